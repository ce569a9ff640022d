"""Self-contact (edp/hm_contact.idp): the penalty's residual is the derivative of its energy and its
tangent the derivative of its residual, for every element order; the contact of a real strip
keeps it out of itself."""
from __future__ import annotations

import pandas as pd
import pytest

from conftest import REPO, run_check

CHECKS = {1: "checks/contact_fd-p1.edp", 2: "checks/contact_fd.edp", 3: "checks/contact_fd-p3.edp"}


def assert_second_order(table: pd.DataFrame) -> None:
    """The residual's and tangent's differences from central differences fall like h^2 (100x per
    decade of h) down to round-off."""
    for column in ("energy_relative_difference", "tangent_relative_difference"):
        errors = table[column]
        assert errors.min() < 1e-8, column
        assert errors[1e-3] / errors[1e-4] == pytest.approx(100.0, rel=0.2), f"{column}: second order"


@pytest.mark.cost(3)
@pytest.mark.parametrize("order", sorted(CHECKS))
def test_contact_residual_and_tangent_are_the_derivatives_of_the_penalty_energy(tmp_path, order):
    """Two boxes pressed 0.15 thicknesses into each other, bent and sheared: central differences of
    the energy and of the residual along a smooth direction agree with the residual and the
    tangent to O(h^2), down to round-off, with the same pairs in contact on both sides."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[order], ["-hm_check_out", str(out), "-hm_contact_formulation", "faces"], tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["active_pairs"].min() >= 10, "the check must have contacts to check"
    assert 0.1 < table["max_depth"].iloc[0] < 0.3, "the boxes enter each other by about the depth imposed"
    assert_second_order(table)

@pytest.mark.cost(3)
@pytest.mark.parametrize("order", sorted(CHECKS))
def test_midsurface_contact_residual_and_tangent_are_the_derivatives_of_its_energy(tmp_path, order):
    """The mid-surface formulation on the same two boxes: the interfaces' points against the other
    interface's triangles and edges (the upper box's points beyond a triangle of the lower one: over
    its rim, or over an edge between two triangles that the bending turns apart). Its residual and
    tangent match central differences of its energy and residual to O(h^2), down to round-off,
    with edge pairs among those in contact."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[order], ["-hm_check_out", str(out), "-hm_contact_formulation", "midsurface"], tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["active_pairs"].min() >= 20, "the check must have contacts to check"
    assert table["edge_pairs"].min() >= 10, "the edges' pairs must be among them"
    # the depth imposed, 0.15, plus the contact's offset, 0.05
    assert 0.15 < table["max_depth"].iloc[0] < 0.3
    assert_second_order(table)


@pytest.mark.cost(1)
def test_midsurface_contacts_smoothed_penalty_is_differentiated_exactly_in_its_band(tmp_path):
    """With an offset of one thickness, the smoothed penalty's band (psi'' rising from 0 at the
    touch to 1 at the offset's depth) holds most of the pairs and the deepest lie beyond it: the
    residual and tangent still match central differences to O(h^2)."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[2], ["-hm_check_out", str(out), "-hm_contact_formulation", "midsurface",
                          "-hm_contact_offset", "1.0"], tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["active_pairs"].min() >= 20, "the check must have contacts to check"
    # the depth imposed, 0.15, plus the offset: the deepest pairs lie past the band
    assert 1.0 < table["max_depth"].iloc[0] < 1.3
    assert_second_order(table)


@pytest.mark.cost(3)
@pytest.mark.parametrize("order", sorted(CHECKS))
def test_smooth_contact_residual_and_tangent_are_the_derivatives_of_its_energy(tmp_path, order):
    """The smooth formulation on the same two boxes: each interface point against the smooth surface
    through the other box's interface triangles, their plane distances averaged with weights that
    end smoothly. Its residual and tangent match central differences of its energy and residual to
    O(h^2), down to round-off."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[order], ["-hm_check_out", str(out), "-hm_contact_formulation", "smooth"], tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["active_pairs"].min() >= 100, "the check must have contacts to check"
    # the depth imposed, 0.15, plus the contact's offset, 0.05
    assert 0.15 < table["max_depth"].iloc[0] < 0.3
    assert_second_order(table)


@pytest.mark.cost(1)
@pytest.mark.parametrize("moved, faded", [(["-hm_check_smooth_fade", "2", "-hm_check_smooth_reach", "-0.6,0.0"], 50),
                                          (["-hm_check_smooth_inner", "0.6,1.0"], 0)])
def test_smooth_contacts_fade_and_normal_steps_are_differentiated_exactly(tmp_path, moved, faded):
    """With the fade raised to a weight of 2 and the outer normal step moved onto the pairs'
    distances, every group in contact is faded out by its weight and every pair stepped down by its
    distance along the normal; with the inner step moved there, every pair is stepped up. The
    residual and tangent still match central differences to O(h^2)."""
    out = tmp_path / "c.csv"
    run_check(CHECKS[2], ["-hm_check_out", str(out), "-hm_contact_formulation", "smooth"] + moved, tmp_path)
    table = pd.read_csv(out).set_index("h")
    assert table["faded_groups"].min() >= faded, "the groups must lie in the fade"
    assert table["stepped_pairs"].min() >= 500, "the pairs must lie in the normal step"
    assert_second_order(table)


PATCH = ["-hm_layers_top_model", "passive", "-hm_layers_top_shear_modulus", "50e6", "-hm_layers_top_lame_modulus", "0",
         "-hm_layers_bottom_lame_modulus", "0", "-hm_solver_update", "additive"]


def run_patch(tmp_path, extra: list[str]) -> pd.Series:
    """contact_patch.edp with its options and `extra`: its name -> value rows."""
    out = tmp_path / "patch.csv"
    run_check("checks/contact_patch.edp", PATCH + ["-hm_check_out", str(out), "-hm_contact_formulation", "faces"] + extra,
              tmp_path)
    return pd.read_csv(out).set_index("name")["value"]


def assert_uniform_applied_pressure(value: pd.Series) -> None:
    """Newton converged, and every vertex of the faces in contact (50 or more) carries the traction
    the held faces carry, which is the blocks' stress at their stretch (5.2), to round-off."""
    assert value["converged"] == 1
    assert value["vertices"] >= 50
    applied = value["applied_traction"]
    assert applied > 0.01, "the blocks are pressed together"
    assert value["analytic_traction"] == pytest.approx(applied, rel=1e-8)
    assert value["pressure_min"] == pytest.approx(applied, rel=1e-8)
    assert value["pressure_max"] == pytest.approx(applied, rel=1e-8)


@pytest.mark.cost(12)
@pytest.mark.parametrize("penalty", [10.0, 1000.0])
def test_two_blocks_pressed_together_carry_a_uniform_pressure_equal_to_the_applied_one(tmp_path, penalty):
    """The patch test: two equal P2 blocks (Poisson's ratio 0), one pushed 0.02 thicknesses into
    the other between held end faces. The pressure at every vertex of both faces in contact is the
    traction the held faces carry and the blocks' stress at their stretch (5.2), to round-off; the
    depth left is that traction over the two passes' penalty."""
    value = run_patch(tmp_path, ["-hm_check_penalty", str(penalty)])
    assert_uniform_applied_pressure(value)
    applied = value["applied_traction"]
    # each face's slaves and facets both push: the depth is the traction over 2 k, k = penalty G / h_n
    h_n = 0.125
    assert value["max_depth"] == pytest.approx(applied / (2.0 * penalty / h_n), rel=1e-6)


@pytest.mark.cost(8)
def test_the_smooth_contact_carries_the_exact_uniform_pressure_where_its_kernel_sees_the_foots_triangles(tmp_path):
    """The patch test with the smooth formulation and a kernel narrower than the matching meshes'
    spacing (0.6 of a triangle's longest edge): a point over a vertex of the other interface weighs
    only the triangles around it, so the formulation is exact there. Every interface vertex carries
    the traction the held faces carry, to round-off, and Newton converges quadratically (the
    mid-surface formulation stalls here at a relative residual of 4e-5: docs/contact.md)."""
    # (a kernel this narrow weighs a point over the interface as little as 0.1, so the surface's
    # fade is set below that: at the default fade, 1, the narrow kernel would fade the blocks out)
    value = run_patch(tmp_path, ["-hm_contact_formulation", "smooth", "-hm_check_smooth_radius", "0.6",
                                 "-hm_check_smooth_fade", "0.1"])
    assert_uniform_applied_pressure(value)
    assert value["newton_iterations"] <= 10


@pytest.mark.cost(20)
@pytest.mark.parametrize("upper", [[], ["-hm_check_shift", "0.0123"], ["-hm_check_upper_elements", "5"]])
def test_the_smooth_contacts_newton_converges_on_matching_shifted_and_non_matching_blocks(tmp_path, upper):
    """The patch test with the smooth formulation at its default kernel, on matching meshes, with the
    upper block shifted off them, and on 5 x 5 over 4 x 4 elements: Newton converges to the final
    tolerance in a few iterations (the residual is continuous where a point passes from one triangle
    to the next, where the mid-surface formulation's jumps and stalls at 4e-5 to 8e-5). The
    pressure's spread, the kernel's, is in docs/contact.md."""
    value = run_patch(tmp_path, ["-hm_contact_formulation", "smooth"] + upper)
    assert value["converged"] == 1 and value["newton_iterations"] <= 20
    assert value["applied_traction"] > 0.01, "the blocks are pressed together"


@pytest.mark.cost(14)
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


# (the faces and mid-surface formulations' path: steps solved to 1e-6 and cut after 60 iterations,
# not the smooth formulation's looser path and long slides that contact.path_tolerance and
# contact.max_iterations default to)
MIRROR = ["-hm_layers_top_fiber_angle", "0", "-hm_load_lambda_par", "1.02", "-hm_solver_predictor", "secant",
          "-hm_solver_update", "additive", "-hm_contact_path_tolerance", "1e-6", "-hm_contact_max_iterations", "60"]


def curved_depth_errors(tmp_path, radius: float, cell: float, side: int, depth: float) -> pd.DataFrame:
    """contact_curved.edp: a turn one clearance less `depth` out (side 1) or in (-1) from a cylinder
    of `radius` thicknesses, the curvature across square cells of `cell` thicknesses, turned across
    one cell in 8 steps. Per step and point of the turn: its groups in contact and the depth found
    less the exact one (of the deepest group), in thicknesses."""
    rows = []
    for k in range(9):
        out = tmp_path / f"curved-{radius}-{cell}-{side}-{depth}-{k}.csv"
        run_check("checks/contact_curved.edp", ["-hm_contact_formulation", "smooth", "-hm_check_out", str(out),
                                                "-hm_check_radius", str(radius), "-hm_check_angle", "90",
                                                "-hm_check_cell_x", str(cell), "-hm_check_cell_y", str(cell),
                                                "-hm_check_side", str(side), "-hm_check_shift", str(cell * k / 8),
                                                "-hm_check_depth", str(depth)], tmp_path)
        pairs = pd.read_csv(out)
        turn = pairs[pairs["slave_Y"] > pairs["facet_Y"]]
        groups = turn.groupby(["slave_X", "slave_Y"])["depth"].agg(["size", "max"])
        rows.append(pd.DataFrame({"step": k, "groups": groups["size"], "error": groups["max"] - depth}))
    return pd.concat(rows)


@pytest.mark.cost(12)
@pytest.mark.parametrize("side", [1, -1])
def test_on_a_mesh_that_resolves_the_coil_the_smooth_surface_finds_the_depth_within_its_band(tmp_path, side):
    """A turn lying on (side 1) or under (-1) a cylinder of fig5b's coil radius, 8 thicknesses,
    meshed as the contact sees it (the P1 sub-mesh through the P3 nodes) with cells of 2.08
    thicknesses (fig5b on 40 x 4 elements): as the turn slides across a cell, every one of its 16
    points is in contact once, at the exact depth to within the smoothed penalty's band (0.05),
    at depths 0.1 and 0.3. (At draft's cells, 4.17 thicknesses or 30 degrees of the turn, it is
    not: docs/contact.md, "The smooth surface on a coarse, curved mesh".)"""
    for depth in (0.1, 0.3):
        table = curved_depth_errors(tmp_path, 8.0, 2.08, side, depth)
        assert len(table) == 9 * 16, "every point of the turn is in contact at every step"
        assert (table["groups"] == 1).all(), "once: no second group from the same turn's far triangles"
        assert table["error"].abs().max() < 0.05, f"depth {depth}"


def run_mirror_pair_and_plane(tmp_path, extra: list[str]) -> tuple[pd.Series, pd.Series]:
    """contact_mirror.edp's pair and its one strip on the plane, each converged with its tips
    pressing (at least 3 pairs): their name -> value rows."""
    values = {}
    for mode in ("pair", "plane"):
        out = tmp_path / f"{mode}.csv"
        run_check("checks/contact_mirror.edp", MIRROR + ["-hm_contact_formulation", "faces"] + extra
                  + ["-hm_check_mode", mode, "-hm_check_out", str(out)], tmp_path)
        values[mode] = pd.read_csv(out).set_index("name")["value"]
        assert values[mode]["converged"] == 1, mode
        assert values[mode]["pairs"] >= 3, f"{mode}: the tips press"
    return values["pair"], values["plane"]


@pytest.mark.cost(55)
def test_a_symmetric_self_contact_is_the_same_problem_as_one_half_on_a_rigid_plane(tmp_path):
    """Two equal cantilevers curl towards each other and press their tips together; each is symmetric
    in y, so the pair is symmetric about the plane between them. The upper one alone against a rigid
    plane there (a separate code path) gives the same shape, contact force and largest pressure, to
    the faceting of the contact surface: the pair's contact zone starts one contact facet earlier
    (a slave's reaction goes to the facet's vertices)."""
    pair, plane = run_mirror_pair_and_plane(tmp_path, [])
    assert pair["tip_uz"] == pytest.approx(plane["tip_uz"], rel=1e-4)
    assert pair["tip_ux"] == pytest.approx(plane["tip_ux"], rel=1e-3)
    assert pair["contact_force"] == pytest.approx(plane["contact_force"], rel=1e-4)
    assert pair["max_pressure"] == pytest.approx(plane["max_pressure"], rel=0.02)
    facet = 40.0 / 16 / 2  # the strip's length over its elements, split in two for P2
    assert plane["contact_start_x"] - facet - 1e-9 <= pair["contact_start_x"] <= plane["contact_start_x"]


@pytest.mark.cost(15)
def test_the_midsurface_contact_finds_a_reflected_strips_interface_and_matches_the_plane_in_force(tmp_path):
    """The mirror pair with the mid-surface formulation: the lower strip is the upper one reflected,
    so its interface lies 3 thicknesses below z = 0 with its top layer underneath, and the contact
    must find it by the layers' regions. The pair presses its tips together and carries the force of
    the upper strip alone on a plane moved half the offset towards it. The two problems differ only
    in the tips' rims, which the mid-surface formulation rounds (0.5 % in the force; contact.md)."""
    pair, plane = run_mirror_pair_and_plane(tmp_path, ["-hm_contact_formulation", "midsurface"])
    assert pair["contact_force"] == pytest.approx(plane["contact_force"], rel=1e-2)


# the scene's overrides, as on the command line (docs/contact.md, "Status"): the contact's defaults
# are the smooth formulation, its looser path and its iterations
COIL_15MM = ["geometry.length=0.015", 'contact.self="on"', 'mesh.quality="draft"']
THICKNESS = 2e-4  # fig5b's strip, m


@pytest.mark.cost(70)
def test_a_coil_with_the_smooth_contact_lies_inside_itself_without_overlap(tmp_path):
    """Fig. 5(b) on a 15 mm strip at draft (1.3 turns) with the smooth contact: the load path and the
    full-load solve converge, and the last part of the coil lies inside the first at the layers'
    clearance instead of passing through it. No point over another part's surface is deeper than
    1 % of the thickness (the issue's bound), and the inner part's mean radius is smaller by more
    than a quarter of a thickness (0.94 of a thickness on 24 Dec; without the contact it is 0.01 mm
    larger: the last part passes through the first), and no two places half a turn apart along
    the strip are closer than the thickness less 1 %. Points that meet another part beyond its rim
    are reported apart."""
    from hygromorph.run import run_scene
    from hygromorph.scene import apply_overrides, load_scene_file, resolve

    scene = resolve(apply_overrides(load_scene_file(REPO / "cases" / "fig5b.toml"), COIL_15MM))
    summary = run_scene(scene, tmp_path / "coil", render=False)
    assert summary["converged"], summary.get("error")
    contact = summary["contact"]
    assert contact["on"] and contact["pairs"] >= 20, "the coil presses on itself"
    assert contact["min_gap"] >= -0.01 * THICKNESS
    assert "rim_contacts" in contact
    radii = summary["turn_radii"]
    assert len(radii) == 2
    assert radii[0] - radii[1] >= 0.25 * THICKNESS, "the last part lies inside the first"
    # the same bound from the sampled lines, a separate code path that sees rims and the clamped
    # end too: the interfaces of parts half a turn apart are at least the layers' thickness apart,
    # less 1 % (the sampling's chords bias this low, by about 0.002 thicknesses here)
    assert summary["closest_turn_distance"] >= 0.99 * THICKNESS
    assert not summary["self_overlap"], "with the contact the measured distance judges, not the pitch"
