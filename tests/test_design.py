"""Inverse design (`hygromorph design`, hygromorph.design.run_design): targets -> scene values.

On the reduced model alone (no FreeFEM, seconds): a target the reduced model produced at known
values is recovered, an unreachable target ends with exit code 3 and the nearest shape and its
values, bad input exits 2 before anything is written, and the 3D stage's secant steps converge
on a stand-in "3D model" that the reduced model is 10-20 % off. With FreeFEM: a 12 mm strip
at draft quality (fig5a's drying, theta = 60 deg, W = 1.5 mm, one run ~12 CPU s) is run once;
a design aiming at its 3D pitch and radius recovers theta within 1 deg and W within 5 %, and
run again it reads its finished points and runs nothing.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import REPO
from hygromorph.api import Scene, run
from hygromorph.cli import main
from hygromorph.design import (OUTPUTS, Iterate, TargetUnreachable, correct_3d, make_problem, output_column,
                               outputs_of, parse_targets, parse_vary, reduced_outputs, run_design, search_reduced)
from hygromorph.reduced import estimate
from hygromorph.scene import apply_overrides, load_scene_file, resolve

FIG5A = REPO / "cases" / "fig5a.toml"
STRIP = ["geometry.length=0.012"]  # a short strip: 0.9 turns, one draft run ~12 CPU s
VARY = {"layers.top.fiber_angle": (40.0, 80.0), "geometry.width": (0.001, 0.002)}
VARY_ARGS = ["--vary", "layers.top.fiber_angle=40:80", "--vary", "geometry.width=0.001:0.002"]


def reduced_shape(theta: float, width: float) -> dict:
    raw = apply_overrides(load_scene_file(FIG5A), [*STRIP, 'mesh.quality="draft"', f"layers.top.fiber_angle={theta}",
                                                   f"geometry.width={width}"])
    return estimate(resolve(raw))


# ---------------------------------------------------------------- the reduced model alone


def test_an_output_is_named_by_its_table_column_its_summary_key_or_a_vector_component():
    assert output_column("helix_pitch") == output_column("helix_pitch_m") == "helix_pitch_m"
    assert output_column("curvature[0]") == output_column("curvature_k1_per_m") == "curvature_k1_per_m"
    assert output_column("tip_displacement[2]") == output_column("tip_uz") == "tip_uz_m"
    assert output_column("twist") == "twist_per_m" and output_column("turns") == "turns"
    summary = {"curvature": [-400.0, 1.0], "tip_displacement": [1.0, 2.0, 3.0], "helix_pitch": None, "turns": 0.5}
    outputs = outputs_of(summary)
    assert set(outputs) == set(OUTPUTS) and outputs["curvature_k2_per_m"] == 1.0 and outputs["tip_uz_m"] == 3.0
    assert math.isnan(outputs["helix_pitch_m"]) and outputs["turns"] == 0.5


def test_the_reduced_search_recovers_the_values_that_produced_a_reduced_target(tmp_path):
    shape = reduced_shape(52.0, 0.0013)
    out = tmp_path / "design"
    table = run_design(FIG5A, {"helix_pitch": shape["helix_pitch"], "helix_radius": shape["helix_radius"]}, VARY, out,
                       overrides=STRIP, quality="draft", max_runs=0)
    result = table.attrs["design"]
    assert result["status"] == "reached" and result["runs_3d"] == 0
    assert abs(result["answer"]["layers.top.fiber_angle"] - 52.0) < 0.05
    assert abs(result["answer"]["geometry.width"] / 0.0013 - 1) < 0.005
    assert set(table["stage"]) == {"reduced"} and table["max_error"].iloc[-1] < 1e-4
    assert (out / "design.csv").exists() and (out / "design.png").exists()
    assert json.loads((out / "design.json").read_text())["answer"] == result["answer"]
    assert not [p for p in out.iterdir() if p.is_dir()]  # no 3D run


def test_an_unreachable_target_exits_3_with_the_nearest_shape_and_its_values(tmp_path, capsys):
    args = ["design", str(FIG5A), "--set", STRIP[0], "--quality", "draft", "--target", "helix_pitch=0.02",
            "--target", "helix_radius=0.0021", *VARY_ARGS, "--out", str(tmp_path / "d"), "--max-runs", "0"]
    assert main(args) == 3
    err = capsys.readouterr().err
    assert "cannot reach the targets" in err and "nearest reachable shape helix_pitch_m = 0.00928" in err, err
    assert "layers.top.fiber_angle=40, geometry.width=0.002" in err and "at its lower bound" in err, err
    with pytest.raises(TargetUnreachable) as caught:
        run_design(FIG5A, ["helix_pitch=0.02", "helix_radius=0.0021"], VARY, tmp_path / "api", overrides=STRIP,
                   quality="draft", max_runs=0)
    assert caught.value.nearest["answer"] == {"layers.top.fiber_angle": 40.0, "geometry.width": 0.002}
    assert caught.value.nearest["status"] == "unreachable" and len(caught.value.table) >= 1


@pytest.mark.parametrize("args,named", [
    (["--target", "helix_pich=0.002", *VARY_ARGS], "did you mean 'helix_pitch'"),
    (["--target", "helix_pitch", *VARY_ARGS], "a target reads NAME=VALUE"),
    (["--target", "helix_pitch=0.002", "--vary", "geometry.width=0.001"], "a varied key reads KEY=LO:HI"),
    (["--target", "helix_pitch=0.002", "--vary", "geometry.width=0.002:0.001"], "LO = 0.002 is not below HI = 0.001"),
    (["--target", "helix_pitch=0.002", "--vary", "geometry.widht=0.001:0.002"], "did you mean 'width'"),
    (["--target", "helix_pitch=0.002", "--vary", "solver.max_steps=100:200"], "not a real-valued scene key"),
    (["--target", "helix_pitch=0.002", "--vary", "geometry.width=-1:0.002"], "geometry.width: -1.0 is out of range"),
])
def test_bad_input_exits_2_naming_what_to_change_before_anything_is_written(tmp_path, capsys, args, named):
    assert main(["design", str(FIG5A), "--out", str(tmp_path / "d"), *args]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


class StandIn3D:
    """In place of Runs3D: a "3D model" that is the reduced one with its pitch 20 % low and its
    radius 10 % high, counted as the design counts its 3D runs."""

    def __init__(self, problem):
        self.problem, self.count, self.ran, self.seen = problem, 0, 0, set()

    def __call__(self, xs, stage):
        done = []
        for x in xs:
            key = tuple(x)
            self.count += key not in self.seen
            self.seen.add(key)
            outputs = reduced_outputs(self.problem, x)
            outputs["helix_pitch_m"] *= 0.8
            outputs["helix_radius_m"] *= 1.1
            done.append(Iterate(stage, x, outputs, self.problem.residual(outputs)))
        return done


def test_secant_steps_from_the_reduced_answer_converge_on_a_model_it_is_off_by_20_percent():
    shape = reduced_shape(62.0, 0.0016)
    targets = parse_targets([f"helix_pitch={0.8 * shape['helix_pitch']}", f"helix_radius={1.1 * shape['helix_radius']}"])
    problem = make_problem(load_scene_file(FIG5A), targets, parse_vary(VARY_ARGS[1::2]), STRIP, "draft", tol=1e-3)
    status, history = correct_3d(problem, search_reduced(problem), StandIn3D(problem), 8, lambda text: None)
    assert status == "reached" and len(history) <= 6, [(list(it.x), list(it.r)) for it in history]
    assert np.abs(history[-1].x - [62.0, 0.0016]).max() / 62.0 < 0.01


# ---------------------------------------------------------------- with FreeFEM


@pytest.fixture(scope="module")
def known_strip(tmp_path_factory):
    """The 3D pitch and radius of the strip at theta = 60 deg, W = 1.5 mm (one draft run)."""
    scene = Scene.load(FIG5A).set("geometry.length", 0.012).set("layers.top.fiber_angle", 60.0).set("geometry.width", 0.0015)
    result = run(scene, tmp_path_factory.mktemp("known") / "run", quality="draft", render=False)
    return result.summary


@pytest.mark.cost(75)  # CPU s: the known strip and five design runs of ~12 s each (18 Dec)
def test_a_design_recovers_theta_and_width_of_a_strip_from_its_own_3d_pitch_and_radius(known_strip, tmp_path):
    targets = {"helix_pitch": known_strip["helix_pitch"], "helix_radius": known_strip["helix_radius"]}
    out = tmp_path / "design"
    # 0.5 %: the radius moves by only 0.4 % per degree of theta here, so 1 % would leave theta 2 deg loose
    kwargs = dict(overrides=STRIP, quality="draft", tol=0.005, max_runs=6, jobs=1, render=False)
    table = run_design(FIG5A, targets, VARY, out, **kwargs)
    result = table.attrs["design"]
    assert result["status"] == "reached", result
    assert abs(result["answer"]["layers.top.fiber_angle"] - 60.0) < 1.0
    assert abs(result["answer"]["geometry.width"] / 0.0015 - 1) < 0.05
    three_d = table[table["stage"] == "3d"]
    assert result["runs_3d"] == result["runs_3d_now"] == len(three_d) <= 6  # 5 on 18 Dec
    assert all((out / folder / "summary.json").exists() for folder in three_d["folder"])
    assert [p["folder"] for p in json.loads((out / "sweep.json").read_text())["points"]] == list(three_d["folder"])
    assert three_d["max_error"].iloc[-1] <= 0.005 < three_d["max_error"].iloc[0]  # the 3D steps did the last part
    again = run_design(FIG5A, targets, VARY, out, **kwargs)  # resumes from the finished points: nothing runs
    assert again.attrs["design"]["runs_3d_now"] == 0 and again.attrs["design"]["answer"] == result["answer"]
