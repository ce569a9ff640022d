"""The presets' table of `make accuracy`: errors against the converged values, the promise, and a
quasi-static ramp measured against the steady scene it ends at."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from hygromorph.accuracy import LADDERS, accuracy_table, converged_errors, select_columns, study_scales
from hygromorph.accuracy_report import main

OUTPUTS = {"tip_ux_m": -0.04, "tip_uy_m": 0.02, "tip_uz_m": -0.005, "curvature_k1_per_m": 200.0,
           "curvature_k2_per_m": 0.0, "twist_per_m": 100.0, "width_curvature_per_m": 60.0, "helix_pitch_m": 0.012}
MESH = {"mesh.order": 3, "mesh.elements_length": 40, "mesh.elements_width": 4, "mesh.elements_top": 1,
        "mesh.elements_bottom": 1, "mesh.clamp_grading": 1.0, "mesh.edge_grading": 1.0, "mesh.path_elements_length": 20,
        "mesh.path_elements_width": 2}


def study(root: Path, scene: str, tip_ux: dict[str, float], converged: dict[str, float] | None = None) -> Path:
    """A presets-only study whose runs differ in tip_ux alone, measured against `converged` where
    given (as a study of a refining ladder is against its converged estimate)."""
    rows = [{"family": "presets", "level": i, "mesh.quality": q, **MESH, "dofs": 1000 * (i + 1), "newton_iterations": 5,
             "load_steps": 1, "turns": 1.9, "wall_s": 10.0 * (i + 1), "cpu_s": 9.0 * (i + 1), "peak_rss_bytes": 2 ** 27,
             "converged": True, "error": "", "folder": f"{scene}-{q}", **OUTPUTS, "tip_ux_m": tip_ux[q]}
            for i, q in enumerate(("draft", "standard", "fine"))]
    out = root / scene
    out.mkdir()
    acc = accuracy_table(pd.DataFrame(rows), LADDERS["presets"])
    if converged:
        acc = converged_errors(acc, converged, study_scales(acc))
    select_columns(acc).to_csv(out / "accuracy.csv", index=False)
    (out / "sweep.json").write_text(json.dumps({"kind": "accuracy", "scene": scene, "ladder": "presets"}))
    values = converged or {}
    pd.DataFrame([{"scene": scene, "ladder": "presets", "output": k, "value": v, "method": "converged estimate",
                   "finest_folder": f"{scene}-fine"} for k, v in values.items()]).to_csv(out / "converged.csv", index=False)
    return out


def test_a_ramp_is_measured_against_the_converged_values_of_the_steady_scene_it_ends_at(tmp_path: Path) -> None:
    tip = {"draft": -0.042, "standard": -0.0403, "fine": -0.04005}
    steady = study(tmp_path, "steady", tip, converged=OUTPUTS)
    ramp = study(tmp_path, "ramp", tip)
    assert main([str(ramp), str(steady), "--ends-at", "ramp=steady", "--csv", str(tmp_path / "t.csv")]) == 0
    table = pd.read_csv(tmp_path / "t.csv").set_index(["scene", "preset"])
    size = (tip["fine"] ** 2 + 0.02 ** 2 + 0.005 ** 2) ** 0.5  # |tip| of the reference run, the finest
    for quality, ux in tip.items():
        for scene in ("steady", "ramp (ends at steady)"):
            assert table.loc[(scene, quality), "tip"] == pytest.approx(abs(ux - OUTPUTS["tip_ux_m"]) / size)
    # 2e-3 / |tip| = 4.4 % at draft, 0.66 % at standard, 0.11 % at fine: every promise kept
    assert table["kept"].all()
    # a ramp solves on its own mesh throughout: its label has no load path's mesh
    assert "path" not in table.loc[("ramp (ends at steady)", "standard"), "mesh"]
    assert "path 20 x 2" in table.loc[("steady", "standard"), "mesh"]


def test_a_preset_beyond_its_promise_is_marked_and_a_missing_twin_is_named(tmp_path: Path, capsys) -> None:
    tip = {"draft": -0.042, "standard": -0.0403, "fine": -0.0403}  # fine 0.66 %: beyond its 0.3 %
    steady = study(tmp_path, "steady", tip, converged=OUTPUTS)
    assert main([str(steady), "--csv", str(tmp_path / "t.csv")]) == 0
    kept = pd.read_csv(tmp_path / "t.csv").set_index("preset")["kept"]
    assert kept.to_dict() == {"draft": True, "standard": True, "fine": False}
    assert "no (0.3 %)" in capsys.readouterr().out
    assert main([str(steady), "--ends-at", "steady=elsewhere"]) == 1
    assert "no study of elsewhere" in capsys.readouterr().err
