"""Scenes: TOML files read with tomllib, checked against the schema, resolved to every value.

A scene file may set any subset of the schema's keys; `resolve` fills in the defaults, applies
the quality preset and checks every value, raising SceneError with the key to change. A
resolved scene is a plain nested dict; its identity is the hash of its sorted-key JSON.
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .schema import (BARREL_QUALITY, EDGE_ELEMENT, EDGE_GRADING, EDGE_MOST_ACROSS, ELEMENTS_PER_TURN, FRONT_ACROSS,
                     FRONT_CLAMP_GRADING, FRONT_LAYERS, HASH_NEUTRAL_KEYS, HUMIDITY_KEYS,
                     LAYER_DEFAULTS, MAX_ASPECT_RATIO, MAX_CLAMP_GRADING, QUALITY, QUALITY_KEYS, SCHEMA, Key, SceneError,
                     layer_defaults, layer_keys)

META_KEYS = {"name", "description"}


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Reads a TOML file; SceneError naming the file when it is missing or not TOML."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise SceneError(str(path), f"{what} not found") from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), f"not valid TOML: {err}") from None


def load_scene_file(path: Path) -> dict[str, Any]:
    """Reads a scene TOML file (no validation)."""
    data = read_toml(path, "scene file")
    data.setdefault("name", path.stem)
    return data


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax (numbers, strings in quotes, booleans), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(scene: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    """Applies `dotted.key=value` assignments to a raw scene (a copy is returned)."""
    out = copy.deepcopy(scene)
    for item in assignments:
        if "=" not in item:
            raise SceneError(item, "an override must read dotted.key=value", "e.g. --set layers.top.fiber_angle=30")
        key, _, text = item.partition("=")
        set_dotted(out, key.strip(), parse_value(text.strip()))
    return out


def set_dotted(scene: dict[str, Any], dotted: str, value: Any) -> None:
    """Sets one key of a raw scene. Setting a value in one of its two forms (a relative humidity or
    a chemical potential) replaces the other form the scene may hold: an override or a sweep's
    value is the value, whichever form the file used."""
    parts = dotted.split(".")
    node = scene
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise SceneError(dotted, f"'{part}' is a value, not a table")
    node[parts[-1]] = value
    for (section, name), (_, target) in HUMIDITY_KEYS.items():
        if len(parts) == 2 and parts[0] == section and parts[1] in (name, target):
            node.pop(target if parts[1] == name else name, None)


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f"did you mean '{close[0]}'?" if close else "allowed: " + ", ".join(sorted(options))


def _check_value(dotted: str, key: Key, value: Any) -> Any:
    if key.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(dotted, f"expected a number, got {value!r}", key.describe_range())
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(dotted, f"expected a finite number, got {value!r}")
    elif key.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise SceneError(dotted, f"expected an integer, got {value!r}", key.describe_range())
    elif key.kind is str:
        if not isinstance(value, str):
            raise SceneError(dotted, f"expected a string, got {value!r}", key.describe_range())
    if key.choices and value not in key.choices:
        raise SceneError(dotted, f"{value!r} is not allowed", key.describe_range())
    if key.low is not None and (value < key.low or (key.low_open and value == key.low)):
        raise SceneError(dotted, f"{value!r} is out of range", "allowed: " + key.describe_range())
    if key.high is not None and (value > key.high or (key.high_open and value == key.high)):
        raise SceneError(dotted, f"{value!r} is out of range", "allowed: " + key.describe_range())
    return value


def _merge_table(dotted: str, keys: dict[str, Key], defaults: dict[str, Any], given: Any) -> dict[str, Any]:
    if not isinstance(given, dict):
        raise SceneError(dotted, f"expected a table, got {given!r}")
    out = dict(defaults)
    for name, value in given.items():
        if name not in keys:
            raise SceneError(f"{dotted}.{name}", "unknown key", _suggest(name, keys))
        out[name] = _check_value(f"{dotted}.{name}", keys[name], value)
    return out


def resolve(raw: dict[str, Any]) -> dict[str, Any]:
    """Checks a raw scene and returns it with every value filled in (SceneError if it cannot run)."""
    sections = set(SCHEMA) | {"layers"} | META_KEYS
    for name in raw:
        if name not in sections:
            raise SceneError(name, "unknown section", _suggest(name, sections))
    scene: dict[str, Any] = {"name": str(raw.get("name", "scene"))}
    if "description" in raw:
        scene["description"] = str(raw["description"])
    given = _without_humidity(raw)
    for section, keys in SCHEMA.items():
        defaults = {k: key.default for k, key in keys.items()}
        scene[section] = _merge_table(section, keys, defaults, given.get(section, {}))
    _apply_humidity(scene, raw)
    layers_raw = raw.get("layers", {})
    if not isinstance(layers_raw, dict):
        raise SceneError("layers", "expected a table with 'top' and 'bottom'")
    for name in layers_raw:
        if name not in LAYER_DEFAULTS:
            raise SceneError(f"layers.{name}", "unknown layer", _suggest(name, LAYER_DEFAULTS))
    scene["layers"] = {}
    for layer, spec in LAYER_DEFAULTS.items():
        given = layers_raw.get(layer, {})
        if not isinstance(given, dict):
            raise SceneError(f"layers.{layer}", f"expected a table, got {given!r}")
        model = given.get("model", spec["model"])
        _check_value(f"layers.{layer}.model", layer_keys("active")["model"], model)
        keys = layer_keys(model)
        for name in given:
            if name not in keys:
                other = layer_keys("passive" if model == "active" else "active")
                hint = (f"'{name}' belongs to the {'passive' if model == 'active' else 'active'} model"
                        if name in other else _suggest(name, keys))
                raise SceneError(f"layers.{layer}.{name}", f"not used by a layer of model '{model}'", hint)
        scene["layers"][layer] = _merge_table(f"layers.{layer}", keys, layer_defaults(layer, model), given)
    _apply_quality(scene, raw)
    _check_consistency(scene)
    return scene


def _without_humidity(raw: dict[str, Any]) -> dict[str, Any]:
    """The raw scene without its relative-humidity keys (they are not schema keys of their table)."""
    out = dict(raw)
    for section, name in HUMIDITY_KEYS:
        if isinstance(out.get(section), dict) and name in out[section]:
            out[section] = {k: v for k, v in out[section].items() if k != name}
    return out


def chemical_potential(relative_humidity: float, environment: dict[str, Any]) -> float:
    """mu = R T ln(RH) in J/mol, with the scene's gas constant and temperature."""
    return environment["gas_constant"] * environment["temperature"] * math.log(relative_humidity)


def relative_humidity(mu: float, environment: dict[str, Any]) -> float:
    """RH = exp(mu / (R T)), the inverse of chemical_potential."""
    return math.exp(mu / (environment["gas_constant"] * environment["temperature"]))


def _apply_humidity(scene: dict[str, Any], raw: dict[str, Any]) -> None:
    """Turns load.relative_humidity and environment.relative_humidity0 into the chemical potentials
    they stand for; setting both forms of one value is an error naming both keys."""
    for (section, name), (key, target) in HUMIDITY_KEYS.items():
        table = raw.get(section, {})
        if not isinstance(table, dict) or name not in table:
            continue
        dotted, other = f"{section}.{name}", f"{section}.{target}"
        if target in table:
            raise SceneError(dotted, f"given together with {other}, which it stands for",
                             f"set either {dotted} or {other}, not both")
        rh = _check_value(dotted, key, table[name])
        mu = chemical_potential(rh, scene["environment"])
        try:
            scene[section][target] = _check_value(other, SCHEMA[section][target], mu)
        except SceneError as err:
            raise SceneError(dotted, f"{rh!r} gives {target} = {mu:.6g} J/mol, which is out of range",
                             f"{other}: {err.hint}") from None


def _apply_quality(scene: dict[str, Any], raw: dict[str, Any]) -> None:
    mesh = scene["mesh"]
    explicit = [k for k in QUALITY_KEYS if k in raw.get("mesh", {})]
    if mesh["quality"] != "custom":
        if explicit:
            raise SceneError(f"mesh.{explicit[0]}", f"explicit sizes need mesh.quality = 'custom' (it is '{mesh['quality']}')")
        mesh.update(QUALITY[mesh["quality"]])
        mesh.update(_scene_aware(scene, "clamp_grading" in raw.get("mesh", {}), "edge_grading" in raw.get("mesh", {})))
        # the preset's load path on a coarser mesh is a saving, not a requirement: a scene whose
        # layers are too thin for that mesh follows the path on its own mesh
        if path_mesh_differs(mesh) and _worst_aspect(scene["geometry"], mesh, *path_mesh_counts(mesh))[0] > MAX_ASPECT_RATIO:
            mesh.update(path_elements_length=0, path_elements_width=0)


def _scene_aware(scene: dict[str, Any], own_grading: bool, own_edges: bool = False) -> dict[str, Any]:
    """The scene-aware part of a preset, from the reduced model's shape: elements along the length
    for its turns (ELEMENTS_PER_TURN); on a clamped strip without a grading of its own, a barrel's
    mesh (BARREL_QUALITY), or at fine the grading its turns allow and, without an edge grading of
    its own, the rows across the width that the free edges need (EDGE_ELEMENT); on a coupled
    transient whose diffusion front is still inside the active layer, the elements it needs
    (_front_mesh)."""
    from .reduced import clamp_driven_barrel, estimate
    from .swelling import SwellingError
    try:
        shape = estimate(scene)
    except (SwellingError, ArithmeticError, ValueError, np.linalg.LinAlgError):
        # no reduced shape (as run.guess_arguments): the plain preset, and a diffusion front's elements
        return _front_mesh(scene, {}, 0.0, own_grading, own_edges)
    mesh, length, quality = scene["mesh"], scene["geometry"]["length"], scene["mesh"]["quality"]
    turns = shape["turns"] or 0.0
    along = max(mesh["elements_length"], math.ceil(ELEMENTS_PER_TURN[quality] * turns))
    changes: dict[str, Any] = {"elements_length": along}
    if scene["boundary"]["support"] == "clamp" and not own_grading:
        if clamp_driven_barrel(shape):
            changes.update(BARREL_QUALITY[quality])
        elif quality == "fine":
            changes["clamp_grading"] = _turn_grading(length, along, turns, quality, MAX_CLAMP_GRADING)
    if quality == "fine" and not own_edges:
        changes.update(_edge_rows(scene["geometry"], changes.get("elements_width", mesh["elements_width"])))
    if quality == "fine":
        # the load path on standard's mesh, whose solution is then the second one of the error
        # estimate: fig4b's estimate from 20 x 2 was 60 times its true error, from 40 x 4 8 times
        standard = copy.deepcopy(scene)
        standard["mesh"].update(QUALITY["standard"], quality="standard")
        standard["mesh"].update(_scene_aware(standard, own_grading, own_edges))
        changes.update(path_elements_length=standard["mesh"]["elements_length"],
                       path_elements_width=standard["mesh"]["elements_width"])
    return _front_mesh(scene, changes, turns, own_grading, own_edges)


def _turn_grading(length: float, along: int, turns: float, quality: str, most: float) -> float:
    """The strongest grading towards the clamp, at most `most`, whose coarsest element keeps the
    preset's ELEMENTS_PER_TURN on a strip of `turns` turns."""
    from .mesh import grading_within
    per_turn = length / turns if turns else math.inf
    return grading_within(length, along, per_turn / ELEMENTS_PER_TURN[quality], most)


def diffusion_length(scene: dict[str, Any]) -> float:
    """How far the water diffuses into the active layer by the end of a transient, sqrt(D t): t is
    the end time, or for a humidity cycle period / pi (its penetration depth) if that is shorter."""
    load = scene["load"]
    time = load["end_time"] if load["profile"] != "sine" else min(load["end_time"], load["period"] / math.pi)
    return math.sqrt(scene["layers"]["top"]["diffusivity"] * time)


def _front_mesh(scene: dict[str, Any], changes: dict[str, Any], turns: float, own_grading: bool,
                own_edges: bool) -> dict[str, Any]:
    """`changes` with the elements that a coupled transient's diffusion front needs where it has not
    crossed the active layer by the end (FRONT_* in schema.py): rows across graded towards the
    edges, the length graded towards the clamp (as far as ELEMENTS_PER_TURN allows) and elements
    through the active layer per diffusion length. Other scenes: `changes` as they are."""
    from .run import transient_mode
    # a passive top layer has no diffusion (_check_consistency then says what to change)
    if scene["load"]["kind"] != "transient" or scene["layers"]["top"]["model"] != "active":
        return changes
    if transient_mode(scene)[0] != "coupled":
        return changes
    g, mesh, quality = scene["geometry"], scene["mesh"], scene["mesh"]["quality"]
    front = diffusion_length(scene)
    if front >= g["thickness_top"]:
        return changes
    changes = dict(changes)
    layers = math.ceil(FRONT_LAYERS[quality] * g["thickness_top"] / front)
    changes["elements_top"] = max(mesh["elements_top"], layers)
    if not own_edges:
        changes.update(elements_width=max(changes.get("elements_width", mesh["elements_width"]), FRONT_ACROSS[quality]),
                       edge_grading=EDGE_GRADING)
    if scene["boundary"]["support"] == "clamp" and not own_grading:
        along = changes.get("elements_length", mesh["elements_length"])
        grading = _turn_grading(g["length"], along, turns, quality, FRONT_CLAMP_GRADING)
        changes["clamp_grading"] = max(changes.get("clamp_grading", mesh["clamp_grading"]), grading)
    return changes


def _edge_rows(g: dict[str, Any], across: int) -> dict[str, Any]:
    """Elements across the width and their grading towards the free edges that keep the edge
    elements at most EDGE_ELEMENT strip thicknesses wide (schema.py): the preset's row if it does
    already, else graded EDGE_GRADING:1, doubled until it does (at most EDGE_MOST_ACROSS)."""
    from .mesh import finest_element
    largest = EDGE_ELEMENT * (g["thickness_top"] + g["thickness_bottom"])
    if g["width"] / across <= largest:
        return {}
    while finest_element(g["width"] / 2, across // 2, EDGE_GRADING) > largest and 2 * across <= EDGE_MOST_ACROSS:
        across *= 2
    return {"elements_width": across, "edge_grading": EDGE_GRADING}


def _check_consistency(scene: dict[str, Any]) -> None:
    g, mesh, load = scene["geometry"], scene["mesh"], scene["load"]
    if mesh["elements_width"] % 2:
        raise SceneError("mesh.elements_width", f"{mesh['elements_width']} is odd",
                         "use an even number so that the mid-line y = 0 is a line of nodes")
    _check_aspect_ratio(g, mesh, mesh["elements_length"], mesh["elements_width"], "elements")
    if load["kind"] != "transient" and path_mesh_differs(mesh):
        _check_path_mesh(g, mesh)
    models = {layer: scene["layers"][layer]["model"] for layer in ("top", "bottom")}
    if "active" not in models.values():
        raise SceneError("layers.top.model", "no active layer: nothing would deform", "set one layer's model to 'active'")
    if load["kind"] == "transient":
        _check_transient(scene)
    elif scene["boundary"]["support"] == "confined":
        raise SceneError("boundary.support", "'confined' is a support of transient scenes", "use 'clamp' or 'free'")
    s = scene["solver"]
    if s["min_step"] > s["initial_step"]:
        raise SceneError("solver.min_step", f"{s['min_step']:g} exceeds solver.initial_step = {s['initial_step']:g}")
    if s["initial_step"] > s["max_step"]:
        raise SceneError("solver.initial_step", f"{s['initial_step']:g} exceeds solver.max_step = {s['max_step']:g}")


def _worst_aspect(g: dict[str, Any], mesh: dict[str, Any], along: int, across: int) -> tuple[float, str, str]:
    """(largest in-plane size over layer thickness, its layer, its direction) of a mesh with
    `along` x `across` cells in plane and the scene's cells through the layers."""
    return max((g[direction] / count / (g[f"thickness_{layer}"] / mesh[f"elements_{layer}"]), layer, direction)
               for layer in ("top", "bottom") for direction, count in (("length", along), ("width", across)))


def _check_aspect_ratio(g: dict[str, Any], mesh: dict[str, Any], along: int, across: int, prefix: str) -> None:
    """Elements of a mesh with `along` x `across` cells in plane (keys mesh.<prefix>_length, _width)."""
    ratio, layer, direction = _worst_aspect(g, mesh, along, across)
    if ratio > MAX_ASPECT_RATIO:
        raise SceneError(f"mesh.{prefix}_{direction}",
                         f"elements {ratio:.0f} times longer ({direction}) than thick in the {layer} layer",
                         f"keep the aspect ratio below {MAX_ASPECT_RATIO:g}: more elements along the "
                         f"{direction} or fewer through the layer")


def path_mesh_differs(mesh: dict[str, Any]) -> bool:
    """Whether a steady scene follows its load path on a mesh of its own (mesh.path_elements_*)."""
    return (mesh["path_elements_length"], mesh["path_elements_width"]) not in {
        (0, 0), (mesh["elements_length"], mesh["elements_width"])}


def path_mesh_counts(mesh: dict[str, Any]) -> tuple[int, int]:
    """Elements along and across the load path's mesh (0 in a key: that of the final mesh)."""
    return (mesh["path_elements_length"] or mesh["elements_length"], mesh["path_elements_width"] or mesh["elements_width"])


def _check_path_mesh(g: dict[str, Any], mesh: dict[str, Any]) -> None:
    along, across = path_mesh_counts(mesh)
    if mesh["refine"] > 1:
        raise SceneError("mesh.path_elements_length", "a load path on a mesh of its own and mesh.refine > 1 exclude "
                         "each other", "set mesh.refine = 1 or both mesh.path_elements_* to 0")
    if along > mesh["elements_length"] or across > mesh["elements_width"]:
        raise SceneError("mesh.path_elements_length", f"the load path's mesh ({along} x {across}) is finer than the "
                         f"mesh ({mesh['elements_length']} x {mesh['elements_width']})",
                         "use at most as many elements along and across on the path")
    if across % 2:
        raise SceneError("mesh.path_elements_width", f"{across} is odd",
                         "use an even number so that the mid-line y = 0 is a line of nodes")
    _check_aspect_ratio(g, mesh, along, across, "path_elements")


def _check_transient(scene: dict[str, Any]) -> None:
    """What the coupled solver needs (nothing is launched when these fail)."""
    layers, mesh, s = scene["layers"], scene["mesh"], scene["solver"]
    if layers["top"]["model"] != "active" or layers["bottom"]["model"] != "passive":
        raise SceneError("layers.bottom.model", "a transient scene needs an active top layer on a passive bottom layer",
                         "the coupled solver has mu unknowns in the top layer only (section 5)")
    if scene["boundary"]["support"] == "free":
        raise SceneError("boundary.support", "a transient scene is clamped or confined", "set boundary.support = 'clamp'")
    if mesh["order"] == 1:
        raise SceneError("mesh.order", "P1 locks in bending and leaves mu no interior node", "use mesh.order = 2 or 3")
    if mesh["order"] == 2 and mesh["elements_top"] * mesh["refine"] < 2:
        raise SceneError("mesh.elements_top", "with mesh.order = 2 (mu in P1) one element through the top layer leaves "
                         "mu no node inside it", "use mesh.elements_top >= 2, or mesh.order = 3 (mu in P2)")
    if scene["load"]["profile"] == "sine" and s["transient_mode"] == "quasi-static":
        raise SceneError("solver.transient_mode", "the quasi-static mode follows monotone loads only (ramp or step)",
                         "use 'coupled' or 'auto' for a humidity cycle")
    if s["min_time_step"] > s["initial_time_step"]:
        raise SceneError("solver.min_time_step", f"{s['min_time_step']:g} s exceeds solver.initial_time_step = "
                         f"{s['initial_time_step']:g} s")


def scene_hash(scene: dict[str, Any], solver_version: str) -> str:
    """Identity of a resolved scene and the solver version (sorted-key JSON, SHA-256, 16 hex digits)."""
    hashed = {k: dict(v) if isinstance(v, dict) else v for k, v in scene.items() if k not in META_KEYS}
    for section, key in HASH_NEUTRAL_KEYS:
        default = SCHEMA[section][key].default
        if section in hashed and hashed[section].get(key, default) == default:
            hashed[section].pop(key, None)
    # a section all of whose keys are hash-neutral at their defaults (contact) hashes as if it did not exist
    hashed = {k: v for k, v in hashed.items() if v != {}}
    payload = json.dumps({"scene": hashed, "solver": solver_version}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def to_toml(scene: dict[str, Any]) -> str:
    """Writes a resolved scene as TOML (tables of scalars only)."""
    lines: list[str] = []
    for key in ("name", "description"):
        if key in scene:
            lines.append(f"{key} = {_toml_scalar(scene[key])}")

    def table(prefix: str, values: dict[str, Any]) -> None:
        scalars = {k: v for k, v in values.items() if not isinstance(v, dict)}
        if scalars:
            lines.append("")
            lines.append(f"[{prefix}]")
            lines.extend(f"{k} = {_toml_scalar(v)}" for k, v in scalars.items())
        for k, v in values.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}", v)

    for section, values in scene.items():
        if isinstance(values, dict):
            table(section, values)
    return "\n".join(lines) + "\n"


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))


def freefem_arguments(scene: dict[str, Any]) -> list[str]:
    """Command-line flags for the FreeFEM scripts (edp/hm_params.idp) from a resolved scene."""
    args: list[str] = []

    def add(flag_name: str, value: Any) -> None:
        args.extend([flag_name, value if isinstance(value, str) else repr(value)])

    for section, keys in SCHEMA.items():
        if section in ("mesh",):
            continue
        for name in keys:
            add("-hm_" + f"{section}_{name}", scene[section][name])
    for layer in ("top", "bottom"):
        for name, value in scene["layers"][layer].items():
            add(f"-hm_layers_{layer}_{name}", value)
    for name in ("elements_length", "elements_width", "elements_top", "elements_bottom"):
        add(f"-hm_mesh_{name}", scene["mesh"][name])
    return args
