"""The coupled ladder of `make bench LADDER=coupled` (bench.COUPLED): what a transient run costs, how
far it is from a reference in time, and what it buys against the quasi-static path.

Writes, beside the point folders (bench/coupled/<hash>/, resumable as every bench ladder):
  results.csv   one row per level: scene, quality, the mode it ran in (coupled or quasi-static), the
                diffusivity D, scheme (bdf1, bdf2; "-" for quasi-static), time tolerance, unknowns
                (of which mu), time steps (load steps in the quasi-static mode), BDF2 steps,
                rejected steps, Newton iterations, Schur fallbacks (iterations solved by the block
                LU), CPU s (FreeFEM's clock), wall s, peak MiB, the time reached, the end tip
                (ux, uy, uz, m) and, for the rows that have a reference in time (the level tagged
                "reference": the same scene and quality at a tight time tolerance):
                  ref_err_ramp_end  |tip - tip_ref| at the end of the ramp over |tip_ref| there
                  ref_err_max       max over the run's times up to the reference's last one of
                                    |tip(t) - tip_ref(t)| over max |tip_ref| (tip_ref interpolated)
  lag.csv       for each coupled run of a scene that also has a level in the quasi-static mode
                (solver.transient_mode = "quasi-static", not auto's) at the same quality: tip_lag()
                between the two.

A run's tip in time is its history.csv (one row per time step, or per load step mapped to time in
the quasi-static mode) with the flat state at t = 0 put first; between rows it is interpolated
linearly, and after the last row it stays at the last one (a quasi-static ramp ends at the ramp's
end, where the strip stays).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from .bench import Level

TIP = ("tip_ux", "tip_uy", "tip_uz")
FRACTIONS = (0.5, 0.9)  # lag.csv: times at which a run has covered these fractions of its end tip

COLUMNS = ("scene", "quality", "mode", "diffusivity", "scheme", "time_tolerance", "unknowns", "mu_unknowns",
           "time_steps", "bdf2_steps", "rejected_steps", "newton_iterations", "schur_fallbacks", "cpu_s", "wall_s",
           "peak_mib", "time_reached", "tip_ux_m", "tip_uy_m", "tip_uz_m", "ref_err_ramp_end", "ref_err_max",
           "converged", "label", "folder")
LAG_COLUMNS = ("scene", "quality", "scheme", "max_diff_m", "max_diff_t", "max_diff_rel", "tip_end_m", "ramp_end_s",
               "ramp_end_diff_m", "ramp_end_diff_rel",
               *(f"{w}_{round(100 * f)}_s" for f in FRACTIONS for w in ("t_quasi_static", "t_coupled", "lag")))


def tip_series(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, tips[n, 3]) of a finished transient run, from its history.csv, starting at the flat state."""
    history = pd.read_csv(folder / "history.csv")
    if "stage" in history.columns and (history["stage"] == "path").any():  # quasi-static: the load path's rows
        history = history[history["stage"] == "path"]
    t = history["t"].to_numpy(float)
    tips = history[list(TIP)].to_numpy(float)
    if len(t) == 0 or t[0] > 0:
        t, tips = np.concatenate([[0.0], t]), np.vstack([np.zeros((1, 3)), tips])
    return t, tips


def tip_at(series: tuple[np.ndarray, np.ndarray], at: np.ndarray | float) -> np.ndarray:
    """The tip at times `at` (linear between rows, held after the last one), shape (len(at), 3)."""
    t, tips = series
    at = np.atleast_1d(np.asarray(at, float))
    return np.column_stack([np.interp(at, t, tips[:, k]) for k in range(3)])


def reference_errors(run: tuple[np.ndarray, np.ndarray], ref: tuple[np.ndarray, np.ndarray],
                     ramp_end: float) -> tuple[float, float]:
    """(error at the ramp's end, largest error up to the reference's end), relative (see the docstring)."""
    t = run[0][run[0] <= ref[0][-1] * (1 + 1e-12)]
    at_end = np.linalg.norm(tip_at(ref, ramp_end)[0])
    ramp = np.linalg.norm(tip_at(run, ramp_end)[0] - tip_at(ref, ramp_end)[0]) / at_end if at_end else math.nan
    scale = np.linalg.norm(ref[1], axis=1).max()
    worst = np.linalg.norm(tip_at(run, t) - tip_at(ref, t), axis=1).max() / scale if scale and len(t) else math.nan
    return float(ramp), float(worst)


def covered_time(series: tuple[np.ndarray, np.ndarray], fraction: float) -> float:
    """The time from which on the tip stays within (1 - fraction) |tip_end| of its end value tip_end
    (linear between rows)."""
    t, tips = series
    end = tips[-1]
    distance = np.linalg.norm(tips - end, axis=1) - (1 - fraction) * np.linalg.norm(end)
    outside = np.nonzero(distance > 0)[0]
    if len(outside) == 0:
        return float(t[0])
    i = outside[-1]
    if i + 1 >= len(t):
        return math.nan  # never got there
    return float(t[i] + (t[i + 1] - t[i]) * distance[i] / (distance[i] - distance[i + 1]))


def tip_lag(coupled_folder: Path, quasi_static_folder: Path) -> dict[str, float]:
    """What the coupled run of a scene shows that its quasi-static path does not: the largest
    distance between the two tips at the same time, over the coupled run's times (m; when; relative
    to the coupled end tip |tip_end|; the quasi-static path, interpolated, should have load steps
    small enough for that: bench.QUASI_STATIC),
    the distance where the quasi-static path ends (the ramp's end), and the times at which each has
    covered FRACTIONS of its end tip (covered_time), with their difference (the lag)."""
    coupled, quasi = tip_series(coupled_folder), tip_series(quasi_static_folder)
    t = coupled[0]  # where the coupled run is computed; the quasi-static path is interpolated there
    diff = np.linalg.norm(tip_at(coupled, t) - tip_at(quasi, t), axis=1)
    i = int(np.argmax(diff))
    end = float(np.linalg.norm(coupled[1][-1]))
    ramp_end = float(quasi[0][-1])  # where the quasi-static path ends and the strip would stay
    at_ramp_end = float(np.linalg.norm(tip_at(coupled, ramp_end) - tip_at(quasi, ramp_end)))
    row: dict[str, float] = {"max_diff_m": float(diff[i]), "max_diff_t": float(t[i]),
                             "max_diff_rel": float(diff[i]) / end if end else math.nan, "tip_end_m": end,
                             "ramp_end_s": ramp_end, "ramp_end_diff_m": at_ramp_end,
                             "ramp_end_diff_rel": at_ramp_end / end if end else math.nan}
    for f in FRACTIONS:
        tq, tc = covered_time(quasi, f), covered_time(coupled, f)
        row |= {f"t_quasi_static_{round(100 * f)}_s": tq, f"t_coupled_{round(100 * f)}_s": tc,
                f"lag_{round(100 * f)}_s": tc - tq}
    return row


def _key(level: Level) -> tuple[str, str]:
    return level.scene, level.quality


def is_reference(level: Level) -> bool:
    return "reference" in level.tag.split()


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def coupled_row(level: Level, point: Any, folder: Path) -> dict[str, Any] | None:
    """The results.csv row of a finished level (None while pending); ref_err_* are filled by coupled_table."""
    from .run import read_result

    summary = _read_json(folder / "summary.json")
    if not summary or summary.get("error") == "running":
        return None
    scene = point.scene
    mode = summary.get("transient_mode", "")
    result = read_result(folder / "raw" / "result.csv")
    rss = _read_json(folder / "point.json").get("peak_rss_bytes")
    tip = list(summary.get("tip_displacement") or [math.nan] * 3)
    steps = summary.get("time_steps", summary.get("load_steps", 0))
    return {
        "scene": Path(level.scene).name, "quality": level.quality, "mode": mode,
        "diffusivity": scene["layers"]["top"]["diffusivity"],
        "scheme": scene["solver"]["time_scheme"] if mode == "coupled" else "-",
        "time_tolerance": scene["solver"]["time_tolerance"] if mode == "coupled" else math.nan,
        "unknowns": int(summary.get("dofs", 0)), "mu_unknowns": int(summary.get("mu_dofs", 0)),
        "time_steps": int(steps), "bdf2_steps": int(summary.get("time_order_2_steps", 0)),
        "rejected_steps": int(summary.get("rejected_steps", 0)),
        "newton_iterations": int(summary.get("newton_iterations", 0)),
        "schur_fallbacks": int(result["schur_fallbacks"]) if "schur_fallbacks" in result else -1,
        "cpu_s": float(summary.get("cpu_s", math.nan)), "wall_s": float(summary.get("wall_s", math.nan)),
        "peak_mib": rss / 2**20 if rss else math.nan,
        "time_reached": float(summary.get("time_reached",  # a quasi-static path ends at the ramp's end
                                          scene["load"]["ramp_time"] if mode != "coupled" else math.nan)),
        "tip_ux_m": tip[0], "tip_uy_m": tip[1], "tip_uz_m": tip[2], "ref_err_ramp_end": math.nan,
        "ref_err_max": math.nan, "converged": bool(summary.get("converged")), "label": level.label,
        "folder": folder.name,
    }


def _done(folder: Path) -> bool:
    return bool(_read_json(folder / "summary.json").get("converged")) and (folder / "history.csv").exists()


def coupled_table(pairs: list[tuple[Level, Any]], out: Path) -> pd.DataFrame:
    references = {_key(level): out / point.folder for level, point in pairs if is_reference(level)}
    rows = []
    for level, point in pairs:
        folder = out / point.folder
        row = coupled_row(level, point, folder)
        if row is None:
            continue
        ref = references.get(_key(level))
        if ref is not None and not is_reference(level) and row["mode"] == "coupled" and _done(ref) and _done(folder):
            ramp_end = point.scene["load"]["ramp_time"] if point.scene["load"]["profile"] == "ramp" else 0.0
            errors = reference_errors(tip_series(folder), tip_series(ref), ramp_end)
            row["ref_err_ramp_end"], row["ref_err_max"] = errors
        rows.append(row)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def lag_table(pairs: list[tuple[Level, Any]], out: Path) -> pd.DataFrame:
    """tip_lag of every finished level that ran coupled (references aside) against the level of its scene
    and quality that asks for the quasi-static mode."""
    quasi = {_key(level): out / point.folder for level, point in pairs
             if point.scene["solver"]["transient_mode"] == "quasi-static"}
    rows = []
    for level, point in pairs:
        qs = quasi.get(_key(level))
        folder = out / point.folder
        if (qs is None or is_reference(level) or not _done(qs) or not _done(folder)
                or _read_json(folder / "summary.json").get("transient_mode") != "coupled"):  # auto may go quasi-static
            continue
        rows.append({"scene": Path(level.scene).name, "quality": level.quality,
                     "scheme": point.scene["solver"]["time_scheme"], **tip_lag(folder, qs)})
    return pd.DataFrame(rows, columns=list(LAG_COLUMNS))


def format_coupled(table: pd.DataFrame) -> str:
    shown = table.drop(columns=["folder", "label"]).copy()
    for column in ("diffusivity", "time_tolerance", "cpu_s", "wall_s", "peak_mib", "time_reached", "tip_ux_m",
                   "tip_uy_m", "tip_uz_m", "ref_err_ramp_end", "ref_err_max"):
        shown[column] = shown[column].map(lambda v: f"{v:.4g}")
    return shown.to_string(index=False)


def format_lag(table: pd.DataFrame) -> str:
    return table.to_string(index=False, float_format=lambda v: f"{v:.4g}")
