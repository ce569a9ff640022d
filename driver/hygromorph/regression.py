"""Regression tables: scene outputs compared with reference CSV files, column by column.

A reference file has one row per scene and named columns (SI units); a tolerance file beside it
gives, per column, an absolute and a relative tolerance: a value passes when
|actual - reference| <= abs + rel * |reference|. References are written only by
`make references` (python -m hygromorph.references), never by the tests.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pandas as pd

from .scene import load_scene_file, resolve, apply_overrides

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases"
STEADY_SCENES = ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5a", "fig5b")
# the coils of Fig. 5 and the frustrated wetting of Fig. 4 take longest: start them first
LONGEST_FIRST = ("fig5b", "fig5a", "fig4a", "fig4b", "fig4c", "fig3b", "fig3c", "fig3a")
COLUMNS = ("tip_ux", "tip_uy", "tip_uz", "k1", "k2", "tau", "width_curvature", "turns", "dofs")


def summary_row(scene_name: str, summary: dict[str, Any]) -> dict[str, Any]:
    """The regression columns of one run."""
    tip = summary.get("tip_displacement") or [float("nan")] * 3
    curvature = summary.get("curvature") or [float("nan")] * 2
    return {
        "scene": scene_name,
        "converged": bool(summary.get("converged")),
        "tip_ux": tip[0], "tip_uy": tip[1], "tip_uz": tip[2],
        "k1": curvature[0], "k2": curvature[1], "tau": summary.get("twist", float("nan")),
        "width_curvature": summary.get("width_curvature", float("nan")),
        "turns": summary.get("turns") if summary.get("turns") is not None else 0.0,
        "dofs": summary.get("dofs", 0),
        "newton_iterations": summary.get("newton_iterations", 0),
        "load_steps": summary.get("load_steps", 0),
        "wall_s": summary.get("wall_s", float("nan")),
    }


def scene_at(name: str, quality: str, overrides: list[str] | None = None) -> dict[str, Any]:
    raw = load_scene_file(CASES / f"{name}.toml")
    return resolve(apply_overrides(raw, [f'mesh.quality="{quality}"', *(overrides or [])]))


def _run_one(job: tuple[str, str, str]) -> dict[str, Any]:
    from .run import run_scene

    name, quality, out = job
    summary = run_scene(scene_at(name, quality), Path(out) / name, render=False)
    return summary_row(name, summary)


def run_scenes(names: tuple[str, ...], quality: str, out: Path, jobs: int | None = None) -> pd.DataFrame:
    """Runs scenes (in parallel, one FreeFEM process per core) and returns their regression rows."""
    jobs = jobs or max(1, min(len(names), os.cpu_count() or 1))
    order = sorted(names, key=lambda n: LONGEST_FIRST.index(n) if n in LONGEST_FIRST else -1)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {name: pool.submit(_run_one, (name, quality, str(out))) for name in order}
        rows = [futures[name].result() for name in names]
    return pd.DataFrame(rows)


def compare(actual: pd.DataFrame, reference: pd.DataFrame, tolerances: pd.DataFrame) -> pd.DataFrame:
    """One row per (scene, column) compared: values, difference, allowed difference, passed."""
    tol = tolerances.set_index("column")
    ref = reference.set_index("scene")
    rows = []
    for _, row in actual.iterrows():
        scene = row["scene"]
        for column in tol.index:
            expected = float(ref.loc[scene, column])
            value = float(row[column])
            allowed = float(tol.loc[column, "abs"]) + float(tol.loc[column, "rel"]) * abs(expected)
            diff = abs(value - expected)
            rows.append({"scene": scene, "column": column, "reference": expected, "actual": value,
                         "difference": diff, "allowed": allowed, "passed": bool(diff <= allowed)})
    return pd.DataFrame(rows)


def diff_table(comparison: pd.DataFrame) -> str:
    """Readable table of the failed comparisons."""
    failed = comparison[~comparison["passed"]]
    if failed.empty:
        return "all values within tolerance"
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.float_format", "{:.6g}".format):
        return failed.to_string(index=False)


def write_meta(path: Path, meta: dict[str, Any]) -> None:
    path.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
