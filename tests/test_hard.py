"""Hard cases stay numerically stable: they converge, with finite outputs, and say what they did.

The cases are the scenes of cases/hard/ at draft quality. `make check` runs the ones that take
well under a minute (IN_CHECK); `make hard` runs every case at draft and standard quality and
fails when one does not converge or moves between the two levels by more than its tolerance
(hygromorph.hard.MOVE_TOLERANCE). The table of the last full run is in the README.
"""
from __future__ import annotations

import json
import math

import pytest

from hygromorph.hard import HARD, MOVE_TOLERANCE, hard_cases, run_hard

pytestmark = pytest.mark.cost(300)  # CPU s of the seven draft runs (16 Dec): queued early under xdist

# The hard cases that take under a minute of CPU at draft (14 Dec 2026): a 20 um thin strip rolling
# 2.3 turns on elements 25 times longer than its layers; the thickness ratios 1:10 and 10:1; the
# clamp-driven barrel of a 10 mm wide strip; a strip as narrow as it is thick, coiling 3.9 turns;
# gamma = 2; a passive layer 10 times stiffer. The others (1-3 min each) are left to `make hard`
# to keep make check within its 15-minute budget.
IN_CHECK = ("thin", "thickness-1-10", "thickness-10-1", "barrel-wide", "narrow", "anisotropy-strong", "passive-stiff")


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

