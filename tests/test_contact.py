"""Self-contact (edp/hm_contact.idp): the penalty's residual is the derivative of its energy and its
tangent the derivative of its residual, for every element order; the contact of a real strip
keeps it out of itself."""
from __future__ import annotations

import pandas as pd
import pytest

from conftest import run_check

CHECKS = {1: "checks/contact_fd-p1.edp", 2: "checks/contact_fd.edp", 3: "checks/contact_fd-p3.edp"}


@pytest.mark.parametrize("order", sorted(CHECKS))
def test_contact_residual_and_tangent_are_the_derivatives_of_the_penalty_energy(tmp_path, order):
    """Two boxes pressed 0.15 thicknesses into each other, bent and sheared: central differences of
    the energy and of the residual along a smooth direction agree with the residual and the
    tangent to O(h^2), down to round-off, with the same pairs in contact on both sides."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[order], ["-hm_check_out", str(out)], tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["active_pairs"].min() >= 10, "the check must have contacts to check"
    assert 0.1 < table["max_depth"].iloc[0] < 0.3, "the boxes enter each other by about the depth imposed"
    for column in ("energy_relative_difference", "tangent_relative_difference"):
        errors = table[column]
        assert errors.min() < 1e-8, column
        assert errors[1e-3] / errors[1e-4] == pytest.approx(100.0, rel=0.2), f"{column}: second order"

PATCH = ["-hm_layers_top_model", "passive", "-hm_layers_top_shear_modulus", "50e6", "-hm_layers_top_lame_modulus", "0",
         "-hm_layers_bottom_lame_modulus", "0", "-hm_solver_update", "additive"]


@pytest.mark.parametrize("penalty", [10.0, 1000.0])
def test_two_blocks_pressed_together_carry_a_uniform_pressure_equal_to_the_applied_one(tmp_path, penalty):
    """The patch test: two equal P2 blocks (Poisson's ratio 0), one pushed 0.02 thicknesses into
    the other between held end faces. The pressure at every vertex of both faces in contact is the
    traction the held faces carry and the blocks' stress at their stretch (5.2), to round-off; the
    depth left is that traction over the two passes' penalty."""
    out = tmp_path / "patch.csv"
    run_check("checks/contact_patch.edp", PATCH + ["-hm_check_out", str(out), "-hm_check_penalty", str(penalty)], tmp_path)
    value = pd.read_csv(out).set_index("name")["value"]
    assert value["converged"] == 1
    assert value["vertices"] >= 50
    applied = value["applied_traction"]
    assert applied > 0.01, "the blocks are pressed together"
    assert value["analytic_traction"] == pytest.approx(applied, rel=1e-8)
    assert value["pressure_min"] == pytest.approx(applied, rel=1e-8)
    assert value["pressure_max"] == pytest.approx(applied, rel=1e-8)
    # each face's slaves and facets both push: the depth is the traction over 2 k, k = penalty G / h_n
    h_n = 0.125
    assert value["max_depth"] == pytest.approx(applied / (2.0 * penalty / h_n), rel=1e-6)


def test_auto_contact_on_a_strip_that_never_enters_itself_changes_nothing(tmp_path):
    """contact.self = "auto" on a helix of less than a turn: the contact never turns on, no pair is
    in contact, and the shape is the contact-free run's to round-off."""
    from hygromorph.run import run_scene
    from hygromorph.scene import resolve

    base = {"name": "short-helix", "geometry": {"length": 0.01}, "mesh": {"quality": "draft"}}
    runs = {}
    for mode in ("off", "auto"):
        scene = resolve({**base, "contact": {"self": mode}})
        runs[mode] = run_scene(scene, tmp_path / mode, render=False)
        assert runs[mode]["converged"]
    assert "contact" not in runs["off"]
    contact = runs["auto"]["contact"]
    assert not contact["on"] and contact["pairs"] == 0 and contact["searches"] >= 1
    assert contact["min_gap"] is None or contact["min_gap"] > 0
    assert runs["auto"]["tip_displacement"] == pytest.approx(runs["off"]["tip_displacement"], rel=1e-9, abs=1e-12)
