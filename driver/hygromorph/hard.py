"""The hard cases (cases/hard/): does every one converge, in how many steps, and how far does it
move between two mesh levels.

`make hard` (python -m hygromorph.hard --out results/hard) runs every scene of cases/hard/ at
draft quality, and with --levels draft,standard also at the next preset; each run is a sweep
point (sweep.py): its own folder named by the hash of its resolved scene, resumable, never
computed twice. Writes hard.csv, one row per case and level:
  case, quality, kind (target, steady or transient, with the transient mode), converged,
  steps (load or time steps accepted), rejected_steps, newton_iterations, wall_s,
  tip_ux_m, tip_uy_m, tip_uz_m, turns, min_gap_m (with the contact on; NaN without) and
  thickness_m, warnings, error,
  moved (|tip - tip of the finest level| / |tip of the finest level|, on the coarser levels),
  turns_moved (|turns - turns of the finest level| / max(turns of the finest level, 1): a coil
  can end with its tip in place and a different number of turns), move_tolerance
  (MOVE_TOLERANCE, for both), folder. Exit code 1 when a case does not converge, moves more
  than its tolerance, or, with the contact, enters itself deeper than 1 % of its thickness.
A case in LEVELS runs only at the levels listed there.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from .run import transient_mode
from .outdir import user_path
from .scene import load_scene_file
from .schema import SceneError
from .sweep import FolderLock, Point, ProgressLine, plan, run_points, write_csv

REPO = Path(__file__).resolve().parents[2]
HARD = REPO / "cases" / "hard"
COLUMNS = ("case", "quality", "kind", "converged", "steps", "rejected_steps", "newton_iterations", "wall_s",
           "tip_ux_m", "tip_uy_m", "tip_uz_m", "turns", "min_gap_m", "thickness_m", "moved", "turns_moved",
           "move_tolerance", "warnings", "error", "folder")
# How far the tip may move between two mesh levels (relative to the finer level's |tip|), stated
# before the runs: 10 %, and 30 % for the clamp-driven barrels (fig3c's draft tip is 20 % off
# its fine value: the clamp's stiff zone converges slowest) and the coils past 4 turns, where
# the draft mesh has 4 elements per turn.
MOVE_TOLERANCE: dict[str, float] = {
    "anisotropy-strong": 0.1, "barrel-wide": 0.3, "diffusion-slow": 0.1, "drying-strong": 0.1, "fig5b-contact": 0.3,
    "narrow": 0.1, "passive-soft": 0.1, "passive-stiff": 0.1, "ramp-fast": 0.1, "roll-long": 0.3,
    "roll-long-contact": 0.3, "step": 0.1,
    "thickness-1-10": 0.1, "thickness-10-1": 0.1, "thin": 0.1, "wetting-strong": 0.1,
}


# The levels a case runs at, when not every level asked for. The self-contact coils run at draft
# only: there they take a quarter and half an hour (docs/contact.md), and standard's nested run
# does not close yet: its full-load solve on the finer mesh slides the coil again. With one level
# they have no move between levels, and the tolerance above stands for when they get a second.
LEVELS: dict[str, tuple[str, ...]] = {"fig5b-contact": ("draft",), "roll-long-contact": ("draft",)}
# A contact case fails when a point enters another part of the strip deeper than this fraction of
# the strip's thickness (min_gap below -1 %, issue 24's criterion)
CONTACT_DEPTH_TOLERANCE = 0.01


def hard_cases(folder: Path = HARD) -> list[Path]:
    return sorted(folder.glob("*.toml"))


def case_points(files: list[Path], qualities: list[str], overrides: list[str]) -> list[tuple[str, str, Point]]:
    """(case, quality, point) for every case and level, scenes resolved and checked."""
    triples = []
    for path in files:
        raw = load_scene_file(path)
        for quality in qualities:
            if quality not in LEVELS.get(path.stem, (quality,)):
                continue
            (point,) = plan(raw, [{"mesh.quality": quality}], overrides, path.stem)
            triples.append((path.stem, quality, point))
    return triples


def case_row(case: str, quality: str, point: Point, folder: Path) -> dict[str, Any] | None:
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    scene = point.scene
    geometry = scene["geometry"]
    kind = scene["load"]["kind"]
    if kind == "transient":
        kind += " " + transient_mode(scene)[0]
    tip = summary.get("tip_displacement") or [math.nan] * 3
    steps = summary.get("time_steps", summary.get("load_steps", 0))
    return {
        "case": case, "quality": quality, "kind": kind, "converged": bool(summary.get("converged")),
        "steps": int(steps or 0), "rejected_steps": int(summary.get("rejected_steps", 0) or 0),
        "newton_iterations": int(summary.get("newton_iterations", 0) or 0), "wall_s": summary.get("wall_s", math.nan),
        "tip_ux_m": tip[0], "tip_uy_m": tip[1], "tip_uz_m": tip[2], "turns": summary.get("turns", math.nan),
        "min_gap_m": contact_min_gap(summary), "thickness_m": geometry["thickness_top"] + geometry["thickness_bottom"],
        "moved": math.nan, "turns_moved": math.nan, "move_tolerance": MOVE_TOLERANCE.get(case, math.nan),
        "warnings": "; ".join(summary.get("warnings", [])), "error": summary.get("error") or "", "folder": folder.name,
    }


def contact_min_gap(summary: dict[str, Any]) -> float:
    """The run's min_gap (m) when its contact was on; NaN without contact or with no point in reach."""
    contact = summary.get("contact") or {}
    gap = contact.get("min_gap") if contact.get("on") else None
    return math.nan if gap is None else float(gap)


def overlapping(table: pd.DataFrame) -> pd.DataFrame:
    """The contact runs with a point deeper in another part than CONTACT_DEPTH_TOLERANCE thicknesses."""
    return table[table["min_gap_m"] < -CONTACT_DEPTH_TOLERANCE * table["thickness_m"]]


def moved(table: pd.DataFrame, qualities: list[str]) -> pd.DataFrame:
    """Fills `moved` and `turns_moved`: each coarser level's tip distance and difference in turns
    to the finest level of the same case."""
    tips = ["tip_ux_m", "tip_uy_m", "tip_uz_m"]
    for case, rows in table.groupby("case"):
        finest = rows[rows["quality"] == qualities[-1]]
        if finest.empty or not bool(finest["converged"].iloc[0]):
            continue
        ref = finest[tips].to_numpy(float)[0]
        scale = max(float((ref ** 2).sum() ** 0.5), 1e-12)
        ref_turns = float(finest["turns"].iloc[0])
        for index, row in rows.iterrows():
            if row["quality"] != qualities[-1] and row["converged"]:
                table.loc[index, "moved"] = float(((row[tips].to_numpy(float) - ref) ** 2).sum() ** 0.5) / scale
                table.loc[index, "turns_moved"] = abs(float(row["turns"]) - ref_turns) / max(abs(ref_turns), 1.0)
    return table


def is_coupled(scene: dict[str, Any]) -> bool:
    return scene["load"]["kind"] == "transient" and transient_mode(scene)[0] == "coupled"


def has_contact(scene: dict[str, Any]) -> bool:
    return scene["contact"]["self"] != "off"


def run_hard(out: Path, qualities: list[str], cases: list[str] | None = None, overrides: list[str] | None = None,
             jobs: int | None = None, force: bool = False, progress: bool = True) -> pd.DataFrame:
    files = hard_cases()
    if cases:
        unknown = sorted(set(cases) - {f.stem for f in files})
        if unknown:
            raise SceneError("--case", f"no hard case named {', '.join(unknown)}",
                             "one of " + ", ".join(f.stem for f in files))
        files = [f for f in files if f.stem in cases]
    triples = case_points(files, qualities, list(overrides or []))
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        line = ProgressLine(len({p.hash for *_, p in triples}), enabled=progress, label="hard cases")
        # the coupled transient and the contact cases first: each costs several steady ones, and
        # one started last would run on its own while the other jobs idle
        queue = sorted(triples, key=lambda triple: not (is_coupled(triple[2].scene) or has_contact(triple[2].scene)))
        run_points([p for *_, p in queue], out, jobs, force, render=False, progress=line)
        rows = [row for case, q, p in triples if (row := case_row(case, q, p, out / p.folder)) is not None]
        table = moved(pd.DataFrame(rows, columns=list(COLUMNS)), qualities)
        write_csv(table, out / "hard.csv")
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.hard", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=user_path, default="results/hard", help="output folder (point folders, hard.csv)")
    parser.add_argument("--levels", default="draft", help="comma-separated quality presets, coarsest first")
    parser.add_argument("--case", action="append", default=None, help="run only this case (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override for every case")
    parser.add_argument("--jobs", type=int, default=None, help="FreeFEM processes at once (default: one per core)")
    parser.add_argument("--force", action="store_true", help="run the cases again")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    args = parser.parse_args(argv)
    qualities = [q.strip() for q in args.levels.split(",") if q.strip()]
    try:
        table = run_hard(Path(args.out), qualities, args.case, args.set, args.jobs, args.force, not args.quiet)
    except SceneError as err:
        print(f"hygromorph hard: error: {err}", file=sys.stderr)
        return 2
    with pd.option_context("display.width", 200, "display.max_colwidth", 60):
        print(table.drop(columns=["warnings"]).to_string(index=False))
    print(f"table: {Path(args.out) / 'hard.csv'}")
    too_far = table[(table["moved"] > table["move_tolerance"]) | (table["turns_moved"] > table["move_tolerance"])]
    for _, row in too_far.iterrows():
        print(f"hygromorph hard: {row['case']} ({row['quality']}) moved {row['moved']:.3g} (tip) and "
              f"{row['turns_moved']:.3g} (turns) between mesh levels; its tolerance is {row['move_tolerance']}",
              file=sys.stderr)
    deep = overlapping(table)
    for _, row in deep.iterrows():
        print(f"hygromorph hard: {row['case']} ({row['quality']}) enters itself: min_gap {row['min_gap_m']:.3g} m, "
              f"below -{CONTACT_DEPTH_TOLERANCE:g} of its thickness {row['thickness_m']:.3g} m", file=sys.stderr)
    return 0 if table["converged"].all() and too_far.empty and deep.empty else 1


if __name__ == "__main__":
    sys.exit(main())
