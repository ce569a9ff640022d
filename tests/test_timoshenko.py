"""Analytic check: a small-mismatch bilayer bends with Timoshenko's bimetal curvature.

Timoshenko, S. (1925) "Analysis of bi-metal thermostats", J. Opt. Soc. Am. 11, 233-255, eq. (4):
for layers of thickness ratio m = h1/h2, modulus ratio n = E1/E2, total thickness h and an
eigenstrain mismatch de,
    kappa = 6 de (1 + m)^2 / (h [3 (1 + m)^2 + (1 + m n)(m^2 + 1/(m n))]).
Scene: fibers along x, target lambda_par = 1.001 (de = (lambda^2 - 1)/2, the eigenstrain of
E = (C - Cbar)/2), lambda_perp = 1, h1 = h2 = 100 um, a narrow strip (W = 1 mm = 5 H, the beam
regime W^2/(R H) ~ 0.04) so that each layer's modulus is its uniaxial Young's modulus along x:
E_x = 1/S_11 of the active layer's C(mu0) (from `hygromorph material`), E = G(3k + 2G)/(k + G)
for the passive one. k1 is the mean over the middle 60 % of the mid-line.
"""
from __future__ import annotations

import io
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from hygromorph.run import run_scene
from hygromorph.scene import resolve

LAMBDA = 1.001
H_TOP = H_BOTTOM = 1e-4
G_BOTTOM, K_BOTTOM = 50e6, 500e6


def timoshenko_curvature() -> float:
    out = subprocess.run([sys.executable, "-m", "hygromorph", "material", "--mu", "-100", "--format", "csv"],
                         capture_output=True, text=True, check=True).stdout
    row = pd.read_csv(io.StringIO(out)).iloc[0]
    normal = ("11", "22", "33")
    moduli = np.array([[row[f"C{a}{b}"] for b in normal] for a in normal])
    e_top = 1.0 / np.linalg.inv(moduli)[0, 0]
    e_bottom = G_BOTTOM * (3 * K_BOTTOM + 2 * G_BOTTOM) / (K_BOTTOM + G_BOTTOM)
    m, n, h = H_TOP / H_BOTTOM, e_top / e_bottom, H_TOP + H_BOTTOM
    mismatch = (LAMBDA ** 2 - 1.0) / 2.0
    return 6 * mismatch * (1 + m) ** 2 / (h * (3 * (1 + m) ** 2 + (1 + m * n) * (m ** 2 + 1 / (m * n))))


def bimetal(order: int, elements_length: int) -> dict:
    return resolve({
        "name": f"timoshenko_p{order}_{elements_length}",
        "geometry": {"width": 0.001},
        "layers": {"top": {"fiber_angle": 0.0}},
        "load": {"kind": "target", "lambda_par": LAMBDA, "lambda_perp": 1.0},
        "mesh": {"quality": "custom", "elements_length": elements_length, "elements_width": 2, "order": order},
    })


@pytest.fixture(scope="module")
def p2_ladder(tmp_path_factory) -> list[float]:
    out = tmp_path_factory.mktemp("timoshenko")
    curvatures = []
    for n in (10, 20, 40):
        summary = run_scene(bimetal(2, n), out / f"p2_{n}", render=False)
        assert summary["converged"]
        curvatures.append(summary["curvature"][0])
    return curvatures


def test_p2_curvature_converges_under_refinement_along_the_strip(p2_ladder):
    """Halving the element length twice: differences shrink at an observed order of at least 2."""
    k10, k20, k40 = p2_ladder
    order = math.log(abs(k10 - k20) / abs(k20 - k40)) / math.log(2.0)
    assert order >= 2.0, f"observed order {order:.2f} for curvatures {p2_ladder}"
    assert abs(k20 - k40) < abs(k10 - k20)


def test_converged_curvature_matches_timoshenko_within_1_percent(p2_ladder, tmp_path):
    kappa = timoshenko_curvature()
    assert p2_ladder[-1] == pytest.approx(kappa, rel=0.01)
    # cubic elements on the coarsest mesh agree with the refined quadratic ones
    summary = run_scene(bimetal(3, 10), tmp_path / "p3", render=False)
    assert summary["curvature"][0] == pytest.approx(kappa, rel=0.01)
    assert summary["curvature"][0] == pytest.approx(p2_ladder[-1], rel=2e-3)
    # a pure bend: no twist, no bending in the plane
    assert abs(summary["twist"]) < 1e-3 * kappa
    assert abs(summary["curvature"][1]) < 1e-3 * kappa


def test_linear_elements_lock_in_bending(tmp_path):
    """P1 tetrahedra with one element per layer are more than 20 times too stiff (README)."""
    summary = run_scene(bimetal(1, 20), tmp_path / "p1", render=False)
    assert summary["converged"]
    assert summary["curvature"][0] < timoshenko_curvature() / 20.0
