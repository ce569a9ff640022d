"""solver.start = "reduced": steady runs start Newton at full load from the reduced model's shape.

The shape (edp/hm_shape_guess.idp) is the helix of hygromorph.reduced's k1 and tau from the
clamp frame, with the cross-section carried by the mid-line frame; a solve from it that does not
converge quickly or ends on another branch falls back to the load path (steady.edp).
"""
from __future__ import annotations

import importlib
import math

import numpy as np
import pandas as pd
import pytest

from conftest import REPO, SMALL_SCENE, run_check
from hygromorph.reduced import rod_position, rod_rotation
from hygromorph.run import guess_arguments, mesh_arguments, run_scene
from hygromorph.scene import freefem_arguments, load_scene_file, resolve, scene_hash
from hygromorph.schema import SCHEMA
from hygromorph.shapes import midline_frame, shape_measures

run_module = importlib.import_module("hygromorph.run")  # hygromorph.run is also the package's run()

import tomllib


def small_scene(**solver) -> dict:
    raw = tomllib.loads(SMALL_SCENE)
    raw.setdefault("solver", {}).update(solver)
    return resolve(raw)


def test_the_default_start_is_the_reduced_model_and_the_path_is_a_scene_of_its_own():
    assert SCHEMA["solver"]["start"].default == "reduced"
    assert guess_arguments(small_scene(start="path")) == []
    assert scene_hash(small_scene(), "x") != scene_hash(small_scene(start="path"), "x"), \
        "runs from the load path, cached before the default changed, are not taken for runs from the guess"


def test_no_guess_is_made_where_the_reduced_model_does_not_apply():
    free = tomllib.loads(SMALL_SCENE)
    free["boundary"] = {"support": "free"}
    assert guess_arguments(resolve(free)) == []


def test_the_driver_passes_the_reduced_estimate_as_guess_flags():
    args = guess_arguments(small_scene(start="reduced"))
    flags = dict(zip(args[::2], map(float, args[1::2])))
    assert set(flags) == {"-hm_guess_k1", "-hm_guess_tau", "-hm_guess_width_curvature", "-hm_guess_clamp_k1",
                          "-hm_guess_clamp_layer", "-hm_guess_stretch"}
    assert flags["-hm_guess_k1"] > 0 and flags["-hm_guess_tau"] < 0  # fibers at 45 deg: a helix


@pytest.mark.cost(1)
def test_the_guess_reproduces_the_requested_k1_tau_and_clamped_helix_on_the_strip(tmp_path):
    """Geometry of the mapping: the guess's mid-line, measured as shapes.py measures a run's, has the k1 and
    tau asked for, and its tip is the clamped helix's (reduced.rod_position); the clamp stays put."""
    scene = small_scene()
    k1, tau, stretch, L = 180.0, -120.0, 1.01, scene["geometry"]["length"]
    guess = {"k1": k1, "tau": tau, "width_curvature": 0.0, "clamp_k1": k1, "clamp_layer": 0.0, "stretch": stretch}
    args = (freefem_arguments(scene) + mesh_arguments(scene, "steady", tmp_path) + ["-hm_output_dir", str(tmp_path)]
            + [a for name, v in guess.items() for a in (f"-hm_guess_{name}", repr(v))] + ["-hm_guess_only", "1"])
    run_check("steady.edp", args, tmp_path)
    lines = pd.read_csv(tmp_path / "lines.csv")
    measures = shape_measures(midline_frame(lines))
    assert measures["k1"] == pytest.approx(k1, rel=2e-3)
    assert measures["tau"] == pytest.approx(tau, rel=2e-3)
    tip = lines[["x_mid", "y_mid", "z_mid"]].to_numpy()[-1]
    assert np.allclose(tip, stretch * rod_position((k1, 0.0, tau), L), rtol=0, atol=1e-6 * L)
    assert np.allclose(lines[["x_mid", "y_mid", "z_mid"]].to_numpy()[0], 0.0, atol=1e-12)
    # the edges: the cross-section is carried by the frame (d1 = the rotated y axis)
    edge = lines[["x_plus", "y_plus", "z_plus"]].to_numpy()[-1] - tip
    W = scene["geometry"]["width"]
    assert np.allclose(edge, 0.5 * W * rod_rotation((k1, 0.0, tau), L)[:, 1], atol=1e-6 * W)
    result = dict(pd.read_csv(tmp_path / "guess.csv").itertuples(index=False, name=None))
    assert result["min_det_F"] > 0.5  # the mapped strip is not inverted anywhere


def _run(tmp_path, name, scene):
    summary = run_scene(scene, (tmp_path / name).resolve(), render=False)
    assert summary["converged"], summary.get("error")
    return summary


@pytest.fixture(scope="module")
def small_path(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("predictor"), "path", small_scene(start="path"))


def _same_tip(a, b, rel=1e-6):
    a, b = np.array(a["tip_displacement"]), np.array(b["tip_displacement"])
    return np.linalg.norm(a - b) <= rel * np.linalg.norm(b)


@pytest.mark.cost(4)
def test_a_run_from_the_reduced_shape_reaches_the_paths_tip_in_fewer_iterations(tmp_path, small_path):
    reduced = _run(tmp_path, "reduced", small_scene(start="reduced"))
    assert reduced["start_used"] == "reduced" and small_path["start_used"] == "path"
    assert reduced["newton_iterations_guess"] == reduced["newton_iterations"] > 0
    assert reduced["newton_iterations"] < small_path["newton_iterations"]
    assert _same_tip(reduced, small_path), (reduced["tip_displacement"], small_path["tip_displacement"])


@pytest.mark.cost(3)
def test_a_poor_guess_falls_back_to_the_path_reaches_its_tip_and_summary_records_the_fallback(tmp_path, small_path,
                                                                                               monkeypatch):
    """A guess rolled the wrong way (k1 and tau reversed): the attempt either fails or ends far from the
    guess, the branch check rejects it, and the load path gives the path's answer."""
    flipped = ("-hm_guess_k1", "-hm_guess_tau", "-hm_guess_clamp_k1")

    def reversed_guess(scene):
        args = guess_arguments(scene)
        return [x for flag, v in zip(args[::2], args[1::2]) for x in (flag, repr(-float(v)) if flag in flipped else v)]

    monkeypatch.setattr(run_module, "guess_arguments", reversed_guess)
    fallback = _run(tmp_path, "fallback", small_scene(start="reduced"))
    assert fallback["start_used"] == "path"
    assert fallback["newton_iterations_guess"] > 0
    assert fallback["newton_iterations"] >= small_path["newton_iterations"] + fallback["newton_iterations_guess"] - 2
    guess = fallback["guess"]
    assert math.copysign(1, guess["curvature"]) != math.copysign(1, small_path["curvature"][0])
    assert _same_tip(fallback, small_path), (fallback["tip_displacement"], small_path["tip_displacement"])


# newton.csv's step length in the row of a line search that found no step (six halvings, hm_newton.idp)
FAILED_SEARCH = 2.0 ** -7


@pytest.mark.cost(40)
def test_a_guess_whose_first_direction_finds_no_descent_is_retried_damped_and_kept(tmp_path):
    """Fig. 4(b)'s wide strip with its fibres at 60 deg: at the reduced model's shape the tangent is nearly
    singular, and the first Newton direction (a correction of some 10 000 H) finds no step length that
    lowers the energy or the residual. The attempt retries it from the damped tangent (hm_newton.idp),
    converges and keeps its start, and ends at the load path's tip; without the retry it gave up at once
    and followed the path (14 against 1 + 31 iterations, 24 Dec)."""
    raw = load_scene_file(REPO / "cases" / "fig4b.toml")
    raw["layers"]["top"]["fiber_angle"] = 60.0
    raw["mesh"] = {"quality": "draft"}
    reduced = _run(tmp_path, "reduced", resolve(raw))
    raw["solver"] = {**raw.get("solver", {}), "start": "path"}
    path = _run(tmp_path, "path", resolve(raw))
    guess_rows = pd.read_csv(tmp_path / "reduced" / "newton.csv").query("stage == 'guess' and iteration > 0")
    assert (guess_rows["step_length"] == FAILED_SEARCH).any(), "every direction found a descent: not the case tested"
    assert reduced["start_used"] == "reduced"
    assert reduced["newton_iterations"] < path["newton_iterations"]
    assert _same_tip(reduced, path), (reduced["tip_displacement"], path["tip_displacement"])


def test_a_scene_the_reduced_model_cannot_estimate_follows_the_path_without_a_guess(monkeypatch):
    import hygromorph.reduced as reduced

    def fails(scene):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(reduced, "estimate", fails)
    assert guess_arguments(small_scene()) == []
