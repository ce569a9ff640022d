"""The presets' errors on every studied scene: python -m hygromorph.accuracy_report DIR...

Reads the accuracy studies in DIR/<scene>/ (accuracy.csv, converged.csv; `make accuracy`) and
writes one table: per scene and preset, the errors of the tip, k1, twist and (where a helix) the
pitch against the scene's converged estimate, with wall time, dofs and peak memory, and whether
the preset keeps its promise (estimate.PROMISES). A quasi-static transient study whose end state
is a steady scene's (--ends-at fig6=fig4b: Fig. 6's ramp ends at Fig. 4(b)) is measured against
that scene's converged values. A second table gives the observed orders of the refinement
families. Markdown on stdout (docs/performance.md, "make accuracy"); with --csv,
the first table as CSV too.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import pandas as pd

from .accuracy import HELIX_TURNS, LADDERS, converged_errors, ladder_settings, study_scales
from .estimate import PROMISES
from .outdir import user_path

PRESETS = ("draft", "standard", "fine")
TIP = ("tip_ux_m", "tip_uy_m", "tip_uz_m")
# (column of the report, error columns of accuracy.csv whose largest it is)
ERRORS = (("tip", tuple(f"err_converged_{c}" for c in TIP)), ("k1", ("err_converged_curvature_k1_per_m",)),
          ("twist", ("err_converged_twist_per_m",)), ("pitch", ("err_converged_helix_pitch_m",)))
PROMISED = ("tip", "k1", "twist")
HELIX_TWIST = 0.05  # |tau| / |k1| from which a strip of a turn or more is a helix (fig5a: 0.09)


def _mesh_label(row: pd.Series, path_mesh: bool = True) -> str:
    grading = float(row.get("mesh.clamp_grading", 1.0))
    edges = float(row.get("mesh.edge_grading", 1.0))
    path = int(row.get("mesh.path_elements_length", 0) or 0) if path_mesh else 0
    return (f"P{int(row['mesh.order'])} {int(row['mesh.elements_length'])} x {int(row['mesh.elements_width'])} x "
            f"({int(row['mesh.elements_top'])} + {int(row['mesh.elements_bottom'])})"
            + (f", graded {grading:g}" if grading != 1.0 else "")
            + (f", edges {edges:g}" if edges != 1.0 else "")
            + (f", path {path} x {int(row['mesh.path_elements_width'])}" if path else ""))


def read_study(study: Path) -> tuple[pd.DataFrame, str, bool]:
    """A study's accuracy.csv, its scene's name, and whether its ladder refines the time step
    control (a transient scene's: solved on its own mesh throughout, without a load path's)."""
    manifest = json.loads((study / "sweep.json").read_text())
    refines_time = "solver.time_tolerance" in ladder_settings(LADDERS.get(manifest.get("ladder", ""), ()))
    return pd.read_csv(study / "accuracy.csv"), manifest.get("scene") or study.name, refines_time


def preset_rows(acc: pd.DataFrame, scene: str, path_mesh: bool = True) -> list[dict]:
    """The rows of one study's presets: errors against its converged estimate (NaN where it has none);
    without `path_mesh` (a transient scene, solved on its own mesh throughout) the mesh's label
    leaves out the load path's mesh."""
    finest = acc[acc["reference"].astype(bool)]
    # a helix: a turn or more, with a twist (a roll's pitch is ~0, and its relative error says nothing)
    helix = (len(finest) > 0 and float(finest["turns"].fillna(0.0).iloc[0]) >= HELIX_TURNS
             and abs(float(finest["twist_per_m"].iloc[0])) >= HELIX_TWIST * abs(float(finest["curvature_k1_per_m"].iloc[0])))
    rows = []
    for _, r in acc[acc["family"] == "presets"].sort_values("level").iterrows():
        row = {"scene": scene, "preset": PRESETS[int(r["level"])], "mesh": _mesh_label(r, path_mesh)}
        for name, columns in ERRORS:
            values = [float(r[c]) for c in columns if c in r and pd.notna(r[c])]
            row[name] = max(values) if values and (name != "pitch" or helix) else math.nan
        row["promise"] = PROMISES[row["preset"]]
        known = [row[k] for k in PROMISED if math.isfinite(row[k])]
        row["kept"] = all(v <= row["promise"] for v in known) if known else None  # None: no converged values yet
        row.update(wall_s=float(r["wall_s"]), cpu_s=float(r["cpu_s"]), dofs=int(r["dofs"]), peak_mib=float(r["peak_rss_bytes"]) / 2 ** 20,
                   newton_iterations=int(r["newton_iterations"]), converged=bool(r["converged"]))
        rows.append(row)
    return rows


def order_rows(acc: pd.DataFrame, scene: str) -> list[dict]:
    """The observed orders of the tip (largest component), k1 and twist per refinement family."""
    rows = []
    largest = max(TIP, key=lambda c: abs(float(acc[c].iloc[-1])))
    for family, group in acc.groupby("family", sort=False):
        orders = {name: group[f"order_{c}"].iloc[0] for name, c in
                  (("tip", largest), ("k1", "curvature_k1_per_m"), ("twist", "twist_per_m"),
                   ("width curvature", "width_curvature_per_m"))}
        if all(pd.isna(v) for v in orders.values()):
            continue
        rows.append({"scene": scene, "family": family, **orders})
    return rows


def percent(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{100 * v:.2g} %"


def markdown(presets: pd.DataFrame, orders: pd.DataFrame) -> str:
    lines = ["| scene | preset | mesh | tip | k1 | twist | pitch | promise kept | wall s | CPU s | dofs | peak MiB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in presets.iterrows():
        cells = " | ".join(percent(r[k]) for k, _ in ERRORS)
        kept = "-" if r["kept"] is None else "yes" if r["kept"] else f"no ({percent(r['promise'])})"
        dofs = f"{r['dofs']:,}".replace(",", " ")
        lines.append(f"| {r['scene']} | {r['preset']} | {r['mesh']} | {cells} | {kept} | {r['wall_s']:.0f} | "
                     f"{r['cpu_s']:.0f} | {dofs} | "
                     f"{r['peak_mib']:.0f} |")
    lines += ["", "| scene | family | tip | k1 | twist | width curvature |", "|---|---|---|---|---|---|"]
    for _, r in orders.iterrows():
        # an order at or below 0: the family's last differences do not shrink (converged to round-off, or not yet
        # in the asymptotic range)
        cells = " | ".join("-" if pd.isna(r[k]) else "none" if r[k] <= 0 else f"{r[k]:.2g}"
                           for k in ("tip", "k1", "twist", "width curvature"))
        lines.append(f"| {r['scene']} | {r['family']} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.accuracy_report", description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=user_path, help="folders of `hygromorph accuracy` runs")
    parser.add_argument("--csv", type=user_path, default=None, help="also write the presets' table here")
    parser.add_argument("--ends-at", action="append", default=[], metavar="STUDY=SCENE",
                        help="measure STUDY's presets against SCENE's converged values (a quasi-static ramp that ends "
                             "at SCENE's steady state)")
    args = parser.parse_args(argv)
    studies = [Path(s) for s in args.studies]
    missing = [s for s in studies if not (s / "accuracy.csv").exists()]
    if missing:
        print(f"accuracy_report: no accuracy.csv in {', '.join(map(str, missing))}: run `make accuracy` first",
              file=sys.stderr)
        return 1
    read = [read_study(s) for s in studies]
    ends_at = dict(item.split("=", 1) for item in args.ends_at)
    converged = {scene: study / "converged.csv" for study, (_, scene, _) in zip(studies, read)}
    for i, (acc, scene, _) in enumerate(read):
        if scene in ends_at:
            twin = ends_at[scene]
            if twin not in converged:
                print(f"accuracy_report: --ends-at {scene}={twin}: no study of {twin} among the folders given",
                      file=sys.stderr)
                return 1
            limits = pd.read_csv(converged[twin]).set_index("output")["value"].to_dict()
            read[i] = (converged_errors(acc, limits, study_scales(acc)), f"{scene} (ends at {twin})", True)
    presets = pd.DataFrame([row for acc, scene, transient in read for row in preset_rows(acc, scene, not transient)])
    orders = pd.DataFrame([row for acc, scene, _ in read for row in order_rows(acc, scene)])
    if args.csv:
        presets.to_csv(args.csv, index=False)
    print(markdown(presets, orders))
    return 0


if __name__ == "__main__":
    sys.exit(main())
