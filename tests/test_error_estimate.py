"""Every run states its own discretisation error (summary.json's error_estimate, estimate.py).

A nested run (the load path on a coarser mesh, one full-load solve on the scene's mesh) has two
converged full-load solutions; Richardson's extrapolation of the pair, with the effective orders
of estimate.ORDERS, is its estimate. A run on one mesh says that it has none, and why. An estimate
above the preset's promise is a warning that names the quality to choose.
The real runs are 10 mm strips on a few elements (seconds each).
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import hygromorph
from hygromorph.estimate import (ORDERS, PROMISES, SWEEP_COLUMNS, error_estimate, promise_warning, refinement_ratio,
                                 richardson)
from hygromorph.run import summarize
from hygromorph.scene import apply_overrides, load_scene_file, resolve
from hygromorph.shapes import midline_frame, shape_measures
from hygromorph.sweep import summary_columns
from conftest import REPO

CASES = REPO / "cases"


def scene_at(*overrides: str, name: str = "fig3b") -> dict:
    return resolve(apply_overrides(load_scene_file(CASES / f"{name}.toml"), list(overrides)))


# ---------------------------------------------------------------- the arithmetic


def test_richardson_recovers_the_error_of_a_value_that_converges_at_the_order_used():
    exact, constant, p = 2.5, 0.3, 2.3
    value = lambda h: exact + constant * h ** p  # noqa: E731
    for r in (2.0, math.sqrt(8.0)):
        assert richardson(value(1.0), value(r), r, p) == pytest.approx(value(1.0) - exact, rel=1e-12)
    # components of a vector each get their own, with the sign of final - exact
    final, path = np.array([1.0, -2.0, 0.5]), np.array([1.3, -2.6, 0.5])
    assert richardson(final, path, 2.0, 1.0) == pytest.approx([0.3, -0.6, 0.0])


def test_the_ratio_is_that_of_the_in_plane_cell_sizes_of_the_path_and_final_meshes():
    assert refinement_ratio(scene_at('mesh.quality="standard"')) == pytest.approx(2.0)  # 20 x 2 -> 40 x 4
    assert refinement_ratio(scene_at('mesh.quality="fine"')) == pytest.approx(2.0)  # 40 x 4 -> 80 x 8 (5 mm wide)
    assert refinement_ratio(scene_at('mesh.quality="draft"')) is None  # one mesh
    assert refinement_ratio(scene_at('mesh.quality="custom"', "mesh.order=3", "mesh.elements_length=10",
                                     "mesh.elements_width=2", "mesh.refine=2")) == 2.0


def standard_summary(tip, k1, tau, k2=0.0) -> dict:
    return {"converged": True, "tip_displacement": list(tip), "curvature": [k1, k2], "twist": tau, "path_dofs": 8967}


def test_the_estimate_of_a_nested_run_applies_the_orders_and_measures_as_the_promises_do():
    scene = scene_at('mesh.quality="standard"')
    final = standard_summary([-0.030, -0.026, -0.013], 148.0, -146.0)
    path = {"tip_displacement": [-0.031, -0.026, -0.015], "curvature": [147.0, 0.0], "twist": -145.0}
    e = error_estimate(scene, "steady", final, path)
    assert e["method"] == "richardson" and e["reason"] is None and e["refinement_ratio"] == 2.0
    assert e["orders"] == ORDERS and e["quality"] == "standard" and e["promise"] == PROMISES["standard"] == 0.01
    tip_error = (np.array(path["tip_displacement"]) - final["tip_displacement"]) / (2 ** ORDERS["tip_displacement"] - 1)
    assert e["tip_displacement"] == pytest.approx(tip_error)
    assert e["tip_displacement_norm"] == pytest.approx(np.linalg.norm(tip_error))
    assert e["curvature_k1"] == pytest.approx((147.0 - 148.0) / (2 ** ORDERS["curvature_k1"] - 1))
    assert e["twist"] == pytest.approx((-145.0 - -146.0) / (2 ** ORDERS["twist"] - 1))
    # relative as `make accuracy` and the promises count: the largest tip component over |tip|,
    # k1 and twist over |(k1, k2, tau)|
    kappa = math.hypot(148.0, 146.0)
    tip_size = np.linalg.norm(final["tip_displacement"])
    assert e["relative"]["tip_displacement"] == pytest.approx(np.abs(tip_error).max() / tip_size)
    assert e["relative"]["curvature_k1"] == pytest.approx(abs(e["curvature_k1"]) / kappa)
    assert e["relative"]["twist"] == pytest.approx(abs(e["twist"]) / kappa)
    assert e["largest_relative"] == max(e["relative"].values())
    assert e["path"]["tip_displacement"] == path["tip_displacement"] and e["path"]["dofs"] == 8967


def test_a_run_on_one_mesh_has_no_estimate_and_says_why():
    final = standard_summary([-0.03, -0.026, -0.013], 148.0, -146.0)
    for scene, mode, says in ((scene_at('mesh.quality="draft"'), "steady", "standard and fine presets state their error"),
                              (scene_at(name="fig6"), "quasi-static", "solves on the scene's mesh throughout"),
                              (scene_at(name="fig6"), "coupled", "solves on the scene's mesh throughout")):
        e = error_estimate(scene, mode, final, None)
        assert e["method"] is None and says in e["reason"], e["reason"]
        assert all(e[k] is None for k in ("tip_displacement", "tip_displacement_norm", "curvature_k1", "twist",
                                          "relative", "largest_relative"))
        assert promise_warning(e, scene) is None
    # nested, but nothing to compare: not converged, or the final solve followed its own load path
    scene = scene_at('mesh.quality="standard"')
    assert error_estimate(scene, "steady", {**final, "converged": False}, None)["reason"] == "the run did not converge"
    assert "own load path" in error_estimate(scene, "steady", final, None)["reason"]


# ---------------------------------------------------------------- the warning


def summary_of(scene: dict, tip, path_tip) -> dict:
    """summarize() of a synthetic converged nested run (result.csv's rows, the shape's measures)."""
    result = {"converged": 1, "load_fraction": 1.0, "tip_ux": tip[0], "tip_uy": tip[1], "tip_uz": tip[2], "dofs": 33033,
              "path_dofs": 8967, "nested": 1}
    measures = {"k1": 148.0, "k2": 0.0, "tau": -146.0, "width_curvature": 145.0, "helix_radius": 3.4e-3,
                "helix_pitch": 2.1e-2, "turns": 1.6, "axial_width": 3.5e-3, "self_overlap": False}
    path = {"tip_displacement": path_tip, "curvature": [147.9, 0.0], "twist": -145.9}
    return summarize(scene, result, measures, {"hash": "h", "returncode": 0, "error": "", "wall_s": 1.0,
                                               "freefem_version": "4.9"}, "steady", path)


def test_an_estimate_above_the_presets_promise_is_a_warning_naming_the_quality_to_choose():
    tip = [-0.030, -0.026, -0.013]
    standard = summary_of(scene_at('mesh.quality="standard"'), tip, [-0.032, -0.026, -0.016])  # ~1.8 % of |tip|
    assert standard["error_estimate"]["largest_relative"] > 0.01
    assert len(standard["warnings"]) == 1 and "standard preset's promise of 1 %" in standard["warnings"][0]
    assert 'mesh.quality = "fine"' in standard["warnings"][0] and "tip_displacement" in standard["warnings"][0]
    # fine has no finer preset: more elements along the length, about as many as the order says
    fine = summary_of(scene_at('mesh.quality="fine"'), tip, [-0.032, -0.026, -0.016])
    assert "fine preset's promise of 0.3 %" in fine["warnings"][0] and 'mesh.quality = "custom"' in fine["warnings"][0]
    # within the promise, or a custom mesh (no promise): no warning
    assert "warnings" not in summary_of(scene_at('mesh.quality="standard"'), tip, [-0.0301, -0.026, -0.0131])
    custom = scene_at("geometry.length=0.01", 'mesh.quality="custom"', "mesh.order=3", "mesh.elements_length=10",
                      "mesh.elements_width=2", "mesh.path_elements_length=5", "mesh.path_elements_width=2")
    assert "warnings" not in summary_of(custom, tip, [-0.032, -0.026, -0.016])


# ---------------------------------------------------------------- real runs


@pytest.fixture(scope="module")
def nested_and_path_mesh(tmp_path_factory):
    """fig3b on a 10 mm strip: nested (path on 5 x 2, P3, then 10 x 2), and the same scene on 5 x 2 alone."""
    tmp = tmp_path_factory.mktemp("estimate")
    base = (hygromorph.Scene.load(CASES / "fig3b.toml").set("geometry.length", 0.01).set("mesh.quality", "custom")
            .set("mesh.order", 3).set("mesh.elements_width", 2))
    nested = hygromorph.run(base.set("mesh.elements_length", 10).set("mesh.path_elements_length", 5)
                            .set("mesh.path_elements_width", 2), out=tmp / "nested", render=False)
    single = hygromorph.run(base.set("mesh.elements_length", 5), out=tmp / "path-mesh", render=False)
    return nested, single


@pytest.mark.cost(12)
def test_a_nested_run_writes_its_path_outputs_and_a_finite_estimate_from_them(nested_and_path_mesh):
    nested, single = nested_and_path_mesh
    s, raw = nested.summary, nested.folder / "raw"
    e = s["error_estimate"]
    assert s["nested"] == 1 and e["method"] == "richardson" and e["refinement_ratio"] == pytest.approx(math.sqrt(2))
    values = [*e["tip_displacement"], e["tip_displacement_norm"], e["curvature_k1"], e["twist"], *e["relative"].values()]
    assert all(math.isfinite(v) for v in values) and e["tip_displacement_norm"] > 0
    # the path stage's outputs: its mid-line (lines_path.csv, as lines.csv) and its tip (result.csv)
    lines_path = pd.read_csv(raw / "lines_path.csv")
    assert list(lines_path.columns) == list(pd.read_csv(raw / "lines.csv").columns)
    result = pd.read_csv(raw / "result.csv").set_index("name")["value"]
    assert e["path"]["tip_displacement"] == pytest.approx([result[f"path_tip_u{a}"] for a in "xyz"], rel=1e-12)
    assert e["path"]["dofs"] == s["path_dofs"] < s["dofs"]
    # measured as the final values are (shapes.py), and extrapolated with the table's orders
    path = shape_measures(midline_frame(lines_path))
    assert e["path"]["curvature"][0] == pytest.approx(path["k1"], rel=1e-12)
    assert e["path"]["twist"] == pytest.approx(path["tau"], rel=1e-12)
    d = math.sqrt(2) ** np.array([ORDERS["tip_displacement"], ORDERS["curvature_k1"], ORDERS["twist"]]) - 1
    tip_difference = np.array(e["path"]["tip_displacement"]) - s["tip_displacement"]
    assert e["tip_displacement"] == pytest.approx(tip_difference / d[0])
    assert e["curvature_k1"] == pytest.approx((path["k1"] - s["curvature"][0]) / d[1])
    assert e["twist"] == pytest.approx((path["tau"] - s["twist"]) / d[2])
    # the path's solution is that of the scene on the path's mesh alone
    assert e["path"]["tip_displacement"] == pytest.approx(single.summary["tip_displacement"], rel=1e-6, abs=1e-9)


@pytest.mark.cost(12)
def test_a_run_on_one_mesh_states_that_it_has_no_estimate(nested_and_path_mesh):
    _, single = nested_and_path_mesh
    e = single.summary["error_estimate"]
    assert single.summary["nested"] == 0 and e["method"] is None and e["tip_displacement"] is None
    assert "mesh.path_elements_length" in e["reason"]
    assert not (single.folder / "raw" / "lines_path.csv").exists()
    assert "path_tip_ux" not in pd.read_csv(single.folder / "raw" / "result.csv")["name"].tolist()


@pytest.mark.cost(12)
def test_show_prints_the_estimate_beside_each_value_and_sweep_rows_carry_it(nested_and_path_mesh):
    nested, single = nested_and_path_mesh
    show = subprocess.run([sys.executable, "-m", "hygromorph", "show", str(nested.folder)], capture_output=True,
                          text=True, check=True).stdout
    lines = {line.split()[0]: line for line in show.splitlines() if line.startswith("  ")}
    e = nested.summary["error_estimate"]
    assert f"+- {1e3 * e['tip_displacement_norm']:.2g}" in lines["tip_displacement"]  # mm, as the value
    assert f"+- {abs(e['curvature_k1']):.2g} (k1)" in lines["curvature"] and f"+- {abs(e['twist']):.2g}" in lines["twist"]
    assert "richardson: largest" in lines["error_estimate"]
    no_estimate = subprocess.run([sys.executable, "-m", "hygromorph", "show", str(single.folder)], capture_output=True,
                                 text=True, check=True).stdout
    assert "+-" not in no_estimate and "error_estimate" in no_estimate and "none: " in no_estimate
    row = summary_columns(nested.summary)
    assert set(SWEEP_COLUMNS) <= set(row) and row["tip_ux_error_m"] == e["tip_displacement"][0]
    assert row["error_estimate_relative"] == e["largest_relative"]
    assert all(summary_columns(single.summary)[c] is None for c in SWEEP_COLUMNS)


@pytest.mark.cost(12)
def test_the_check_against_converged_values_finds_ratio_one_where_the_reference_is_the_extrapolation(
        nested_and_path_mesh, tmp_path):
    from hygromorph.estimate_check import against_converged, markdown

    nested, single = nested_and_path_mesh
    s, e = nested.summary, nested.summary["error_estimate"]
    extrapolated = {"tip_ux_m": s["tip_displacement"][0] - e["tip_displacement"][0],
                    "tip_uy_m": s["tip_displacement"][1] - e["tip_displacement"][1],
                    "tip_uz_m": s["tip_displacement"][2] - e["tip_displacement"][2],
                    "curvature_k1_per_m": s["curvature"][0] - e["curvature_k1"], "curvature_k2_per_m": s["curvature"][1],
                    "twist_per_m": s["twist"] - e["twist"], "width_curvature_per_m": s["width_curvature"]}
    converged = tmp_path / "converged.csv"
    pd.DataFrame([{"scene": s["scene"], "output": k, "value": v, "method": "converged estimate"}
                  for k, v in extrapolated.items()]).to_csv(converged, index=False)
    table = against_converged([nested.folder, single.folder], converged)
    ratios = table[table["folder"] == str(nested.folder)].set_index("output")["ratio"]
    # 1 up to the scales: the true error's are the reference's sizes, the estimate's the run's
    assert ratios.to_dict() == pytest.approx({"tip_displacement": 1.0, "curvature_k1": 1.0, "twist": 1.0}, rel=0.02)
    text = markdown(table)
    assert text.count("\n| fig3b | custom |") == 2 and "none / " in text  # the single-mesh run: its true error only
