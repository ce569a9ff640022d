"""The assembled tangent is the derivative of the assembled residual; Newton converges quadratically."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from conftest import run_check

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


def last_order(residuals: list[float]) -> float:
    """Order of the last Newton iteration above round-off, measured from the step's start:
    q = log(r_k+1 / r_0) / log(r_k / r_0); q ~ 2 for Newton near a solution, ~1 for a linear
    method (a residual at the round-off floor, within 10x of the final one, is not used)."""
    r0, floor = residuals[0], 10.0 * residuals[-1]
    pairs = [(a, b) for a, b in zip(residuals[:-1], residuals[1:]) if b > floor and b < a < r0]
    assert pairs, f"no iteration above round-off to measure: {residuals}"
    a, b = pairs[-1]
    return math.log(b / r0) / math.log(a / r0)


def test_newton_converges_quadratically_on_the_last_load_step(steady_draft):
    """On the final load step of these scenes the last Newton iteration doubles the digits gained."""
    _, out = steady_draft
    for scene in ("fig3a", "fig3b", "fig4b", "fig5a"):
        log = pd.read_csv(out / scene / "newton.csv")
        last = log[(log["stage"] == log["stage"].iloc[-1]) & (log["step"] == log["step"].iloc[-1])]
        residuals = list(last["relative_residual"])
        order = last_order(residuals)
        assert order >= 1.6, f"{scene}: Newton residuals {residuals} (order {order:.2f})"


def test_the_order_measure_tells_newton_from_a_linear_method():
    assert last_order([1e-2, 1e-4, 1e-8, 3e-12]) == pytest.approx(3.0)
    assert last_order([1e-2, 1e-3, 1e-4, 1e-5, 3e-12]) < 1.6
