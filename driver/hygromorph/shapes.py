"""How shapes are measured (docs/model.md, "How shapes are measured"), from the sampled lines of a run.

The mid-line r(X) is the deformed position of (X, 0, 0); the edge lines those of (X, +-W/2, 0).
Material frame: d3 = r'/|r'|, d1 = the edge-to-edge vector made orthogonal to d3 and normalised,
d2 = d3 x d1. Darboux components, derivatives in the reference arc length X:
    k1 = d2'.d3 (bending about the width axis), k2 = d3'.d1 (bending in the strip's plane),
    tau = d1'.d2 (twist).
Reported: their means over the middle 60 % of the length. With constant (k1, k2, tau) the
mid-line is a helix of Frenet curvature kappa = (k1^2 + k2^2)^(1/2) and torsion tau, radius
kappa / (kappa^2 + tau^2) and pitch 2 pi |tau| / (kappa^2 + tau^2).
The width curvature measures the curl of the cross-section (the barrel of Fig. 3(c)): the
curvature of the circle through the two edge points and the mid point, positive when the edges
lie below the mid-line (on the -d2 side), the sign k1 has for a bend with the top layer outside.
On a cylinder of curvature kappa about the direction at angle phi to x, k1 = kappa cos^2 phi,
width_curvature = kappa sin^2 phi and tau = -kappa sin phi cos phi.
Turn radii (strips of more than one turn): the mid-line seen along the helix axis, about the
centre of the circle that fits it best; each turn's mean distance from that centre, the turns
counted by the angle swept about it from the clamp. With self-contact the outer turns lie on
the inner ones, about one strip thickness farther out per turn.
Closest turn distance (strips of more than one turn): the smallest distance between the interface
z = 0 at two places of the strip at least half a turn apart along it, from the sampled lines
(the surface quadratic across the width through the edge lines and the mid-line, as triangles).
It does not use the contact's own gap, so it checks min_gap: with the contact, turns that touch
lie about the clearance apart (the two layers' thicknesses plus contact.offset); without it,
turns that pass through each other give about 0.
Self-overlap: the strip spans W |d1 . e| along the helix axis e; with more than one turn and a
pitch below that span, successive turns pass through each other (without the contact, as in the
paper's Figs. 3(a), 4(a) and 5(b)).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

MIDDLE = (0.2, 0.8)  # the part of the length the means are taken over


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def midline_frame(lines: pd.DataFrame) -> pd.DataFrame:
    """Adds the frame (d1, d2, d3), Darboux components and width curvature to a lines table."""
    X = lines["X"].to_numpy()
    r = lines[["x_mid", "y_mid", "z_mid"]].to_numpy()
    minus = lines[["x_minus", "y_minus", "z_minus"]].to_numpy()
    plus = lines[["x_plus", "y_plus", "z_plus"]].to_numpy()
    d3 = _unit(np.gradient(r, X, axis=0, edge_order=2))
    e = plus - minus
    d1 = _unit(e - np.sum(e * d3, axis=1, keepdims=True) * d3)
    d2 = np.cross(d3, d1)
    dd1, dd2, dd3 = (np.gradient(d, X, axis=0, edge_order=2) for d in (d1, d2, d3))
    out = lines.copy()
    out["stretch"] = np.linalg.norm(np.gradient(r, X, axis=0, edge_order=2), axis=1)
    out["k1"] = np.sum(dd2 * d3, axis=1)
    out["k2"] = np.sum(dd3 * d1, axis=1)
    out["tau"] = np.sum(dd1 * d2, axis=1)
    sagitta = np.sum((0.5 * (plus + minus) - r) * d2, axis=1)
    half_chord = 0.5 * np.linalg.norm(e, axis=1)
    out["width_curvature"] = -2.0 * sagitta / (half_chord ** 2 + sagitta ** 2)
    for name, d in (("d1", d1), ("d2", d2), ("d3", d3)):
        for i, axis in enumerate("xyz"):
            out[f"{name}_{axis}"] = d[:, i]
    return out


def shape_measures(frame: pd.DataFrame) -> dict[str, float | None]:
    """Means over the middle of the strip, and the helix they describe."""
    X = frame["X"].to_numpy()
    length = X[-1] - X[0]
    middle = (X >= X[0] + MIDDLE[0] * length) & (X <= X[0] + MIDDLE[1] * length)
    mean = {k: float(frame.loc[middle, k].mean()) for k in ("k1", "k2", "tau", "width_curvature")}
    kappa = math.hypot(mean["k1"], mean["k2"])
    tau = mean["tau"]
    omega2 = kappa ** 2 + tau ** 2
    out: dict[str, float | bool | None] = {
        "k1": mean["k1"], "k2": mean["k2"], "tau": tau, "width_curvature": mean["width_curvature"],
        "frenet_curvature": kappa, "helix_radius": None, "helix_pitch": None, "turns": None,
        "axial_width": None, "self_overlap": False, "turn_radii": None,
    }
    if omega2 * length ** 2 > 1e-6:  # bent or twisted: a (possibly degenerate) helix
        out["helix_radius"] = kappa / omega2
        out["helix_pitch"] = 2.0 * math.pi * abs(tau) / omega2
        out["turns"] = math.sqrt(omega2) * length / (2.0 * math.pi)
        part = frame.loc[middle]
        d = {n: part[[f"{n}_x", f"{n}_y", f"{n}_z"]].to_numpy() for n in ("d1", "d2", "d3")}
        omega = (part["k1"].to_numpy()[:, None] * d["d1"] + part["k2"].to_numpy()[:, None] * d["d2"]
                 + part["tau"].to_numpy()[:, None] * d["d3"]).mean(axis=0)
        axis = omega / np.linalg.norm(omega)
        chord = np.linalg.norm(part[["x_plus", "y_plus", "z_plus"]].to_numpy()
                               - part[["x_minus", "y_minus", "z_minus"]].to_numpy(), axis=1)
        out["axial_width"] = float(np.mean(chord * np.abs(d["d1"] @ axis)))
        out["self_overlap"] = bool(out["turns"] > 1.0 and out["helix_pitch"] < out["axial_width"])
        if out["turns"] > 1.0:
            out["turn_radii"] = turn_radii(frame[["x_mid", "y_mid", "z_mid"]].to_numpy(), axis)
    return out


# A strip's turns pass through each other when two places of its interface half a turn apart or
# more are closer than the layers' thickness, less the 1 % the contact is held to.
OVERLAP_TOLERANCE = 0.01


def self_overlap(measures: dict[str, Any], thickness: float, contact_on: bool) -> bool:
    """Whether successive turns pass through each other. Without the contact every turn has the
    helix's radius, and a pitch below the strip's axial width is an overlap (shape_measures). With
    it the turns lie on one another, the pitch says nothing, and closest_turn_distance judges
    (`thickness`: both layers')."""
    if not contact_on or not measures["self_overlap"]:
        return bool(measures["self_overlap"])
    distance = measures.get("closest_turn_distance")
    return distance is not None and distance < (1.0 - OVERLAP_TOLERANCE) * thickness


def turn_radii(midline: np.ndarray, axis: np.ndarray) -> list[float]:
    """Mean distance of each turn of `midline` (points from the clamp on) from the axis `axis` (a
    unit vector) through the centre of the best-fitting circle of the mid-line seen along it."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    u, v = midline @ e1, midline @ e2
    # algebraic circle fit: u^2 + v^2 = 2 a u + 2 b v + c
    design = np.column_stack([2.0 * u, 2.0 * v, np.ones_like(u)])
    (a, b, _), *_ = np.linalg.lstsq(design, u ** 2 + v ** 2, rcond=None)
    angle = np.unwrap(np.arctan2(v - b, u - a))
    turn = np.floor(np.abs(angle - angle[0]) / (2.0 * math.pi)).astype(int)
    radius = np.hypot(u - a, v - b)
    return [float(radius[turn == k].mean()) for k in range(turn.max() + 1) if np.any(turn == k)]


def frame_closest_turn_distance(frame: pd.DataFrame, measures: dict[str, Any]) -> float | None:
    """closest_turn_distance of a run's final lines (strips of more than one turn, else None), half a
    turn being that of the helix of `measures` (shape_measures). Kept out of shape_measures, which
    the transient runs call at every step for their curvatures: it costs about 0.4 s."""
    if not measures.get("turns") or measures["turns"] <= 1.0:
        return None
    omega = math.hypot(measures["frenet_curvature"], measures["tau"])
    lines = [frame[[f"x_{n}", f"y_{n}", f"z_{n}"]].to_numpy() for n in ("minus", "mid", "plus")]
    closest = closest_turn_distance(frame["X"].to_numpy(), *lines, math.pi / omega)
    return closest if math.isfinite(closest) else None


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from each point p[k] to the triangle (a[k], b[k], c[k]) (rows): the closest point by
    the triangle's Voronoi regions (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = 1e-300
    # the face, then each edge and vertex region overrides where it applies (last wins)
    denom = va + vb + vc + tiny
    q = a + ab * (vb / denom)[:, None] + ac * (vc / denom)[:, None]
    regions = [
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda: a + ac * (d2 / (d2 - d6 + tiny))[:, None]),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda: a + ab * (d1 / (d1 - d3 + tiny))[:, None]),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
         lambda: b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6) + tiny))[:, None]),
        ((d1 <= 0) & (d2 <= 0), lambda: a),
        ((d3 >= 0) & (d4 <= d3), lambda: b),
        ((d6 >= 0) & (d5 <= d6), lambda: c),
    ]
    for where, point in regions:
        q = np.where(where[:, None], point(), q)
    return np.linalg.norm(p - q, axis=1)


def closest_turn_distance(X: np.ndarray, minus: np.ndarray, mid: np.ndarray, plus: np.ndarray, half_turn: float,
                          across: int = 11, nearest: int = 8) -> float:
    """Smallest distance between two places of the surface through the lines `minus`, `mid` and `plus`
    (points at reference arc length X, rows) at least `half_turn` apart in X. The surface is quadratic
    across the width through the three lines, sampled at `across` points and cut into triangles; each
    sample is measured against its `nearest` allowed triangles by centroid. inf when no two places are
    that far apart."""
    u = np.linspace(-1.0, 1.0, across)
    grid = (mid[:, None, :] + 0.5 * u[None, :, None] * (plus - minus)[:, None, :]
            + 0.5 * (u ** 2)[None, :, None] * (plus + minus - 2.0 * mid)[:, None, :])
    n, m = grid.shape[:2]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(m - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    corners = [(i, j, i + 1, j, i, j + 1), (i + 1, j, i + 1, j + 1, i, j + 1)]
    tri = np.concatenate([np.stack([grid[r0, c0], grid[r1, c1], grid[r2, c2]], axis=1)
                          for r0, c0, r1, c1, r2, c2 in corners])
    tri_x = np.concatenate([0.5 * (X[i] + X[i + 1])] * 2)
    centroid = tri.mean(axis=1)
    points = grid.reshape(-1, 3)
    point_x = np.repeat(X, m)
    best = math.inf
    for start in range(0, len(points), 256):
        p, px = points[start:start + 256], point_x[start:start + 256]
        d2 = ((p[:, None, :] - centroid[None, :, :]) ** 2).sum(axis=2)
        d2[np.abs(px[:, None] - tri_x[None, :]) < half_turn] = np.inf
        k = min(nearest, d2.shape[1])
        candidates = np.argpartition(d2, k - 1, axis=1)[:, :k]
        keep = np.isfinite(np.take_along_axis(d2, candidates, axis=1))
        rows = np.repeat(np.arange(len(p)), k)[keep.ravel()]
        cols = candidates.ravel()[keep.ravel()]
        if len(rows):
            best = min(best, float(_closest_on_triangles(p[rows], tri[cols, 0], tri[cols, 1], tri[cols, 2]).min()))
    return best
