"""The presets keep their promises on every paper scene (issue 22), read from the reference files.

tests/references/converged.csv holds each steady paper scene's converged values (`make accuracy`:
Richardson extrapolation along the length and across the width of a mesh graded towards the
clamp, the ladder `clamp`), and tests/references/presets.csv the outputs of its draft, standard
and fine runs in that study. Promises (estimate.PROMISES): draft within 5 %, standard 1 %, fine
0.3 %, in the largest tip component over |u_tip| and in k1 and the twist over |(k1, k2, tau, k_w)|.
The draft regression references (steady_draft.csv, which `make check` compares runs with) must
keep draft's promise too, and the presets in presets.csv must be the meshes the presets resolve
to today (otherwise the study is stale: rerun `make accuracy`). Runs nothing heavy.
"""
from __future__ import annotations

import math

import pandas as pd
import pytest

from conftest import REFERENCES
from hygromorph.estimate import PROMISES
from hygromorph.estimate_check import errors_against
from hygromorph.mesh import coarsest_element, finest_element, grading_within
from hygromorph.reduced import estimate
from hygromorph.regression import STEADY_SCENES, scene_at
from hygromorph.scene import SceneError, diffusion_length, resolve
from hygromorph.schema import (BARREL_QUALITY, EDGE_ELEMENT, EDGE_GRADING, EDGE_MOST_ACROSS, ELEMENTS_PER_TURN,
                               FRONT_ACROSS, FRONT_CLAMP_GRADING, FRONT_LAYERS, MAX_CLAMP_GRADING, QUALITY)

CONVERGED = pd.read_csv(REFERENCES / "converged.csv")
PRESETS = pd.read_csv(REFERENCES / "presets.csv")
DRAFT = pd.read_csv(REFERENCES / "steady_draft.csv").set_index("scene")
MESH = ("order", "elements_length", "elements_width", "elements_top", "elements_bottom", "clamp_grading",
        "edge_grading", "path_elements_length", "path_elements_width")


def converged(scene: str) -> pd.Series:
    values = CONVERGED[CONVERGED["scene"] == scene].set_index("output")["value"]
    assert not values.empty, f"converged.csv has no values of {scene}: run `make accuracy`"
    return values


def preset_row(study: str, quality: str) -> pd.Series:
    rows = PRESETS[(PRESETS["study"] == study) & (PRESETS["mesh.quality"] == quality)]
    assert len(rows) == 1, f"presets.csv has {len(rows)} {quality} rows of {study}: run `make accuracy`"
    return rows.iloc[0]


# make accuracy's coupled study (the Makefile's accuracy recipe): slow-wetting on a 10 mm x 2 mm
# strip at t = 5 s, while the water still diffuses in (sqrt(D t) = 70 um into 100 um)
COUPLED_STUDY = "slow-wetting-short"
COUPLED_SHORT = ["geometry.length=0.01", "geometry.width=0.002", "load.end_time=5.0"]


# Where a preset does not keep its promise (docs/performance.md, "make accuracy"), with why; the
# test below then checks that it still misses, so that the entry goes when a fix lands.
KNOWN_MISSES: dict[tuple[str, str], str] = {}  # fig4b and fig5b at fine until fine graded its rows towards the edges


def preset_errors(scene: str, quality: str, study: str | None = None) -> dict[str, float]:
    row = preset_row(study or scene, quality)
    assert row["converged"]
    return errors_against(row[["tip_ux_m", "tip_uy_m", "tip_uz_m"]].to_numpy(float), row["curvature_k1_per_m"],
                           row["twist_per_m"], converged(scene))


@pytest.mark.parametrize("quality", tuple(PROMISES))
@pytest.mark.parametrize("scene", STEADY_SCENES)
def test_each_preset_is_within_its_promise_of_the_converged_values(scene: str, quality: str) -> None:
    errors = preset_errors(scene, quality)
    if (scene, quality) in KNOWN_MISSES:
        assert max(errors.values()) > PROMISES[quality], f"{scene} at {quality} keeps its promise now: drop it from KNOWN_MISSES"
    else:
        assert max(errors.values()) <= PROMISES[quality], errors


@pytest.mark.parametrize("quality", tuple(PROMISES))
@pytest.mark.parametrize("scene", STEADY_SCENES)
def test_the_study_ran_the_mesh_each_preset_resolves_to_today(scene: str, quality: str) -> None:
    mesh = scene_at(scene, quality)["mesh"]
    row = preset_row(scene, quality)
    assert {k: float(row[f"mesh.{k}"]) for k in MESH} == {k: float(mesh[k]) for k in MESH}


@pytest.mark.parametrize("quality", tuple(PROMISES))
def test_each_preset_keeps_its_promise_on_a_coupled_transient_while_the_water_diffuses_in(quality: str) -> None:
    errors = preset_errors("slow-wetting", quality, COUPLED_STUDY)
    assert max(errors.values()) <= PROMISES[quality], errors


@pytest.mark.parametrize("quality", tuple(PROMISES))
def test_the_coupled_study_ran_the_mesh_each_preset_resolves_to_today(quality: str) -> None:
    mesh = scene_at("slow-wetting", quality, COUPLED_SHORT)["mesh"]
    row = preset_row(COUPLED_STUDY, quality)
    assert {k: float(row[f"mesh.{k}"]) for k in MESH} == {k: float(mesh[k]) for k in MESH}


def test_a_diffusion_front_inside_the_active_layer_gets_elements_at_every_face_where_water_enters() -> None:
    for quality in PROMISES:
        resolved = scene_at("slow-wetting", quality, COUPLED_SHORT)
        mesh, g = resolved["mesh"], resolved["geometry"]
        front = diffusion_length(resolved)
        assert front == pytest.approx((1e-9 * 5.0) ** 0.5) and front < g["thickness_top"]
        assert mesh["edge_grading"] == EDGE_GRADING and mesh["elements_width"] >= FRONT_ACROSS[quality]
        assert mesh["elements_top"] == max(1, math.ceil(FRONT_LAYERS[quality] * g["thickness_top"] / front))
        assert mesh["clamp_grading"] >= FRONT_CLAMP_GRADING
        # by the scene's own end time (120 s) the water has crossed the layer: the plain preset
        plain = scene_at("slow-wetting", quality)["mesh"]
        steady = scene_at("slow-wetting", quality, ["load.kind='steady'"])["mesh"]
        assert {k: plain[k] for k in MESH} == {k: steady[k] for k in MESH}
    assert [scene_at("slow-wetting", q, COUPLED_SHORT)["mesh"]["elements_top"] for q in PROMISES] == [1, 2, 2]
    # a scene's own gradings stand
    own = scene_at("slow-wetting", "standard", [*COUPLED_SHORT, "mesh.clamp_grading=2.0", "mesh.edge_grading=1.0"])["mesh"]
    assert (own["clamp_grading"], own["edge_grading"], own["elements_width"]) == (2.0, 1.0, QUALITY["standard"]["elements_width"])
    # the quasi-static mode solves no diffusion: no front
    quasi = scene_at("slow-wetting", "standard", [*COUPLED_SHORT, "solver.transient_mode='quasi-static'"])["mesh"]
    assert (quasi["elements_top"], quasi["edge_grading"]) == (1, 1.0)
    # a passive top layer diffuses nothing: the scene's own error, not the rule's
    with pytest.raises(SceneError, match="no active layer"):
        resolve({"layers": {"top": {"model": "passive"}}, "load": {"kind": "transient", "end_time": 1.0}})


def test_a_humidity_cycle_penetrates_by_its_period_over_pi() -> None:
    cycle = scene_at("slow-wetting", "draft", ["load.profile='sine'", "load.period=10.0", "load.end_time=100.0"])
    assert diffusion_length(cycle) == pytest.approx((1e-9 * 10.0 / math.pi) ** 0.5)


@pytest.mark.parametrize("scene", STEADY_SCENES)
def test_the_draft_regression_references_keep_drafts_promise(scene: str) -> None:
    ref = DRAFT.loc[scene]
    errors = errors_against(ref[["tip_ux", "tip_uy", "tip_uz"]].to_numpy(float), ref["k1"], ref["tau"], converged(scene))
    assert max(errors.values()) <= PROMISES["draft"], errors


def test_a_clamp_driven_barrel_gets_graded_elements_and_more_across_the_width() -> None:
    for scene in ("fig3c", "fig4a"):
        for quality, mesh in BARREL_QUALITY.items():
            resolved = scene_at(scene, quality)["mesh"]
            assert {k: resolved[k] for k in mesh} == mesh, (scene, quality)
    # a scene's own grading stands, and the rest of the preset with it
    own = scene_at("fig3c", "standard", ["mesh.clamp_grading=2.0"])["mesh"]
    assert own["clamp_grading"] == 2.0 and own["elements_width"] == QUALITY["standard"]["elements_width"]


def test_fine_grades_other_clamped_strips_as_far_as_their_turns_allow() -> None:
    for scene in ("fig3a", "fig3b", "fig4b", "fig4c", "fig5a", "fig5b"):
        mesh, g = scene_at(scene, "fine")["mesh"], scene_at(scene, "fine")["geometry"]
        turns = estimate(scene_at(scene, "fine"))["turns"]
        largest = coarsest_element(g["length"], mesh["elements_length"], mesh["clamp_grading"])
        assert largest <= g["length"] / turns / ELEMENTS_PER_TURN["fine"] * (1 + 1e-9) or mesh["clamp_grading"] == 1.0
        assert 1.0 <= mesh["clamp_grading"] <= MAX_CLAMP_GRADING
        assert scene_at(scene, "standard")["mesh"]["clamp_grading"] == 1.0
    assert scene_at("fig5b", "fine")["mesh"]["clamp_grading"] == 1.0  # five turns: uniform
    assert scene_at("fig3b", "fine")["mesh"]["clamp_grading"] > 10.0  # 1.7 turns: strongly graded


def test_fine_keeps_the_elements_at_the_free_edges_within_two_strip_thicknesses() -> None:
    for scene in STEADY_SCENES:
        resolved = scene_at(scene, "fine")
        mesh, g = resolved["mesh"], resolved["geometry"]
        edge = finest_element(g["width"] / 2, mesh["elements_width"] // 2, mesh["edge_grading"])
        assert edge <= EDGE_ELEMENT * (g["thickness_top"] + g["thickness_bottom"]) * (1 + 1e-9), scene
        assert mesh["edge_grading"] in (1.0, EDGE_GRADING), scene
        assert scene_at(scene, "standard")["mesh"]["edge_grading"] == 1.0
    # a 5 mm strip of two 100 um layers: 8 across graded 4:1 (the edge element 0.27 mm); a 1 mm
    # strip's 4 across (0.25 mm) and a barrel's 16 (0.31 mm) are fine as they are
    assert {k: scene_at("fig4b", "fine")["mesh"][k] for k in ("elements_width", "edge_grading")} == {
        "elements_width": 8, "edge_grading": EDGE_GRADING}
    assert scene_at("fig5a", "fine")["mesh"]["edge_grading"] == 1.0
    assert scene_at("fig3c", "fine")["mesh"]["edge_grading"] == 1.0
    # a scene's own edge grading stands
    assert scene_at("fig4b", "fine", ["mesh.edge_grading=2.0"])["mesh"]["edge_grading"] == 2.0
    # a strip 250 times wider than thick stops at EDGE_MOST_ACROSS (its edge elements 0.7 mm)
    wide = scene_at("fig4b", "fine", ["geometry.width=0.05"])["mesh"]
    assert (wide["elements_width"], wide["edge_grading"]) == (EDGE_MOST_ACROSS, EDGE_GRADING)


def test_fine_follows_its_load_path_on_standards_mesh() -> None:
    # the path's solution is the error estimate's second one: standard's is in the asymptotic range
    for scene in STEADY_SCENES:
        fine, standard = scene_at(scene, "fine")["mesh"], scene_at(scene, "standard")["mesh"]
        assert (fine["path_elements_length"], fine["path_elements_width"]) == (
            standard["elements_length"], standard["elements_width"]), scene


def test_each_preset_keeps_its_elements_per_turn_along_the_length() -> None:
    for scene in STEADY_SCENES:
        for quality in PROMISES:
            resolved = scene_at(scene, quality)
            turns = estimate(resolved)["turns"] or 0.0
            assert resolved["mesh"]["elements_length"] >= ELEMENTS_PER_TURN[quality] * turns
            assert resolved["mesh"]["elements_length"] >= QUALITY[quality]["elements_length"]
    assert scene_at("fig5b", "draft")["mesh"]["elements_length"] == 25  # 4.96 turns
    assert scene_at("fig3b", "draft")["mesh"]["elements_length"] == 20


def test_the_coarsest_element_of_a_graded_row_and_the_grading_that_bounds_it() -> None:
    assert coarsest_element(1.0, 4, 1.0) == 0.25
    # 1 + 2 + 4 = 7 parts, grading 4: the last is 4/7
    assert coarsest_element(1.0, 3, 4.0) == pytest.approx(4.0 / 7.0)
    g = grading_within(1.0, 40, 0.05, 30.0)
    assert coarsest_element(1.0, 40, g) <= 0.05 < coarsest_element(1.0, 40, g + 0.1)
    assert grading_within(1.0, 40, 0.01, 30.0) == 1.0 and grading_within(1.0, 40, 0.9, 30.0) == 30.0
    assert finest_element(1.0, 3, 4.0) == pytest.approx(1.0 / 7.0)
