"""The coupled ladder of `make bench LADDER=coupled` (bench.COUPLED, bench_coupled.py): its levels, and
its tables computed as bench_coupled's docstring says, on synthetic run folders (no FreeFEM)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hygromorph.bench import COUPLED, LADDERS, bench_points
from hygromorph.run import transient_mode
from hygromorph.bench_coupled import (coupled_table, covered_time, lag_table, reference_errors, tip_at, tip_lag,
                                      tip_series)

END = np.array([-0.04, 0.02, -0.006])  # an end tip (m)


def _history(folder: Path, t: np.ndarray, tips: np.ndarray, steady: bool = False) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    table = pd.DataFrame({"t": t, "tip_ux": tips[:, 0], "tip_uy": tips[:, 1], "tip_uz": tips[:, 2]})
    if steady:  # a quasi-static run's history: the load path's rows, mapped to time
        table.insert(0, "stage", "path")
    table.to_csv(folder / "history.csv", index=False)
    return folder


def _quasi_static(folder: Path) -> Path:
    t = np.array([0.5, 1.0, 1.5, 2.0])  # a 2 s ramp, the tip linear in the load
    return _history(folder, t, np.outer(t / 2, END), steady=True)


def _coupled(folder: Path, tau: float = 5.0) -> Path:
    t = np.arange(0.01, 80.0, 0.01)  # lags behind the ramp with time constant tau
    return _history(folder, t, np.outer(1 - np.exp(-t / tau), END))


def test_tip_series_starts_flat_and_is_held_after_its_last_row(tmp_path):
    series = tip_series(_quasi_static(tmp_path / "qs"))
    assert series[0][0] == 0.0 and np.all(series[1][0] == 0.0)
    assert tip_at(series, 0.25)[0] == pytest.approx(END / 8)
    assert tip_at(series, [2.0, 50.0]) == pytest.approx(np.vstack([END, END]))


def test_covered_time_is_when_the_tip_stays_within_the_fraction_of_its_end():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    tips = np.outer([0.0, 0.6, 1.2, 0.95, 1.0], END)  # overshoots, then comes back
    # distance to the end: 1, 0.4, 0.2, 0.05, 0 of |END|; within 0.5 from t = 1 - 0.1/0.6
    assert covered_time((t, tips), 0.5) == pytest.approx(1 - 0.1 / 0.6)
    assert covered_time((t, tips), 0.9) == pytest.approx(2 + 0.1 / 0.15)  # the overshoot at t = 2 is outside
    assert covered_time((t[:2], tips[:2]), 0.9) == pytest.approx(0.9)  # its own last row is its end


def test_tip_lag_of_a_first_order_lag_behind_a_ramp(tmp_path):
    lag = tip_lag(_coupled(tmp_path / "c"), _quasi_static(tmp_path / "qs"))
    # quasi-static: min(t/2, 1) END; coupled: (1 - exp(-t/5)) END; the gap is largest at the ramp's
    # end, exp(-0.4) |END|
    end = np.linalg.norm(END)
    assert lag["max_diff_t"] == pytest.approx(2.0)
    assert lag["max_diff_m"] == pytest.approx(math.exp(-0.4) * end, rel=1e-4)
    assert lag["max_diff_rel"] == pytest.approx(math.exp(-0.4), rel=1e-3)
    assert lag["tip_end_m"] == pytest.approx(end, rel=1e-6)
    assert lag["ramp_end_s"] == 2.0 and lag["ramp_end_diff_rel"] == pytest.approx(math.exp(-0.4), rel=1e-3)
    assert lag["t_quasi_static_50_s"] == pytest.approx(1.0) and lag["t_quasi_static_90_s"] == pytest.approx(1.8)
    assert lag["t_coupled_50_s"] == pytest.approx(5 * math.log(2), abs=1e-3)
    assert lag["t_coupled_90_s"] == pytest.approx(5 * math.log(10), abs=1e-3)
    assert lag["lag_90_s"] == pytest.approx(5 * math.log(10) - 1.8, abs=1e-3)


def test_reference_errors_at_the_ramp_end_and_over_the_reference_span():
    t_ref = np.linspace(0.0, 10.0, 1001)
    ref = (t_ref, np.outer(np.minimum(t_ref / 2, 1.0), END))
    t = np.array([0.0, 1.0, 2.0, 6.0, 30.0])
    scale = np.array([0.0, 0.5, 1.01, 1.0, 3.0])  # 1 % off at the ramp's end; t = 30 s is past the reference
    ramp, worst = reference_errors((t, np.outer(scale, END)), ref, 2.0)
    assert ramp == pytest.approx(0.01) and worst == pytest.approx(0.01)


def _run(folder: Path, summary: dict) -> None:
    (folder / "raw").mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "point.json").write_text(json.dumps({"peak_rss_bytes": 100 * 2**20}))
    pd.DataFrame({"name": ["schur_fallbacks"], "value": [0]}).to_csv(folder / "raw" / "result.csv", index=False)


def test_the_tables_of_a_finished_ladder(tmp_path):
    pairs = bench_points(COUPLED, [])
    by_label = {(level.label, level.quality): (level, point) for level, point in pairs}
    base = {"converged": True, "dofs": 9084, "mu_dofs": 117, "rejected_steps": 2, "newton_iterations": 142,
            "cpu_s": 95.0, "wall_s": 99.0, "tip_displacement": list(END)}
    for label, kind in (("slow-wetting bdf2", "coupled"), ("slow-wetting reference bdf2", "reference"),
                        ("slow-wetting quasi-static", "qs"), ("fig6 auto", "qs"), ("fig6 quasi-static", "qs")):
        level, point = by_label[(label, "draft")]
        folder = tmp_path / point.folder
        if kind == "qs":
            _quasi_static(folder)
            _run(folder, {**base, "load_steps": 4, "transient_mode": "quasi-static"})
        else:
            if kind == "coupled":
                _coupled(folder)
            else:
                _history(folder, *_reference())
            _run(folder, {**base, "time_steps": 50, "time_order_2_steps": 48, "time_reached": 79.99,
                          "transient_mode": "coupled"})
    table = coupled_table(pairs, tmp_path).set_index("label")
    assert len(table) == 5  # the pending levels have no row
    row = table.loc["slow-wetting bdf2"]
    assert (row["scheme"], row["mode"], row["time_steps"], row["bdf2_steps"]) == ("bdf2", "coupled", 50, 48)
    assert row["peak_mib"] == 100
    assert row["diffusivity"] == 1e-9 and row["time_tolerance"] == 1e-3 and row["schur_fallbacks"] == 0
    assert row["ref_err_ramp_end"] == pytest.approx(math.exp(-0.4), rel=1e-3)  # against the ramp below
    qs = table.loc["slow-wetting quasi-static"]
    assert qs["scheme"] == "-" and qs["time_steps"] == 4 and math.isnan(qs["ref_err_max"])
    assert math.isnan(table.loc["slow-wetting reference bdf2", "ref_err_max"])
    assert table.loc["fig6 auto", "mode"] == "quasi-static"
    lag = lag_table(pairs, tmp_path)  # fig6's auto run went quasi-static: no lag against its quasi-static path
    assert list(lag["scene"]) == ["slow-wetting"] and list(lag["scheme"]) == ["bdf2"]
    assert lag["max_diff_t"].iloc[0] == pytest.approx(2.0)


def _reference() -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.01, 10.0, 1000)
    return t, np.outer(np.minimum(t / 2, 1.0), END)


def test_the_coupled_ladder_has_both_schemes_of_every_scene_and_forces_figs_6_and_7_coupled():
    assert LADDERS["coupled"] is COUPLED
    pairs = bench_points(COUPLED, [])
    seen = {}
    for level, point in pairs:
        mode = transient_mode(point.scene)[0]  # what the run will solve (auto resolved)
        seen.setdefault((Path(level.scene).name, level.quality, mode), set()).add(point.scene["solver"]["time_scheme"])
        assert point.scene["mesh"]["quality"] == level.quality
    for scene in ("slow-wetting", "step", "diffusion-slow", "fig6", "fig7"):
        assert seen[(scene, "draft", "coupled")] >= {"bdf1", "bdf2"}, scene
    for scene in ("slow-wetting", "fig6", "fig7"):
        assert seen[(scene, "standard", "coupled")] >= {"bdf1", "bdf2"}, scene
    for scene in ("slow-wetting", "fig6", "fig7"):  # beside their quasi-static paths (auto's, for Figs. 6 and 7)
        assert (scene, "draft", "quasi-static") in seen, scene
    assert len({point.hash for _, point in pairs}) == len(pairs)
