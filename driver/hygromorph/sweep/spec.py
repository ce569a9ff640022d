"""Sweep files: a base scene and the values its points vary, expanded and checked into Points.

A sweep file (TOML, `cases/sweeps/`):

    base = "../fig5a.toml"          # scene file, relative to the sweep file
    quality = "draft"               # optional: mesh.quality of every point
    [vary]                          # cartesian product of these values
    "layers.top.fiber_angle" = {start = 0.0, stop = 90.0, step = 15.0}
    "geometry.width" = [0.001, 0.002]
    [zip]                           # lists of equal length, varied together (one point per row)
    "geometry.thickness_top" = [1e-4, 2e-4]
    "geometry.thickness_bottom" = [2e-4, 1e-4]

A range {start, stop, step} holds start, start + step, ... up to stop, and stop itself when it
lands on the grid (within 1e-9 of a step). Every point's scene is resolved and checked before
anything is launched.
"""
from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from .. import __version__
from ..scene import apply_overrides, load_scene_file, read_toml, resolve, scene_hash, set_dotted
from ..schema import SceneError

SWEEP_KEYS = {"base", "quality", "vary", "zip", "name", "description"}
GRID_SLACK = 1e-9  # a range's stop is included when within this fraction of a step of the grid


@dataclass(frozen=True)
class Point:
    """One point: the values it sets (dotted key -> value) and its resolved scene."""

    values: dict[str, Any]
    scene: dict[str, Any]
    hash: str

    @property
    def folder(self) -> str:
        return self.hash


@dataclass
class Sweep:
    """A parsed sweep file: the base scene (raw), its varied keys and the points' values."""

    name: str
    source: Path
    base: Path
    quality: str | None
    keys: list[str]
    combos: list[dict[str, Any]]


# ---------------------------------------------------------------- sweep files


def expand_range(key: str, spec: dict[str, Any]) -> list[float | int]:
    """Values of a range {start, stop, step}: start + i step up to stop (stop included when on the grid)."""
    unknown = set(spec) - {"start", "stop", "step"}
    missing = {"start", "stop", "step"} - set(spec)
    if unknown or missing:
        raise SceneError(key, "a range is a table {start, stop, step}",
                         f"unknown: {', '.join(sorted(unknown))}" if unknown else f"missing: {', '.join(sorted(missing))}")
    start, stop, step = spec["start"], spec["stop"], spec["step"]
    for name, value in (("start", start), ("stop", stop), ("step", step)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SceneError(f"{key}.{name}", f"expected a finite number, got {value!r}")
    if step == 0 or (stop - start) * step < 0:
        raise SceneError(f"{key}.step", f"step {step!r} does not lead from {start!r} to {stop!r}",
                         "use a non-zero step with the sign of stop - start")
    count = int(math.floor((stop - start) / step + GRID_SLACK)) + 1
    integers = all(isinstance(v, int) for v in (start, stop, step))
    values: list[float | int] = []
    for i in range(count):
        value = start + i * step
        values.append(int(value) if integers else float(f"{value:.12g}"))
    return values


def _values(key: str, spec: Any) -> list[Any]:
    if isinstance(spec, dict):
        return expand_range(key, spec)
    if isinstance(spec, list):
        if not spec:
            raise SceneError(key, "an empty list of values")
        if any(isinstance(v, (list, dict)) for v in spec):
            raise SceneError(key, "values must be scalars (numbers, strings)")
        return list(spec)
    raise SceneError(key, f"expected a list of values or a range {{start, stop, step}}, got {spec!r}")


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a [vary] or [zip] table: `layers.top.fiber_angle = [...]` without quotes is a
    nested table in TOML; a table with a `start` is a range, not a level of keys."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict) and "start" not in value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def expand(vary: dict[str, Any], zipped: dict[str, Any] | None = None) -> tuple[list[str], list[dict[str, Any]]]:
    """The varied keys and the points' values: the cartesian product of `vary` times the rows of `zip`."""
    vary, zipped = flatten(vary), flatten(zipped or {})
    both = sorted(set(vary) & set(zipped))
    if both:
        raise SceneError(both[0], "is in both [vary] and [zip]", "list each key once")
    axes = [(key, _values(f"vary.{key}", spec)) for key, spec in vary.items()]
    rows: list[dict[str, Any]] = [{}]
    if zipped:
        columns = {key: _values(f"zip.{key}", spec) for key, spec in zipped.items()}
        lengths = {key: len(v) for key, v in columns.items()}
        if len(set(lengths.values())) > 1:
            raise SceneError("zip", "lists of different lengths: " + ", ".join(f"{k} has {n}" for k, n in lengths.items()),
                             "the lists of [zip] are varied together and need the same length")
        n = next(iter(lengths.values()))
        rows = [{key: columns[key][i] for key in columns} for i in range(n)]
    keys = [key for key, _ in axes] + list(zipped)
    if not keys:
        raise SceneError("vary", "nothing is varied", "add a [vary] or [zip] table")
    combos = []
    for product in itertools.product(*(values for _, values in axes)):
        for row in rows:
            combo = {key: value for (key, _), value in zip(axes, product)}
            combo.update(row)
            combos.append(combo)
    return keys, combos


def load_sweep(path: Path) -> Sweep:
    """Reads and checks a sweep file (the points' scenes are checked by `plan`)."""
    data = read_toml(path, "sweep file")
    for key in data:
        if key not in SWEEP_KEYS:
            raise SceneError(key, "unknown key of a sweep file", "allowed: " + ", ".join(sorted(SWEEP_KEYS)))
    if not isinstance(data.get("base"), str):
        raise SceneError("base", "missing or not a string", 'e.g. base = "../fig5a.toml" (relative to the sweep file)')
    quality = data.get("quality")
    if quality is not None and not isinstance(quality, str):
        raise SceneError("quality", f"expected a string, got {quality!r}")
    for table in ("vary", "zip"):
        if not isinstance(data.get(table, {}), dict):
            raise SceneError(table, "expected a table of dotted scene keys")
    keys, combos = expand(data.get("vary", {}), data.get("zip", {}))
    return Sweep(str(data.get("name", path.stem)), path, (path.parent / data["base"]).resolve(), quality, keys, combos)


def plan(base: dict[str, Any], combos: list[dict[str, Any]], overrides: Iterable[str] = (),
         name: str = "point") -> list[Point]:
    """Resolves and checks every point's scene (SceneError names the key and the point)."""
    raw_base = apply_overrides(base, list(overrides))
    points = []
    for combo in combos:
        raw = copy.deepcopy(raw_base)
        label = ", ".join(f"{k}={v}" for k, v in combo.items())
        raw["name"] = f"{name} {label}"
        for key, value in combo.items():
            set_dotted(raw, key, value)
        try:
            scene = resolve(raw)
        except SceneError as err:
            raise SceneError(err.key, f"{err.message} (at the point {label})", err.hint) from None
        points.append(Point(dict(combo), scene, scene_hash(scene, __version__)))
    return points


def plan_sweep(sweep: Sweep, overrides: Iterable[str] = (), quality: str | None = None) -> list[Point]:
    assignments = []
    if quality or sweep.quality:
        assignments.append(f'mesh.quality="{quality or sweep.quality}"')
    return plan(load_scene_file(sweep.base), sweep.combos, [*assignments, *overrides], sweep.name)
