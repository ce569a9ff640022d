"""One run: scene -> mesh -> FreeFEM -> raw results -> summary, tables and pictures.

Output folder (SI units everywhere):
  scene.toml    the fully resolved scene          summary.json  key outputs, named, with units
  history.csv   one row per accepted load step    midline.csv   lines, frame, k1, k2, tau along X
  newton.csv    one row per Newton iteration      shape.vtu     ParaView file (Warp By Vector)
  shape.png     picture of the deformed strip     log.txt       FreeFEM's full console output
  series.pvd    transient: ParaView time series   morph.gif     transient: the shape through time
  raw/          FreeFEM's own files (mesh.msh, params.csv, result.csv, lines.csv, ...; a nested run's
                path stage also lines_path.csv and path_tip_* in result.csv, for error_estimate)
Every file is written atomically (a temporary file renamed into place): a reader never sees a
half-written result, and an interrupted or failed run leaves what it computed with
"converged": false in summary.json.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from . import __version__
from .freefem import FreeFemError, check_freefem, run_script
from .mesh import BoxMesh, nested_grading, write_box_mesh
from .outdir import OutputError, copy_atomic, prepare_output, write_atomic  # noqa: F401 (re-exported)
from .schema import SceneError
from .scene import freefem_arguments, path_mesh_counts, path_mesh_differs, relative_humidity, scene_hash, to_toml
from .estimate import error_estimate, promise_warning
from .shapes import frame_closest_turn_distance, midline_frame, self_overlap, shape_measures

SCRIPTS = {1: "steady-p1.edp", 2: "steady.edp", 3: "steady-p3.edp"}
TRANSIENT_SCRIPTS = {2: "transient.edp", 3: "transient-p3.edp"}

UNITS = {
    "tip_displacement": "m", "curvature": "1/m", "twist": "1/m", "width_curvature": "1/m",
    "helix_radius": "m", "helix_pitch": "m", "axial_width": "m", "turn_radii": "m", "closest_turn_distance": "m", "elastic_energy": "J", "wall_s": "s", "cpu_s": "s",
    "mu0": "J/mol", "mu_ext": "J/mol", "relative_humidity0": "", "relative_humidity": "",
    "time_reached": "s", "water_mol": "mol", "uptake_mol": "mol", "flux_mol": "mol", "rate_mol": "mol", "timings": "s (the *_cpu_s entries)",
    "error_estimate": "those of the outputs estimated (m, 1/m); relative: a fraction",
    "contact": "min_gap, max_depth: m; max_pressure: Pa; search_cpu_s: s; engaged_load: load fraction",
}


# What a run folder may hold, in the order `hygromorph run` lists them
OUTPUT_FILES = ("summary.json", "history.csv", "midline.csv", "newton.csv", "shape.vtu", "shape.png", "series.pvd",
                "morph.gif", "log.txt")


def mark_interrupted(out: Path, signal_name: str) -> None:
    """Records a run stopped outside FreeFEM: its placeholder summary says "interrupted by SIG..."."""
    path = out / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    if summary.get("error") == "running":
        summary["error"] = f"interrupted by {signal_name}"
        write_atomic(path, json.dumps(summary, indent=2) + "\n")


def written(path: Path) -> bool:
    """A file FreeFEM has written something into (one it opened and was stopped before writing to is empty)."""
    return path.exists() and path.stat().st_size > 0


def read_result(path: Path) -> dict[str, float]:
    if not written(path):
        return {}
    table = pd.read_csv(path)
    return {str(k): float(v) for k, v in zip(table["name"], table["value"])}


def base_mesh(scene: dict[str, Any], along: int | None = None, across: int | None = None) -> BoxMesh:
    """The scene's mesh, or with `along` x `across` cells in plane (the load path's mesh, graded so that
    its nodes along x are nodes of the scene's mesh: the path's solution then starts the final solve
    without the kinks of an interpolation across element boundaries)."""
    g, m = scene["geometry"], scene["mesh"]
    n, k = along or m["elements_length"], across or m["elements_width"]
    return BoxMesh(g["length"], g["width"], g["thickness_top"], g["thickness_bottom"], n, k,
                   m["elements_top"], m["elements_bottom"], nested_grading(m["clamp_grading"], m["elements_length"], n),
                   nested_grading(m["edge_grading"], m["elements_width"] // 2, k // 2))


def mesh_arguments(scene: dict[str, Any], mode: str, raw: Path) -> list[str]:
    """Writes the mesh files of a run into `raw` and returns their FreeFEM flags. A steady scene with
    mesh.path_elements_* follows its load path on a mesh of its own (mesh.msh) and solves once on
    the scene's mesh (final_mesh.msh); transient ones solve on the scene's mesh throughout."""
    args = ["-hm_mesh_refine", str(scene["mesh"]["refine"])]
    if mode == "steady" and path_mesh_differs(scene["mesh"]):
        along, across = path_mesh_counts(scene["mesh"])
        args += ["-hm_mesh_file", str(write_box_mesh(base_mesh(scene, along, across), raw / "mesh.msh")),
                 "-hm_mesh_final_file", str(write_box_mesh(base_mesh(scene), raw / "final_mesh.msh"))]
    else:
        args += ["-hm_mesh_file", str(write_box_mesh(base_mesh(scene), raw / "mesh.msh"))]
    return args


TIMING_COUNTS = ("residual_evaluations", "tangent_assemblies", "chord_solves", "updates", "tangent_nnz")
TIMING_KEYS = ("residual_cpu_s", "assembly_cpu_s", "factorization_cpu_s", "chord_solve_cpu_s", "update_cpu_s", *TIMING_COUNTS)


def path_outputs(raw: Path, result: dict[str, float]) -> dict[str, Any] | None:
    """A nested run's path-stage outputs at full load (steady.edp: lines_path.csv, path_tip_* in result.csv),
    measured as the final ones are (shapes.py); None when the run wrote none."""
    if not written(raw / "lines_path.csv") or "path_tip_ux" not in result:
        return None
    measures = shape_measures(midline_frame(pd.read_csv(raw / "lines_path.csv")))
    return {"tip_displacement": [result[f"path_tip_u{a}"] for a in "xyz"], "curvature": [measures["k1"], measures["k2"]],
            "twist": measures["tau"]}


def summarize(scene: dict[str, Any], result: dict[str, float], measures: dict[str, Any], run_info: dict[str, Any],
              mode: str = "steady", path: dict[str, Any] | None = None) -> dict[str, Any]:
    """summary.json from FreeFEM's result.csv (`result`), the shape `measures` and the run's facts; `path`: the
    path stage's outputs of a nested run (path_outputs), for the error estimate."""
    converged = bool(result.get("converged", 0)) and run_info["returncode"] == 0 and not run_info["error"]
    summary: dict[str, Any] = {
        "scene": scene["name"],
        "hash": run_info["hash"],
        "converged": converged,
        "error": run_info["error"] or None,
        "load_fraction": result.get("load_fraction"),
        "tip_displacement": [result[k] for k in ("tip_ux", "tip_uy", "tip_uz")] if "tip_ux" in result else None,
    }
    # the humidity in both of its forms: the chemical potential the model uses and the relative humidity
    environment, load = scene["environment"], scene["load"]
    summary["mu0"] = environment["mu0"]
    summary["relative_humidity0"] = relative_humidity(environment["mu0"], environment)
    if load["kind"] != "target":
        summary["mu_ext"] = load["mu_ext"]
        summary["relative_humidity"] = relative_humidity(load["mu_ext"], environment)
    if measures:
        summary.update({
            "curvature": [measures["k1"], measures["k2"]],
            "twist": measures["tau"],
            "width_curvature": measures["width_curvature"],
            "helix_radius": measures["helix_radius"],
            "helix_pitch": measures["helix_pitch"],
            "turns": measures["turns"],
            "axial_width": measures["axial_width"],
            "self_overlap": self_overlap(measures, scene["geometry"]["thickness_top"] + scene["geometry"]["thickness_bottom"],
                                         bool(result.get("contact_on"))),
            "turn_radii": measures.get("turn_radii"),
            "closest_turn_distance": measures.get("closest_turn_distance"),
        })
        if measures["self_overlap"] and not result.get("contact_on"):
            summary.setdefault("warnings", []).append(
                f"self-overlap: {measures['turns']:.2f} turns with pitch {1e3 * measures['helix_pitch']:.2f} mm below the "
                f"strip's axial width {1e3 * measures['axial_width']:.2f} mm; the turns pass through each other "
                "(contact.self is off)")
    for key in ("dofs", "path_dofs", "element_order", "nested", "load_steps", "rejected_steps",
                "newton_iterations_path", "newton_iterations_final", "factorizations"):
        if key in result:
            summary[key] = int(result[key])
    if "newton_iterations_path" in result:
        summary["newton_iterations"] = int(result["newton_iterations_path"] + result["newton_iterations_final"])
    # the discretisation error, from the path stage's solution against the final one (estimate.py)
    summary["error_estimate"] = error_estimate(scene, mode, summary, path)
    warning = promise_warning(summary["error_estimate"], scene)
    if warning:
        summary.setdefault("warnings", []).append(warning)
    if "guess_used" in result:
        # solver.start = "reduced": the full-load attempt from the reduced model's shape (counted in
        # newton_iterations_path), and whether the run kept it or fell back to the load path
        summary["start_used"] = "reduced" if result["guess_used"] else "path"
        summary["newton_iterations_guess"] = int(result["newton_iterations_guess"])
        summary["guess"] = {"newton_status": int(result["guess_status"]),
                            "curvature": result["guess_k1"], "twist": result["guess_tau"],
                            "converged_curvature": result["guess_converged_k1"],
                            "converged_twist": result["guess_converged_tau"],
                            "tip_shift_over_length": result["guess_tip_shift"]}
    elif "newton_iterations_path" in result and scene["load"]["kind"] != "transient":
        summary["start_used"] = "path"
    if "contact_on" in result:
        # contact.self = "on" or "auto" (edp/hm_contact.idp, docs/contact.md): whether the contact was on
        # at the end, from which load fraction (-1: from the start), and its state there
        summary["contact"] = {
            "on": bool(result["contact_on"]), "engaged_load": result["contact_engaged_load"],
            "pairs": int(result["contact_pairs"]), "min_gap": result.get("min_gap"),
            "max_depth": result["contact_max_depth"], "max_pressure": result["contact_max_pressure"],
            "slaves": int(result["contact_slaves"]), "facets": int(result["contact_facets"]),
            "searches": int(result["contact_searches"]), "search_cpu_s": result["contact_search_cpu_s"]}
        if "contact_rim_groups" in result:
            # the smooth formulation: points in contact beyond another part's rim, where its surface
            # fades out, and their smallest (extrapolated) gap; min_gap leaves them out
            summary["contact"]["rim_contacts"] = int(result["contact_rim_groups"])
            summary["contact"]["rim_min_gap"] = result.get("contact_rim_min_gap")
    for key in ("time_steps", "time_order_2_steps", "displacement_dofs", "mu_dofs", "settled", "frames"):
        if key in result:
            summary[key] = int(result[key])
    for key in ("relative_residual", "min_det_F", "max_strain", "elastic_energy", "time_reached", "water_mol",
                "uptake_mol", "flux_mol", "rate_mol", "cpu_s"):
        if key in result:
            summary[key] = result[key]
    if "path_assembly_cpu_s" in result:
        # where the Newton iterations spend their time, per discretisation level (CPU s of FreeFEM, hm_newton.idp)
        summary["timings"] = {level: {key: (int(result[level + "_" + key]) if key in TIMING_COUNTS else result[level + "_" + key])
                                      for key in TIMING_KEYS if level + "_" + key in result}
                              for level in ("path", "final")}
    summary["wall_s"] = run_info["wall_s"]
    summary["freefem_version"] = run_info["freefem_version"]
    summary["hygromorph_version"] = __version__
    summary["units"] = UNITS
    return summary


QUASI_STATIC_RATIO = 1e-3  # diffusion time over ramp time below which `auto` goes quasi-static


def transient_mode(scene: dict[str, Any]) -> tuple[str, str]:
    """The mode a transient scene runs in, and why (coupled or quasi-static)."""
    load, top = scene["load"], scene["layers"]["top"]
    requested = scene["solver"]["transient_mode"]
    diffusion_time = scene["geometry"]["thickness_top"] ** 2 / top["diffusivity"]
    if load["profile"] == "sine" or requested == "coupled":
        if requested == "quasi-static":
            raise SceneError("solver.transient_mode", "the quasi-static mode follows monotone loads only (ramp or step)",
                             "use 'coupled' for a humidity cycle")
        return "coupled", f"coupled: diffusion time h_top^2/D = {diffusion_time:.3g} s"
    loading_time = load["ramp_time"] if load["profile"] == "ramp" else 0.0
    why = (f"diffusion time h_top^2/D = {diffusion_time:.3g} s, loading time {loading_time:.3g} s")
    if requested == "quasi-static":
        return "quasi-static", f"quasi-static (as asked): {why}"
    if loading_time > 0 and diffusion_time < QUASI_STATIC_RATIO * loading_time:
        return "quasi-static", (f"quasi-static: {why}, {loading_time / diffusion_time:.2g} times longer; the strip passes "
                                "through steady states (solver.transient_mode = 'coupled' solves the diffusion)")
    return "coupled", f"coupled: {why}"


def quasi_static_scene(scene: dict[str, Any]) -> dict[str, Any]:
    """The steady scene whose load path is the quasi-static history of a transient ramp or step."""
    steady = json.loads(json.dumps(scene))
    steady["load"]["kind"] = "steady"
    return steady


def quasi_static_history(history: pd.DataFrame, scene: dict[str, Any]) -> pd.DataFrame:
    """Maps the steady load path (load fraction s) to time: mu_ext(t) = mu0 + s (mu_ext - mu0)."""
    load, mu0 = scene["load"], scene["environment"]["mu0"]
    s = history["load_fraction"]
    ramp = load["ramp_time"] if load["profile"] == "ramp" else 0.0
    out = history.copy()
    out.insert(1, "t", s * ramp)
    out.insert(2, "mu_ext", mu0 + s * (load["mu_ext"] - mu0))
    return out


def with_step_measures(history: pd.DataFrame, lines_dir: Path) -> pd.DataFrame:
    """Adds the mean curvatures k1, k2 and twist (1/m) of every accepted step to a transient history."""
    rows = []
    for step in history["step"]:
        path = lines_dir / f"step_{100000 + int(step)}.csv"
        measures = shape_measures(midline_frame(pd.read_csv(path))) if path.exists() else {}
        rows.append({"curvature_k1": measures.get("k1"), "curvature_k2": measures.get("k2"), "twist": measures.get("tau")})
    return pd.concat([history.reset_index(drop=True), pd.DataFrame(rows)], axis=1)


def write_series(raw: Path, out: Path, scene: dict[str, Any]) -> pd.DataFrame:
    """ParaView time series: out/series/frame_*.vtu, out/series.pvd (time in s) and out/series.csv
    (frame, t, mu_ext, file); the quasi-static mode's frames are at load fractions, mapped to time."""
    frames = pd.read_csv(raw / "frames.csv")
    if "load_fraction" in frames.columns:
        frames = quasi_static_history(frames, scene)
    frames = frames[[c for c in ("frame", "step", "t", "mu_ext", "file") if c in frames.columns]]
    write_atomic(out / "series.csv", frames.to_csv(index=False))
    series = out / "series"
    series.mkdir(exist_ok=True)
    entries = []
    for _, row in frames.iterrows():
        if (raw / row["file"]).exists():
            copy_atomic(raw / row["file"], series / row["file"])
            entries.append(f'    <DataSet timestep="{row["t"]:.9g}" part="0" file="series/{row["file"]}"/>')
    write_atomic(out / "series.pvd", '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                 + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")
    return frames


def guess_arguments(scene: dict[str, Any]) -> list[str]:
    """solver.start = "reduced": the reduced model's shape (reduced.estimate) as FreeFEM's -hm_guess_* flags (SI),
    the start of steady.edp's full-load Newton attempt (edp/hm_shape_guess.idp); none for "path"."""
    if scene["solver"].get("start", "path") != "reduced" or scene["boundary"]["support"] != "clamp":
        return []
    from .reduced import CLAMP_LAYER, clamp_driven_barrel, estimate
    from .swelling import SwellingError
    try:
        e = estimate(scene)
    except (SwellingError, ArithmeticError, ValueError, np.linalg.LinAlgError):
        return []  # no reduced shape for this scene: the load path, as with start = "path"
    g = scene["geometry"]
    k1, tau, kw = e["curvature"][0], e["twist"], e["width_curvature"]
    # over the clamp layer the mid-line bends without twisting; with the helix's k1 (a kink in k1 there
    # cost fig3b 5 more iterations), but with the clamp's own k1 on a barrel, whose bend is all there
    values = {"k1": k1, "tau": tau, "width_curvature": kw, "clamp_k1": e["clamp_curvature"] if clamp_driven_barrel(e) else k1,
              "clamp_layer": min(CLAMP_LAYER * g["width"], g["length"]), "stretch": e["midline_stretch"]}
    return [arg for name, value in values.items() for arg in (f"-hm_guess_{name}", repr(float(value)))]


def script_for(scene: dict[str, Any], mode: str | None = None) -> str:
    """The edp/ script that solves a resolved scene (mode: its transient mode, found when None)."""
    if mode is None:
        mode = transient_mode(scene)[0] if scene["load"]["kind"] == "transient" else "steady"
    return (TRANSIENT_SCRIPTS if mode == "coupled" else SCRIPTS)[scene["mesh"]["order"]]


def run_scene(scene: dict[str, Any], out: Path, progress: Callable[[str], None] | None = None,
              render: bool = True) -> dict[str, Any]:
    """Runs a resolved scene into folder `out`; returns the summary (also in summary.json).

    FreeFEM (executable and plugins) and the output folder are checked before anything is
    written: FreeFemError or OutputError, each one line saying what to change.
    """
    if not out.is_absolute():  # FreeFEM runs in out/raw: a relative path there points elsewhere
        raise ValueError(f"run_scene needs an absolute output folder, got {out}; resolve it where it is taken "
                         "(outdir.user_path)")
    transient = scene["load"]["kind"] == "transient"
    mode, why = transient_mode(scene) if transient else ("steady", "")
    script = script_for(scene, mode)
    version = check_freefem((script,))
    prepare_output(out)
    raw = out / "raw"
    if raw.exists():
        shutil.rmtree(raw)
    raw.mkdir()
    run_hash = scene_hash(scene, __version__)
    write_atomic(out / "scene.toml", to_toml(scene))
    started = {"scene": scene["name"], "hash": run_hash, "converged": False, "error": "running",
               "hygromorph_version": __version__}
    write_atomic(out / "summary.json", json.dumps(started, indent=2) + "\n")

    t0 = time.monotonic()
    mesh_args = mesh_arguments(scene, mode, raw)
    if why and progress:
        progress(f"hm-info {why}")
    solved = quasi_static_scene(scene) if mode == "quasi-static" else scene
    args = freefem_arguments(solved) + mesh_args + ["-hm_output_dir", str(raw)]
    if mode == "quasi-static":
        args += ["-hm_output_step_lines", "1"]
    elif mode == "steady":
        args += guess_arguments(solved)
    error = ""
    try:
        ff = run_script(script, args, raw, out / "log.txt", progress)
        returncode, error = ff.returncode, ff.error_line
    except FreeFemError as err:
        returncode, error = -1, str(err)
    wall = time.monotonic() - t0

    try:
        result = read_result(raw / "result.csv")
        measures: dict[str, Any] = {}
        mid_frame = None
        if written(raw / "lines.csv") and result:
            frame = midline_frame(pd.read_csv(raw / "lines.csv"))
            measures = shape_measures(frame)
            measures["closest_turn_distance"] = frame_closest_turn_distance(frame, measures)
            write_atomic(out / "midline.csv", frame.to_csv(index=False))
            row = frame.iloc[len(frame) // 2]
            mid_frame = np.array([[row[f"{d}_{a}"] for a in "xyz"] for d in ("d1", "d2", "d3")])
        for name in ("newton.csv", "shape.vtu"):
            if (raw / name).exists():
                copy_atomic(raw / name, out / name)
        if written(raw / "history.csv"):
            history = pd.read_csv(raw / "history.csv")
            if mode == "quasi-static":
                history = quasi_static_history(history, scene)
            if (raw / "lines").is_dir():
                history = with_step_measures(history, raw / "lines")
            write_atomic(out / "history.csv", history.to_csv(index=False))
        if transient and written(raw / "frames.csv"):
            write_series(raw, out, scene)
        if returncode not in (0, 3) and not error:
            error = f"FreeFEM exited with code {returncode}"
        summary = summarize(scene, result, measures, {"hash": run_hash, "returncode": returncode, "error": error,
                                                      "wall_s": wall, "freefem_version": version},
                            mode, path_outputs(raw, result))
        if transient:
            summary["transient_mode"] = mode
            summary["transient_mode_reason"] = why
        if render and (out / "shape.vtu").exists() and result:
            try:
                from .render import render_shape
                render_shape(out / "shape.vtu", out / "shape.png", scene, summary, mid_frame)
            except Exception as err:  # a picture must never cost the results
                summary.setdefault("warnings", []).append(f"shape.png not written: {err}")
                print(f"hygromorph: warning: shape.png not written: {err}", file=sys.stderr)
        if render and (out / "series.pvd").exists():
            try:
                from .render import render_animation
                frames = pd.read_csv(out / "series.csv")
                render_animation([(out / "series" / f, t, mu) for f, t, mu in zip(frames["file"], frames["t"], frames["mu_ext"])
                                  if (out / "series" / f).exists()], out / "morph.gif", title=scene["name"])
            except Exception as err:  # a picture must never cost the results
                summary.setdefault("warnings", []).append(f"morph.gif not written: {err}")
                print(f"hygromorph: warning: morph.gif not written: {err}", file=sys.stderr)
        write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    except OutputError as err:  # a full disk: record the failure if a small file still fits, keep the rest
        failed = {**started, "error": str(err)}
        try:
            write_atomic(out / "summary.json", json.dumps(failed, indent=2) + "\n")
        except OutputError:
            pass
        raise
    return summary


def run_unless_done(scene: dict[str, Any], folder: Path, who: str) -> Path:
    """Runs `scene` into `folder` (no picture) unless a converged run of the same scene is already there: the
    resumable studies' step (estimate_check, reduced_check). `who` names the caller in the progress line."""
    try:
        done = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):  # not run yet, or stopped while writing
        done = {}
    if not (done.get("converged") and done.get("hash") == scene_hash(scene, __version__)):
        print(f"{who}: running {scene.get('name', 'scene')} into {folder}", file=sys.stderr, flush=True)
        run_scene(scene, folder, render=False)
    return folder
