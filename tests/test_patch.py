"""Patch test: a free body with a uniform target reaches C = Cbar everywhere.

Both layers active and identical, fibers at 30 deg, target lambda_par = 1.04, lambda_perp = 0.98,
no clamp: a statically determinate 3-2-1 support removes the rigid motions only, so the exact
solution is the homogeneous stretch F = R (lambda_par A + lambda_perp P), stress-free. Every
element order must reproduce it to solver tolerance.
"""
from __future__ import annotations

import pytest

from hygromorph.run import run_scene
from hygromorph.scene import resolve

LAMBDA_PAR, LAMBDA_PERP = 1.04, 0.98


def patch_scene(order: int) -> dict:
    layer = {"model": "active", "shear_modulus": 30e6, "anisotropy": 0.2, "flory_chi": 0.2, "fiber_angle": 30.0}
    return resolve({
        "name": f"patch_p{order}",
        "geometry": {"length": 0.01, "width": 0.004},
        "layers": {"top": dict(layer), "bottom": dict(layer)},
        "load": {"kind": "target", "lambda_par": LAMBDA_PAR, "lambda_perp": LAMBDA_PERP},
        "boundary": {"support": "free"},
        "mesh": {"quality": "custom", "elements_length": 6, "elements_width": 4, "order": order, "refine": 1},
    })


@pytest.mark.parametrize("order", [1, 2, 3])
def test_free_body_with_uniform_target_is_stress_free(tmp_path, order):
    summary = run_scene(patch_scene(order), tmp_path / "run", render=False)
    assert summary["converged"]
    # E = (C - Cbar)/2 at every quadrature point, against a target strain of order 1e-2
    assert summary["max_strain"] < 1e-9
    assert abs(summary["elastic_energy"]) < 1e-15  # J; the frustrated flat state stores ~1e-4 J
    # the tip point moves as the homogeneous stretch predicts: |F e1| = stretch of the x axis
    stretch_x = (LAMBDA_PAR ** 2 * 0.75 + LAMBDA_PERP ** 2 * 0.25) ** 0.5
    tip = summary["tip_displacement"]
    length = 0.01
    assert ((length + tip[0]) ** 2 + tip[1] ** 2 + tip[2] ** 2) ** 0.5 == pytest.approx(stretch_x * length, rel=1e-9)
