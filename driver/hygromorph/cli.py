"""Command line: hygromorph run | estimate | material | keys | show | figures | sweep | table | accuracy | design.

Exit codes: 0 success, 1 environment or FreeFEM failure (FreeFem++ or a plugin missing, an output
folder that cannot be written, a full disk, a FreeFEM crash), 2 bad input (nothing launched),
3 the solver did not converge (what it computed is in the output folder), 130 / 143 stopped by
SIGINT / SIGTERM (what was computed is kept, with "converged": false).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

from . import __version__
from .freefem import FreeFemError
from .outdir import OutputError, user_path
from .scene import apply_overrides, chemical_potential, load_scene_file, resolve
from .schema import SceneError

EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED = 1, 2, 3


def _scene_from(args: argparse.Namespace) -> dict[str, Any]:
    raw: dict[str, Any] = load_scene_file(Path(args.scene)) if getattr(args, "scene", None) else {"name": "default"}
    overrides = list(args.set or [])
    if getattr(args, "quality", None):
        overrides.append(f'mesh.quality="{args.quality}"')
    if getattr(args, "mode", None):
        overrides.append(f'solver.transient_mode="{args.mode}"')
    return resolve(apply_overrides(raw, overrides))


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a default only where there is one worth showing (not None, [], False, or one the help names)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, [], False, argparse.SUPPRESS) or not action.option_strings:
            return text
        return super()._get_help_string(action)


class Progress:
    """A live status line on stderr from the solver's progress lines."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.verbose = enabled and not sys.stderr.isatty()
        self.start = time.monotonic()

    def __call__(self, line: str) -> None:
        elapsed = time.monotonic() - self.start
        fields = dict(part.split("=", 1) for part in line.split()[1:] if "=" in part)
        if "load" in fields and "step" in fields:
            text = (f"[{elapsed:6.0f} s] {fields.get('stage', '')} step {fields['step']}  load {float(fields['load']):.3f}"
                    f"  newton {fields.get('newton', '?')}  residual {fields.get('residual', '?')}"
                    f"  rejected {fields.get('rejected', '0')}")
            try:
                load = float(fields["load"])
                if 0 < load < 1:
                    text += f"  ~{elapsed * (1 - load) / load:.0f} s left on this stage"
            except ValueError:
                pass
        elif "time" in fields and "step" in fields and "end" in fields:
            text = (f"[{elapsed:6.0f} s] step {fields['step']}  t {float(fields['time']):.4g} s of {float(fields['end']):.4g} s"
                    f"  dt {float(fields.get('dt', 0)):.3g} s  mu_ext {float(fields.get('mu_ext', 0)):.4g} J/mol"
                    f"  newton {fields.get('newton', '?')}  residual {fields.get('residual', '?')}"
                    f"  rejected {fields.get('rejected', '0')}")
            t, end = float(fields["time"]), float(fields["end"])
            if 0 < t < end:
                text += f"  <= {elapsed * (end - t) / t:.0f} s left"
        else:
            text = f"[{elapsed:6.0f} s] " + line.removeprefix("hm-progress ").removeprefix("hm-info ")
        if self.enabled:
            sys.stderr.write("\r\033[K" + text[:160])
            sys.stderr.flush()
        elif self.verbose:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def cmd_run(args: argparse.Namespace) -> int:
    from .api import execute_run, run_status  # shared with the API: hygromorph.run()
    from .run import OUTPUT_FILES

    scene = _scene_from(args)
    out = args.out or user_path(Path("results") / scene["name"])
    progress = Progress(not args.quiet)
    try:
        summary, stopped = execute_run(scene, out, progress=progress)
    finally:
        progress.close()
    if summary:
        print(format_summary(summary))
    written = [f"{out}/{name}" for name in OUTPUT_FILES if (out / name).exists()]
    print("results: " + ", ".join(written))
    status, message = run_status(summary, stopped, out)
    if status == "converged":
        return 0
    print(f"hygromorph: error: {message}", file=sys.stderr)
    if status == "interrupted":
        return _stopped_code(message.removeprefix("interrupted by ").split()[0])
    return EXIT_NOT_CONVERGED if status == "not converged" else EXIT_FAILURE


SUMMARY_GROUPS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("shape", (
        ("tip_displacement", "ux, uy, uz of the point (L, 0, 0)"),
        ("curvature", "k1 (bending about the width axis), k2 (in the strip's plane)"),
        ("twist", "tau, rate of rotation of the cross-section about the mid-line"),
        ("width_curvature", "curl of the cross-section (a barrel)"),
        ("helix_radius", "radius of the helix of the mid-line"),
        ("helix_pitch", "rise per turn along the helix axis"),
        ("turns", "turns of the mid-line about the helix axis"),
        ("axial_width", "span of the strip along the helix axis"),
        ("self_overlap", "successive turns pass through each other"),
        ("turn_radii", "each turn's mean distance from the helix axis"),
        ("closest_turn_distance", "least distance between the interface at places half a turn apart or more"),
        ("elastic_energy", "stored elastic energy"),
        ("min_det_F", "smallest volume ratio"),
        ("max_strain", "largest principal Green-Lagrange strain"),
    )),
    ("load", (
        ("mu0", "chemical potential of the reference state"),
        ("relative_humidity0", "the same as a relative humidity, exp(mu0 / (R T))"),
        ("mu_ext", "external chemical potential (steady: the load; transient: the profile's end value)"),
        ("relative_humidity", "the same as a relative humidity, exp(mu_ext / (R T))"),
    )),
    ("solver", (
        ("converged", "final Newton iteration met the tolerances"),
        ("load_fraction", "fraction of the load reached"),
        ("relative_residual", "final residual relative to the flat strip's"),
        ("dofs", "unknowns of the final mesh"),
        ("path_dofs", "unknowns of the mesh the load path was followed on"),
        ("element_order", "polynomial order of the displacement"),
        ("nested", "1: load path on a coarser base mesh (or lower order), one full-load solve on the final one"),
        ("error_estimate", "discretisation error: the path mesh's solution against the final one (Richardson)"),
        ("start_used", "reduced: Newton at full load from the reduced model's shape; path: the load path"),
        ("newton_iterations_guess", "Newton iterations from the reduced model's shape (in newton_iterations_path)"),
        ("guess", "the reduced start: Newton status, curvature and twist asked and reached, tip shift"),
        ("load_steps", "accepted load steps"),
        ("rejected_steps", "load steps cut and retried"),
        ("newton_iterations", "Newton iterations in all"),
        ("newton_iterations_path", "on the load path"),
        ("newton_iterations_final", "on the final mesh"),
        ("factorizations", "tangent factorisations"),
        ("timings", "CPU s of residuals, assemblies, factorisations and updates, per mesh level"),
        ("error", "what went wrong"),
    )),
    ("transient", (
        ("transient_mode", "coupled diffusion or a quasi-static sequence of steady states"),
        ("transient_mode_reason", ""),
        ("time_reached", "last accepted time"),
        ("time_steps", "accepted time steps"),
        ("time_order_2_steps", "of them BDF2 steps (solver.time_scheme; the others backward Euler)"),
        ("settled", "1: mu reached mu_ext everywhere before the end time"),
        ("water_mol", "water taken up by the active layer since t = 0"),
        ("uptake_mol", "water taken in through its boundary, as the time scheme integrates it (equals water_mol)"),
        ("flux_mol", "sum over the steps of dt times the boundary flux"),
        ("rate_mol", "sum over the steps of dt times the scheme's discrete rate of water (equals flux_mol)"),
        ("displacement_dofs", "displacement unknowns"),
        ("mu_dofs", "chemical potential unknowns (inside the active layer)"),
        ("frames", "states saved in series.pvd"),
    )),
    ("run", (
        ("scene", "scene name"),
        ("hash", "identity of the resolved scene and solver version"),
        ("wall_s", "elapsed time"),
        ("cpu_s", "FreeFEM's CPU time"),
        ("freefem_version", ""),
        ("hygromorph_version", ""),
    )),
)
SHOWN_IN_MM = {"m"}  # lengths are printed in mm (summary.json keeps SI)


def _format_value(value: Any, unit: str) -> tuple[str, str]:
    """A summary value as text, and the unit it is printed in."""
    scale = 1e3 if unit in SHOWN_IN_MM else 1.0
    shown_unit = "mm" if unit in SHOWN_IN_MM else unit

    def one(v: Any) -> str:
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v * scale:.5g}"
        if isinstance(v, int):
            return str(v)
        return "-" if v is None else str(v)

    if isinstance(value, dict):  # a block of details (timings, the reduced start): too long for a line
        return f"{len(value)} entries in summary.json", ""
    if isinstance(value, list):
        return "(" + ", ".join(one(v) for v in value) + ")", shown_unit
    if value is None:
        return "-", ""
    return one(value), shown_unit if not isinstance(value, (bool, str)) else ""


LONG_TEXT = 40
# Outputs printed with their estimated error beside them: the key in error_estimate, and what it covers
ESTIMATE_BESIDE = {"tip_displacement": ("tip_displacement_norm", ""), "curvature": ("curvature_k1", " (k1)"),
                   "twist": ("twist", "")}


def _estimate_beside(key: str, summary: dict[str, Any], unit: str) -> str:
    """'+- error' of an output with an error estimate (in the unit it is printed in), else ''."""
    estimate = summary.get("error_estimate")
    if key not in ESTIMATE_BESIDE or not isinstance(estimate, dict) or estimate.get(ESTIMATE_BESIDE[key][0]) is None:
        return ""
    name, which = ESTIMATE_BESIDE[key]
    scale = 1e3 if unit in SHOWN_IN_MM else 1.0
    return f"+- {abs(estimate[name]) * scale:.2g}{which}"


def _format_estimate(estimate: Any) -> str:
    """The error_estimate line: its largest relative error against the preset's promise, or why there is none."""
    if not isinstance(estimate, dict):
        return "-"
    if not estimate.get("method"):
        return f"none: {estimate.get('reason')}"
    promise = estimate.get("promise")
    against = (f" ({estimate['quality']} promises {100 * promise:.2g} %)" if promise is not None
               else f" ({estimate.get('quality')}: no promise)")
    short = {"tip_displacement": "tip", "curvature_k1": "k1"}
    orders = ", ".join(f"{short.get(k, k)} {v:g}" for k, v in estimate["orders"].items())
    return (f"{estimate['method']}: largest {100 * estimate['largest_relative']:.2g} %{against}; "
            f"r = {estimate['refinement_ratio']:.3g}, p = {orders}")


def format_summary(summary: dict[str, Any]) -> str:
    """A run's summary as an aligned table: group, name, value, unit (lengths in mm), estimated error, meaning."""
    units = summary.get("units", {})
    known = {key for _, rows in SUMMARY_GROUPS for key, _ in rows} | {"units", "warnings"}
    groups = [(group, [(key, meaning) for key, meaning in rows if key in summary]) for group, rows in SUMMARY_GROUPS]
    other = [(key, "") for key in summary if key not in known]
    if other:
        groups.append(("other", other))
    table = []
    for group, rows in groups:
        for key, meaning in rows:
            if key == "error_estimate":
                text, unit = _format_estimate(summary[key]), ""
            else:
                text, unit = _format_value(summary[key], units.get(key, ""))
            table.append((group, key, text, unit, _estimate_beside(key, summary, units.get(key, "")), meaning))
    # long texts (errors, reasons) go after the aligned columns rather than widening them
    short = [r for r in table if len(r[2]) <= LONG_TEXT]
    name_w = max((len(r[1]) for r in table), default=4)
    value_w = max((len(r[2]) for r in short), default=5)
    unit_w = max((len(r[3]) for r in table), default=4)
    beside_w = max((len(r[4]) for r in table), default=0)
    lines = []
    current = None
    for group, key, text, unit, beside, meaning in table:
        if group != current:
            lines.append(f"{group}:")
            current = group
        if len(text) > LONG_TEXT:
            lines.append(f"  {key:<{name_w}}  {text}")
        else:
            beside = f"  {beside:<{beside_w}}" if beside_w else ""
            lines.append(f"  {key:<{name_w}}  {text:>{value_w}}  {unit:<{unit_w}}{beside}  {meaning}".rstrip())
    for warning in summary.get("warnings", []) or []:
        lines.append(f"warning: {warning}")
    return "\n".join(lines)


def cmd_show(args: argparse.Namespace) -> int:
    path = Path(args.dir) / "summary.json"
    if not path.exists():
        print(f"hygromorph: error: {path} not found; give a folder written by `hygromorph run`", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(format_summary(json.loads(path.read_text())))
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    from .figures import FIGURES, FigureError, make_figures

    names = getattr(args, "figure", None) or list(FIGURES)
    try:
        pngs = make_figures(names, getattr(args, "quality", None), Path(args.runs), Path(args.out), quiet=args.quiet)
    except FigureError as err:
        print(f"hygromorph: error: {err}", file=sys.stderr)
        return EXIT_FAILURE
    print("figures: " + ", ".join(str(p) for p in pngs))
    return 0


def cmd_material(args: argparse.Namespace) -> int:
    from .material import format_material, material_table

    scene = _scene_from(args)
    for value in args.mu or []:
        if value > 0:
            raise SceneError("--mu", f"{value:g} J/mol is positive", "a chemical potential mu = RT ln(humidity) is <= 0")
    for value in args.rh or []:
        if not 0 < value <= 1:
            raise SceneError("--rh", f"{value:g} is not a relative humidity", "give 0 < RH <= 1")
    mu = [*(args.mu or []), *(chemical_potential(rh, scene["environment"]) for rh in args.rh or [])]
    mu = mu or [scene["environment"]["mu0"], scene["load"]["mu_ext"]]
    table = material_table(scene, mu, args.layer)
    print(table.to_csv(index=False) if args.format == "csv" else format_material(table), end="" if args.format == "csv" else "\n")
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    from .keys import format_markdown, format_text

    print(format_markdown() if args.format == "markdown" else format_text())
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    from .reduced import estimate, format_estimate
    from .swelling import SwellingError

    scene = _scene_from(args)
    try:
        summary = estimate(scene)
    except SwellingError as err:
        raise SceneError("load.mu_ext", str(err), "choose mu_ext <= 0") from err
    print(format_estimate(summary, args.format))
    return 0


def _stopped_code(signal_name: str) -> int:
    """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
    return 130 if signal_name == "SIGINT" else 143


def _check_jobs(jobs: int | None) -> None:
    if jobs is not None and jobs < 1:
        raise SceneError("--jobs", f"{jobs} is not a number of processes", "give 1 or more")


def _report_outcome(run: Callable[[], tuple[Any, Any]], done: Callable[[Any, Any], str], stopped: str) -> int:
    """The common end of `sweep` and `accuracy`: runs `run()`, prints `done(outcome, table)`, and
    turns the outcome into the exit code (a busy folder or an unreachable cluster, a signal, failed points)."""
    from .sweep import ClusterError, SweepError

    try:
        outcome, table = run()
    except ClusterError as err:
        print(f"hygromorph: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SweepError as err:
        print(f"hygromorph: error: {err}", file=sys.stderr)
        return EXIT_FAILURE
    print(done(outcome, table))
    if outcome.stopped_by:
        print(f"hygromorph: {stopped} by {outcome.stopped_by}; rerun the same command to resume", file=sys.stderr)
        return _stopped_code(outcome.stopped_by)
    return EXIT_NOT_CONVERGED if outcome.failed else 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from .api import prepare_sweep  # shared with the API: hygromorph.sweep()
    from .sweep import run_sweep

    sweep = prepare_sweep(Path(args.sweep), args.jobs, args.dask)
    out = Path(args.out)
    return _report_outcome(
        lambda: run_sweep(sweep, out, jobs=args.jobs, force=args.force, quality=args.quality, overrides=args.set,
                          render=not args.no_pictures, progress=not args.quiet, dask=args.dask),
        lambda outcome, table: (f"sweep {sweep.name}: {outcome.converged} converged, {outcome.failed} failed, "
                                f"{outcome.pending} not run; table: {out}/table.csv ({len(table)} rows), "
                                f"plot: {out}/table.png"),
        "sweep stopped")


def cmd_table(args: argparse.Namespace) -> int:
    from .sweep import read_manifest, rebuild_table

    out = Path(args.dir)
    if read_manifest(out).get("kind") == "accuracy":
        from .accuracy import write_accuracy

        table = write_accuracy(out)
        print(f"table: {out}/table.csv, {out}/accuracy.csv ({len(table)} rows), plot: {out}/accuracy.png")
        return 0
    table = rebuild_table(out)
    print(f"table: {out}/table.csv ({len(table)} rows), plot: {out}/table.png")
    return 0


def cmd_accuracy(args: argparse.Namespace) -> int:
    from .accuracy import run_accuracy

    _check_jobs(args.jobs)
    raw = load_scene_file(Path(args.scene))
    out = Path(args.out)
    return _report_outcome(
        lambda: run_accuracy(raw, out, ladder=args.ladder, overrides=args.set, jobs=args.jobs, force=args.force,
                             progress=not args.quiet, source=Path(args.scene)),
        lambda outcome, _table: (f"accuracy: {outcome.converged} converged, {outcome.failed} failed, "
                                 f"{outcome.pending} not run; {out}/accuracy.csv, {out}/accuracy.png"),
        "stopped")


def cmd_design(args: argparse.Namespace) -> int:
    from .design import cmd_design as design  # inverse design: docs/design.md

    return design(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hygromorph", description=__doc__.splitlines()[0],
                                     formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"hygromorph {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def scene_options(p: argparse.ArgumentParser, scene_required: bool) -> None:
        if scene_required:
            p.add_argument("scene", type=user_path, help="scene file (TOML), e.g. cases/fig3b.toml")
        else:
            p.add_argument("scene", nargs="?", type=user_path, default=None,
                           help="scene file (TOML); default: the built-in default scene")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                       help="override a scene value, e.g. --set layers.top.fiber_angle=30 (repeatable)")
        p.add_argument("--quality", choices=("draft", "standard", "fine"), default=None,
                       help="mesh quality preset (overrides mesh.quality)")

    p = sub.add_parser("run", help="solve a scene", formatter_class=HelpFormatter)
    scene_options(p, True)
    p.add_argument("--out", type=user_path, default=None, help="output folder (default: results/<scene name>)")
    p.add_argument("--quiet", action="store_true", help="no progress line (the full log is in OUT/log.txt)")
    p.add_argument("--mode", choices=("auto", "coupled", "quasi-static"), default=None,
                   help="transient scenes: solve the diffusion (coupled), a sequence of steady states (quasi-static), "
                   "or choose from the diffusion and ramp times (auto; overrides solver.transient_mode)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("estimate", help="closed-form estimate of a scene's shape in milliseconds, without FreeFEM "
                       "(a laminated bilayer plate; docs/reduced-model.md)", formatter_class=HelpFormatter)
    scene_options(p, True)
    p.add_argument("--format", choices=("table", "json", "csv"), default="table",
                   help="output format (table: lengths in mm; json, csv: SI units, summary.json's names)")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("material", help="swelling states and moduli C(mu) of the active layer",
                       formatter_class=HelpFormatter)
    scene_options(p, False)
    p.add_argument("--mu", type=float, action="append", default=None, metavar="MU",
                   help="chemical potential in J/mol (repeatable; default: mu0 and the scene's mu_ext)")
    p.add_argument("--rh", type=float, action="append", default=None, metavar="RH",
                   help="relative humidity 0 < RH <= 1, instead of a chemical potential: mu = R T ln(RH) with the "
                   "scene's gas constant and temperature (repeatable)")
    p.add_argument("--layer", choices=("top", "bottom"), default="top", help="which layer")
    p.add_argument("--format", choices=("table", "csv"), default="table", help="output format")
    p.set_defaults(func=cmd_material)

    p = sub.add_parser("keys", help="every scene key: default, unit, allowed range, meaning (from the schema)",
                       formatter_class=HelpFormatter)
    p.add_argument("--format", choices=("text", "markdown"), default="text",
                   help="output format (markdown: docs/keys.md)")
    p.set_defaults(func=cmd_keys)

    p = sub.add_parser("show", help="print a run's summary", formatter_class=HelpFormatter)
    p.add_argument("dir", type=user_path, help="output folder of a run")
    p.set_defaults(func=cmd_show)

    from .figures import FIGURES

    p = sub.add_parser("figures", help="the paper's Figs. 3-5 as multi-panel PNGs from the shipped scenes",
                       description="Runs the shipped scenes of each figure (cases/*.toml), reusing a run folder "
                       "whose summary.json has the resolved scene's hash, and writes OUT/<figure>.png.",
                       formatter_class=HelpFormatter)
    p.add_argument("--out", type=user_path, default="results/figures", help="folder for fig3.png, fig4.png, fig5.png")
    p.add_argument("--quality", choices=("draft", "standard", "fine"), default=argparse.SUPPRESS,
                   help="mesh quality preset for every scene (default: each scene's mesh.quality)")
    p.add_argument("--from", dest="runs", type=user_path, default="results", metavar="RUNS_DIR",
                   help="run folders to reuse (RUNS_DIR/<scene> or RUNS_DIR/<scene>-<quality>); missing runs are "
                   "written to RUNS_DIR/<scene>-<quality>")
    p.add_argument("--figure", action="append", choices=tuple(FIGURES), default=argparse.SUPPRESS,
                   help="only this figure (repeatable; default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("sweep", help="run a parameter sweep (resumable) into a table",
                       formatter_class=HelpFormatter)
    p.add_argument("sweep", type=user_path, help="sweep file (TOML), e.g. cases/sweeps/theta_drying.toml")
    p.add_argument("--out", type=user_path, required=True,
                   help="output folder (one subfolder per point, table.csv, table.png)")
    p.add_argument("--jobs", type=int, default=None,
                   help="FreeFEM processes at once on this machine (default: one per core; not with --dask)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the points on the Dask cluster whose scheduler is at ADDRESS (e.g. tcp://HOST:8786), one "
                   "per worker thread; the workers need FreeFEM, hygromorph and the output folder (a shared file system)")
    p.add_argument("--force", action="store_true",
                   help="recompute every point, finished ones too (each one's previous results stay until its new "
                   "ones replace them; an interrupted rerun keeps them)")
    p.add_argument("--quality", choices=("draft", "standard", "fine"), default=None,
                   help="mesh quality of every point (overrides the sweep file's quality)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="override a value of the base scene for every point (repeatable)")
    p.add_argument("--no-pictures", action="store_true", help="no shape.png per point")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("table", help="rebuild a sweep's table.csv and table.png from its point folders",
                       formatter_class=HelpFormatter)
    p.add_argument("dir", type=user_path, help="output folder of `hygromorph sweep` or `hygromorph accuracy`")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("accuracy", help="error and cost of a ladder of discretisations of one scene",
                       formatter_class=HelpFormatter)
    p.add_argument("scene", type=user_path, help="scene file (TOML), e.g. cases/fig3b.toml")
    p.add_argument("--out", type=user_path, required=True, help="output folder (point folders, accuracy.csv, accuracy.png)")
    p.add_argument("--ladder", default="paper",
                   help="ladder of discretisations: paper (hours), clamp (graded towards the clamp: Figs. 3 and 4, 10-30 min each), coil (the same, uniform: the coils of Fig. 5), calibration (presets, length, width: an hour), "
                        "presets (the three presets), transient (time tolerances and presets), coupled (a coupled transient: time, "
                        "length, width, thickness and presets), smoke (minutes), coarse (short test strips)")
    p.add_argument("--jobs", type=int, default=1,
                   help="FreeFEM processes at once (1: wall times are not disturbed by each other)")
    p.add_argument("--force", action="store_true",
                   help="recompute every level, finished ones too (each one's previous results stay until its new "
                   "ones replace them; an interrupted rerun keeps them)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="override a scene value (not mesh.*: the ladder sets those) (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_accuracy)

    p = sub.add_parser("design", help="the scene values that give a target shape: the reduced model, then a few 3D "
                       "runs (resumable; docs/design.md)", formatter_class=HelpFormatter)
    scene_options(p, True)
    p.add_argument("--target", action="append", metavar="OUTPUT=VALUE", default=[], required=True,
                   help="an output and its target in SI units, e.g. helix_pitch=0.002 (a summary key, a table column "
                   "such as curvature_k1_per_m, or key[i] such as tip_displacement[2]) (repeatable)")
    p.add_argument("--vary", action="append", metavar="KEY=LO:HI", default=[], required=True,
                   help="a real-valued scene key and its bounds, e.g. layers.top.fiber_angle=30:90 (repeatable)")
    p.add_argument("--out", type=user_path, required=True,
                   help="output folder (design.csv, design.png, design.json, one subfolder per 3D run)")
    p.add_argument("--tol", type=float, default=0.01, help="largest relative error to each target")
    p.add_argument("--max-runs", type=int, default=8, help="3D runs at most (0: the reduced model only)")
    p.add_argument("--jobs", type=int, default=None,
                   help="FreeFEM processes at once (the 3D runs of a finite-difference Jacobian run together)")
    p.add_argument("--no-pictures", action="store_true", help="no shape.png per 3D run")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_design)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except SceneError as err:
        print(f"hygromorph: error in scene: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FreeFemError, OutputError) as err:  # a broken environment: one line saying what to change
        print(f"hygromorph: error: {err}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("hygromorph: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
