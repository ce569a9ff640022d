"""Regenerates the regression references: `make references` (python -m hygromorph.references).

Runs the paper's steady scenes (Figs. 3-5) at the quality the tests use (draft) and writes
  tests/references/steady_draft.csv        one row per scene (SI units)
  tests/references/steady_draft.meta.json  solver versions, scene hashes, date, command
The tolerances (tests/references/steady_draft.tolerances.csv) are written by hand, not here.
With --converged-from DIR (make accuracy) it only collects the converged values of the accuracy
studies in DIR/*/converged.csv into tests/references/converged.csv (the values each scene is
measured against, with how each was obtained) and their preset levels into
tests/references/presets.csv, and runs nothing.
Review the diff of the CSV before committing it: a reference records what the code computes,
it is not checked by anything but review.
"""
from __future__ import annotations

import argparse
import datetime
import sys
import tempfile
from pathlib import Path

import pandas as pd

from . import __version__
from .freefem import freefem_version
from .outdir import user_path
from .regression import COLUMNS, STEADY_SCENES, run_scenes, scene_at, write_meta
from .scene import scene_hash
from .sweep import write_csv

QUALITY = "draft"


# presets.csv: per scene and preset, the mesh it resolved to and its outputs in the accuracy study
PRESET_COLUMNS = ("mesh.quality", "mesh.order", "mesh.elements_length", "mesh.elements_width", "mesh.elements_top",
                  "mesh.elements_bottom", "mesh.clamp_grading", "mesh.edge_grading", "mesh.path_elements_length",
                  "mesh.path_elements_width", "tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m",
                  "curvature_k2_per_m", "twist_per_m", "width_curvature_per_m", "helix_pitch_m", "turns", "dofs",
                  "newton_iterations", "wall_s", "converged")


def collect_converged(root: Path, out: Path) -> int:
    """Concatenates root/*/converged.csv (one accuracy study each, of those with a converged
    estimate) into out/converged.csv, and the studies' preset levels into out/presets.csv (what
    tests/test_presets.py holds to the promises)."""
    parts = sorted(root.glob("*/converged.csv"))
    if not parts:
        print(f"references: no {root}/*/converged.csv; run `make accuracy` first", file=sys.stderr)
        return 1
    table = pd.concat([pd.read_csv(p).assign(study=p.parent.name) for p in parts], ignore_index=True)
    # a study without a refining family (the presets of a transient scene) has no converged values
    estimated = table.groupby("study")["method"].transform(lambda m: (m == "converged estimate").any())
    table = table[estimated]
    write_csv(table.sort_values(["study", "output"], kind="stable"), out / "converged.csv")
    presets = []
    for p in parts:
        acc = pd.read_csv(p.parent / "accuracy.csv")
        rows = acc[acc["family"] == "presets"].sort_values("level")
        presets.append(rows.reindex(columns=list(PRESET_COLUMNS)).assign(study=p.parent.name))
    write_csv(pd.concat(presets, ignore_index=True)[["study", *PRESET_COLUMNS]], out / "presets.csv")
    print(f"references: {len(table)} converged values and {sum(map(len, presets))} preset runs from {len(parts)} "
          f"studies in {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.references", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=user_path, default="tests/references", help="folder of the reference files")
    parser.add_argument("--jobs", type=int, default=None, help="FreeFEM processes at once (default: one per core)")
    parser.add_argument("--converged-from", type=user_path, default=None,
                        help="only collect DIR/*/converged.csv of `hygromorph accuracy` runs into OUT/converged.csv")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.converged_from is not None:
        return collect_converged(args.converged_from, out)
    with tempfile.TemporaryDirectory(prefix="hygromorph-references-") as tmp:
        table = run_scenes(STEADY_SCENES, QUALITY, Path(tmp), args.jobs)
    if not table["converged"].all():
        print("references: some scenes did not converge; nothing written:\n" + table.to_string(), file=sys.stderr)
        return 1
    table[["scene", *COLUMNS]].to_csv(out / f"steady_{QUALITY}.csv", index=False, float_format="%.10g")
    write_meta(out / f"steady_{QUALITY}.meta.json", {
        "quality": QUALITY,
        "hygromorph_version": __version__,
        "freefem_version": freefem_version(),
        "date": datetime.date.today().isoformat(),
        "command": "make references",
        "scene_hashes": {name: scene_hash(scene_at(name, QUALITY), __version__) for name in STEADY_SCENES},
        "newton_iterations": dict(zip(table["scene"], map(int, table["newton_iterations"]))),
        "wall_s": dict(zip(table["scene"], map(float, table["wall_s"]))),
    })
    print(table.to_string(index=False))
    print(f"references written to {out}; review `git diff {out}` before committing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
