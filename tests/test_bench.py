"""The benchmark and hard-case tables are computed as their docstrings say (no FreeFEM needed)."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from hygromorph.bench import Level, level_row, power_law
from hygromorph.hard import moved


def test_power_law_recovers_exponent_and_prefactor():
    dofs = np.array([1e4, 3e4, 1e5, 4e5])
    exponent, prefactor = power_law(dofs, 2e-6 * dofs ** 1.3)
    assert exponent == pytest.approx(1.3) and prefactor == pytest.approx(2e-6)
    assert math.isnan(power_law(dofs[:1], dofs[:1])[0])  # one point fits nothing


def test_level_row_measures_the_final_level_of_a_nested_run(tmp_path):
    timings = {"path": {"assembly_cpu_s": 99.0, "tangent_assemblies": 1},
               "final": {"residual_cpu_s": 1.0, "residual_evaluations": 10, "assembly_cpu_s": 8.0,
                         "tangent_assemblies": 4, "factorization_cpu_s": 16.0, "chord_solve_cpu_s": 1.0,
                         "chord_solves": 1, "tangent_nnz": 1234}}
    (tmp_path / "summary.json").write_text(json.dumps({
        "converged": True, "nested": 1, "dofs": 50000, "timings": timings, "newton_iterations_path": 30,
        "newton_iterations_final": 5, "load_steps": 9, "rejected_steps": 1, "wall_s": 60.0}))
    (tmp_path / "point.json").write_text(json.dumps({"peak_rss_bytes": 500 * 2**20}))
    row = level_row(Level("fig3a", 2, 40, 4, 1, refine=2), tmp_path)
    assert row["mesh"] == "40x4x(1+1) split 2" and row["nnz"] == 1234
    assert row["assembly_s"] == 2.0 and row["factorization_s"] == 4.0 and row["assembly_over_factorization"] == 0.5
    assert row["residual_s"] == 0.1
    assert row["time_per_newton_s"] == pytest.approx((8 + 16 + 1 + 1) / 5)
    assert row["peak_rss_mb"] == 500 and row["mb_per_kdof"] == 10
    assert level_row(Level("fig3a", 2, 40, 4, 1), tmp_path / "missing") is None


def _levels(rows: list[tuple[str, str, bool, float, float]]) -> pd.DataFrame:
    return pd.DataFrame([{"case": case, "quality": quality, "converged": converged, "tip_ux_m": ux, "tip_uy_m": 0.0,
                          "tip_uz_m": 1.0, "turns": turns, "moved": math.nan, "turns_moved": math.nan}
                         for case, quality, converged, ux, turns in rows])


def test_moved_is_the_tip_distance_to_the_finest_level_relative_to_its_size():
    table = _levels([("a", "draft", True, 0.0, 2.0), ("a", "standard", True, 0.0, 2.0),
                     ("b", "draft", True, 1.0, 2.0), ("b", "standard", False, 9.0, 2.0)])
    table.loc[0, "tip_uz_m"] = 1.1
    out = moved(table, ["draft", "standard"]).set_index(["case", "quality"])["moved"]
    assert out[("a", "draft")] == pytest.approx(0.1) and math.isnan(out[("a", "standard")])
    assert math.isnan(out[("b", "draft")])  # against a finer level that did not converge: unknown


def test_a_coil_whose_tip_stays_but_whose_turns_change_has_moved():
    # drying-strong on its former 50 mm strip (16 Dec): the tip moved 9 % between draft and
    # standard, the turns 7.3 -> 10.3.
    table = _levels([("coil", "draft", True, 0.0, 7.3), ("coil", "standard", True, 0.0, 10.3),
                     ("flat", "draft", True, 0.0, 0.01), ("flat", "standard", True, 0.0, 0.02)])
    out = moved(table, ["draft", "standard"]).set_index(["case", "quality"])
    assert out.loc[("coil", "draft"), "moved"] == 0.0
    assert out.loc[("coil", "draft"), "turns_moved"] == pytest.approx(3.0 / 10.3)
    # below one turn the difference is taken in turns: a barrel's 0.01 -> 0.02 is not a 50 % move
    assert out.loc[("flat", "draft"), "turns_moved"] == pytest.approx(0.01)
