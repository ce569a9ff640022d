"""The cost of the coupled transient solver (hm_coupled.idp, transient.edp): its Newton corrections
are solved through the Schur complement on mu (LDL^T of the u-u block, GMRES on the mu unknowns)
without falling back on the LU of the block matrix, and a ramp's run saves output.frames states
over the ramp, then states at doubling times while it settles, not one per step."""
from __future__ import annotations

import pandas as pd
import pytest

from hygromorph.run import read_result, run_scene
from hygromorph.scene import resolve

# The 10 mm strip of tests/test_transient.py, run to 4 s: after the 2 s ramp the steps grow past
# the frame spacing (2 s / 3).
SCENE = {
    "name": "coupled-cost",
    "geometry": {"length": 0.01, "width": 0.002},
    "layers": {"top": {"model": "active", "fiber_angle": 45.0, "diffusivity": 1e-9}},
    "load": {"kind": "transient", "profile": "ramp", "ramp_time": 2.0, "mu_ext": -60.0, "end_time": 4.0},
    "solver": {"initial_time_step": 0.02, "time_tolerance": 1e-2, "transient_mode": "coupled"},
    "mesh": {"quality": "custom", "elements_length": 6, "elements_width": 2, "elements_top": 2,
             "elements_bottom": 1, "order": 2},
    "output": {"frames": 4},
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("coupled-cost")
    summary = run_scene(resolve(SCENE), out, render=False)
    return summary, out


def test_newton_corrections_take_the_schur_complement_without_falling_back_on_the_lu(run):
    summary, out = run
    assert summary["converged"]
    result = read_result(out / "raw" / "result.csv")
    assert result["schur_gmres_products"] > 0 and result["schur_fallbacks"] == 0


def test_frames_are_spread_over_the_ramp_then_at_doubling_times(run):
    summary, out = run
    frames = pd.read_csv(out / "series.csv")
    history = pd.read_csv(out / "history.csv")
    ramp = SCENE["load"]["ramp_time"]
    after_ramp = history[history["t"] > ramp + 1e-9]
    assert len(after_ramp) >= 2, "the run needs several steps after the ramp for this test"
    assert (frames["t"] <= ramp + 1e-9).sum() <= SCENE["output"]["frames"]
    late = frames["t"][frames["t"] > ramp + 1e-9].to_numpy()
    assert len(late) < len(after_ramp), "not a frame per step after the ramp"
    previous = frames["t"][frames["t"] <= ramp + 1e-9].iloc[-1]
    for t in late[:-1]:
        assert t >= 2 * previous - 1e-9, (list(frames["t"]), "frames at doubling times")
        previous = t
    assert frames["t"].iloc[-1] == pytest.approx(history["t"].iloc[-1]), "the last state is a frame"
