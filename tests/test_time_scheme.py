"""Second-order time stepping of the coupled transient (solver.time_scheme = "bdf2"): variable-step
BDF2 converges at second order in time (the confined layer against Crank's series, the bending
strip against a fine-step reference), keeps the water balance of its discrete rate, stays as
bounded as backward Euler after a step of mu_ext, and at the default time tolerance is at least as
accurate as backward Euler (solver.time_scheme = "bdf1") in fewer steps, and holds a time tolerance
far below the default's, where the stored states' Newton error would otherwise floor its estimate."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from conftest import confined_layer_linearised, crank_uptake_fraction
from test_transient import CONFINED, STEP_SCENE as TRANSIENT_STEP_SCENE
from hygromorph.run import run_scene
from hygromorph.scene import resolve

# The scenes of tests/test_transient.py: the short strip with slow diffusion (h_top^2 / D = 10 s)
# and a fast ramp of mu_ext (2 s), here with two frames; the laterally confined active layer after
# a small step of mu_ext (one-dimensional swelling, whose uptake is Crank's series).
STEP_SCENE = {**TRANSIENT_STEP_SCENE, "output": {"frames": 2}}
STEP_JUMP = {**STEP_SCENE, "name": "step-jump",
             "load": {"kind": "transient", "profile": "step", "mu_ext": -60.0, "end_time": 0.5},
             "solver": {"initial_time_step": 0.01, "time_tolerance": 1e-2, "transient_mode": "coupled",
                        "boundary_homotopy": 1, "mu_stabilisation": 1.0}}
ORDER_RANGE = (1.7, 2.5)


def fixed_steps(scene: dict, dt: float, end_time: float, **solver) -> dict:
    """The scene with fixed time steps dt (time_tolerance at its largest, max = initial step), BDF2."""
    return {**scene, "solver": {"initial_time_step": dt, "max_time_step": dt, "time_tolerance": 0.5,
                                "transient_mode": "coupled", "time_scheme": "bdf2", **solver},
            "load": {**scene["load"], "end_time": end_time}}


def observed_order(dts, errors) -> float:
    """Least-squares slope of log |error| against log dt."""
    return float(np.polyfit(np.log(dts), np.log(np.abs(errors)), 1)[0])


def row_at(history: pd.DataFrame, t: float) -> pd.Series:
    rows = history[np.isclose(history["t"], t, rtol=0, atol=1e-9)]
    assert len(rows) == 1, f"no accepted step at t = {t} s"
    return rows.iloc[0]


# ---- the confined layer against Crank's series ------------------------------------------------
CONFINED_STEPS = (0.4, 0.2, 0.1)   # s; h^2 / D_eff = 40 s, one element's diffusion time 0.6 s
CONFINED_TIME = 4.0                # s: about 0.1 h^2 / D_eff, 36 % of the uptake


@pytest.fixture(scope="module")
def confined_fixed(tmp_path_factory):
    runs = {}
    for dt in CONFINED_STEPS:
        out = tmp_path_factory.mktemp(f"confined-bdf2-{dt}")
        runs[dt] = (run_scene(resolve(fixed_steps(CONFINED, dt, CONFINED_TIME, settle_tolerance=1e-4)), out,
                              render=False), pd.read_csv(out / "history.csv"))
    return runs


def crank_fraction(scene: dict, t: float) -> tuple[float, float]:
    """Crank's uptake fraction M(t)/M_inf of the confined layer (eq. 4.18) and the linearised M_inf (mol)."""
    d_eff, water_inf = confined_layer_linearised(scene)
    return crank_uptake_fraction(d_eff, scene["geometry"]["thickness_top"], t), water_inf


@pytest.mark.cost(12)
def test_bdf2_converges_at_second_order_on_the_confined_layer_against_cranks_series(confined_fixed):
    """The uptake fraction at t = 4 s with fixed steps of 0.4, 0.2, 0.1 s, against Crank's series:
    the error is e(dt) = e_space + C dt^p (the mesh's error, 0.0044 of the uptake on 8 elements
    through the layer, is fixed), and the three step sizes give p = 2 within ORDER_RANGE (2.03 on 18
    Dec; backward Euler: 0.97), the spatial part below 0.006 and the time part at dt = 0.1 s below
    5e-4 (1.7e-4 on 18 Dec; backward Euler's is 3.7e-3 there)."""
    scene = resolve(CONFINED)
    exact, water_inf = crank_fraction(scene, CONFINED_TIME)
    errors = []
    for dt in CONFINED_STEPS:
        summary, history = confined_fixed[dt]
        assert summary["converged"], summary.get("error")
        assert history["t"].iloc[-1] == pytest.approx(CONFINED_TIME)
        # backward Euler across the jump and on the step after it, BDF2 from the third on
        assert list(history["order"][:3]) == [1, 1, 2] and (history["order"][2:] == 2).all()
        errors.append(summary["water_mol"] / water_inf - exact)
    d1, d2 = errors[0] - errors[1], errors[1] - errors[2]
    order = np.log2(d1 / d2)
    assert ORDER_RANGE[0] < order < ORDER_RANGE[1], (errors, order)
    time_error = abs(d2) / (2 ** order - 1)
    assert time_error < 5e-4, (errors, time_error)
    assert abs(errors[2] + np.sign(d2) * time_error) < 0.006, errors


# ---- the bending strip against a fine-step reference ------------------------------------------
STRIP_STEPS = (0.4, 0.2, 0.1)   # s, on the 2 s ramp, read at t = 1.2 s
STRIP_TIME = 1.2
REFERENCE_STEP = 0.025          # s: 1/256 of the coarsest step's error (BDF2), 6e-7 of the tip at 4 s
ADAPTIVE_END = 4.0              # s: the ramp (2 s) and 2 s of the hold after its kink


@pytest.fixture(scope="module")
def strip_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("strip-reference")
    summary = run_scene(resolve(fixed_steps(STEP_SCENE, REFERENCE_STEP, ADAPTIVE_END)), out, render=False)
    assert summary["converged"], summary.get("error")
    return pd.read_csv(out / "history.csv")


@pytest.fixture(scope="module")
def strip_fixed(tmp_path_factory):
    runs = {}
    for dt in STRIP_STEPS:
        out = tmp_path_factory.mktemp(f"strip-bdf2-{dt}")
        runs[dt] = (run_scene(resolve(fixed_steps(STEP_SCENE, dt, STRIP_TIME)), out, render=False),
                    pd.read_csv(out / "history.csv"))
    return runs


@pytest.mark.cost(22)
def test_bdf2_converges_at_second_order_on_the_bending_strip(strip_fixed, strip_reference):
    """Tip deflection and water content at t = 1.2 s with fixed steps of 0.4, 0.2, 0.1 s against
    BDF2 at 0.025 s: the fitted order is 2 within ORDER_RANGE (2.04 and 2.03 on 18 Dec), and the
    finest error is below 1e-3 of the value (2e-4 of the tip, 2.5e-4 of the water)."""
    reference = row_at(strip_reference, STRIP_TIME)
    for name in ("tip_uz", "water_mol"):
        errors = []
        for dt in STRIP_STEPS:
            summary, history = strip_fixed[dt]
            assert summary["converged"], summary.get("error")
            assert list(history["order"][:2]) == [1, 2] and (history["order"][1:] == 2).all()
            errors.append(row_at(history, STRIP_TIME)[name] - reference[name])
        order = observed_order(STRIP_STEPS, errors)
        assert ORDER_RANGE[0] < order < ORDER_RANGE[1], (name, errors, order)
        assert abs(errors[-1]) < 1e-3 * abs(reference[name]), (name, errors)


# ---- adaptive steps: the water balance and the accuracy at the default tolerance --------------
@pytest.fixture(scope="module")
def strip_adaptive(tmp_path_factory):
    """Both schemes on the strip's ramp and hold at the default time tolerance (every step solved
    to 1e-10, so that the balance below sees the scheme and not Newton's tolerance)."""
    runs = {}
    for scheme in ("bdf1", "bdf2"):
        out = tmp_path_factory.mktemp(f"strip-adaptive-{scheme}")
        scene = {**STEP_SCENE, "solver": {**STEP_SCENE["solver"], "time_tolerance": 1e-3, "transient_mode": "coupled",
                                          "time_scheme": scheme},
                 "load": {**STEP_SCENE["load"], "end_time": ADAPTIVE_END}}
        runs[scheme] = (run_scene(resolve(scene), out, render=False), pd.read_csv(out / "history.csv"))
    return runs


BALANCE = 1e-8


@pytest.mark.cost(24)
def test_bdf2_keeps_the_water_balance_of_its_discrete_rate(strip_adaptive):
    """At every accepted step of an adaptive BDF2 run (backward Euler on the first step and on the
    step from the end of the ramp, variable steps, rejections): the time-integrated boundary flux
    sum dt_n F_n (flux_mol) equals sum dt_n int (a0 J + a1 J_n + a2 J_n-1) dV / Omega (rate_mol, from
    J), and the uptake through the boundary as BDF2 implies it (uptake_mol) equals the water
    content int (J - 1) dV / Omega (water_mol), both to BALANCE relative (about 1e-12 on 18 Dec)."""
    summary, history = strip_adaptive["bdf2"]
    assert summary["converged"], summary.get("error")
    assert (history["water_mol"] > 0).all()
    flux = (history["flux_mol"] - history["rate_mol"]).abs() / history["rate_mol"].abs()
    assert flux.max() < BALANCE
    water = (history["water_mol"] - history["uptake_mol"]).abs() / history["water_mol"].abs()
    assert water.max() < BALANCE
    # the first step and the one from the kink at the end of the ramp are backward Euler, the others BDF2
    after_kink = history.index[np.isclose(history["t"].shift(1), STEP_SCENE["load"]["ramp_time"], rtol=0, atol=1e-9)]
    assert len(after_kink) == 1
    first_order = set(history.index[history["order"] == 1])
    assert first_order == {0, after_kink[0]}, history[["t", "dt", "order"]]


@pytest.mark.cost(24)
def test_adaptive_bdf2_is_no_less_accurate_than_backward_euler_in_fewer_steps(strip_adaptive, strip_reference):
    """At the default time tolerance (1e-3), BDF2's tip displacement and water content at the end
    of the ramp (t = 2 s, where both land) and at t = 4 s are at least as close to the fine-step
    reference as backward Euler's, in fewer time steps (18 Dec: 21 steps and 79 Newton iterations
    against 54 and 167, errors of the tip at 4 s 1.2e-4 against 3.4e-4 of its value)."""
    lines = []
    for t in (STEP_SCENE["load"]["ramp_time"], ADAPTIVE_END):
        reference = row_at(strip_reference, t)
        errors = {}
        for scheme, (summary, history) in strip_adaptive.items():
            assert summary["converged"], summary.get("error")
            row = row_at(history, t)
            tip = np.array([row[c] - reference[c] for c in ("tip_ux", "tip_uy", "tip_uz")])
            errors[scheme] = (np.linalg.norm(tip), abs(row["water_mol"] - reference["water_mol"]))
        lines.append(f"t = {t}: {errors}")
        assert errors["bdf2"][0] <= errors["bdf1"][0], lines
        assert errors["bdf2"][1] <= errors["bdf1"][1], lines
    (s1, _), (s2, _) = strip_adaptive["bdf1"], strip_adaptive["bdf2"]
    assert s2["time_steps"] < s1["time_steps"], (s1["time_steps"], s2["time_steps"])
    print("\n".join(lines + [f"{k}: steps {s['time_steps']}, rejected {s['rejected_steps']}, Newton "
                             f"{s['newton_iterations']}, CPU {s['cpu_s']:.1f} s" for k, (s, _) in strip_adaptive.items()]))


# ---- bounds after a step of mu_ext ---------------------------------------------------------
STEP_OVERSHOOT = 0.01        # of the step, with the stabilisation (as for backward Euler)
PLAIN_UNDERSHOOT = 0.65      # plain Galerkin: backward Euler's first step dips by 0.59 of the step here


@pytest.mark.cost(8)
@pytest.mark.parametrize("stabilisation", [0.0, 1.0])
def test_a_step_of_mu_ext_keeps_mu_as_bounded_with_bdf2_as_with_backward_euler(tmp_path, stabilisation):
    """The confined layer's step of mu_ext (first steps far below one element's diffusion time):
    the steps across the jump are backward Euler's, so the first undershoot is theirs (0.0013 of
    the step with solver.mu_stabilisation = 1, within STEP_OVERSHOOT; 0.59 in plain Galerkin), and
    the BDF2 steps after them add none: mu_min never falls below its value at the last backward
    Euler step, mu never exceeds mu_ext, and there is no NaN."""
    scene = resolve({**CONFINED, "solver": {**CONFINED["solver"], "mu_stabilisation": stabilisation, "time_scheme": "bdf2"},
                     "load": {**CONFINED["load"], "end_time": 2.0}})
    summary = run_scene(scene, tmp_path, render=False)
    assert summary["converged"], summary.get("error")
    history = pd.read_csv(tmp_path / "history.csv")
    assert not history[["mu_min", "mu_max"]].isna().any().any()
    mu0, mu_ext = scene["environment"]["mu0"], scene["load"]["mu_ext"]
    span = abs(mu_ext - mu0)
    bound = STEP_OVERSHOOT if stabilisation > 0 else PLAIN_UNDERSHOOT
    assert history["mu_min"].min() >= mu0 - bound * span
    assert history["mu_max"].max() <= mu_ext + STEP_OVERSHOOT * span
    bdf2 = history["order"] == 2
    assert bdf2.sum() >= 5 and not bdf2.iloc[:2].any()
    assert history["mu_min"][bdf2].min() >= min(history["mu_min"].iloc[1], mu0) - 1e-6 * span


@pytest.mark.cost(4)
def test_a_step_of_mu_ext_on_the_clamped_strip_goes_through_the_homotopy_with_bdf2(tmp_path):
    """As with backward Euler (test_transient.py): the first step takes the jump through the
    boundary homotopy, the next is backward Euler too (its last two states straddle the jump), BDF2
    follows; mu stays within [mu0, mu_ext] up to STEP_OVERSHOOT, no NaN, det F > 0."""
    scene = resolve({**STEP_JUMP, "solver": {**STEP_JUMP["solver"], "time_scheme": "bdf2"}})
    summary = run_scene(scene, tmp_path, render=False)
    assert summary["converged"], summary.get("error")
    assert "homotopy" in (tmp_path / "log.txt").read_text()
    history = pd.read_csv(tmp_path / "history.csv")
    assert not history.isna().any().any() and summary["min_det_F"] > 0
    assert list(history["order"][:3]) == [1, 1, 2] and (history["order"][2:] == 2).all()
    assert history["t"].iloc[-1] == pytest.approx(0.5)
    mu0, mu_ext = scene["environment"]["mu0"], scene["load"]["mu_ext"]
    span = abs(mu_ext - mu0)
    assert history["mu_min"].min() >= mu0 - STEP_OVERSHOOT * span
    assert history["mu_max"].max() <= mu_ext + STEP_OVERSHOOT * span
    assert abs(history["tip_uz"].iloc[0]) > 1e-5
    # each step solved to the default path tolerance only (1e-6): the free rows' residual, not the
    # scheme, sets the balance here (5e-7 on 18 Dec; 1e-12 at 1e-10, the test above)
    water = (history["water_mol"] - history["uptake_mol"]).abs() / history["water_mol"].abs()
    assert water.max() < 1e-5


@pytest.mark.cost(12)
def test_a_time_tolerance_far_below_the_default_holds_with_bdf2(tmp_path):
    """time_tolerance = 1e-5 with the default path tolerance (1e-6): BDF2's steps are solved to at most
    1e-2 time_tolerance, so the stored states' Newton error does not floor the estimate. Without that rule
    the step collapsed after the ramp's kink (51 rejections, stalled at t = 2.016 s)."""
    scene = {**STEP_SCENE, "solver": {"initial_time_step": 0.01, "time_tolerance": 1e-5, "transient_mode": "coupled",
                                      "time_scheme": "bdf2"}, "load": {**STEP_SCENE["load"], "end_time": 4.0}}
    summary = run_scene(resolve(scene), tmp_path / "tight", render=False)
    assert summary["converged"] and summary["time_reached"] == pytest.approx(4.0)
    assert summary["rejected_steps"] <= 10, summary["rejected_steps"]
