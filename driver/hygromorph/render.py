"""Pictures of deformed strips from shape.vtu: shaded 3D surfaces, multi-panel figures, animations.

Everything is drawn headless (matplotlib's Agg backend) from the run's ParaView file alone:
the surface is the boundary of the tetrahedral mesh (the faces that belong to exactly one
tetrahedron) moved by its displacement, in mm. The top layer is coloured by the paper's field,
lambda_par for target scenes (Fig. 3) and c/c0 for scenes driven by mu_ext (Figs. 4-7); the
bottom layer is grey. Faces are shaded by a light attached to the camera.

Views: a helical mid-line (roll, helix, coil) has an axis, the direction of its Darboux vector
k1 d1 + k2 d2 + tau d3 at mid-length. The "character" view looks across that axis and
partly along it, so a roll shows its spiral and a helix its turns; the second view looks along
the axis (for a straight strip or a barrel, along the strip). The axis comes from the summary
when the caller has it, else from the mid-line and edge lines read off the mesh.

Entry points: `render_shape` (a run's shape.png, two views), `render_panels` (several shapes in
one figure with a shared colour bar: the paper's Figs. 3-5, and later series at several times)
and `render_animation` (morph.gif through a series of shapes).
"""
from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import meshio  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import Colormap, ListedColormap, Normalize  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from .outdir import writing  # noqa: E402
from .shapes import midline_frame, shape_measures  # noqa: E402

TOP_LAYER = 1
GREY = np.array([0.70, 0.70, 0.70, 1.0])
CONTACT_COLOUR = "black"  # the self-contact's vertices on shape.png
FIELD_LABELS = {
    "lambda_par": r"target stretch along the fibers $\bar\lambda_\parallel$ (top layer)",
    "c_over_c0": r"moisture content $c\,/\,c_0$ (top layer)",
    "lambda_perp": r"target stretch across the fibers $\bar\lambda_\perp$ (top layer)",
    "det_F": r"volume ratio $\det F$ (top layer)",
}
CHARACTER_TILT_DEG = 35.0          # how far the character view leans towards the helix axis
DEFAULT_VIEW = (24.0, -40.0)      # (elevation, azimuth) in degrees for strips with no axis
MIN_TURNS_FOR_AXIS = 0.08         # below this the mid-line is treated as straight
DPI = 110


@dataclass(frozen=True)
class Surface:
    """The deformed boundary of a strip: points in mm, outward-ordered triangles, per-face fields."""

    points: np.ndarray               # (n, 3) deformed positions, mm
    reference: np.ndarray            # (n, 3) reference positions, mm
    triangles: np.ndarray            # (m, 3) vertex indices, ordered so the normal points outwards
    fields: dict[str, np.ndarray]    # per-face values of the scalar cell fields (first component)

    @property
    def top(self) -> np.ndarray:
        return self.fields.get("layer", np.full(len(self.triangles), TOP_LAYER)) == TOP_LAYER

    def normals(self) -> np.ndarray:
        p = self.points[self.triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-30)


def contact_points(vtu: Path) -> np.ndarray:
    """Deformed positions (mm) of the vertices of `vtu` that carry a self-contact pressure (none
    when the run had no contact)."""
    mesh = meshio.read(vtu)
    pressure = mesh.point_data.get("contact_pressure")
    if pressure is None or "displacement" not in mesh.point_data:
        return np.zeros((0, 3))
    on = np.asarray(pressure, dtype=float).reshape(len(mesh.points), -1)[:, 0] > 0
    return (np.asarray(mesh.points, dtype=float)[on] + np.asarray(mesh.point_data["displacement"], dtype=float)[on]) * 1e3


def read_surface(vtu: Path) -> Surface:
    """The boundary faces of the tetrahedra of `vtu`, moved by its `displacement` point field."""
    mesh = meshio.read(vtu)
    blocks = [i for i, cells in enumerate(mesh.cells) if cells.type == "tetra"]
    if not blocks:
        raise ValueError(f"{vtu} has no tetrahedra")
    if "displacement" not in mesh.point_data:
        raise ValueError(f"{vtu} has no 'displacement' point field")
    block = blocks[0]
    tets = mesh.cells[block].data
    ref = np.asarray(mesh.points, dtype=float) * 1e3
    pts = ref + np.asarray(mesh.point_data["displacement"], dtype=float) * 1e3
    # the four faces of each tetrahedron, with the vertex opposite each face
    local = np.array([[0, 1, 2, 3], [0, 1, 3, 2], [0, 2, 3, 1], [1, 2, 3, 0]])
    faces = np.concatenate([tets[:, f[:3]] for f in local])
    opposite = np.concatenate([tets[:, f[3]] for f in local])
    owner = np.tile(np.arange(len(tets)), 4)
    _, index, counts = np.unique(np.sort(faces, axis=1), axis=0, return_index=True, return_counts=True)
    once = np.sort(index[counts == 1])
    tris, opp = faces[once].copy(), opposite[once]
    a, b, c = (ref[tris[:, i]] for i in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), ref[opp] - a) > 0
    tris[inward] = tris[inward][:, [0, 2, 1]]
    fields: dict[str, np.ndarray] = {}
    for name, data in mesh.cell_data.items():
        values = np.asarray(data[block])
        if values.size % len(tets) == 0:
            fields[name] = values.reshape(len(tets), -1)[owner[once], 0].astype(float)
    return Surface(pts, ref, tris, fields)


def colormap() -> Colormap:
    """Plasma without its pale yellow end: deep blue (low) to orange (high), readable when shaded."""
    return ListedColormap(plt.get_cmap("plasma")(np.linspace(0.05, 0.82, 256)), name="hygromorph")


def field_of(scene: dict[str, Any]) -> str:
    """The field the paper colours the top layer by: lambda_par for target scenes, else c/c0."""
    return "lambda_par" if scene.get("load", {}).get("kind", "target") == "target" else "c_over_c0"


# ---------------------------------------------------------------------------------------------
# The shape's axis and the views


def _lines_from_surface(surface: Surface) -> pd.DataFrame | None:
    """Mid-line (y = 0) and edge lines (y = +-W/2) on the interface z = 0, as shapes.midline_frame wants."""
    ref = surface.reference
    tol = 1e-6 * max(1.0, float(np.ptp(ref[:, 0])))
    on_interface = np.abs(ref[:, 2]) < tol
    y = ref[:, 1]
    columns: dict[str, np.ndarray] = {}
    stations = None
    for suffix, target in (("mid", 0.0), ("minus", float(y.min())), ("plus", float(y.max()))):
        pick = on_interface & (np.abs(y - target) < tol)
        order = np.argsort(ref[pick, 0])
        X = ref[pick, 0][order]
        if stations is None:
            stations = X
        elif len(X) != len(stations) or np.abs(X - stations).max() > tol:
            return None
        for i, axis in enumerate("xyz"):
            columns[f"{axis}_{suffix}"] = surface.points[pick][order, i] * 1e-3
    if stations is None or len(stations) < 5:
        return None
    return pd.DataFrame({"X": stations * 1e-3, **columns})


def _axis_from_measures(k1: float, k2: float, tau: float, turns: float | None, frame: np.ndarray) -> np.ndarray | None:
    if turns is None or turns < MIN_TURNS_FOR_AXIS:
        return None
    omega = k1 * frame[0] + k2 * frame[1] + tau * frame[2]
    norm = float(np.linalg.norm(omega))
    return omega / norm if norm > 0 else None


def shape_axis(surface: Surface, summary: dict[str, Any] | None = None,
               midline_frame_mid: np.ndarray | None = None) -> np.ndarray | None:
    """Unit axis of the helix the mid-line follows (None for a straight strip)."""
    if summary and midline_frame_mid is not None and summary.get("curvature") is not None:
        k1, k2 = summary["curvature"]
        return _axis_from_measures(k1, k2, summary["twist"], summary.get("turns"), np.asarray(midline_frame_mid))
    lines = _lines_from_surface(surface)
    if lines is None:
        return None
    frame = midline_frame(lines)
    measures = shape_measures(frame)
    row = frame.iloc[len(frame) // 2]
    mid = np.array([[row[f"{d}_{a}"] for a in "xyz"] for d in ("d1", "d2", "d3")])
    return _axis_from_measures(measures["k1"], measures["k2"], measures["tau"], measures["turns"], mid)


def _elev_azim(direction: np.ndarray) -> tuple[float, float]:
    """Matplotlib's (elevation, azimuth) of a camera placed along `direction` from the scene."""
    d = direction / np.linalg.norm(direction)
    return math.degrees(math.asin(max(-1.0, min(1.0, float(d[2]))))), math.degrees(math.atan2(d[1], d[0]))


def _camera(elev: float, azim: float) -> np.ndarray:
    e, a = math.radians(elev), math.radians(azim)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def character_view(axis: np.ndarray | None) -> tuple[float, float]:
    """A view across the helix axis, leaning towards it, as close as possible to the default view."""
    if axis is None:
        return DEFAULT_VIEW
    default = _camera(*DEFAULT_VIEW)
    along = float(default @ axis)
    across = default - along * axis
    if np.linalg.norm(across) < 1e-6:
        across = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    tilt = math.radians(CHARACTER_TILT_DEG)
    return _elev_azim(math.cos(tilt) * across + math.sin(tilt) * math.copysign(1.0, along or 1.0) * axis)


def axial_direction(axis: np.ndarray | None, surface: Surface) -> np.ndarray:
    """Where the end view looks from: the helix axis, or for a straight strip or a barrel the
    mid-line's chord from the clamp to the tip; on the side of the default camera (no mirror images)."""
    if axis is None:
        lines = _lines_from_surface(surface)
        if lines is not None:
            mid = lines[["x_mid", "y_mid", "z_mid"]].to_numpy()
        else:
            mid = surface.points[np.argsort(surface.reference[:, 0])]
        chord = mid[-1] - mid[0]
        axis = chord / np.linalg.norm(chord) if np.linalg.norm(chord) > 0 else np.array([1.0, 0.0, 0.0])
    return axis if float(_camera(*DEFAULT_VIEW) @ axis) >= 0 else -axis


# ---------------------------------------------------------------------------------------------
# Drawing


def field_norm(surfaces: Sequence[Surface], name: str) -> Normalize:
    """One colour scale over the top layers of `surfaces`; a uniform field spans it up to 1 (no change)."""
    values = np.concatenate([s.fields.get(name, np.ones(len(s.triangles)))[s.top] for s in surfaces] or [np.ones(1)])
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-6 * max(1.0, abs(hi)):
        lo, hi = min(lo, 1.0), max(hi, 1.0)
        if hi - lo < 1e-9:
            lo, hi = lo - 0.01, hi + 0.01
    return Normalize(lo, hi)


def face_colours(surface: Surface, name: str, norm: Normalize, cmap: Colormap, camera: np.ndarray,
                 up: np.ndarray | None = None) -> np.ndarray:
    """RGBA per face: the field on the top layer, grey below, shaded by a light above-left of the camera.

    `camera` points from the scene to the viewer, `up` is the screen's up direction.
    """
    values = surface.fields.get(name, np.ones(len(surface.triangles)))
    base = np.where(surface.top[:, None], cmap(norm(values)), GREY)
    camera = camera / np.linalg.norm(camera)
    up = np.array([0.0, 0.0, 1.0]) if up is None else up
    up = up - (up @ camera) * camera
    if np.linalg.norm(up) < 1e-6:
        up = np.array([0.0, 1.0, 0.0]) - camera[1] * camera
    up /= np.linalg.norm(up)
    right = np.cross(up, camera)
    light = camera + 0.6 * up - 0.4 * right
    light /= np.linalg.norm(light)
    normals = surface.normals()
    diffuse = np.abs(normals @ light)
    half = light + camera
    half /= np.linalg.norm(half)
    specular = np.abs(normals @ half) ** 30
    colours = base.copy()
    colours[:, :3] = np.clip(base[:, :3] * (0.30 + 0.70 * diffuse[:, None]) + 0.15 * specular[:, None], 0.0, 1.0)
    return colours


def _limits(surfaces: Sequence[Surface]) -> tuple[np.ndarray, np.ndarray]:
    lo = np.min([s.points.min(axis=0) for s in surfaces], axis=0)
    hi = np.max([s.points.max(axis=0) for s in surfaces], axis=0)
    span = hi - lo
    pad = np.maximum(0.04 * span.max(), 0.5 * (0.12 * span.max() - span).clip(0))  # no axis flatter than 12 %
    return lo - pad, hi + pad


def draw_surface(ax: Any, surface: Surface, name: str, norm: Normalize, cmap: Colormap, view: tuple[float, float],
                 limits: tuple[np.ndarray, np.ndarray] | None = None, marks: np.ndarray | None = None) -> None:
    """Draws `surface` into a 3D axes (orthographic, equal scales in mm), seen from `view` = (elev, azim);
    `marks` (points in mm) on top."""
    elev, azim = view
    colours = face_colours(surface, name, norm, cmap, _camera(elev, azim))
    poly = Poly3DCollection(surface.points[surface.triangles], facecolors=colours, edgecolors=colours,
                            linewidths=0.25, antialiased=True)
    ax.add_collection3d(poly)
    if marks is not None and len(marks):
        ax.scatter(marks[:, 0], marks[:, 1], marks[:, 2], s=4, c=CONTACT_COLOUR, depthshade=False, zorder=3)
    lo, hi = limits if limits is not None else _limits([surface])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (mm)", fontsize=7, labelpad=-3)
    ax.set_ylabel("y (mm)", fontsize=7, labelpad=-3)
    ax.set_zlabel("z (mm)", fontsize=7, labelpad=-3)
    ax.tick_params(labelsize=6, pad=-2)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.pane.set_alpha(0.35)


def _screen_axis(direction: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, str, bool]:
    """Coordinates of `points` along a screen direction, their label, and whether the axis runs backwards."""
    k = int(np.argmax(np.abs(direction)))
    if abs(direction[k]) > 0.98:  # along a lab axis: show its own coordinate
        return points[:, k], f"{'xyz'[k]} (mm)", bool(direction[k] < 0)
    return points @ direction, "mm", False


def draw_projection(ax: Any, surface: Surface, name: str, norm: Normalize, cmap: Colormap, axis: np.ndarray,
                    marks: np.ndarray | None = None) -> None:
    """Draws `surface` seen along `axis` into a 2D axes: an end view with equal scales in mm; `marks`
    (points in mm, e.g. the self-contact's) on top.

    Faces are painted from the farthest to the nearest (the surface is opaque); the screen's up
    is lab z projected on the view plane (lab y when looking along z).
    """
    from matplotlib.collections import PolyCollection

    camera = axis / np.linalg.norm(axis)
    up = np.array([0.0, 0.0, 1.0]) - camera[2] * camera
    if np.linalg.norm(up) < 0.2:
        up = np.array([0.0, 1.0, 0.0]) - camera[1] * camera
    up /= np.linalg.norm(up)
    right = np.cross(up, camera)
    u, xlabel, flip_x = _screen_axis(right, surface.points)
    v, ylabel, flip_y = _screen_axis(up, surface.points)
    colours = face_colours(surface, name, norm, cmap, camera, up)
    depth = (surface.points @ camera)[surface.triangles].mean(axis=1)
    order = np.argsort(depth)
    tris = surface.triangles[order]
    xy = np.stack([u[tris], v[tris]], axis=-1)
    ax.add_collection(PolyCollection(xy, facecolors=colours[order], edgecolors=colours[order], linewidths=0.25))
    if marks is not None and len(marks):
        ax.scatter(_screen_axis(right, marks)[0], _screen_axis(up, marks)[0], s=4, c=CONTACT_COLOUR, zorder=3)
    pad = 0.06 * max(float(np.ptp(u)), float(np.ptp(v)), 1e-9)
    ax.set_xlim(u.min() - pad, u.max() + pad)
    ax.set_ylim(v.min() - pad, v.max() + pad)
    if flip_x:
        ax.invert_xaxis()
    if flip_y:
        ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel, fontsize=7)
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(labelsize=6)
    ax.grid(True, color="0.9", linewidth=0.5)
    ax.set_axisbelow(True)


def is_helical(summary: dict[str, Any]) -> bool:
    """A mid-line with a quarter turn or more and a twist of at least 5 % of its curvature."""
    curvature = summary.get("curvature")
    if curvature is None or summary.get("helix_pitch") is None or (summary.get("turns") or 0.0) < 0.25:
        return False
    return abs(summary.get("twist") or 0.0) >= 0.05 * math.hypot(*curvature)


def caption_lines(summary: dict[str, Any]) -> list[str]:
    """Key outputs, one kind per line: tip displacement (mm), curvatures and twist (1/m), helix (mm)."""
    lines = []
    tip = summary.get("tip_displacement")
    if tip:
        lines.append("tip u = (" + ", ".join(f"{1e3 * v:.1f}" for v in tip) + ") mm")
    if summary.get("curvature") is not None:
        k1, k2 = summary["curvature"]
        text = f"k1 = {_number(k1)}, k2 = {_number(k2)}, twist = {_number(summary['twist'])}"
        if abs(summary.get("width_curvature") or 0.0) >= 1.0:
            text += f", width curv. = {_number(summary['width_curvature'])}"
        lines.append(text + " 1/m")
    helix = []
    if is_helical(summary):
        helix.append(f"pitch = {1e3 * summary['helix_pitch']:.1f} mm, radius = {1e3 * summary['helix_radius']:.1f} mm")
    if (summary.get("turns") or 0.0) >= 0.05:
        contact_on = bool((summary.get("contact") or {}).get("on"))
        helix.append(f"{summary['turns']:.2f} turns" + (", with self-contact" if contact_on else
                                                         ", overlapping (no contact)" if summary.get("self_overlap") else ""))
    if helix:
        lines.append(", ".join(helix))
    if not summary.get("converged", False):
        lines.append(f"NOT CONVERGED (load fraction {summary.get('load_fraction')})")
    return lines


def caption(scene: dict[str, Any], summary: dict[str, Any]) -> str:
    """One line: the scene's name and its key outputs."""
    return "   ".join([scene.get("name", "scene"), *caption_lines(summary)])


def _number(value: float) -> str:
    """A curvature or twist in 1/m for a caption: integers above 10, one decimal below, no '-0'."""
    text = f"{value:.0f}" if abs(value) >= 10 else f"{value:.1f}"
    return "0" if float(text) == 0 else text


def _temporary_beside(path: Path) -> Path:
    """An empty temporary file in the folder of `path`, readable by all as a picture should be."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    os.chmod(tmp, 0o644)
    return Path(tmp)


def save_atomic(fig: Any, path: Path, **kwargs: Any) -> Path:
    """Saves a figure through a temporary file renamed into place, and closes it."""
    try:
        with writing(path):
            tmp = _temporary_beside(path)
            try:
                fig.savefig(tmp, **kwargs)
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
    finally:
        plt.close(fig)
    return path


def render_shape(vtu: Path, png: Path, scene: dict[str, Any], summary: dict[str, Any],
                 midline_frame_mid: np.ndarray | None = None, size: tuple[float, float] = (11.0, 5.0)) -> Path:
    """Writes `png`: the shape's character view and its end view along the axis, a colour bar, a caption.

    `midline_frame_mid` is the material frame (d1, d2, d3, rows) at mid-length; with the
    summary's curvatures it gives the helix axis, which is otherwise measured on the mesh.
    """
    surface = read_surface(vtu)
    name = field_of(scene)
    norm, cmap = field_norm([surface], name), colormap()
    axis = shape_axis(surface, summary, midline_frame_mid)
    marks = contact_points(vtu)
    fig = plt.figure(figsize=size, dpi=DPI)
    ax1 = fig.add_axes((0.0, 0.08, 0.52, 0.80), projection="3d")
    draw_surface(ax1, surface, name, norm, cmap, character_view(axis), marks=marks)
    ax1.set_title("shape" + (", self-contact in black" if len(marks) else ""), fontsize=9, pad=0)
    ax2 = fig.add_axes((0.57, 0.16, 0.28, 0.66))
    draw_projection(ax2, surface, name, norm, cmap, axial_direction(axis, surface), marks=marks)
    ax2.set_title("seen along the helix axis" if axis is not None else "seen along the strip, tip in front",
                  fontsize=9)
    cax = fig.add_axes((0.91, 0.22, 0.012, 0.58))
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax).set_label(FIELD_LABELS.get(name, name), fontsize=8)
    cax.tick_params(labelsize=7)
    fig.text(0.01, 0.975, scene.get("description") or scene.get("name", ""), fontsize=10, va="top")
    fig.text(0.01, 0.015, caption(scene, summary), fontsize=8)
    return save_atomic(fig, png)


@dataclass(frozen=True)
class Panel:
    """One shape in a multi-panel figure: the run's vtu, a title, the field colouring its top layer."""

    vtu: Path
    title: str
    field: str = "c_over_c0"
    caption: str = ""                       # a line under the shape (key outputs)
    view: tuple[float, float] | None = None  # (elev, azim); default: the shape's character view
    end_view: bool = False                   # add a small view along the helix axis (or the strip)


def render_panels(panels: Sequence[Panel], png: Path, title: str = "", columns: int | None = None,
                  shared_limits: bool = False, panel_size: tuple[float, float] = (4.4, 4.0)) -> Path:
    """Writes `png`: the panels' shapes side by side, one colour bar per field shared by its panels.

    `shared_limits` puts every panel in the same box (shapes of one series at several times);
    otherwise each shape fills its own panel (different shapes, as in Figs. 3-5).
    """
    if not panels:
        raise ValueError("no panels to render")
    surfaces = [read_surface(p.vtu) for p in panels]
    fields = list(dict.fromkeys(p.field for p in panels))
    norms = {f: field_norm([s for s, p in zip(surfaces, panels) if p.field == f], f) for f in fields}
    cmap = colormap()
    columns = columns or min(len(panels), 3)
    rows = math.ceil(len(panels) / columns)
    bar = 1.0
    width, height = panel_size[0] * columns + bar * len(fields), panel_size[1] * rows + (0.45 if title else 0.1)
    fig = plt.figure(figsize=(width, height), dpi=DPI)
    top = 1.0 - (0.45 / height if title else 0.02)
    cell_w, cell_h = panel_size[0] / width, (top - 0.01) / rows
    limits = _limits(surfaces) if shared_limits else None
    for i, (panel, surface) in enumerate(zip(panels, surfaces)):
        r, c = divmod(i, columns)
        x0, y0 = c * cell_w, top - (r + 1) * cell_h
        axis = shape_axis(surface)
        main_w = 0.70 if panel.end_view else 1.0
        ax = fig.add_axes((x0, y0 + 0.2 * cell_h, main_w * cell_w, 0.72 * cell_h), projection="3d")
        draw_surface(ax, surface, panel.field, norms[panel.field], cmap, panel.view or character_view(axis), limits)
        if panel.end_view:
            inset = fig.add_axes((x0 + 0.78 * cell_w, y0 + 0.36 * cell_h, 0.20 * cell_w, 0.36 * cell_h))
            draw_projection(inset, surface, panel.field, norms[panel.field], cmap, axial_direction(axis, surface))
            inset.set_title("along the axis" if axis is not None else "along the strip", fontsize=7)
            inset.tick_params(labelsize=5)
            inset.xaxis.label.set_fontsize(6)
            inset.yaxis.label.set_fontsize(6)
        fig.text(x0 + 0.5 * cell_w, y0 + 0.97 * cell_h, panel.title, ha="center", va="top", fontsize=10)
        if panel.caption:
            fig.text(x0 + 0.5 * cell_w, y0 + 0.03 * cell_h, panel.caption, ha="center", va="bottom", fontsize=7,
                     wrap=True)
    for j, f in enumerate(fields):
        x = (panel_size[0] * columns + bar * j + 0.15) / width
        cax = fig.add_axes((x, 0.2, 0.12 / width, 0.6))
        fig.colorbar(plt.cm.ScalarMappable(norm=norms[f], cmap=cmap), cax=cax).set_label(
            FIELD_LABELS.get(f, f), fontsize=8)
        cax.tick_params(labelsize=7)
    if title:
        fig.text(0.01, 1.0 - 0.08 / height, title, fontsize=11, va="top")
    return save_atomic(fig, png)


def render_animation(frames: Sequence[tuple[Path, float, float]], out_gif: Path, field_name: str = "c_over_c0",
                     fps: float = 4.0, title: str = "", view: tuple[float, float] | None = None,
                     size: tuple[float, float] = (6.4, 5.0)) -> Path:
    """Writes `out_gif`: one frame per (vtu, t in s, mu_ext in J/mol), in one box and one colour scale.

    The view is the character view of the last shape unless given; each frame shows its time
    and mu_ext.
    """
    from matplotlib.animation import PillowWriter

    if not frames:
        raise ValueError("no frames to animate")
    surfaces = [read_surface(Path(vtu)) for vtu, _, _ in frames]
    norm, cmap = field_norm(surfaces, field_name), colormap()
    limits = _limits(surfaces)
    view = view or character_view(shape_axis(surfaces[-1]))
    fig = plt.figure(figsize=size, dpi=90)
    cax = fig.add_axes((0.88, 0.2, 0.02, 0.6))
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax).set_label(
        FIELD_LABELS.get(field_name, field_name), fontsize=8)
    cax.tick_params(labelsize=7)
    if title:
        fig.text(0.02, 0.97, title, fontsize=9, va="top")
    label = fig.text(0.02, 0.03, "", fontsize=10)
    ax = fig.add_axes((0.0, 0.08, 0.86, 0.84), projection="3d")
    tmp = _temporary_beside(out_gif)
    try:
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi=90):
            for surface, (_, t, mu_ext) in zip(surfaces, frames):
                ax.clear()
                draw_surface(ax, surface, field_name, norm, cmap, view, limits)
                label.set_text(f"t = {t:.4g} s    mu_ext = {mu_ext:.4g} J/mol")
                writer.grab_frame()
        os.replace(tmp, out_gif)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return out_gif
