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


def observed_orders(residuals: list[float], floor: float = 1e-13) -> list[float]:
    """log(r_k+1 / r_k) / log(r_k / r_k-1) for the Newton residuals above round-off."""
    r = [v for v in residuals if v > floor]
    return [math.log(r[k + 1] / r[k]) / math.log(r[k] / r[k - 1]) for k in range(1, len(r) - 1)]


def test_newton_converges_quadratically_on_the_last_load_step(steady_draft):
    """On every scene's final load step, the last Newton iterations show order >= 1.6."""
    _, out = steady_draft
    for scene in ("fig3a", "fig3b", "fig4b", "fig5a"):
        log = pd.read_csv(out / scene / "newton.csv")
        last = log[(log["stage"] == log["stage"].iloc[-1]) & (log["step"] == log["step"].iloc[-1])]
        residuals = list(last["relative_residual"])
        orders = observed_orders(residuals)
        assert orders, f"{scene}: too few iterations to measure an order: {residuals}"
        assert max(orders[-2:]) >= 1.6, f"{scene}: Newton residuals {residuals} (orders {orders})"
