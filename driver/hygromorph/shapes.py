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
Self-overlap: the strip spans W |d1 . e| along the helix axis e; with more than one turn and a
pitch below that span, successive turns pass through each other (the model has no contact, as
in the paper's Figs. 3(a), 4(a) and 5(b)).
"""
from __future__ import annotations

import math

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
