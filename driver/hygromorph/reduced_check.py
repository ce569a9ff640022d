"""The reduced model against the 3D standard runs: python -m hygromorph.reduced_check --out DIR.

Runs the eight steady paper scenes at standard quality into DIR/<scene>/, one FreeFEM process at
a time (a folder whose run converged with the same scene hash is kept), and the shipped sweeps
(the two theta sweeps and width_drying) at standard with the sweep runner and one worker into
DIR/sweeps/<name>/ (finished points are reused), then prints per run the 3D value, the reduced
value (`hygromorph estimate` of the run's own resolved scene.toml) and the relative error of each
output, as the Markdown tables of docs/reduced-model.md. Rerun the same command to resume.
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

from .outdir import user_path
from .reduced import estimate
from .regression import REPO, STEADY_SCENES, scene_at

SWEEPS = ("theta_wetting", "theta_drying", "width_drying")
LABELS = {"layers.top.fiber_angle": ("theta (deg)", 1.0), "geometry.width": ("W (mm)", 1e3)}  # varied key: header, scale
# (column, unit, scale of the printed value): k1, twist, width curvature in 1/m; lengths in mm
OUTPUTS = (("k1", "1/m", 1.0), ("twist", "1/m", 1.0), ("width_curvature", "1/m", 1.0), ("helix_radius", "mm", 1e3),
           ("helix_pitch", "mm", 1e3), ("turns", "", 1.0), ("tip", "mm", 1e3))
NEAR_ZERO = 1e-2  # a 3D value below 1 % of its scale has no relative error ('-')
HELIX_TURNS = 0.25  # fewer turns: not a helix, so radius, pitch and turns have no error ('-')
HELIX_OUTPUTS = ("helix_radius", "helix_pitch", "turns")


def outputs(summary: dict[str, Any]) -> dict[str, float | None]:
    """The compared outputs of a summary.json or an estimate (SI; tip = |tip_displacement|)."""
    return {"k1": summary["curvature"][0], "twist": summary["twist"], "width_curvature": summary["width_curvature"],
            "helix_radius": summary.get("helix_radius"), "helix_pitch": summary.get("helix_pitch"),
            "turns": summary.get("turns"), "tip": float(np.linalg.norm(summary["tip_displacement"]))}


def relative_error(d3: float | None, reduced: float | None, scale: float) -> float | None:
    """(reduced - 3D) / |3D|; None where the 3D value is below NEAR_ZERO of `scale` or missing."""
    if d3 is None or reduced is None or abs(d3) <= NEAR_ZERO * scale:
        return None
    return (reduced - d3) / abs(d3)


def compare_row(summary: dict[str, Any], est: dict[str, Any]) -> dict[str, Any]:
    """3D value, reduced value and relative error per output. Curvatures are near zero against the
    largest 3D curvature; pitch against the arc length of one turn; radius, pitch and turns count
    only for a 3D helix (>= HELIX_TURNS turns); the tip error is |tip_red - tip_3D| / |tip_3D|."""
    d3, red = outputs(summary), outputs(est)
    curv = max(abs(d3["k1"]), abs(d3["twist"]), abs(d3["width_curvature"]))
    helix = (d3["turns"] or 0.0) >= HELIX_TURNS
    omega = math.hypot(d3["k1"], d3["twist"])
    scales = {"k1": curv, "twist": curv, "width_curvature": curv, "helix_radius": 0.0, "turns": 0.0,
              "helix_pitch": 2 * math.pi / omega if omega > 0 else math.inf}
    row: dict[str, Any] = {"ribbon_parameter": est["ribbon_parameter"], "regime": est["regime"], "helix": helix}
    for name in scales:
        row[f"{name}_3d"], row[name] = d3[name], red[name]
        counts = helix or name not in HELIX_OUTPUTS
        row[f"{name}_err"] = relative_error(d3[name], red[name], scales[name]) if counts else None
    row["tip_3d"], row["tip"] = d3["tip"], red["tip"]
    tip3d = np.asarray(summary["tip_displacement"], dtype=float)
    row["tip_err"] = float(np.linalg.norm(np.asarray(est["tip_displacement"], dtype=float) - tip3d) / np.linalg.norm(tip3d))
    return row


def folder_row(folder: Path) -> dict[str, Any]:
    """compare_row of a run folder (its summary.json and resolved scene.toml); failed runs carry 'error'."""
    summary = json.loads((folder / "summary.json").read_text())
    if not summary.get("converged"):
        return {"error": str(summary.get("error") or "not converged"), "folder": str(folder)}
    row = compare_row(summary, estimate(tomllib.loads((folder / "scene.toml").read_text())))
    estimated = (summary.get("error_estimate") or {}).get("largest_relative")  # the 3D run's own error
    return {**row, "error_estimate": estimated, "cpu_s": summary.get("cpu_s"), "folder": str(folder)}


def percent(err: float, sign: str = "") -> str:
    """A relative error in %: one decimal below 10 %, none above."""
    return f"{100 * err:{sign}.0f} %" if abs(err) >= 0.0995 else f"{100 * err:{sign}.1f} %"


def markdown(rows: list[tuple[str, dict[str, Any]]], label: str = "scene") -> str:
    """One line per run: '3D / reduced (error)' per output, W^2 |K0| / H, the 3D run's error estimate."""
    def cell(r: dict[str, Any], name: str, scale: float) -> str:
        d3, red, err = r[f"{name}_3d"], r[name], r[f"{name}_err"]
        if name in ("helix_radius", "helix_pitch") and not r["helix"]:
            return "- (no helix)"
        digits = 2 if name in HELIX_OUTPUTS else 1
        value = " / ".join("-" if v is None else f"{scale * v:.{digits}f}" for v in (d3, red))
        return value + ("" if err is None else f" ({percent(err, '+')})")

    head = [f"{n.replace('_', ' ')}" + (f" ({u})" if u else "") for n, u, _ in OUTPUTS]
    head[-1] = "abs(tip) (mm) (err of the vector)"
    lines = [f"| {label} | " + " | ".join(head) + " | W^2 abs(K0)/H | 3D error est. |", "|---" * (len(OUTPUTS) + 3) + "|"]
    for name, r in rows:
        if "error" in r:
            lines.append(f"| {name} | 3D run failed: {r['error']} |" + " |" * (len(OUTPUTS) + 1))
            continue
        cells = [cell(r, n, s) for n, _, s in OUTPUTS[:-1]]
        cells.append(f"{1e3 * r['tip_3d']:.1f} / {1e3 * r['tip']:.1f} ({percent(r['tip_err'])})")
        est = "-" if r.get("error_estimate") is None else percent(r["error_estimate"])
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {r['ribbon_parameter']:.2g} ({r['regime']}) | {est} |")
    return "\n".join(lines)


def run_scenes(out: Path, quality: str = "standard") -> list[Path]:
    """The steady paper scenes into out/<scene>/, one at a time; a converged folder of the same scene is kept."""
    from .run import run_unless_done

    return [run_unless_done(scene_at(name, quality), out / name, "reduced_check") for name in STEADY_SCENES]


def run_sweep(name: str, out: Path, quality: str = "standard") -> tuple[str, list[tuple[str, Path]]]:
    """A shipped sweep with one worker into out/ (finished points reused): the header of the keys that
    vary, and per point (its values of those keys, its folder)."""
    from .api import sweep

    print(f"reduced_check: sweep {name} at {quality} into {out}", file=sys.stderr, flush=True)
    sweep(REPO / "cases" / "sweeps" / f"{name}.toml", out, jobs=1, quality=quality, render=False)
    entries = json.loads((out / "sweep.json").read_text())["points"]
    keys = [k for k in entries[0]["values"] if len({e["values"][k] for e in entries}) > 1]
    labels = [LABELS.get(k, (k, 1.0)) for k in keys]
    return ", ".join(h for h, _ in labels), [(", ".join(f"{s * e['values'][k]:g}" for k, (_, s) in zip(keys, labels)),
                                             out / e["folder"]) for e in entries]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.reduced_check", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=user_path, default="results/reduced_check", help="where the 3D runs go")
    parser.add_argument("--sweep", action="append", help=f"sweeps of cases/sweeps/ (default: {', '.join(SWEEPS)})")
    args = parser.parse_args(argv)
    out = Path(args.out)
    scenes = [(f.name, folder_row(f)) for f in run_scenes(out)]
    sweeps = {name: run_sweep(name, out / "sweeps" / name) for name in args.sweep or SWEEPS}
    tables = {name: (header, [(label, folder_row(f)) for label, f in points]) for name, (header, points) in sweeps.items()}
    print("### Paper scenes\n\n" + markdown(scenes))
    for name, (header, rows) in tables.items():
        print(f"\n### {name}\n\n" + markdown(rows, header))
    cpu = sum(r.get("cpu_s") or 0.0 for _, r in scenes + [x for _, rows in tables.values() for x in rows])
    print(f"\nFreeFEM CPU s of the runs in these tables (summary.json cpu_s): {cpu:.0f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
