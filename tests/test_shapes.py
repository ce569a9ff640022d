"""The steady shapes have the character of the paper's Figs. 3-5 (signs per docs/model.md).

On a cylinder of curvature kappa whose bending direction makes an angle phi with x:
k1 = kappa cos^2 phi, width_curvature = kappa sin^2 phi, twist = -kappa sin phi cos phi, positive
kappa meaning the top layer outside. The target scenes lengthen the top layer along the fibers
(phi = theta, kappa > 0); drying at 75 deg shortens it mostly across them (phi ~ 165 deg, kappa < 0).
"""
from __future__ import annotations


def test_fig3a_rolls_up_about_the_width_axis_about_2_4_turns(steady_summaries):
    s = steady_summaries["fig3a"]
    k1, k2 = s["curvature"]
    assert k1 > 0
    assert abs(k2) < 0.01 * k1 and abs(s["twist"]) < 0.01 * k1
    assert 2.0 < s["turns"] < 2.8
    assert s["self_overlap"], "2.4 turns of a roll pass through each other (no contact in the model)"


def test_fig3b_is_a_helix(steady_summaries):
    s = steady_summaries["fig3b"]
    k1, _ = s["curvature"]
    assert k1 > 0 and s["twist"] < 0 and s["width_curvature"] > 0
    assert abs(s["twist"]) > 0.5 * k1  # fibers at 45 deg: twist as large as the bend
    assert s["helix_pitch"] > 0 and not s["self_overlap"]


def test_fig3c_is_a_barrel_bent_down_by_the_clamp(steady_summaries):
    s = steady_summaries["fig3c"]
    k1, _ = s["curvature"]
    assert s["width_curvature"] > 0, "the cross-section curls with the top layer outside"
    assert abs(k1) < 0.05 * s["width_curvature"] and abs(s["twist"]) < 0.05 * s["width_curvature"]
    tip_uz = s["tip_displacement"][2]
    assert tip_uz < -1e-3, "the clamp's 3D stress state bends the straight barrel down"


def test_fig4_wetting_bends_the_strip_with_the_top_layer_outside(steady_summaries):
    for name in ("fig4a", "fig4b", "fig4c"):
        s = steady_summaries[name]
        assert s["curvature"][0] + s["width_curvature"] > 0, name


def test_fig5a_is_a_helix_with_a_narrow_pitch(steady_summaries):
    s = steady_summaries["fig5a"]
    k1, _ = s["curvature"]
    assert k1 < 0 and s["twist"] < 0, "drying shortens the top layer across the fibers at 75 deg"
    assert abs(s["twist"]) > 0.05 * abs(k1)
    assert s["turns"] > 1 and not s["self_overlap"]
    assert 0 < s["helix_pitch"] < s["helix_radius"], "a narrow pitch"


def test_fig5b_coils_onto_itself(steady_summaries):
    s = steady_summaries["fig5b"]
    assert s["curvature"][0] < 0
    assert s["turns"] > 1 and s["self_overlap"]


def test_turn_radii_of_a_helix_are_its_radius_and_of_a_spiral_grow_by_its_step_per_turn():
    """turn_radii (shapes.py): the mid-line seen along the axis, each turn's mean distance from the
    best-fitting centre. A helix of radius 2 mm has 2 mm in every turn; a roll whose radius grows
    by one 0.2 mm thickness per turn has turns 0.2 mm apart."""
    import numpy as np

    from hygromorph.shapes import turn_radii

    angle = np.linspace(0.0, 3.5 * 2.0 * np.pi, 2001)
    axis = np.array([0.0, 1.0, 0.0])
    helix = np.column_stack([2e-3 * np.sin(angle), 1e-4 * angle, 2e-3 * (1.0 - np.cos(angle))])
    radii = turn_radii(helix, axis)
    assert len(radii) == 4
    assert np.allclose(radii, 2e-3, rtol=1e-3)
    grow = 3e-3 + 2e-4 * angle / (2.0 * np.pi)
    spiral = np.column_stack([grow * np.sin(angle), np.zeros_like(angle), grow * np.cos(angle)])
    steps = np.diff(turn_radii(spiral, axis)[:3])
    assert np.allclose(steps, 2e-4, rtol=0.05)


def test_closest_turn_distance_of_a_roll_is_its_step_and_of_a_ribbon_helix_the_gap_between_its_edges():
    """closest_turn_distance (shapes.py), which checks the contact's min_gap without using it: the
    smallest distance between two places of the strip's interface at least half a turn apart. A
    roll whose radius grows by 0.2 mm per turn has its turns 0.2 mm apart (to the sampling's chord
    error, about 1 %); a ribbon helix of pitch 6 mm and width 5 mm along its axis has its edges 1 mm
    apart along the axis, 0.953 mm at their closest; with a pitch of 4 mm its turns overlap, and the
    distance is 0 to the chord error."""
    import math

    import numpy as np

    from hygromorph.shapes import closest_turn_distance

    def strip(angle: np.ndarray, radius: np.ndarray, pitch: float, width: float):
        mid = np.column_stack([radius * np.sin(angle), pitch * angle / (2.0 * np.pi), radius * np.cos(angle)])
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(mid, axis=0), axis=1))])
        half_width = np.array([0.0, 0.5 * width, 0.0])
        return arc, mid - half_width, mid, mid + half_width

    angle = np.linspace(0.0, 3.5 * 2.0 * np.pi, 301)
    roll = strip(angle, 3e-3 + 2e-4 * angle / (2.0 * np.pi), 0.0, 5e-3)
    assert math.isclose(closest_turn_distance(*roll, half_turn=math.pi * 3e-3), 2e-4, rel_tol=0.02)
    apart = strip(angle, np.full_like(angle, 3e-3), 6e-3, 5e-3)
    # the two edges' helices, 1 mm apart along the axis at the same angle, come closest a little aside:
    # (g - c d)^2 + (2 R sin(d / 2))^2 at its least over the angle d between them, g = 1 mm, c = 6 mm / 2 pi
    d = np.linspace(-0.5, 0.5, 200001)
    edges = float(np.sqrt(np.min((1e-3 - 6e-3 / (2.0 * np.pi) * d) ** 2 + (2.0 * 3e-3 * np.sin(d / 2.0)) ** 2)))
    assert 0.95e-3 < edges < 0.96e-3
    assert math.isclose(closest_turn_distance(*apart, half_turn=math.pi * 3e-3), edges, rel_tol=1e-3)
    overlapping = strip(angle, np.full_like(angle, 3e-3), 4e-3, 5e-3)
    assert closest_turn_distance(*overlapping, half_turn=math.pi * 3e-3) < 0.02 * 2e-4


def test_with_the_contact_on_self_overlap_is_the_measured_distance_between_turns_not_the_pitch():
    """shapes.self_overlap: without the contact a pitch below the axial width is an overlap (every turn
    at the helix radius); with it the turns lie on one another, and only places half a turn apart
    closer than the layers' thickness less 1 % are."""
    from hygromorph.shapes import self_overlap

    thickness = 2e-4
    pitch_says_overlap = {"self_overlap": True, "closest_turn_distance": 2.1e-4}
    assert self_overlap(pitch_says_overlap, thickness, contact_on=False)
    assert not self_overlap(pitch_says_overlap, thickness, contact_on=True)
    assert self_overlap({"self_overlap": True, "closest_turn_distance": 1.97e-4}, thickness, contact_on=True)
    assert not self_overlap({"self_overlap": False, "closest_turn_distance": 0.0}, thickness, contact_on=True)
