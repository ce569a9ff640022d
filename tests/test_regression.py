"""The paper's steady scenes (Figs. 3-5) at draft quality reproduce their reference values.

References: tests/references/steady_draft.csv, written by `make references` (never by the tests),
with per-column tolerances in steady_draft.tolerances.csv (|a - b| <= abs + rel |b|).
"""
from __future__ import annotations

import pandas as pd

from conftest import REFERENCES
from hygromorph.regression import compare, diff_table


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
