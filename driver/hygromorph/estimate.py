"""The discretisation error a run states about itself: summary.json's `error_estimate`.

A nested steady run (the standard and fine presets: the load path on a coarser mesh, draft's
for standard and standard's for fine, then one full-load Newton solve on the scene's mesh) ends
with two converged full-load solutions: Q_path on the path's mesh and Q on the final one. If
the error of a mesh of cell size h is C h^p, Richardson's extrapolation gives the error of the
final value,

    e = Q - Q_exact ~ (Q_path - Q) / (r^p - 1),

r the ratio of the cell sizes and p the order of the output (ORDERS). Both meshes have one
element through each layer, so the cell size is the in-plane one, h = (L W / cells)^(1/2), and r
is the square root of the ratio of the in-plane cell counts: 2 for standard (20 x 2 -> 40 x 4)
and for fine on the 5 mm strips (40 x 4 -> 80 x 8); a split mesh (mesh.refine) has r = refine.

The orders are effective orders of that pair of meshes, which differ in two directions at once.
They were chosen on the uniform presets of fig3b, fig5a and fig6, the smallest over those
scenes and presets rounded down to a tenth, and are checked against the converged values of the
eight steady scenes (tests/references/converged.csv) by `python -m hygromorph.estimate_check`
(docs/verification.md, "The error estimate of a run").

The relative errors are those the presets promise (PROMISES) and `make accuracy` measures: the
largest component of the tip's error over |u_tip|, and the errors of k1 and of the twist over
|(k1, k2, tau, k_w)|, k_w the width curvature (a barrel's mid-line hardly bends: its k1 and twist
are measured against its curl). A run that solves on one mesh (draft, transient scenes, custom meshes without a
path mesh) has no second solution: its estimate is null, with the reason.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .scene import path_mesh_counts, path_mesh_differs

METHOD = "richardson"
# Effective order p of each output for the path -> final pair, with r the cell-size ratio above.
ORDERS: dict[str, float] = {"tip_displacement": 2.3, "curvature_k1": 2.7, "twist": 2.1}
# What each preset promises: the largest relative error of the tip, k1 and twist (README, issue 22).
PROMISES: dict[str, float] = {"draft": 0.05, "standard": 0.01, "fine": 0.003}
# The preset to choose when a run's estimate exceeds its own preset's promise.
FINER = {"draft": "standard", "standard": "fine"}
ESTIMATED = ("tip_displacement", "tip_displacement_norm", "curvature_k1", "twist")


def richardson(final: Any, path: Any, ratio: float, order: float) -> Any:
    """The error of `final` (final - exact) from the coarser `path` value: (path - final) / (r^p - 1)."""
    return (np.asarray(path, dtype=float) - np.asarray(final, dtype=float)) / (ratio ** order - 1.0)


def refinement_ratio(scene: dict[str, Any]) -> float | None:
    """The cell-size ratio r of a nested steady run's path and final meshes (None: not nested)."""
    mesh = scene["mesh"]
    if mesh["refine"] > 1:
        return float(mesh["refine"])
    if not path_mesh_differs(mesh):
        return None
    along, across = path_mesh_counts(mesh)
    return math.sqrt(mesh["elements_length"] * mesh["elements_width"] / (along * across))


def no_estimate(reason: str) -> dict[str, Any]:
    """The estimate of a run that has none: every value null, and why."""
    return {"method": None, "reason": reason, **{key: None for key in ESTIMATED}, "relative": None,
            "largest_relative": None}


def single_mesh_reason(scene: dict[str, Any], mode: str) -> str:
    """Why a run with one discretisation has no estimate, and what would give one."""
    if mode != "steady":
        return (f"a transient scene ({mode}) solves on the scene's mesh throughout: one solution, nothing to compare "
                "it with")
    quality = scene["mesh"]["quality"]
    if quality == "custom":
        return ("the load path and the answer share one mesh: set mesh.path_elements_length and "
                "mesh.path_elements_width (a coarser mesh) for an estimate")
    return (f"the {quality} preset solves on one mesh, so there is no second solution to compare: the standard and "
            "fine presets state their error")


def error_estimate(scene: dict[str, Any], mode: str, summary: dict[str, Any],
                   path: dict[str, Any] | None) -> dict[str, Any]:
    """summary.json's error_estimate from the final outputs (`summary`) and the path's (`path`:
    tip_displacement, curvature, twist of its full-load solution, or None when it wrote none)."""
    ratio = refinement_ratio(scene) if mode == "steady" else None
    if ratio is None:
        return no_estimate(single_mesh_reason(scene, mode))
    if not summary.get("converged"):
        return no_estimate("the run did not converge")
    if path is None or summary.get("tip_displacement") is None or summary.get("curvature") is None:
        return no_estimate("the final mesh's full-load solve did not converge from the path's solution and followed "
                           "its own load path: the two solutions are not known to be on the same branch")
    tip = np.asarray(summary["tip_displacement"], dtype=float)
    k1, k2 = summary["curvature"]
    tau = summary["twist"]
    e_tip = richardson(tip, path["tip_displacement"], ratio, ORDERS["tip_displacement"])
    e_k1 = float(richardson(k1, path["curvature"][0], ratio, ORDERS["curvature_k1"]))
    e_tau = float(richardson(tau, path["twist"], ratio, ORDERS["twist"]))
    tip_scale = float(np.linalg.norm(tip))
    curvature_scale = math.sqrt(k1 ** 2 + k2 ** 2 + tau ** 2 + (summary.get("width_curvature") or 0.0) ** 2)
    relative = {
        "tip_displacement": float(np.abs(e_tip).max() / tip_scale) if tip_scale > 0 else None,
        "curvature_k1": abs(e_k1) / curvature_scale if curvature_scale > 0 else None,
        "twist": abs(e_tau) / curvature_scale if curvature_scale > 0 else None,
    }
    known = [v for v in relative.values() if v is not None]
    quality = scene["mesh"]["quality"]
    return {
        "method": METHOD,
        "reason": None,
        "tip_displacement": [float(v) for v in e_tip],
        "tip_displacement_norm": float(np.linalg.norm(e_tip)),
        "curvature_k1": e_k1,
        "twist": e_tau,
        "relative": relative,
        "largest_relative": max(known) if known else None,
        "refinement_ratio": ratio,
        "orders": dict(ORDERS),
        "quality": quality,
        "promise": PROMISES.get(quality),
        "path": {"tip_displacement": [float(v) for v in path["tip_displacement"]],
                 "curvature": [float(v) for v in path["curvature"]], "twist": float(path["twist"]),
                 "dofs": summary.get("path_dofs")},
    }


def promise_warning(estimate: dict[str, Any], scene: dict[str, Any]) -> str | None:
    """The warning of a run whose estimate exceeds its preset's promise, naming the quality to choose."""
    promise, largest = estimate.get("promise"), estimate.get("largest_relative")
    if promise is None or largest is None or largest <= promise:
        return None
    quality = estimate["quality"]
    worst = max((k for k, v in estimate["relative"].items() if v is not None), key=lambda k: estimate["relative"][k])
    if quality in FINER:
        choice = f'choose mesh.quality = "{FINER[quality]}" (--quality {FINER[quality]})'
    else:
        # no finer preset: elements along the length for the promise, from the error's order
        along = scene["mesh"]["elements_length"]
        needed = math.ceil(along * (largest / promise) ** (1.0 / ORDERS[worst]))
        choice = (f'no preset promises more; choose mesh.quality = "custom" with about {needed} elements along the '
                  "length (mesh.elements_length) and a path mesh (mesh.path_elements_*) to check it")
    return (f"estimated discretisation error {100 * largest:.2g} % ({worst}) exceeds the {quality} preset's promise of "
            f"{100 * promise:.2g} %: {choice}")


# A sweep table's columns of the estimate (sweep/tables.py), SI units in the names as the outputs'
SWEEP_COLUMNS = ("tip_ux_error_m", "tip_uy_error_m", "tip_uz_error_m", "tip_error_m", "curvature_k1_error_per_m",
                 "twist_error_per_m", "error_estimate_relative")


def estimate_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """The SWEEP_COLUMNS of a summary: the estimated errors (final - exact), their largest relative one; empty
    (None) where the run has no estimate."""
    e = summary.get("error_estimate") or {}
    tip = e.get("tip_displacement") or [None] * 3
    values = (*tip, e.get("tip_displacement_norm"), e.get("curvature_k1"), e.get("twist"), e.get("largest_relative"))
    return dict(zip(SWEEP_COLUMNS, values))

