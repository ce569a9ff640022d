"""What accuracy costs: a ladder of discretisations of one scene, its errors and its wall times.

A ladder is a list of families. A family refines one thing (elements along the length, across
the width, through the layers, or the time tolerance of a transient scene) by a constant ratio
from level to level at one element order, or is a plain list of settings (the quality presets,
a graded mesh, P1 once to show its locking).
Every level is a point of the sweep machinery (sweep.py): its own folder named by the hash of
its resolved scene, resumable, never computed twice (levels shared by families run once).

For each output f (tip displacement, curvatures k1 and k2, twist, width curvature, and a helix's
pitch) and level:
  err_finest_<f>      |f - f_finest| / scale, f_finest from the run with the most dofs at the
                      highest order (its own error is 0 by definition)
  err_richardson_<f>  |f - f_extrapolated| / scale, in families of at least three converged
                      levels: from the three finest f1, f2, f3 (ratio r) the observed order
                      p = ln(|f1 - f2| / |f2 - f3|) / ln r and f_extrapolated = f3 - (f2 - f3)/(r^p - 1)
  order_<f>           that observed order p (the same on every row of the family)
  err_converged_<f>   |f - f_converged| / scale, f_converged the converged value estimated from
                      the families that refine one direction each from a level they share (at
                      the reference's order): f_base + sum over them of (f_extrapolated - f_base),
                      since the errors of the directions add to leading order; a family whose
                      extrapolation is undefined contributes its finest level instead. Where the
                      ladder has a diagonal family (length and width refined together), its
                      extrapolation is f_converged where its observed order is at least
                      DIAGONAL_MIN_ORDER (or the output has converged): it holds the cross terms
                      that the sum misses (fig3c: the sum is 0.2 % beyond the diagonal's limit in
                      the tip)
The scale is the size of the vector an output belongs to in the reference run: |u_tip| for
the tip components, |(k1, k2, tau, k_w)| for the curvatures, the twist and the width curvature,
so that an output that vanishes (no twist in a pure bend, nearly no k1 in a barrel) is measured
against the shape's overall curvature; the pitch against itself.
err_finest, err_richardson and err_converged are the largest over the outputs but the pitch.

Output folder: the point folders, sweep.json (kind "accuracy"), table.csv (as a sweep),
accuracy.csv (one row per level), accuracy.png (error against wall time, Pareto front) and
converged.csv (the value each output is measured against, and how it was obtained).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from .outdir import prepare_output
from .schema import EDGE_GRADING, SceneError
from .sweep import (FolderLock, save_figure, Outcome, Point, ProgressLine, build_table, plan, read_manifest, run_points, write_csv,
                    write_manifest)

OUTPUTS = ("tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m", "curvature_k2_per_m", "twist_per_m",
           "width_curvature_per_m")
# The curvatures' scale includes the width's: a barrel's mid-line is nearly straight (fig3c: k1 =
# -0.24 1/m) while its width curls at 289 1/m, and its k1 and twist are measured against that.
SCALE_GROUPS = (("tip_ux_m", "tip_uy_m", "tip_uz_m"),
                ("curvature_k1_per_m", "curvature_k2_per_m", "twist_per_m", "width_curvature_per_m"))
# Outputs with errors of their own that do not enter the largest error: a helix's pitch, relative
# to itself (meaningful where the strip makes at least HELIX_TURNS turns).
SHAPE_OUTPUTS = ("helix_pitch_m",)
HELIX_TURNS = 1.0
# A diagonal family's extrapolation stands for the converged value only at an observed order of at
# least this (P3's tips converge at about 2 on the paper's strips); below, the sum of the
# one-direction families' corrections does
DIAGONAL_MIN_ORDER = 1.5
# Differences between levels below this fraction of an output's scale are solver noise (the
# Newton tolerances are ~1e-6 relative): no order is fitted to them.
NOISE = 1e-7
MESH_KEYS = ("order", "elements_length", "elements_width", "elements_top", "elements_bottom", "clamp_grading",
             "edge_grading", "refine", "path_elements_length", "path_elements_width")


@dataclass(frozen=True)
class Family:
    """Levels of settings (mesh keys, or dotted scene keys such as solver.time_tolerance);
    `refined` names the key scaled by a constant ratio from level to level (or none): growing
    element counts or a shrinking tolerance, the ratio counted > 1 either way."""

    name: str
    levels: tuple[dict[str, Any], ...]
    refined: str | None = None
    # refines the length and the width together (each level halves every in-plane cell): its
    # extrapolation holds the directions' cross terms that the sum of one-direction families misses
    diagonal: bool = False
    # its levels need not hold the level the other families share: its limit is the same one (the
    # width refined on rows graded towards the edges tends to what uniform rows tend to)
    own_base: bool = False

    def ratio(self) -> float | None:
        if not self.refined or len(self.levels) < 2:
            return None
        n = [level[self.refined] for level in self.levels]
        ratios = {round(max(b / a, a / b), 9) for a, b in zip(n, n[1:])}
        return ratios.pop() if len(ratios) == 1 else None


def scene_key(key: str) -> str:
    """The dotted scene key of a level's key (mesh keys are written without their section)."""
    return key if "." in key else f"mesh.{key}"


def ladder_settings(ladder: tuple["Family", ...]) -> list[str]:
    """The dotted scene keys other than the mesh's that a ladder's levels set, in ladder order."""
    return list(dict.fromkeys(k for family in ladder for level in family.levels for k in level if "." in k))


def _mesh(order: int, length: int, width: int, layers: int, grading: float = 1.0, edges: float = 1.0) -> dict[str, Any]:
    # a row of one element per half-width has no grading: such levels share the uniform ones' runs
    return {"order": order, "elements_length": length, "elements_width": width, "elements_top": layers,
            "elements_bottom": layers, "clamp_grading": grading, "edge_grading": edges if width > 2 else 1.0, "refine": 1}


def _preset(name: str) -> dict[str, Any]:
    """A preset as a scene gets it: the scene's own mesh for that quality (scene-aware on barrels)."""
    return {"quality": name}


# The paper's strips (50 mm long, 1 or 5 mm wide, two 100 um layers): each family refines the
# standard mesh (40 x 4 x (1 + 1), P3) in one direction. Hours on 2 cores (`make accuracy`).
PAPER = (
    Family("presets", tuple(_preset(q) for q in ("draft", "standard", "fine"))),
    Family("P3-length", tuple(_mesh(3, n, 4, 1) for n in (10, 20, 40, 80)), "elements_length"),
    Family("P3-width", tuple(_mesh(3, 40, n, 1) for n in (2, 4, 8)), "elements_width"),
    Family("P2-length", tuple(_mesh(2, n, 4, 1) for n in (20, 40, 80)), "elements_length"),
    Family("P3-graded", tuple(_mesh(3, 20, 4, 1, g) for g in (2.0, 4.0))),
    Family("P1-locking", (_mesh(1, 40, 4, 1),)),
    # Last: its finest level costs as much as all the others together.
    Family("P3-thickness", tuple(_mesh(3, 40, 4, n) for n in (1, 2, 4)), "elements_top"),
)
# The presets and the two directions that matter on the paper's strips (the thickness family of
# PAPER moves fig3b's tip by 5e-4 from one to two elements per layer): an hour on 2 cores.
CALIBRATION = PAPER[:3]
# The presets alone, errors against fine (transient scenes, whose runs cost minutes at draft).
PRESETS = PAPER[:1]
# A few seconds per level on strips up to ~25 mm long with 100 um layers (tests, smoke runs).
COARSE = (
    Family("P2-length", tuple(_mesh(2, n, 2, 1) for n in (4, 8, 16)), "elements_length"),
    Family("P1-locking", (_mesh(1, 8, 2, 1),)),
)
# Transient scenes: the draft mesh with the tolerance of the time step control divided by 4
# twice (coupled mode: its time error; the last level is draft at the default tolerance), then
# the presets.
TRANSIENT = (
    Family("time-tolerance", tuple({**_preset("draft"), "solver.time_tolerance": t} for t in (1.6e-2, 4e-3, 1e-3)),
           "solver.time_tolerance"),
    Family("presets", tuple(_preset(q) for q in ("draft", "standard", "fine"))),
)
# Minutes on the paper's strips: P3 along the length on the draft cross-section (a quick look).
SMOKE = (
    Family("P3-length", tuple(_mesh(3, n, 2, 1) for n in (10, 20, 40)), "elements_length"),
)
# The clamp-driven barrels (fig3c, fig4a): the bending boundary layer at the clamp, of width about
# sqrt(R H) (0.8 mm on the paper's strips), needs elements graded towards it. Each family refines
# 40 x 4 x (1 + 1), P3, graded 10:1 towards the clamp, in one direction, at a fixed grading (so
# that every element halves from level to level); the load path runs on 20 x 2 with the same
# grading (the full-load solve on the level's mesh decides the result). About an hour on 2 cores.
def _graded(length: int, width: int, layers: int = 1, grading: float = 10.0, order: int = 3, edges: float = 1.0) -> dict[str, Any]:
    return {**_mesh(order, length, width, layers, grading, edges), "path_elements_length": 20, "path_elements_width": 2}


CLAMP = (
    Family("presets", tuple(_preset(q) for q in ("draft", "standard", "fine"))),
    Family("P3-length-graded", tuple(_graded(n, 4) for n in (20, 40, 80, 160)), "elements_length"),
    # across the width on rows graded 4:1 towards the free edges, whose interface-edge
    # singularity held uniform rows to an observed order of about 1 (fig4b, fig5b)
    Family("P3-width-edges-graded", tuple(_graded(40, n, edges=EDGE_GRADING) for n in (4, 8, 16)), "elements_width",
           own_base=True),
    Family("P3-grading", tuple(_graded(40, 4, grading=g) for g in (1.0, 3.0, 10.0, 30.0))),
    Family("P3-thickness-graded", tuple(_graded(40, 4, n) for n in (1, 2)), "elements_top"),
    Family("P3-both-graded", tuple(_graded(20 * k, 2 * k, edges=EDGE_GRADING) for k in (1, 2, 4)), "elements_length",
           diagonal=True),
)
# The coils of Figs. 5(a, b) (4-5 turns): the same families on uniform meshes. A graded mesh
# coarsens the turns near the tip (fig5b graded 10:1 at 40 x 4: 3 elements per turn there, 150
# Newton iterations against 24, k1 2 % off).
COIL = tuple(Family(f.name.replace("-graded", ""),
                    tuple({**level, "clamp_grading": 1.0} if "clamp_grading" in level else level for level in f.levels),
                    f.refined, f.diagonal, f.own_base) for f in CLAMP if f.name != "P3-grading")
# Coupled transients on a short strip, stopped while the water still diffuses in (make accuracy:
# slow-wetting on 10 mm x 2 mm at t = 5 s, where sqrt(D t) = 70 um is less than the active
# layer's 100 um): P3 20 x 4 x (2 + 2), rows graded towards the edges, refined in time (the time
# step control's tolerance divided by 4 twice, down to its default), along the length, across the
# width and through the layers, each from that level; then the presets. The directions interact
# on coarser levels: from 20 x 2 x (1 + 1) two elements per layer move the tip by 3.0 % of
# |u_tip|, from 20 x 4 x (1 + 1) by 0.86 % (the corners where water enters through two faces).
# About 2 hours on 2 cores.
def _coupled(length: int = 20, width: int = 4, layers: int = 2, tolerance: float = 1e-3) -> dict[str, Any]:
    return {**_mesh(3, length, width, layers, edges=EDGE_GRADING), "solver.time_tolerance": tolerance}


COUPLED = (
    Family("presets", tuple(_preset(q) for q in ("draft", "standard", "fine"))),
    Family("time-tolerance", tuple(_coupled(tolerance=t) for t in (1.6e-2, 4e-3, 1e-3)), "solver.time_tolerance"),
    Family("P3-length", tuple(_coupled(length=n) for n in (20, 40, 80)), "elements_length"),
    Family("P3-width", tuple(_coupled(width=n) for n in (2, 4, 8)), "elements_width"),
    Family("P3-thickness", tuple(_coupled(layers=n) for n in (1, 2, 4)), "elements_top"),
)
LADDERS: dict[str, tuple[Family, ...]] = {"paper": PAPER, "clamp": CLAMP, "coil": COIL, "calibration": CALIBRATION, "presets": PRESETS,
                                          "transient": TRANSIENT, "coupled": COUPLED, "smoke": SMOKE, "coarse": COARSE}


def ladder_points(raw: dict[str, Any], ladder: tuple[Family, ...],
                  overrides: Iterable[str] = ()) -> tuple[list[Point], list[dict[str, Any]]]:
    """The points (checked) and the table entries {folder, values} of a ladder, in ladder order."""
    overrides = list(overrides)
    settings = ladder_settings(ladder)
    for item in overrides:
        key = item.partition("=")[0].strip()
        if key.startswith("mesh.") or key in settings:
            raise SceneError(key, "the ladder sets " + ("the mesh" if key.startswith("mesh.") else "this key"), "drop this --set")
    combos, labels = [], []
    for family in ladder:
        for i, level in enumerate(family.levels):
            combo = {"mesh.quality": "custom", **{scene_key(k): v for k, v in level.items()}}
            combos.append(combo)
            labels.append({"family": family.name, "level": i})
    points = plan(raw, combos, overrides, str(raw.get("name", "scene")))
    # the mesh each level resolved to (a preset's is the scene's, see _preset)
    entries = [{"folder": p.folder, "values": {**label, **p.values, **{f"mesh.{k}": p.scene["mesh"][k] for k in MESH_KEYS}}}
               for p, label in zip(points, labels)]
    return points, entries


def _scale(row: pd.Series, output: str) -> float:
    for group in SCALE_GROUPS:
        if output in group:
            return float(math.sqrt(sum(float(row[c]) ** 2 for c in group)))
    return abs(float(row[output]))


def richardson(values: list[float], ratio: float, floor: float = 0.0) -> tuple[float, float]:
    """(observed order, extrapolated value) from three levels coarse -> fine; NaN order when undefined.

    Differences at or below `floor` are noise (solver tolerance): the output has converged, its
    order is undefined and the finest value stands.
    """
    f1, f2, f3 = values
    d1, d2 = f1 - f2, f2 - f3
    if max(abs(d1), abs(d2)) <= floor or d2 == 0.0:
        return math.nan, f3
    if d1 == 0.0 or d1 * d2 < 0:
        return math.nan, math.nan
    p = math.log(abs(d1) / abs(d2)) / math.log(ratio)
    if p <= 0:
        return p, math.nan
    return p, f3 - d2 / (ratio ** p - 1.0)


def _finest(rows: pd.DataFrame) -> pd.Series:
    """The run with the most dofs, and of those the smallest time tolerance when a ladder varies it."""
    keys = ["dofs", *(["solver.time_tolerance"] if "solver.time_tolerance" in rows else [])]
    return rows.sort_values(keys, ascending=[True, False][:len(keys)], kind="stable").iloc[-1]


def _meshes(levels: pd.DataFrame) -> dict[str, tuple[Any, ...]]:
    """Each level's mesh settings but the edge grading, by folder."""
    keys = [f"mesh.{k}" for k in MESH_KEYS if k != "edge_grading" and f"mesh.{k}" in levels]
    return {str(row["folder"]): tuple(row[k] for k in keys) for _, row in levels.iterrows()}


def converged_estimate(rows: pd.DataFrame, ladder: tuple[Family, ...], output: str, noise: float) -> float:
    """f_converged of the module doc from the converged rows of one element order (NaN without a
    shared level of at least one family of three)."""
    families, complete = [], []
    for family in ladder:
        ratio = family.ratio()
        levels = rows[rows["family"] == family.name].sort_values("level")
        if ratio is not None and len(levels) == len(family.levels) and len(levels) >= 3:
            families.append((ratio, levels))
            complete.append(family)
    if not families:
        return math.nan

    def limit(ratio: float, levels: pd.DataFrame) -> float:
        values = [float(v) for v in levels[output].iloc[-3:]]
        extrapolated = richardson(values, ratio, noise)[1]
        return extrapolated if math.isfinite(extrapolated) else values[-1]

    diagonal = [(ratio, levels) for (ratio, levels), family in zip(families, complete) if family.diagonal]
    if diagonal:
        ratio, levels = diagonal[0]
        order, extrapolated = richardson([float(v) for v in levels[output].iloc[-3:]], ratio, noise)
        # only in the asymptotic range: fig4a's tip converges at an observed order of 0.9 from 20 x 2
        if math.isfinite(extrapolated) and (math.isnan(order) or order >= DIAGONAL_MIN_ORDER):
            return extrapolated
    own = [(ratio, levels) for (ratio, levels), family in zip(families, complete) if family.own_base]
    families = [(ratio, levels) for (ratio, levels), family in zip(families, complete) if not (family.diagonal or family.own_base)]
    if not families:
        return limit(*own[0]) if len(own) == 1 else math.nan
    if len(families) == 1 and not own:
        return limit(*families[0])
    shared = set.intersection(*(set(levels["folder"]) for _, levels in families))
    if own:  # of those, the level that an own-base family's level is but for its edge grading
        meshes = {mesh for _, levels in own for mesh in _meshes(levels).values()}
        shared = {folder for folder, mesh in _meshes(families[0][1]).items() if folder in shared and mesh in meshes}
    if len(shared) != 1:
        return math.nan
    (base_folder,) = shared
    base = float(families[0][1].set_index("folder").loc[base_folder, output])
    return base + sum(limit(ratio, levels) - base for ratio, levels in (*families, *own))


def reference(table: pd.DataFrame, ladder: tuple[Family, ...]) -> tuple[pd.Series, dict[str, float], dict[str, float]] | None:
    """(finest run, output scales, converged estimates) from the converged runs of the highest
    element order; None without a converged run."""
    good = table[table["converged"].astype(bool)] if len(table) else table
    if good.empty:
        return None
    top = good[good["mesh.order"] == good["mesh.order"].max()]
    finest = _finest(top)
    scales = _scales(finest)
    limits = {o: converged_estimate(top, ladder, o, NOISE * scales[o]) for o in (*OUTPUTS, *SHAPE_OUTPUTS)}
    return finest, scales, limits


def accuracy_table(table: pd.DataFrame, ladder: tuple[Family, ...]) -> pd.DataFrame:
    """Errors against the finest run and by Richardson extrapolation, observed orders (see module doc)."""
    acc = table.copy()
    for c in ("err_finest", "err_richardson", "err_converged"):
        acc[c] = math.nan
    for output in (*OUTPUTS, *SHAPE_OUTPUTS):
        for c in ("err_finest_", "err_richardson_", "err_converged_", "order_"):
            acc[c + output] = math.nan
    acc["reference"] = False
    ref = reference(acc, ladder)
    if ref is None:
        return acc
    finest, scales, limits = ref
    acc.loc[acc["folder"] == finest["folder"], "reference"] = True
    converged = acc["converged"].astype(bool)
    for output in (*OUTPUTS, *SHAPE_OUTPUTS):
        acc.loc[converged, "err_finest_" + output] = (acc.loc[converged, output] - finest[output]).abs() / scales[output]
    for family in ladder:
        ratio = family.ratio()
        rows = acc[(acc["family"] == family.name) & converged].sort_values("level")
        if ratio is None or len(rows) < 3:
            continue
        last3 = rows.iloc[-3:]
        for output in (*OUTPUTS, *SHAPE_OUTPUTS):
            order, extrapolated = richardson([float(v) for v in last3[output]], ratio, NOISE * scales[output])
            index = acc["family"] == family.name
            acc.loc[index, "order_" + output] = order
            if math.isfinite(extrapolated):
                acc.loc[index & converged, "err_richardson_" + output] = (
                    (acc.loc[index & converged, output] - extrapolated).abs() / scales[output])
    acc["err_finest"] = acc[["err_finest_" + o for o in OUTPUTS]].max(axis=1, skipna=True)
    errors = acc[["err_richardson_" + o for o in OUTPUTS]]
    acc["err_richardson"] = errors.max(axis=1, skipna=True).where(errors.notna().any(axis=1))
    return converged_errors(acc, limits, scales)


def converged_errors(acc: pd.DataFrame, limits: dict[str, float], scales: dict[str, float]) -> pd.DataFrame:
    """err_converged_<output> and err_converged of the converged rows of `acc` against `limits`
    (NaN where an output has none), relative to `scales`."""
    converged = acc["converged"].astype(bool)
    for output, limit in limits.items():
        if math.isfinite(limit):
            acc.loc[converged, "err_converged_" + output] = (acc.loc[converged, output] - limit).abs() / scales[output]
    errors = acc[["err_converged_" + o for o in OUTPUTS]]
    acc["err_converged"] = errors.max(axis=1, skipna=True).where(errors.notna().any(axis=1))
    return acc


def _scales(finest: pd.Series) -> dict[str, float]:
    """The outputs' scales (module doc) in the reference run `finest`."""
    return {o: _scale(finest, o) or 1.0 for o in (*OUTPUTS, *SHAPE_OUTPUTS)}


def study_scales(acc: pd.DataFrame) -> dict[str, float]:
    """The outputs' scales from a study's accuracy table (its row marked as the reference)."""
    return _scales(acc[acc["reference"].astype(bool)].iloc[0])


def converged_table(table: pd.DataFrame, ladder: tuple[Family, ...], scene: str, ladder_name: str) -> pd.DataFrame:
    """The value each output is measured against: the converged estimate where the ladder gives
    one, else the finest run's value (converged.csv; make accuracy collects these beside the
    regression references)."""
    ref = reference(table, ladder)
    if ref is None:
        return pd.DataFrame(columns=["scene", "ladder", "output", "value", "method", "finest_folder"])
    finest, _, limits = ref
    rows = []
    for output, limit in limits.items():
        estimated = math.isfinite(limit)
        rows.append({"scene": scene, "ladder": ladder_name, "output": output,
                     "value": limit if estimated else float(finest[output]),
                     "method": "converged estimate" if estimated else "finest run", "finest_folder": finest["folder"]})
    return pd.DataFrame(rows)


ACCURACY_COLUMNS = ("family", "level", "mesh.quality", "mesh.order", "mesh.elements_length", "mesh.elements_width", "mesh.elements_top",
                    "mesh.elements_bottom", "mesh.clamp_grading", "mesh.edge_grading", "mesh.path_elements_length",
                    "mesh.path_elements_width",
                    "dofs", "newton_iterations", "load_steps", "turns", "wall_s", "cpu_s",
                    "peak_rss_bytes", "converged", "reference", "err_finest", "err_richardson", "err_converged")


def select_columns(acc: pd.DataFrame) -> pd.DataFrame:
    per_output = [f"{prefix}{o}" for o in (*OUTPUTS, *SHAPE_OUTPUTS)
                  for prefix in ("", "err_finest_", "err_richardson_", "err_converged_", "order_")]
    settings = [c for c in acc.columns if c.startswith("solver.")]
    return acc[[*ACCURACY_COLUMNS, *settings, *per_output, "error", "folder"]]


def pareto(wall: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Indices of the runs no other run beats in both wall time and error, by increasing wall time."""
    order = np.argsort(wall, kind="stable")
    front, best = [], math.inf
    for i in order:
        if error[i] < best:
            front.append(i)
            best = error[i]
    return np.array(front, dtype=int)


def plot_accuracy(acc: pd.DataFrame, path: Path, title: str) -> None:
    """Largest relative error against wall time, log-log, one marker per family, Pareto front; the
    error against the converged estimate where the ladder gives one, else against the finest run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    error = "err_converged" if acc["err_converged"].notna().any() else "err_finest"
    fig, ax = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
    data = acc[acc["converged"].astype(bool) & (acc[error] > 0)].drop_duplicates("folder")
    markers = "osD^v<>ph*"
    for i, (family, group) in enumerate(data.groupby("family", sort=False)):
        ax.loglog(group["wall_s"], group[error], markers[i % len(markers)], color=f"C{i}", label=family)
        for _, row in group.iterrows():
            ax.annotate(f"P{int(row['mesh.order'])} {int(row['mesh.elements_length'])}x{int(row['mesh.elements_width'])}"
                        f"x{int(row['mesh.elements_top'])}", (row["wall_s"], row[error]), fontsize=6,
                        xytext=(3, 3), textcoords="offset points")
    if len(data):
        front = pareto(data["wall_s"].to_numpy(float), data[error].to_numpy(float))
        ax.step(data["wall_s"].to_numpy()[front], data[error].to_numpy()[front], where="post", color="k",
                lw=1, alpha=0.6, label="Pareto front")
        ax.plot(data["wall_s"].to_numpy()[front], data[error].to_numpy()[front], "o", mfc="none", mec="k", ms=11)
    for _, row in acc[acc["reference"].astype(bool)].iterrows():
        ax.axvline(row["wall_s"], color="0.4", ls=":", lw=1, label=f"finest run (the reference), {int(row['dofs'])} dofs")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("largest relative error against the " + ("converged estimate" if error == "err_converged" else "finest run"))
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    save_figure(fig, path)


def write_accuracy(out: Path) -> pd.DataFrame:
    """accuracy.csv, accuracy.png, table.csv from the point folders and sweep.json (kind accuracy)."""
    manifest = read_manifest(out)
    ladder = LADDERS[manifest["ladder"]]
    table = build_table(out, manifest["keys"], manifest["points"])
    write_csv(table, out / "table.csv")
    acc = select_columns(accuracy_table(table, ladder))
    write_csv(acc, out / "accuracy.csv")
    write_csv(converged_table(table, ladder, manifest.get("scene", ""), manifest["ladder"]), out / "converged.csv")
    plot_accuracy(acc, out / "accuracy.png", f"{manifest.get('scene', '')}: ladder '{manifest['ladder']}'")
    return acc


def run_accuracy(raw: dict[str, Any], out: Path, ladder: str = "paper", overrides: Iterable[str] = (),
                 jobs: int | None = 1, force: bool = False, progress: bool = True,
                 source: Path | None = None) -> tuple[Outcome, pd.DataFrame]:
    """Checks every level, runs the pending ones, writes accuracy.csv and accuracy.png."""
    if ladder not in LADDERS:
        raise SceneError("--ladder", f"unknown ladder {ladder!r}", "one of " + ", ".join(LADDERS))
    points, entries = ladder_points(raw, LADDERS[ladder], overrides)
    prepare_output(out)
    keys = ["family", "level", *[f"mesh.{k}" for k in ("quality", *MESH_KEYS)], *ladder_settings(LADDERS[ladder])]
    with FolderLock(out):
        write_manifest(out, "accuracy", source or Path(""), keys, entries,
                       {"ladder": ladder, "scene": str(raw.get("name", "")), "overrides": list(overrides)})
        line = ProgressLine(len({p.hash for p in points}), enabled=progress, label="accuracy")
        outcome = run_points(points, out, jobs, force, render=False, progress=line)
        return outcome, write_accuracy(out)
