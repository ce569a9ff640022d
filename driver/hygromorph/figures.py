"""The paper's figures from the shipped scenes: one multi-panel PNG per figure.

`make_figures` runs the scenes of each figure (cases/<scene>.toml) unless a run folder already
holds a converged run of the same resolved scene (the hash in its summary.json equals
scene.scene_hash of the scene), then draws the panels side by side with render.render_panels,
one colour bar per field. A figure is a list of (scene, panel title); transient figures (the
paper's Figs. 6 and 7: one scene at several times) are panels on the frames of one series and
go through the same render_panels with shared_limits=True.

Run folders: RUNS/<scene> (where `hygromorph run` writes by default, reused when it matches)
or RUNS/<scene>-<quality> (written here when nothing matches, so a run of another quality is
never overwritten).
"""
from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import __version__
from .outdir import prepare_output
from .regression import CASES
from .scene import apply_overrides, load_scene_file, resolve, scene_hash


class FigureError(RuntimeError):
    """A figure cannot be drawn (a scene left no shape); the message names the scene and its log."""


@dataclass(frozen=True)
class Figure:
    """One figure of the paper: its title and its panels as (scene name, panel title)."""

    name: str
    title: str
    panels: tuple[tuple[str, str], ...]
    times: tuple[float, ...] = ()    # transient: one scene at these fractions of its ramp time


FIGURES: dict[str, Figure] = {f.name: f for f in (
    Figure("fig3", r"Fig. 3: target $\bar\lambda_\parallel$ = 1.04 along the fibers of the top layer, fibers at θ to the x axis",
           (("fig3a", "(a) θ = 0°: a roll"), ("fig3b", "(b) θ = 45°: a helix"),
            ("fig3c", "(c) θ = 90°: a barrel, bent down by the clamp"))),
    Figure("fig4", "Fig. 4: steady state after wetting, μ from −100 to −30 J/mol",
           (("fig4a", "(a) θ = 0°"), ("fig4b", "(b) θ = 45°"), ("fig4c", "(c) θ = 90°"))),
    Figure("fig5", "Fig. 5: steady state after drying, μ from −100 to −350 J/mol, θ = 75°",
           (("fig5a", "(a) W = 1 mm: a helix"), ("fig5b", "(b) W = 5 mm: overlapping coils (no contact)"))),
    Figure("fig6", "Fig. 6: wetting, μ_ext ramped from −100 to −30 J/mol over 10 min, θ = 45°",
           (("fig6", ""),), times=(0.25, 0.5, 0.75, 1.0)),
    Figure("fig7", "Fig. 7: drying, μ_ext ramped from −100 to −350 J/mol over 10 min, θ = 75°, W = 1 mm",
           (("fig7", ""),), times=(0.25, 0.5, 0.75, 1.0)),
)}


def shipped_scene(name: str, quality: str | None) -> dict[str, Any]:
    """The resolved scene cases/<name>.toml, at `quality` (None: the scene's own mesh.quality)."""
    overrides = [f'mesh.quality="{quality}"'] if quality else []
    return resolve(apply_overrides(load_scene_file(CASES / f"{name}.toml"), overrides))


def matching_run(folder: Path, run_hash: str) -> dict[str, Any] | None:
    """The summary of a converged run of the scene with hash `run_hash` in `folder`, else None."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if summary.get("hash") != run_hash or summary.get("converged") is not True or not (folder / "shape.vtu").exists():
        return None
    return summary


def ensure_run(name: str, quality: str | None, runs: Path,
               say: Callable[[str], None] = lambda text: None) -> tuple[dict[str, Any], dict[str, Any], Path]:
    """A run of shipped scene `name`: (resolved scene, summary, folder), reused or computed now."""
    from .run import run_scene

    scene = shipped_scene(name, quality)
    run_hash = scene_hash(scene, __version__)
    quality_name = scene["mesh"]["quality"]
    for folder in (runs / name, runs / f"{name}-{quality_name}"):
        summary = matching_run(folder, run_hash)
        if summary is not None:
            say(f"{name}: reusing {folder} (hash {run_hash})")
            return scene, summary, folder
    folder = runs / f"{name}-{quality_name}"
    say(f"{name}: running at {quality_name} quality into {folder}")
    summary = run_scene(scene, folder)
    if not summary.get("converged"):
        say(f"{name}: warning: not converged ({summary.get('error')}); its panel shows what was computed")
    return scene, summary, folder


def make_figure(figure: Figure, quality: str | None, runs: Path, out: Path,
                say: Callable[[str], None] = lambda text: None) -> Path:
    """Runs (or reuses) a figure's scenes and writes OUT/<figure>.png."""
    from .render import Panel, caption_lines, field_of, render_panels  # matplotlib: only when drawing

    if figure.times:
        return make_series_figure(figure, quality, runs, out, say)
    panels = []
    for scene_name, title in figure.panels:
        scene, summary, folder = ensure_run(scene_name, quality, runs, say)
        if not (folder / "shape.vtu").exists():
            raise FigureError(f"{scene_name} left no shape.vtu in {folder}: {summary.get('error')} "
                              f"(details in {folder}/log.txt)")
        panels.append(Panel(folder / "shape.vtu", title, field_of(scene), "\n".join(caption_lines(summary)),
                            end_view=True))
    quality_note = f"{quality} quality" if quality else "each scene's mesh quality"
    png = render_panels(panels, out / f"{figure.name}.png", title=f"{figure.title}   [{quality_note}]",
                        panel_size=(5.0, 4.0))
    say(f"{figure.name}: {png}")
    return png


def make_series_figure(figure: Figure, quality: str | None, runs: Path, out: Path,
                       say: Callable[[str], None] = lambda text: None) -> Path:
    """A transient figure: the saved states of one run nearest to the figure's times, in one box."""
    import pandas as pd

    from .render import Panel, field_of, render_panels

    scene_name = figure.panels[0][0]
    scene, summary, folder = ensure_run(scene_name, quality, runs, say)
    if not (folder / "series.csv").exists():
        raise FigureError(f"{scene_name} left no series.csv in {folder}: {summary.get('error')} "
                          f"(details in {folder}/log.txt)")
    frames = pd.read_csv(folder / "series.csv")
    ramp = scene["load"]["ramp_time"]
    panels = []
    for fraction in figure.times:
        row = frames.iloc[(frames["t"] - fraction * ramp).abs().idxmin()]
        panels.append(Panel(folder / "series" / row["file"], f"t = {row['t']:.0f} s, μ_ext = {row['mu_ext']:.0f} J/mol",
                            field_of(scene)))
    quality_note = f"{quality} quality" if quality else "the scene's mesh quality"
    mode = summary.get("transient_mode", "")
    png = render_panels(panels, out / f"{figure.name}.png", title=f"{figure.title}   [{quality_note}, {mode}]",
                        columns=len(panels), shared_limits=True, panel_size=(4.4, 4.0))
    say(f"{figure.name}: {png}")
    return png


def make_figures(names: list[str], quality: str | None, runs: Path, out: Path, quiet: bool = False) -> list[Path]:
    """Writes OUT/<name>.png for each figure name (keys of FIGURES)."""
    def say(text: str) -> None:
        if not quiet:
            print(f"hygromorph figures: {text}", file=sys.stderr, flush=True)

    prepare_output(out)
    return [make_figure(FIGURES[name], quality, runs, out, say) for name in names]
