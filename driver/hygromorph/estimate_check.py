"""The error estimate of a run against the true error: python -m hygromorph.estimate_check.

Runs the eight steady paper scenes, whose converged values are in tests/references/converged.csv,
at draft, standard and fine, one FreeFEM process at a time, into OUT/<scene>-<quality>/ (a folder
whose run converged with the same scene is kept: rerun to resume), and prints per run and output
the estimated relative error (summary.json's error_estimate), the true one against the converged
value, and their ratio, as a Markdown table (docs/verification.md, "The error estimate of a
run"). With run folders as arguments it runs nothing and compares those (the preset levels of
`make accuracy`'s studies, for example).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .outdir import user_path
from .regression import STEADY_SCENES, scene_at

REPO = Path(__file__).resolve().parents[2]
CONVERGED = REPO / "tests" / "references" / "converged.csv"
SCENES = STEADY_SCENES
QUALITIES = ("draft", "standard", "fine")
OUTPUTS = ("tip_displacement", "curvature_k1", "twist")


def errors_against(tip: Any, k1: float, tau: float, ref: pd.Series) -> dict[str, float]:
    """Relative errors of a tip, k1 and twist against converged values (ref: converged.csv's values
    by output), as the promises count them (estimate.py)."""
    tip_ref = ref[["tip_ux_m", "tip_uy_m", "tip_uz_m"]].to_numpy(dtype=float)
    kappa = math.sqrt(ref["curvature_k1_per_m"] ** 2 + ref["curvature_k2_per_m"] ** 2 + ref["twist_per_m"] ** 2
                      + ref["width_curvature_per_m"] ** 2)
    tip = np.asarray(tip, dtype=float)
    return {"tip_displacement": float(np.abs(tip - tip_ref).max() / np.linalg.norm(tip_ref)),
            "curvature_k1": abs(k1 - ref["curvature_k1_per_m"]) / kappa,
            "twist": abs(tau - ref["twist_per_m"]) / kappa}


def true_errors(summary: dict[str, Any], ref: pd.Series) -> dict[str, float]:
    """A run's relative errors against converged values."""
    return errors_against(summary["tip_displacement"], summary["curvature"][0], summary["twist"], ref)


def against_converged(folders: list[Path], converged: Path = CONVERGED) -> pd.DataFrame:
    """Per run folder and output: the estimated and the true relative error and their ratio (None
    where the run has no estimate, with its reason)."""
    values = pd.read_csv(converged)
    rows = []
    for folder in folders:
        summary = json.loads((folder / "summary.json").read_text())
        scene = summary["scene"].split()[0]  # a sweep point's scene is named "<scene> <its settings>"
        rows_of_scene = values[values["scene"] == scene]
        ref = rows_of_scene.set_index("output")["value"]
        if ref.empty:
            raise ValueError(f"{converged} has no converged values of {scene} ({folder})")
        quality = tomllib.loads((folder / "scene.toml").read_text())["mesh"]["quality"]
        estimate = summary.get("error_estimate") or {}
        # a reference that is a run itself (fig6: its fine run, not a converged estimate) has no error of its own
        errors = true_errors(summary, ref)
        is_reference = rows_of_scene["method"].iloc[0] == "finest run" and max(errors.values()) < 1e-9
        for output, true in errors.items():
            estimated = (estimate.get("relative") or {}).get(output)
            rows.append({"folder": str(folder), "scene": scene, "quality": quality, "output": output,
                         "estimate": estimated,
                         "true": None if is_reference else true,
                         "ratio": estimated / true if estimated is not None and not is_reference and true > 0 else None,
                         "reference": rows_of_scene["method"].iloc[0], "reason": estimate.get("reason") or "",
                         "wall_s": summary.get("wall_s")})
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    """One row per run: for the tip, k1 and twist, "estimate / true error (ratio)"."""
    def percent(v: Any) -> str:
        return "-" if v is None or v != v else f"{100 * v:.2g} %"

    def cell(r: pd.Series) -> str:
        if r["true"] is None or r["true"] != r["true"]:
            return f"{percent(r['estimate'])} / (the reference)"
        if r["estimate"] is None or r["estimate"] != r["estimate"]:
            return f"none / {percent(r['true'])}"
        return f"{percent(r['estimate'])} / {percent(r['true'])} ({r['ratio']:.2g})"

    lines = ["| scene | preset | wall s | tip: estimate / true (ratio) | k1 | twist |", "|---|---|---|---|---|---|"]
    for (_, scene, quality), run in table.groupby(["folder", "scene", "quality"], sort=False):
        cells = {r["output"]: cell(r) for _, r in run.iterrows()}
        lines.append(f"| {scene} | {quality} | {run['wall_s'].iloc[0]:.0f} | "
                     + " | ".join(cells[o] for o in OUTPUTS) + " |")
    return "\n".join(lines)


def run_all(out: Path) -> list[Path]:
    """Runs SCENES at QUALITIES into out/ (one at a time; a converged folder of the same scene is kept)."""
    from .run import run_unless_done

    folders = []
    for name in SCENES:
        for quality in QUALITIES:
            scene = scene_at(name, quality)
            folders.append(run_unless_done(scene, out / f"{name}-{quality}", "estimate_check"))
    return folders


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.estimate_check", description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", type=user_path, help="run folders to compare (default: run SCENES)")
    parser.add_argument("--out", type=user_path, default="results/estimate_check", help="where SCENES run")
    parser.add_argument("--converged", type=user_path, default=CONVERGED, help="the converged values")
    args = parser.parse_args(argv)
    folders = args.folders or run_all(Path(args.out))
    print(markdown(against_converged(folders, args.converged)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
