"""The paper's steady scenes (Figs. 3-5) at draft quality reproduce their reference values.

References: tests/references/steady_draft.csv, written by `make references` (never by the tests),
with per-column tolerances in steady_draft.tolerances.csv (|a - b| <= abs + rel |b|).
"""
from __future__ import annotations

import json

import pandas as pd
import pytest

from conftest import REFERENCES
from hygromorph.regression import compare, diff_table

pytestmark = pytest.mark.cost(450)  # CPU s of the eight draft runs (16 Dec): queued first under xdist



def test_every_scene_converges(steady_draft):
    table, _ = steady_draft
    assert table["converged"].all(), table[["scene", "converged"]].to_string()


def test_draft_outputs_match_the_references(steady_draft):
    table, _ = steady_draft
    reference = pd.read_csv(REFERENCES / "steady_draft.csv")
    tolerances = pd.read_csv(REFERENCES / "steady_draft.tolerances.csv")
    assert set(reference["scene"]) == set(table["scene"])
    comparison = compare(table, reference, tolerances)
    assert comparison["passed"].all(), "\n" + diff_table(comparison)


# Newton iterations may differ by a few from the references' (round-off decides the last
# iteration of some steps), not by a factor: the co-rotational update cut them 3-9 fold.
ITERATION_SLACK = 1.25


def test_newton_iterations_stay_near_the_references_counts(steady_draft):
    """The load path costs no more Newton iterations than when the references were made."""
    table, _ = steady_draft
    reference = json.loads((REFERENCES / "steady_draft.meta.json").read_text())["newton_iterations"]
    counts = dict(zip(table["scene"], table["newton_iterations"]))
    grown = {name: (int(counts[name]), limit) for name, limit in reference.items()
             if counts[name] > ITERATION_SLACK * limit + 2}
    assert not grown, f"Newton iterations (now, reference): {grown}"
