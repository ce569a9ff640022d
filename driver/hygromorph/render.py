"""Pictures of deformed strips: a shaded 3D surface from shape.vtu, two views, headless.

The surface is the boundary of the tetrahedral mesh moved by its displacement, in mm. The top
layer is coloured by the paper's field (lambda_par for target scenes as in Fig. 3, c/c0 for
steady ones as in Figs. 4-5), the bottom layer is grey. The first view shows the shape's
character from above and aside; the second looks along the axis of the mid-line's helix (for a
roll, its axis; for a barrel or a straight strip, along the strip).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import meshio  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

TOP_LAYER = 1
LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def boundary_surface(vtu: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Deformed points (mm), reference points (mm), boundary triangles and their cell fields."""
    mesh = meshio.read(vtu)
    tets = None
    block = 0
    for i, cells in enumerate(mesh.cells):
        if cells.type == "tetra":
            tets, block = cells.data, i
    if tets is None:
        raise ValueError(f"{vtu} has no tetrahedra")
    ref = mesh.points * 1e3
    pts = ref + mesh.point_data["displacement"] * 1e3
    faces = np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]])
    owner = np.tile(np.arange(len(tets)), 4)
    key = np.sort(faces, axis=1)
    _, index, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    once = index[counts == 1]
    fields = {name: np.asarray(data[block]).reshape(len(tets), -1)[:, 0] for name, data in mesh.cell_data.items()
              if np.asarray(data[block]).size % len(tets) == 0}
    return pts, ref, faces[once], {name: values[owner[once]] for name, values in fields.items()}


def _view_axis(summary: dict[str, Any], midline: np.ndarray | None) -> np.ndarray:
    """Axis of the helix the mid-line follows, from its frame and mean Darboux components."""
    if midline is None or summary.get("curvature") is None:
        return np.array([1.0, 0.0, 0.0])
    k1, k2 = summary["curvature"]
    tau = summary["twist"]
    d1, d2, d3 = midline
    omega = k1 * d1 + k2 * d2 + tau * d3
    turns = summary.get("turns") or 0.0
    if np.linalg.norm(omega) == 0 or turns < 0.08:
        return np.array([1.0, 0.0, 0.0])
    return omega / np.linalg.norm(omega)


def _elev_azim(axis: np.ndarray) -> tuple[float, float]:
    return math.degrees(math.asin(max(-1.0, min(1.0, axis[2])))), math.degrees(math.atan2(axis[1], axis[0]))


def _draw(ax, pts, tris, colors, elev, azim):
    poly = Poly3DCollection(pts[tris], facecolors=colors, edgecolors="none", linewidths=0)
    ax.add_collection3d(poly)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, span = 0.5 * (lo + hi), max(hi - lo) * 0.55 + 1e-9
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_zlim(centre[2] - span, centre[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.tick_params(labelsize=7)


def caption(scene: dict[str, Any], summary: dict[str, Any]) -> str:
    parts = [scene.get("name", "scene")]
    tip = summary.get("tip_displacement")
    if tip:
        parts.append("tip u = (" + ", ".join(f"{1e3 * v:.2f}" for v in tip) + ") mm")
    if summary.get("curvature") is not None:
        k1, k2 = summary["curvature"]
        parts.append(f"k1 = {k1:.1f} 1/m, k2 = {k2:.1f} 1/m, twist = {summary['twist']:.1f} 1/m")
    if summary.get("helix_pitch") is not None:
        parts.append(f"pitch = {1e3 * summary['helix_pitch']:.2f} mm")
    if not summary.get("converged", False):
        parts.append(f"NOT CONVERGED (load fraction {summary.get('load_fraction')})")
    return "   ".join(parts)


def render_shape(vtu: Path, png: Path, scene: dict[str, Any], summary: dict[str, Any],
                 midline_frame_mid: np.ndarray | None = None, size: tuple[float, float] = (11.0, 5.2)) -> Path:
    """Writes `png`: two shaded views of the deformed strip with a colour bar and a caption."""
    pts, _, tris, fields = boundary_surface(vtu)
    steady = scene.get("load", {}).get("kind") in ("steady", "transient")
    name, label = ("c_over_c0", "c / c0 (top layer)") if steady else ("lambda_par", "target lambda_par (top layer)")
    values = fields.get(name, np.ones(len(tris)))
    layer = fields.get("layer", np.full(len(tris), TOP_LAYER))
    top = layer == TOP_LAYER
    vmin, vmax = (float(values[top].min()), float(values[top].max())) if top.any() else (0.0, 1.0)
    if vmax - vmin < 1e-9:
        vmin, vmax = vmin - 0.01, vmax + 0.01
    cmap = plt.get_cmap("viridis")
    base = np.where(top[:, None], cmap((values - vmin) / (vmax - vmin)), np.array([0.72, 0.72, 0.72, 1.0]))
    normal = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-30
    shade = 0.35 + 0.65 * np.abs(normal @ LIGHT)
    colors = base.copy()
    colors[:, :3] *= shade[:, None]

    fig = plt.figure(figsize=size, dpi=110)
    ax1 = fig.add_subplot(1, 2, 1, projection="3d")
    _draw(ax1, pts, tris, colors, 28, -58)
    ax1.set_title("shape", fontsize=9)
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    elev, azim = _elev_azim(_view_axis(summary, midline_frame_mid))
    _draw(ax2, pts, tris, colors, elev, azim)
    ax2.set_title("along the mid-line's axis", fontsize=9)
    mappable = plt.cm.ScalarMappable(norm=plt.Normalize(vmin, vmax), cmap=cmap)
    fig.colorbar(mappable, ax=[ax1, ax2], shrink=0.6, label=label, pad=0.08, fraction=0.03)
    fig.text(0.01, 0.01, caption(scene, summary), fontsize=8)
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(f".{png.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(png)
    return png
