"""Accuracy ladder: errors shrink with refinement at the order of the elements, and cost is measured.

Scene: a 20 mm x 1 mm small-mismatch bend (target lambda_par = 1.001 along x, two 100 um layers),
ladder `coarse`: P2 with 4, 8, 16 elements along the strip (2 across, 1 per layer) and P1 once.
Expected: quadratic elements converge at order >= 2 (the energy-norm rate of P2; the mean
curvature of the bend, an average over the middle of the strip, converges faster: ~3-4, README
"Elements"); the test asserts an observed order between 2 and 5 for the curvature, at least
1.5 for every tip component, and the finest level within 0.5 % of the extrapolated curvature.
P1 locks: its curvature is more than 90 % off.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from conftest import REPO
from hygromorph.accuracy import pareto, richardson

BEND = """
name = "bend"
[geometry]
length = 0.02
width = 0.001
[layers.top]
fiber_angle = 0.0
[load]
kind = "target"
lambda_par = 1.001
lambda_perp = 1.0
"""


def hygromorph(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hygromorph", *args], capture_output=True, text=True, cwd=REPO)


@pytest.fixture(scope="module")
def ladder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("accuracy")
    (tmp / "bend.toml").write_text(BEND)
    proc = hygromorph("accuracy", str(tmp / "bend.toml"), "--out", str(tmp / "out"), "--ladder", "coarse", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return tmp, pd.read_csv(tmp / "out" / "accuracy.csv")


def test_richardson_recovers_order_and_limit_of_a_known_sequence():
    h = np.array([0.4, 0.2, 0.1])
    order, limit = richardson(list(1.5 + 0.7 * h ** 3), 2.0)
    assert order == pytest.approx(3.0, abs=1e-9) and limit == pytest.approx(1.5, abs=1e-12)
    assert math.isnan(richardson([1.0, 2.0, 1.5], 2.0)[0])  # oscillating: no order


def test_pareto_front_keeps_runs_no_other_beats_in_time_and_error():
    wall = np.array([1.0, 2.0, 3.0, 4.0, 0.5])
    error = np.array([0.5, 0.6, 0.1, 0.2, 0.9])
    assert list(pareto(wall, error)) == [4, 0, 2]


def test_p2_errors_decrease_with_refinement_at_a_plausible_order(ladder):
    _, acc = ladder
    p2 = acc[acc["family"] == "P2-length"].sort_values("level")
    assert list(p2["mesh.elements_length"]) == [4, 8, 16] and p2["converged"].all()
    order_k1 = p2["order_curvature_k1_per_m"].iloc[0]
    assert 2.0 <= order_k1 <= 5.0, f"observed order {order_k1:.2f} of the curvature"
    for component in ("tip_ux_m", "tip_uz_m"):
        assert p2[f"order_{component}"].iloc[0] >= 1.5, component
    errors = p2["err_richardson"].to_numpy()
    assert np.all(errors[1:] < errors[:-1] / 3.0), errors  # each halving: at least 3 times smaller
    assert p2["err_richardson_curvature_k1_per_m"].iloc[-1] < 5e-3
    # against the finest run (the last P2 level, the reference): decreasing, zero on itself
    finest = p2["err_finest"].to_numpy()
    assert finest[0] > finest[1] > finest[2] == 0.0
    assert p2["reference"].tolist() == [False, False, True]


def test_p1_is_shown_to_lock(ladder):
    _, acc = ladder
    p1 = acc[acc["family"] == "P1-locking"].iloc[0]
    assert p1["converged"] and p1["err_finest_curvature_k1_per_m"] > 0.9


def test_cost_is_recorded_for_every_level(ladder):
    tmp, acc = ladder
    assert (acc["wall_s"] > 0).all() and (acc["newton_iterations"] > 0).all()
    p2 = acc[acc["family"] == "P2-length"].sort_values("level")
    assert p2["dofs"].is_monotonic_increasing
    # peak resident memory of the FreeFEM process: more than its bare start (> 10 MB), not absurd
    assert ((acc["peak_rss_bytes"] > 10e6) & (acc["peak_rss_bytes"] < 4e9)).all()
    assert (tmp / "out" / "accuracy.png").stat().st_size > 0


def test_rerunning_the_ladder_recomputes_nothing(ladder):
    tmp, acc = ladder
    out = tmp / "out"
    before = {p: p.stat().st_mtime_ns for p in out.glob("*/summary.json")}
    proc = hygromorph("accuracy", str(tmp / "bend.toml"), "--out", str(out), "--ladder", "coarse", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/summary.json")} == before
    again = pd.read_csv(out / "accuracy.csv")
    pd.testing.assert_frame_equal(again, acc)


def test_converged_estimate_adds_the_extrapolated_corrections_of_each_direction():
    # f = 2 + 0.3 hx^2 + 0.05 hy^3 + 0.01 hz^2: three families refine one direction each from the
    # shared level (hx, hy, hz) = (1, 1, 1); the estimate is the exact limit 2
    from hygromorph.accuracy import Family, converged_estimate

    def f(hx, hy, hz):
        return 2.0 + 0.3 * hx ** 2 + 0.05 * hy ** 3 + 0.01 * hz ** 2

    ladder = (Family("x", tuple({"n": n} for n in (1, 2, 4)), "n"), Family("y", tuple({"n": n} for n in (1, 2, 4)), "n"),
              Family("z", tuple({"n": n} for n in (1, 2, 4)), "n"), Family("presets", ({"n": 1},)))
    rows = []
    for family in ("x", "y", "z"):
        for level, n in enumerate((1, 2, 4)):
            h = {d: (1.0 / n if d == family else 1.0) for d in "xyz"}
            folder = "base" if n == 1 else f"{family}{n}"
            rows.append({"family": family, "level": level, "folder": folder, "out": f(h["x"], h["y"], h["z"])})
    rows.append({"family": "presets", "level": 0, "folder": "base", "out": f(1, 1, 1)})
    assert converged_estimate(pd.DataFrame(rows), ladder, "out", 0.0) == pytest.approx(2.0, abs=1e-12)
    # without a level shared by the families there is no estimate
    assert math.isnan(converged_estimate(pd.DataFrame([r for r in rows if r["folder"] != "base"]), ladder, "out", 0.0))


def test_a_tolerance_family_refines_by_a_ratio_above_one_and_extrapolates_alone():
    # time tolerances shrink by 4 per level; f = 1 + 0.2 tol (first order in the tolerance)
    from hygromorph.accuracy import Family, converged_estimate

    tolerances = (1.6e-2, 4e-3, 1e-3)
    family = Family("time-tolerance", tuple({"solver.time_tolerance": t} for t in tolerances), "solver.time_tolerance")
    assert family.ratio() == pytest.approx(4.0)
    rows = pd.DataFrame([{"family": family.name, "level": i, "folder": f"t{i}", "out": 1.0 + 0.2 * t}
                         for i, t in enumerate(tolerances)])
    assert converged_estimate(rows, (family,), "out", 0.0) == pytest.approx(1.0, abs=1e-12)


def test_converged_values_are_written_and_collected_beside_the_references(ladder, tmp_path):
    # the coarse ladder has one refining family: its Richardson limit is the converged value
    from hygromorph.references import collect_converged

    tmp, acc = ladder
    converged = pd.read_csv(tmp / "out" / "converged.csv")
    assert list(converged["output"]) == ["tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m", "curvature_k2_per_m",
                                         "twist_per_m", "width_curvature_per_m", "helix_pitch_m"]
    k1 = converged.set_index("output").loc["curvature_k1_per_m"]
    p2 = acc[acc["family"] == "P2-length"].sort_values("level")
    assert k1["method"] == "converged estimate"
    assert k1["value"] == pytest.approx(p2["curvature_k1_per_m"].iloc[-1], rel=5e-3)
    assert collect_converged(tmp, tmp_path) == 0
    collected = pd.read_csv(tmp_path / "converged.csv")
    assert len(collected) == 8 and set(collected["study"]) == {"out"}
    # the study's preset levels beside them (the coarse ladder has none: an empty table with its columns)
    presets = pd.read_csv(tmp_path / "presets.csv")
    assert "mesh.clamp_grading" in presets and "tip_uz_m" in presets and len(presets) == 0
    assert collect_converged(tmp_path / "nothing", tmp_path / "none") == 1


def test_a_family_on_edge_graded_rows_adds_its_limit_without_holding_the_shared_level():
    # uniform rows: f = 2 + 0.3 hx^2 + 0.05 hy^3; rows graded towards the edges converge to the same
    # limit from elsewhere, g = 2 + 0.3 hx^2 + 0.02 hy^3; the shared level is the x family's (1, 1)
    from hygromorph.accuracy import Family, converged_estimate

    ladder = (Family("x", tuple({"n": n} for n in (1, 2, 4)), "n"),
              Family("y-edges", tuple({"n": n} for n in (1, 2, 4)), "n", own_base=True))
    rows = [{"family": "x", "level": i, "folder": f"x{n}", "out": 2.0 + 0.3 / n ** 2 + 0.05,
             "mesh.elements_length": 10 * n, "mesh.elements_width": 4, "mesh.edge_grading": 1.0}
            for i, n in enumerate((1, 2, 4))]
    rows += [{"family": "y-edges", "level": i, "folder": f"y{n}", "out": 2.0 + 0.3 + 0.02 / n ** 3,
              "mesh.elements_length": 10, "mesh.elements_width": 4 * n, "mesh.edge_grading": 4.0}
             for i, n in enumerate((1, 2, 4))]
    assert converged_estimate(pd.DataFrame(rows), ladder, "out", 0.0) == pytest.approx(2.0, abs=1e-12)
    # no level of the x family is the graded family's but for its grading: no estimate
    shifted = [{**r, "mesh.elements_width": 6} if r["family"] == "x" else r for r in rows]
    assert math.isnan(converged_estimate(pd.DataFrame(shifted), ladder, "out", 0.0))


def test_the_coupled_ladders_families_refine_time_length_width_and_thickness_from_one_level():
    from hygromorph.accuracy import LADDERS, ladder_points
    from hygromorph.scene import load_scene_file

    raw = load_scene_file(REPO / "cases" / "slow-wetting.toml")
    points, entries = ladder_points(raw, LADDERS["coupled"], ["geometry.length=0.01", "geometry.width=0.002"])
    by_family: dict[str, list[str]] = {}
    for entry, point in zip(entries, points):
        by_family.setdefault(entry["values"]["family"], []).append(point.hash)
    refining = ("time-tolerance", "P3-length", "P3-width", "P3-thickness")
    shared = set.intersection(*(set(by_family[f]) for f in refining))
    assert len(shared) == 1  # the last time level (the default tolerance) is a level of each of the others
    (base,) = shared
    assert by_family["time-tolerance"][-1] == by_family["P3-length"][0] == base
    assert by_family["P3-width"][1] == by_family["P3-thickness"][1] == base  # refined both ways from it
    tolerances = [p.scene["solver"]["time_tolerance"] for p, e in zip(points, entries) if e["values"]["family"] == "time-tolerance"]
    assert tolerances == sorted(tolerances, reverse=True) and len(set(tolerances)) == 3
