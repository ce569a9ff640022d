"""The assembled tangent is the derivative of the assembled residual; Newton converges quadratically."""
from __future__ import annotations

import math

import pandas as pd
import pytest

from conftest import QUADRATIC_CONSTANT, asymptotic_pair, run_check
from hygromorph.run import run_scene
from hygromorph.scene import resolve

STATES = {
    "target_30deg": ["-hm_load_kind", "target", "-hm_layers_top_fiber_angle", "30", "-hm_load_lambda_par", "1.04",
                     "-hm_load_lambda_perp", "0.99"],
    "steady_drying_75deg": ["-hm_load_kind", "steady", "-hm_load_mu_ext", "-350", "-hm_layers_top_fiber_angle", "75"],
    "steady_wetting_both_active": ["-hm_load_kind", "steady", "-hm_load_mu_ext", "-30", "-hm_layers_top_fiber_angle", "10",
                                   "-hm_layers_bottom_model", "active", "-hm_layers_bottom_fiber_angle", "100"],
}


@pytest.mark.parametrize("state", sorted(STATES))
def test_tangent_matches_finite_differences_of_the_residual(tmp_path, state):
    """|FD(R)[w] - K w| / |K w| falls like h^2 to below 1e-7, at a state with finite rotations."""
    run_check("checks/tangent_fd.edp", STATES[state] + ["-hm_check_out", str(tmp_path / "t.csv")], tmp_path)
    table = pd.read_csv(tmp_path / "t.csv")
    errors = dict(zip(table["h"], table["relative_difference"]))
    assert min(errors.values()) < 1e-7
    # central differences: second order until round-off takes over
    assert errors[1e-3] / errors[1e-4] == pytest.approx(100.0, rel=0.2)


def test_mixed_newton_predicts_the_stress_of_a_correction_to_first_order(tmp_path):
    """The mixed Newton's geometric stiffness takes S_c at the metric C + h (F^T G + G^T F)
    (hm_forms.idp): C(u + h w) to first order, so that S_c there misses S_c(u + h w) by a fraction
    of the change that falls like h; with no step taken its tangent is the exact one."""
    out = tmp_path / "mixed.csv"
    run_check("checks/tangent_fd.edp", STATES["steady_drying_75deg"] + ["-hm_check_out", str(tmp_path / "t.csv"),
                                                                          "-hm_check_mixed_out", str(out)], tmp_path)
    misses = dict(zip(*pd.read_csv(out).to_dict("list").values()))
    assert misses.pop(0.0) < 1e-13, "at its own metric the mixed tangent (and the stress after it) is the state's"
    assert misses[1e-3] / misses[1e-4] == pytest.approx(10.0, rel=0.05)
    assert misses[1e-6] < 1e-4


def test_newton_converges_quadratically_on_the_bimetal(tmp_path):
    """Quadratic convergence of the corrections on the last load step of a small-strain bend.

    (On the paper's strips the last corrections reach the round-off floor, about 1e-5 H: the
    bending modes of a 250:1 strip are soft, so a residual at round-off still moves the
    solution; tests/test_regression.py checks that every scene converges.)"""
    scene = resolve({"name": "bimetal", "geometry": {"width": 0.001}, "layers": {"top": {"fiber_angle": 0.0}},
                     "load": {"kind": "target", "lambda_par": 1.001, "lambda_perp": 1.0},
                     "mesh": {"quality": "custom", "elements_length": 10, "elements_width": 2, "order": 3}})
    summary = run_scene(scene, tmp_path / "run", render=False)
    assert summary["converged"]
    log = pd.read_csv(tmp_path / "run" / "newton.csv")
    last = log[(log["step"] == log["step"].iloc[-1]) & (log["iteration"] > 0)]
    assert (last["step_length"] == 1.0).all(), "near the solution every Newton step is a full step"
    a, b = asymptotic_pair(list(last["increment_norm"]))
    assert b <= QUADRATIC_CONSTANT * a * a, f"corrections {list(last['increment_norm'])}"


def test_the_quadratic_test_tells_newton_from_a_linear_method():
    a, b = asymptotic_pair([3e-1, 8e-3, 5e-5, 2e-9])
    assert (a, b) == (5e-5, 2e-9) and b <= QUADRATIC_CONSTANT * a * a
    a, b = asymptotic_pair([1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    assert b > QUADRATIC_CONSTANT * a * a


def test_corotational_update_turns_without_stretching(tmp_path):
    """A linearised turn of theta: added, it stretches the strip by theta^2 / 2; applied through
    the centre-line rotations (solver.update = "corotational"), the strip turns rigidly."""
    run_check("checks/corotational_update.edp", ["-hm_check_out", str(tmp_path / "u.csv"),
                                                  "-hm_check_segments_out", str(tmp_path / "s.csv")], tmp_path)
    table = pd.read_csv(tmp_path / "u.csv")
    for row in table.itertuples():
        if row.update == "additive":
            assert row.max_strain == pytest.approx(row.theta**2 / 2, rel=1e-6)
        else:
            assert row.max_strain < 1e-12
        # both turn the tip by atan(theta): the corotational update keeps the correction's rotation
        assert row.tip_angle == pytest.approx(math.atan(row.theta), rel=1e-9)
    # the blend's centre-line description rebuilds the strip it came from, from turns of 1e-9 rad
    # between stations to 2 rad (beyond 90 degrees: the scalar logarithm), summing 100 chords
    segments = pd.read_csv(tmp_path / "s.csv")
    assert segments["turn"].max() > math.pi / 2
    assert (segments["position_error"] < 1e-12).all() and (segments["frame_error"] < 1e-12).all(), segments
