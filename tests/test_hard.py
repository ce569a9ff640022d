"""Hard cases stay numerically stable: they converge, with finite outputs, and say what they did.

The cases are the scenes of cases/hard/ at draft quality. `make check` runs eleven of them
(IN_CHECK); `make hard` runs every case at draft and standard quality and fails when one does
not converge or moves between the two levels by more than its tolerance
(hygromorph.hard.MOVE_TOLERANCE). The table of the last full run is in the README.
"""
from __future__ import annotations

import json
import math

import pytest

import pandas as pd

from hygromorph.hard import HARD, LEVELS, MOVE_TOLERANCE, case_points, hard_cases, overlapping, run_hard

pytestmark = pytest.mark.cost(180)  # CPU s of the eleven draft runs (24 Dec): queued early under xdist

# Eleven of the sixteen cases: the thin, narrow and long strips, the thickness ratios, strong
# anisotropy, strong drying and wetting, the stiff and the soft passive layer, and the ramp 100
# times faster than Fig. 6 (quasi-static). Left to `make hard`, to keep make check within its 15
# minutes on 2 cores in the machine's slower hours: the two coupled transient ones, `step` and
# `diffusion-slow` (143 and 104 coupled Newton iterations, 147 and 105 CPU s at draft), and since
# 24 Dec `barrel-wide`, 98 of the twelve draft cases' 275 CPU s (8 load steps, 42 iterations: the
# reduced start cannot see a clamp-driven barrel). The draft regression keeps fig3c's barrel. And
# the contact coils, 700 and 1 800 CPU s; make check's is test_contact.py's 15 mm fig5b strip.
IN_CHECK = ("thin", "thickness-1-10", "thickness-10-1", "narrow", "anisotropy-strong", "passive-stiff",
            "passive-soft", "roll-long", "drying-strong", "wetting-strong", "ramp-fast")


@pytest.fixture(scope="module")
def hard_draft(tmp_path_factory):
    out = tmp_path_factory.mktemp("hard")
    table = run_hard(out, ["draft"], list(IN_CHECK), jobs=2, progress=False)
    return table.set_index("case"), out


def test_every_shipped_hard_case_has_a_move_tolerance_and_a_description():
    names = {path.stem for path in hard_cases()}
    assert set(IN_CHECK) <= names
    assert names == set(MOVE_TOLERANCE), "each case in cases/hard states how far it may move between mesh levels"
    for path in hard_cases(HARD):
        assert "description" in path.read_text(), path.name


def test_the_contact_coils_run_at_draft_only_and_with_the_smooth_contact():
    files = [HARD / f"{case}.toml" for case in LEVELS]
    triples = case_points(files, ["draft", "standard"], [])
    assert {(case, quality) for case, quality, _ in triples} == {(case, "draft") for case in LEVELS}
    for _, _, point in triples:
        assert point.scene["contact"]["self"] == "on" and point.scene["contact"]["formulation"] == "smooth"


def test_a_contact_run_deeper_than_one_percent_of_the_thickness_fails_make_hard():
    table = pd.DataFrame({"case": ["a", "b", "c"], "min_gap_m": [-1.9e-6, -2.1e-6, float("nan")],
                          "thickness_m": [2e-4, 2e-4, 2e-4]})
    assert list(overlapping(table)["case"]) == ["b"]


@pytest.mark.parametrize("case", IN_CHECK)
def test_hard_case_converges_with_finite_outputs(hard_draft, case):
    table, _ = hard_draft
    row = table.loc[case]
    assert row["converged"], row["error"]
    assert row["steps"] >= 1 and row["newton_iterations"] >= row["steps"]
    for column in ("tip_ux_m", "tip_uy_m", "tip_uz_m", "turns", "wall_s"):
        assert math.isfinite(float(row[column])), column


@pytest.mark.parametrize("case", IN_CHECK)
def test_hard_case_summary_records_rejected_steps_and_a_sound_state(hard_draft, case):
    table, out = hard_draft
    summary = json.loads((out / table.loc[case, "folder"] / "summary.json").read_text())
    assert "rejected_steps" in summary and summary["rejected_steps"] >= 0
    assert summary["min_det_F"] > 0 and math.isfinite(summary["elastic_energy"])
    assert summary["relative_residual"] < 1e-8


def test_the_thin_strip_rolls_its_predicted_turns(hard_draft):
    # Fig. 3(a)'s target on a strip 10 times thinner and 10 times shorter: the same number of
    # turns (curvature scales with 1/H), about 2.3; its turns overlap, which the summary says.
    table, out = hard_draft
    assert table.loc["thin", "turns"] == pytest.approx(2.34, abs=0.05)
    assert "self-overlap" in table.loc["thin", "warnings"]



def test_the_long_roll_passes_through_itself_and_says_so(hard_draft):
    # Fig. 3(a)'s target on a strip twice as long: twice its 2.34 turns (4.7; draft's 4 elements
    # per turn reach 4.2, standard 4.67), and the turns overlap, which the summary reports.
    table, _ = hard_draft
    assert table.loc["roll-long", "turns"] > 4.0
    assert "self-overlap" in table.loc["roll-long", "warnings"]


def test_the_fast_ramp_goes_quasi_static_since_diffusion_is_still_much_faster(hard_draft):
    # 6 s ramp against a 1 ms diffusion time through the active layer: auto mode's choice.
    table, _ = hard_draft
    assert table.loc["ramp-fast", "kind"] == "transient quasi-static"
