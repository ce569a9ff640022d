"""The reduced model (hygromorph estimate, hygromorph/reduced.py): a laminated bilayer plate.

Its inputs (free swelling and C(mu)) are a numpy port of edp/constitutive.idp, so the first test
holds that port to FreeFEM's own output; the others check the plate against closed forms
(Timoshenko's bimetal, the helix), its symmetries, the command line, and the recorded 3D draft
runs where the model is meant to hold.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hygromorph.cli import main
from hygromorph.material import material_table
from hygromorph.reduced import (clamped_tip, estimate, isotropic_layer, laminate, layer_law, natural_state, plane_stress,
                                rod_position, rod_rotation, scene_layers, strip_curvature)
from hygromorph.scene import load_scene_file, resolve
from hygromorph.swelling import active_state, fiber_projector, law_moduli, transverse, voigt_table

REPO = Path(__file__).resolve().parents[1]
MU = (-350.0, -100.0, -30.0, -5.0)


def scene_of(name: str, **sets: dict) -> dict:
    raw = load_scene_file(REPO / "cases" / f"{name}.toml")
    for section, values in sets.items():
        raw.setdefault(section, {}).update(values)
    return resolve(raw)


@pytest.mark.cost(5)
def test_python_swelling_and_moduli_equal_freefem_material_table():
    """swelling.py's stretches (reference and target) and all 36 moduli C(mu) (fiber frame) equal
    FreeFEM's `material_table` to 1e-9 relative at four chemical potentials, anisotropy 0.5."""
    scene = resolve({"name": "material", "layers": {"top": {"anisotropy": 0.5}}})
    table = material_table(scene, list(MU))
    top, env = scene["layers"]["top"], scene["environment"]
    for _, row in table.iterrows():
        s = active_state(row["mu"], env["mu0"], top["shear_modulus"], top["anisotropy"], top["flory_chi"],
                         env["molar_volume"], env["gas_constant"] * env["temperature"])
        for key in ("lambda0_par", "lambda0_perp", "lambda_par", "lambda_perp", "J"):
            assert getattr(s, key) == pytest.approx(row[key], rel=1e-9), (row["mu"], key)
        A = fiber_projector(0.0)
        C = voigt_table(law_moduli(A, transverse(s.lambda_par ** -2, s.lambda_perp ** -2, A), s.beta, s.sigma1, s.sigma2))
        ff = np.array([[row[f"C{r}{c}"] for c in ("11", "22", "33", "23", "13", "12")]
                       for r in ("11", "22", "33", "23", "13", "12")])
        assert np.abs(C - ff).max() <= 1e-9 * np.abs(ff).max(), row["mu"]


def timoshenko(m: float, n: float, h: float, mismatch: float) -> float:
    """Timoshenko (1925) eq. (4): m = h1/h2, n = E1/E2, h = h1 + h2."""
    return 6 * mismatch * (1 + m) ** 2 / (h * (3 * (1 + m) ** 2 + (1 + m * n) * (m ** 2 + 1 / (m * n))))


@pytest.mark.parametrize("m, n", [(1.0, 1.0), (0.5, 3.0), (2.0, 0.2)])
def test_isotropic_mismatch_bends_with_timoshenkos_bimetal_curvature(m, n):
    """Two isotropic layers (nu = 0: a plate's biaxial modulus is then Young's modulus, the beam's)
    with an isotropic eigenstrain mismatch bend as Timoshenko's formula, for three ratios."""
    h2, e2, de = 1e-4, 1e8, 1e-4
    h1 = m * h2
    layers = [isotropic_layer(n * e2, 0.0, de, 0.0, h1), isotropic_layer(e2, 0.0, 0.0, -h2, 0.0)]
    _, K = natural_state(layers)
    assert K[0, 0] == pytest.approx(timoshenko(m, n, h1 + h2, de), rel=1e-10)
    assert K[1, 1] == pytest.approx(K[0, 0], rel=1e-10) and abs(K[0, 1]) < 1e-12 * K[0, 0]


def test_isotropic_mismatch_with_equal_poisson_ratios_bends_the_plate_as_timoshenkos_beam():
    """Equal Poisson ratios: both biaxial moduli E/(1 - nu) keep the ratio n, so the plate's spherical
    curvature is Timoshenko's for the same mismatch, whatever nu."""
    h2, e2, de = 1e-4, 1e8, 1e-4
    for nu in (0.3, 0.45):
        for m, n in ((1.0, 2.0), (0.5, 0.3)):
            layers = [isotropic_layer(n * e2, nu, de, 0.0, m * h2), isotropic_layer(e2, nu, 0.0, -h2, 0.0)]
            _, K = natural_state(layers)
            assert K[0, 0] == pytest.approx(timoshenko(m, n, (1 + m) * h2, de), rel=1e-10)


def test_isotropic_target_on_an_isotropic_active_layer_is_the_isotropic_laminate():
    """Anisotropy 0 (C(mu0) isotropic: Lame sigma1, shear sigma2/2) and lambda_par = lambda_perp: the
    scene's natural curvature is spherical and equals the laminate of two `isotropic_layer`s."""
    scene = scene_of("fig3a", load={"lambda_par": 1.01, "lambda_perp": 1.01}, layers={"top": {"anisotropy": 0.0}})
    out = estimate(scene)
    k0 = out["natural_curvature"]
    assert k0[0] == pytest.approx(k0[1], rel=1e-12) and abs(k0[2]) < 1e-12 * k0[0]
    top, bottom = scene["layers"]["top"], scene["layers"]["bottom"]
    env = scene["environment"]
    s = active_state(env["mu0"], env["mu0"], top["shear_modulus"], 0.0, top["flory_chi"], env["molar_volume"],
                     env["gas_constant"] * env["temperature"])

    def young_poisson(lame: float, shear: float) -> tuple[float, float]:
        return shear * (3 * lame + 2 * shear) / (lame + shear), lame / (2 * (lame + shear))

    h = scene["geometry"]["thickness_top"]
    layers = [isotropic_layer(*young_poisson(s.sigma1, s.sigma2 / 2), (1.01 ** 2 - 1) / 2, 0.0, h),
              isotropic_layer(*young_poisson(bottom["lame_modulus"], bottom["shear_modulus"]), 0.0, -h, 0.0)]
    assert natural_state(layers)[1][0, 0] == pytest.approx(k0[0], rel=1e-10)


@pytest.mark.parametrize("name", ["fig3b", "fig4b", "fig5a"])
def test_mirroring_the_fiber_angle_keeps_k1_and_flips_twist_and_uy(name):
    """theta -> -theta is the mirror y -> -y: k1 and the width curvature stay, tau and uy change sign."""
    theta = scene_of(name)["layers"]["top"]["fiber_angle"]
    a, b = estimate(scene_of(name)), estimate(scene_of(name, layers={"top": {"fiber_angle": -theta}}))
    assert b["curvature"][0] == pytest.approx(a["curvature"][0], rel=1e-7)
    assert b["width_curvature"] == pytest.approx(a["width_curvature"], rel=1e-7)
    assert b["twist"] == pytest.approx(-a["twist"], rel=1e-7)
    assert b["tip_displacement"][1] == pytest.approx(-a["tip_displacement"][1], rel=1e-7)
    assert b["tip_displacement"][2] == pytest.approx(a["tip_displacement"][2], rel=1e-7)


def frame_ode_tip(darboux: tuple[float, float, float], length: float, steps: int = 4000) -> np.ndarray:
    """r' = d3, d_i' = w x d_i with w = k1 d1 + k2 d2 + tau d3 (RK4), from d3 = x, d1 = y, d2 = z."""
    k1, k2, tau = darboux

    def rhs(y: np.ndarray) -> np.ndarray:
        d1, d2, d3 = y[3:6], y[6:9], y[9:12]
        w = k1 * d1 + k2 * d2 + tau * d3
        return np.concatenate([d3, np.cross(w, d1), np.cross(w, d2), np.cross(w, d3)])

    y = np.concatenate([np.zeros(3), [0, 1, 0], [0, 0, 1], [1, 0, 0]]).astype(float)
    h = length / steps
    for _ in range(steps):
        s1 = rhs(y)
        s2 = rhs(y + h / 2 * s1)
        s3 = rhs(y + h / 2 * s2)
        s4 = rhs(y + h * s3)
        y = y + h / 6 * (s1 + 2 * s2 + 2 * s3 + s4)
    return y


@pytest.mark.parametrize("darboux", [(294.6, 0.0, 0.0), (148.4, 0.0, -146.0), (-477.0, 0.0, -42.0), (50.0, 30.0, 80.0)])
def test_closed_form_helix_tip_equals_the_integrated_frame_equations(darboux):
    """Rodrigues' closed form of the ideal helix clamped with d3 = x, d1 = y, d2 = z equals an RK4
    integration of the frame ODE, position and frame."""
    y = frame_ode_tip(darboux, 0.05)
    assert np.abs(rod_position(darboux, 0.05) - y[:3]).max() < 1e-10
    R = rod_rotation(darboux, 0.05)
    assert np.abs(R @ [1, 0, 0] - y[9:12]).max() < 1e-9 and np.abs(R @ [0, 1, 0] - y[3:6]).max() < 1e-9
    # two pieces with the same Darboux vector are one helix
    assert np.abs(clamped_tip(darboux, darboux, 0.05, 0.01) - y[:3]).max() < 1e-10


def test_a_bend_with_the_top_layer_swelling_curls_down_towards_minus_x_and_z():
    """The signs of shapes.py: top-layer swelling along x gives k1 > 0, the tip at -x and -z (fig3a's roll)."""
    out = estimate(scene_of("fig3a"))
    assert out["curvature"][0] > 0 and out["tip_displacement"][0] < 0 and out["tip_displacement"][2] < 0


def test_plane_stress_condensation_equals_inverting_the_compliance_with_all_out_of_plane_stresses_zero():
    """For the active law at 30 deg (steady, mu_ext = -350) and the passive one, condensing S_33 = 0
    alone gives the in-plane stiffness of S_13 = S_23 = S_33 = 0: the out-of-plane shear decouples."""
    scene = scene_of("fig5a", layers={"top": {"fiber_angle": 30.0}})
    eng = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    for name in ("top", "bottom"):
        C, _ = layer_law(scene["layers"][name], scene)
        full = np.array([[C[i, j, k, l] for (k, l) in eng] for (i, j) in eng])  # on engineering strains
        compliance = np.linalg.inv(full)  # (E11, E22, E33, 2E23, 2E13, 2E12) from S
        expected = np.linalg.inv(compliance[np.ix_([0, 1, 5], [0, 1, 5])])
        assert np.abs(plane_stress(C) - expected).max() < 1e-9 * np.abs(expected).max()


def test_strip_curvature_is_natural_when_narrow_and_developable_when_wide():
    """The strip curvature is K0 for W -> 0 and a cylinder (det K -> 0) for a wide strip."""
    scene = scene_of("fig5a")
    ABD, NM0 = laminate(scene_layers(scene))
    _, K0 = natural_state(scene_layers(scene))
    _, narrow = strip_curvature(ABD, NM0, 1e-6)
    _, wide = strip_curvature(ABD, NM0, 0.05)
    assert np.abs(narrow - K0).max() < 1e-6 * np.abs(K0).max()
    assert abs(np.linalg.det(wide)) < 1e-3 * abs(np.linalg.det(K0))


def test_cli_estimate_prints_json_with_the_summary_keys_and_units(capsys):
    """`hygromorph estimate cases/fig3b.toml --format json`: valid JSON, summary.json's key names
    and a units table, computed in well under a second (the process start-up is the CLI's own)."""
    main(["estimate", str(REPO / "cases" / "fig3b.toml")])  # the CLI's own imports (its parser loads matplotlib)
    capsys.readouterr()
    start = time.process_time()
    assert main(["estimate", str(REPO / "cases" / "fig3b.toml"), "--format", "json"]) == 0
    assert time.process_time() - start < 0.3
    out = json.loads(capsys.readouterr().out)
    for key in ("tip_displacement", "curvature", "twist", "width_curvature", "helix_radius", "helix_pitch", "turns"):
        assert key in out
        assert key in out["units"] or key == "turns"  # turns has no unit, as in summary.json
    assert out["units"]["curvature"] == "1/m" and len(out["tip_displacement"]) == 3


def test_cli_estimate_table_and_csv_formats(capsys):
    """The table prints lengths in mm, the CSV one row with the sweep tables' column names."""
    assert main(["estimate", str(REPO / "cases" / "fig3a.toml")]) == 0
    assert "tip_displacement" in capsys.readouterr().out
    assert main(["estimate", str(REPO / "cases" / "fig3a.toml"), "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("tip_ux_m,tip_uy_m,tip_uz_m,curvature_k1_per_m")


def test_cli_estimate_bad_input_exits_2_naming_the_key():
    """A value out of range is a scene error, as for `run`: exit code 2, the key named."""
    ff = subprocess.run([sys.executable, "-m", "hygromorph", "estimate", str(REPO / "cases" / "fig3b.toml"),
                         "--set", "layers.top.fiber_angle=1000"], capture_output=True, text=True)
    assert ff.returncode == 2 and "layers.top.fiber_angle" in ff.stderr


@pytest.mark.parametrize("name", ["fig3a", "fig3b"])
def test_k1_and_twist_agree_with_the_3d_draft_references_within_3_percent(name):
    """Where the model holds (the target helix and roll), k1 and tau are those of the 3D draft runs
    (tests/references/steady_draft.csv) within 3 % of the largest of the two."""
    ref = pd.read_csv(REPO / "tests" / "references" / "steady_draft.csv").set_index("scene").loc[name]
    out = estimate(scene_of(name))
    scale = max(abs(ref["k1"]), abs(ref["tau"]))
    assert abs(out["curvature"][0] - ref["k1"]) < 0.03 * scale
    assert abs(out["twist"] - ref["tau"]) < 0.03 * scale
    assert abs(out["width_curvature"] - ref["width_curvature"]) < 0.05 * scale


def test_narrow_drying_helix_agrees_with_the_3d_draft_reference():
    """fig5a (W = 1 mm, the narrow regime): k1 within 3 %, tau within 10 %, tip within 2 % of |tip|."""
    ref = pd.read_csv(REPO / "tests" / "references" / "steady_draft.csv").set_index("scene").loc["fig5a"]
    out = estimate(scene_of("fig5a"))
    assert out["regime"] == "narrow"
    assert out["curvature"][0] == pytest.approx(ref["k1"], rel=0.03)
    assert out["twist"] == pytest.approx(ref["tau"], rel=0.10)
    tip = np.array([ref["tip_ux"], ref["tip_uy"], ref["tip_uz"]])
    assert np.linalg.norm(np.array(out["tip_displacement"]) - tip) < 0.02 * np.linalg.norm(tip)


def test_transient_scene_estimates_its_end_state_the_steady_one():
    steady = estimate(scene_of("fig5a"))
    transient = estimate(scene_of("fig5a", load={"kind": "transient"}))
    assert transient["curvature"] == steady["curvature"] and transient["twist"] == steady["twist"]


def test_passive_top_on_active_bottom_bends_the_other_way():
    """Layers by model: the active layer at the bottom (fibers along x) swelling bends the strip up (k1 < 0)."""
    scene = resolve({"name": "flipped", "layers": {"top": {"model": "passive"},
                                                   "bottom": {"model": "active", "fiber_angle": 0.0}},
                     "load": {"kind": "target", "lambda_par": 1.04, "lambda_perp": 1.0}})
    assert estimate(scene)["curvature"][0] < 0
    assert math.isfinite(estimate(scene)["twist"])


def test_an_isotropic_natural_curvature_is_estimated_without_a_singular_solve():
    """A passive top on the default active bottom (anisotropy 0): a spherical natural curvature, whose
    uniform-curvature strip has a nearly singular Hessian in its Newton solve; the estimate warns."""
    from hygromorph.reduced import estimate
    from hygromorph.scene import resolve

    e = estimate(resolve({"layers": {"top": {"model": "passive"}, "bottom": {"model": "active"}},
                          "load": {"kind": "steady", "mu_ext": -30.0}}))
    assert all(np.isfinite(e["tip_displacement"])) and any("spherical" in w for w in e.get("warnings", []))


# ---------------------------------------------------------------- reduced_check: the comparison tables

def synthetic(k1: float, twist: float, width_curvature: float, tip: tuple[float, float, float],
              length: float = 0.05) -> dict:
    """A summary.json-shaped dict whose helix outputs follow shapes.py's formulas."""
    omega2 = k1 ** 2 + twist ** 2
    return {"curvature": [k1, 0.0], "twist": twist, "width_curvature": width_curvature,
            "helix_radius": abs(k1) / omega2, "helix_pitch": 2 * math.pi * abs(twist) / omega2,
            "turns": math.sqrt(omega2) * length / (2 * math.pi), "tip_displacement": list(tip),
            "ribbon_parameter": 38.0, "regime": "wide"}


def test_reduced_check_row_gives_signed_relative_errors_per_output_and_the_tip_vector_error():
    """(reduced - 3D) / |3D| per output, with the helix outputs derived from k1 and twist, and the
    tip error as |tip_red - tip_3D| / |tip_3D| (not the difference of the magnitudes)."""
    from hygromorph.reduced_check import compare_row

    d3 = synthetic(100.0, -100.0, 50.0, (-0.03, 0.0, -0.04))
    red = synthetic(110.0, -90.0, 45.0, (-0.04, 0.0, -0.03))
    row = compare_row(d3, red)
    assert row["k1_err"] == pytest.approx(0.10) and row["twist_err"] == pytest.approx(0.10)  # -90 vs -100: +10 %
    assert row["width_curvature_err"] == pytest.approx(-0.10)
    assert row["helix_radius_err"] == pytest.approx((110 / (110 ** 2 + 90 ** 2)) / (100 / 2e4) - 1)
    assert row["helix_pitch_err"] == pytest.approx((90 / (110 ** 2 + 90 ** 2)) / (100 / 2e4) - 1)
    assert row["turns_err"] == pytest.approx(math.hypot(110, 90) / math.hypot(100, 100) - 1)
    assert row["tip_3d"] == pytest.approx(0.05) and row["tip"] == pytest.approx(0.05)
    assert row["tip_err"] == pytest.approx(math.hypot(0.01, 0.01) / 0.05)  # equal magnitudes, 28 % apart
    assert row["ribbon_parameter"] == 38.0 and row["regime"] == "wide"


def test_reduced_check_has_no_error_for_near_zero_values_or_the_helix_of_a_straight_strip():
    """A roll's twist and pitch (below 1 % of the curvature, of one turn's arc) and a barrel's helix
    outputs (under 0.25 turns) get no relative error, shown as a value pair without '(... %)'."""
    from hygromorph.reduced_check import compare_row, markdown

    roll = compare_row(synthetic(300.0, 1e-3, -0.3, (-0.047, 0.0, -0.005)),
                       synthetic(290.0, 0.0, -0.2, (-0.047, 0.0, -0.005)))
    assert roll["twist_err"] is None and roll["width_curvature_err"] is None and roll["helix_pitch_err"] is None
    assert roll["k1_err"] == pytest.approx(-1 / 30) and roll["turns_err"] is not None
    barrel = compare_row(synthetic(0.2, 0.0, 290.0, (-0.001, 0.0, -0.009)),
                         synthetic(-0.2, 0.0, 300.0, (-0.002, 0.0, -0.014)))
    assert all(barrel[f"{n}_err"] is None for n in ("k1", "twist", "helix_radius", "helix_pitch", "turns"))
    assert barrel["width_curvature_err"] == pytest.approx(1 / 29)
    table = markdown([("roll", roll), ("barrel", barrel), ("broken", {"error": "no convergence"})])
    lines = table.splitlines()
    assert len(lines) == 5 and all(line.count("|") == lines[0].count("|") for line in lines)
    assert "| roll | 300.0 / 290.0 (-3.3 %) | 0.0 / 0.0 |" in lines[2]
    assert "290.0 / 300.0 (+3.4 %)" in lines[3] and "47.3 / 47.3 (0.0 %)" in lines[2]
    assert "3D run failed: no convergence" in lines[4]


def test_reduced_check_folder_row_estimates_the_runs_own_resolved_scene(tmp_path):
    """A run folder's row is the estimate of its scene.toml (the resolved scene, as `run` writes it)
    against its summary.json; a run that did not converge is a row with its error."""
    from hygromorph.reduced_check import folder_row
    from hygromorph.regression import scene_at
    from hygromorph.scene import to_toml

    scene = scene_at("fig5a", "standard")
    (tmp_path / "scene.toml").write_text(to_toml(scene))
    (tmp_path / "summary.json").write_text(json.dumps({**synthetic(-480.0, -42.0, -338.0, (-0.05, 0.004, 0.0005)),
                                                       "converged": True, "cpu_s": 12.5}))
    row = folder_row(tmp_path)
    assert row["k1"] == pytest.approx(estimate(scene)["curvature"][0]) and row["cpu_s"] == 12.5
    assert row["k1_err"] == pytest.approx((row["k1"] + 480.0) / 480.0) and row["regime"] == "narrow"
    (tmp_path / "summary.json").write_text(json.dumps({"converged": False, "error": "stalled at load 0.72"}))
    assert folder_row(tmp_path)["error"] == "stalled at load 0.72"
