"""Transient morphing (section 7.3): the coupled tangent is exact, water is conserved, a step
change of mu_ext stays bounded and settles, and the outputs of a transient run are complete."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from conftest import QUADRATIC_CONSTANT, confined_layer_linearised, crank_uptake_fraction, run_check
from hygromorph.run import run_scene
from hygromorph.scene import resolve

COUPLED_STATES = {
    "wetting_deformation_mobility": ["-hm_load_mu_ext", "-30", "-hm_layers_top_fiber_angle", "45"],
    "drying_constant_mobility": ["-hm_load_mu_ext", "-350", "-hm_layers_top_fiber_angle", "75",
                                 "-hm_layers_top_mobility", "constant"],
}


@pytest.mark.parametrize("state", sorted(COUPLED_STATES))
def test_coupled_tangent_matches_finite_differences_of_both_residuals(tmp_path, state):
    """Every block of the monolithic Jacobian (u-u, u-mu, mu-u, mu-mu) equals the central
    difference of the residuals to below 1e-7, at a rotated state with a non-uniform mu, and the
    difference falls like h^2 until round-off."""
    run_check("checks/coupled_tangent_fd.edp", COUPLED_STATES[state] + ["-hm_check_out", str(tmp_path / "t.csv")], tmp_path)
    table = pd.read_csv(tmp_path / "t.csv")
    for direction, rows in table.groupby("direction"):
        for column in ("rows_u", "rows_mu"):
            errors = dict(zip(rows["h"], rows[column]))
            assert min(errors.values()) < 1e-7, (direction, column, errors)
    u_rows = dict(zip(table[table.direction == "u"]["h"], table[table.direction == "u"]["rows_u"]))
    assert u_rows[1e-3] / u_rows[1e-4] == pytest.approx(100.0, rel=0.2)


# A short strip with slow diffusion (h_top^2 / D = 10 s) and a fast ramp of mu_ext (2 s): a sharp
# boundary layer of mu at early times, then the water diffuses in and the strip bends and twists.
# (A true step, profile = "step", on the 50 mm strip is cases/hard/step.toml: an hour at draft.)
STEP_SCENE = {
    "name": "step-wetting",
    "geometry": {"length": 0.01, "width": 0.002},
    "layers": {"top": {"model": "active", "fiber_angle": 45.0, "diffusivity": 1e-9}},
    "load": {"kind": "transient", "profile": "ramp", "ramp_time": 2.0, "mu_ext": -60.0, "end_time": 30.0},
    # path_tolerance: every step solved to 1e-10 (the default solves all but the last to 1e-6), so
    # that the Newton test below sees each step's asymptotic regime
    "solver": {"initial_time_step": 0.02, "time_tolerance": 1e-2, "path_tolerance": 1e-10},
    "mesh": {"quality": "custom", "elements_length": 6, "elements_width": 2, "elements_top": 2,
             "elements_bottom": 1, "order": 2},
    "output": {"frames": 4},
}
MU0, MU_EXT = -100.0, -60.0
SETTLED = 0.01  # of |mu_ext - mu0|, at the end of the run


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("step")
    summary = run_scene(resolve(STEP_SCENE), out, render=False)
    return summary, out


@pytest.mark.cost(45)  # CPU s of step_run (16 Dec, array-arithmetic law), for the order of make check's queue
def test_fast_ramp_with_slow_diffusion_converges(step_run):
    summary, _ = step_run
    assert summary["converged"], summary.get("error")
    assert summary["time_steps"] >= 5


ROUND_OFF_CORRECTION = 1e-8  # thicknesses H: corrections below this are round-off on these strips


def test_coupled_newton_converges_quadratically(step_run):
    """Each time step's last pair of successive corrections in the asymptotic regime (|du| <=
    1e-2 H, above round-off) satisfies |du_k+1| <= C |du_k|^2: the monolithic tangent is exact. A
    tangent with a wrong block converges linearly and fails this (as one did until 16 Dec)."""
    _, out = step_run
    log = pd.read_csv(out / "newton.csv")
    checked = 0
    for (_, t), rows in log[log["iteration"] > 0].groupby(["step", "t"]):
        above = [c for c in rows["increment_norm"] if c > ROUND_OFF_CORRECTION]
        pairs = [(a, b) for a, b in zip(above[:-1], above[1:]) if b < a <= 1e-2]
        if pairs:
            a, b = pairs[-1]
            assert b <= QUADRATIC_CONSTANT * a * a, f"t = {t} s: corrections {list(rows['increment_norm'])}"
            checked += 1
    assert checked >= 3, "too few time steps reach the asymptotic regime to tell"


def test_water_uptake_through_the_boundary_equals_the_change_of_water_content(step_run):
    """Water balance (4.7)-(4.9): the time-integrated boundary flux equals the change of
    int (c - c0) dV to 1e-6 relative, at every accepted step (J from the discrete deformation)."""
    _, out = step_run
    history = pd.read_csv(out / "history.csv")
    assert (history["water_mol"] > 0).all()    # wetting: the layer takes up water
    balance = (history["water_mol"] - history["uptake_mol"]).abs() / history["water_mol"].abs()
    assert balance.max() < 1e-6


def test_fast_ramp_settles_to_mu_ext_without_nan_or_dry_state(step_run):
    """mu never turns NaN, det F stays positive (the line search also keeps J J0 > 1), and at the
    end mu is mu_ext everywhere to the settling tolerance. (During the ramp the interior mu dips
    below mu0, by about 40 % of the span on this mesh: see the README; not yet explained.)"""
    summary, out = step_run
    history = pd.read_csv(out / "history.csv")
    assert not history.isna().any().any()
    last = history.iloc[-1]
    span = abs(MU_EXT - MU0)
    assert abs(last["mu_min"] - MU_EXT) <= SETTLED * span and abs(last["mu_max"] - MU_EXT) <= SETTLED * span
    assert summary["min_det_F"] > 0


def test_transient_run_writes_history_series_and_shape_measures(step_run):
    summary, out = step_run
    history = pd.read_csv(out / "history.csv")
    for column in ("t", "dt", "mu_ext", "tip_ux", "tip_uy", "tip_uz", "water_mol", "newton_iterations",
                   "curvature_k1", "curvature_k2", "twist"):
        assert column in history.columns
    assert history["t"].is_monotonic_increasing
    assert (out / "series.pvd").exists()
    frames = list((out / "series").glob("frame_*.vtu"))
    assert len(frames) >= 2
    assert summary["frames"] == len(frames)
    assert json.loads((out / "summary.json").read_text())["units"]["water_mol"] == "mol"
    # the strip bends as the water comes in: the tip moves by a fraction of the thickness or more
    assert abs(history["tip_uz"].iloc[-1]) > 2e-5


# Figs. 6 (wetting) and 7 (drying) on a short strip (10 mm x 2 mm, same layers and ramps):
# Table 1's D makes the diffusion time (1e-3 s) 6e5 times shorter than the ramp, so the coupled
# solution passes through the steady states that the quasi-static mode computes.
SHORT_STRIP = ["geometry.length=0.01", "geometry.width=0.002", 'mesh.quality="custom"', "mesh.order=2",
               "mesh.elements_length=6", "mesh.elements_width=2", "mesh.elements_top=2", "mesh.elements_bottom=1"]


@pytest.fixture(scope="module", params=["fig6", "fig7"])
def both_modes(request, tmp_path_factory):
    from hygromorph.scene import apply_overrides, load_scene_file
    from conftest import REPO

    raw = load_scene_file(REPO / "cases" / f"{request.param}.toml")
    runs = {}
    # coupled states every 10 s at most along the 600 s ramp, so that the path between them is resolved
    # for the comparison: BDF2's steps alone grow to 170 s there (11 steps on Fig. 6), and interpolating
    # between them errs by 1.3 % of the tip, with 30 s steps by 0.5 % (the states themselves agree)
    for mode in ("coupled", "quasi-static"):
        scene = resolve(apply_overrides(raw, SHORT_STRIP + [f'solver.transient_mode="{mode}"', "solver.max_time_step=10.0"]))
        out = tmp_path_factory.mktemp(f"{request.param}-{mode}")
        runs[mode] = (run_scene(scene, out, render=False), pd.read_csv(out / "history.csv"))
        runs[mode + " folder"] = out
    runs["scene"] = scene  # the load is the same in both modes
    return runs


def test_auto_mode_chooses_quasi_static_for_table_1_diffusivity():
    from hygromorph.run import transient_mode
    from hygromorph.scene import load_scene_file
    from conftest import REPO

    mode, why = transient_mode(resolve(load_scene_file(REPO / "cases" / "fig6.toml")))
    assert mode == "quasi-static" and "diffusion time" in why
    mode, _ = transient_mode(resolve(load_scene_file(REPO / "cases" / "slow-wetting.toml")))
    assert mode == "coupled"


@pytest.mark.cost(50)  # CPU s of one scene's two runs (16 Dec, array-arithmetic law)
def test_coupled_run_ends_at_the_steady_shape_and_follows_the_quasi_static_path(both_modes):
    """The end state of the coupled run is the steady shape at mu_ext (-30 J/mol for Fig. 6, -350
    for Fig. 7; the quasi-static run is the steady solver's load path) to 1e-5 of the tip
    displacement; along the ramp, at the quasi-static path's load steps, to 0.5 % of the largest
    tip displacement (0.05-0.12 % on 17 Dec), the coupled run's finer steps interpolated there
    (the other way round the error of interpolating the few load steps dominates: 2-4 %)."""
    (coupled, ch), (quasi, qh) = both_modes["coupled"], both_modes["quasi-static"]
    assert coupled["converged"] and quasi["converged"]
    assert coupled["transient_mode"] == "coupled" and quasi["transient_mode"] == "quasi-static"
    a, b = np.array(coupled["tip_displacement"]), np.array(quasi["tip_displacement"])
    assert np.linalg.norm(a - b) <= 1e-5 * np.linalg.norm(b)
    for column in ("tip_ux", "tip_uy", "tip_uz"):
        # both start from the flat strip at t = 0 (mu_ext = mu0)
        along = np.interp(qh["t"], np.r_[0.0, ch["t"]], np.r_[0.0, ch[column]])
        assert np.max(np.abs(along - qh[column])) <= 0.005 * np.max(np.abs(qh[column]))


def test_coupled_steps_stop_at_the_path_tolerance_and_the_last_goes_on_to_the_tolerance(both_modes):
    """Every time step but the last ends its Newton solve once both residuals are below
    solver.path_tolerance (far below the time error it carries); the last step, the run's
    answer, goes on to solver.tolerance, and the summary's residual is that of the last step."""
    scene = both_modes["scene"]
    path_tol, tol = scene["solver"]["path_tolerance"], scene["solver"]["tolerance"]
    log = pd.read_csv(both_modes["coupled folder"] / "newton.csv")
    last_rows = log.groupby("step").tail(1).set_index("step")
    final = last_rows.iloc[-1]
    assert max(final["residual_u"], final["residual_mu"]) <= tol
    earlier = last_rows.iloc[:-1]
    assert (earlier[["residual_u", "residual_mu"]].max(axis=1) <= path_tol).all()
    summary = both_modes["coupled"][0]
    assert summary["relative_residual"] <= np.sqrt(2) * tol   # the merit: both residuals in quadrature


# Fixed time steps (time_tolerance at its largest, max_time_step = initial_time_step = dt) on the
# fast ramp with slow diffusion, read half-way up the ramp (t = 1 s), where the strip lags.
TIME_STEPS = (0.2, 0.1, 0.05)


@pytest.fixture(scope="module")
def fixed_step_runs(tmp_path_factory):
    results = {}
    for dt in TIME_STEPS:
        scene = dict(STEP_SCENE, solver={"initial_time_step": dt, "max_time_step": dt, "time_tolerance": 0.5,
                                         "transient_mode": "coupled", "time_scheme": "bdf1"},
                     load=dict(STEP_SCENE["load"], end_time=1.0), output={"frames": 2})
        out = tmp_path_factory.mktemp(f"dt{dt}")
        results[dt] = run_scene(resolve(scene), out, render=False)
    return results


@pytest.mark.cost(31)
def test_backward_euler_converges_at_first_order_in_time(fixed_step_runs):
    """Observed order of the tip displacement and of the water uptake at t = 1 s over dt = 0.2,
    0.1, 0.05 s is 1 (backward Euler) within 0.25, and the finest error (Richardson estimate) is
    below 1 % of the value."""
    for name in ("tip_uz", "water_mol"):
        values = [s["tip_displacement"][2] if name == "tip_uz" else s["water_mol"] for s in
                  (fixed_step_runs[dt] for dt in TIME_STEPS)]
        d1, d2 = values[0] - values[1], values[1] - values[2]
        order = np.log2(d1 / d2)
        assert 0.75 < order < 1.25, (name, values, order)
        error_finest = abs(d2) / (2 ** order - 1)
        assert error_finest < 0.01 * abs(values[2]), (name, values)


# A laterally confined active layer (rollers on every side face and on the bottom, solvent through
# its top face and the interface only) after a small step of mu_ext swells in one dimension.
# Linearised at mu0 (docs/model.md's law): the vertical stress S_c33 = C3333 eps - (C3311 l_par' +
# (C3322 + C3333) l_perp') dmu = 0 gives J - 1 = eps = alpha dmu (fiber frame, l' = d lambda / d mu),
# and (4.9) with Omega M = D (1 - 1/J0) / (R T) at C = I becomes mu_t = D_eff mu_zz with
# D_eff = D (1 - 1/J0) / (R T alpha). The uptake through both faces of a layer of thickness h is
# Crank's series M(t)/M_inf = 1 - sum 8/((2n+1)^2 pi^2) exp(-(2n+1)^2 pi^2 D_eff t / h^2)
# (J. Crank, The Mathematics of Diffusion, 2nd ed., 1975, eq. 4.18).
CONFINED = {
    "name": "confined",
    "geometry": {"length": 0.001, "width": 0.001},
    "boundary": {"support": "confined"},
    "layers": {"top": {"model": "active", "fiber_angle": 30.0, "diffusivity": 1e-9}},
    "load": {"kind": "transient", "profile": "step", "mu_ext": -99.0, "end_time": 100.0},
    "solver": {"initial_time_step": 0.01, "time_tolerance": 1e-3, "transient_mode": "coupled", "settle_tolerance": 1e-4},
    "mesh": {"quality": "custom", "elements_length": 2, "elements_width": 2, "elements_top": 8, "elements_bottom": 1,
             "order": 2},
    "output": {"frames": 2},
}


@pytest.mark.cost(58)
def test_confined_layer_takes_up_water_as_the_fickian_series_with_the_derived_diffusivity(tmp_path):
    """Uptake fraction within 0.01 of the series for t > 0.02 h^2/D_eff (the first instants need a
    finer mesh at the faces), and the final uptake within 1 % of the linearised alpha dmu V / Omega."""
    scene = resolve(CONFINED)
    summary = run_scene(scene, tmp_path, render=False)
    assert summary["converged"] and summary["settled"], summary.get("error")
    d_eff, water_inf = confined_layer_linearised(scene)
    h = scene["geometry"]["thickness_top"]
    assert summary["water_mol"] == pytest.approx(water_inf, rel=0.01)

    history = pd.read_csv(tmp_path / "history.csv")
    t = history["t"].to_numpy()
    exact = crank_uptake_fraction(d_eff, h, t, terms=200)
    numerical = history["water_mol"].to_numpy() / history["water_mol"].iloc[-1]
    late = t > 0.02 * h ** 2 / d_eff
    assert late.sum() > 20
    assert np.max(np.abs(numerical[late] - exact[late])) < 0.01


# Undershoot of the interior mu below mu0 after the confined layer's step, as a fraction of the
# step (measured 16 Dec, first step 0.01 s: 0.59 plain Galerkin, 0.0013 with the stabilisation).
STEP_OVERSHOOT = 0.01


@pytest.mark.cost(18)
def test_a_step_of_mu_ext_keeps_mu_within_its_bounds_with_the_stabilisation(tmp_path):
    """After a step of mu_ext with first steps far below one element's diffusion time, mu stays
    within [mu0, mu_ext] up to STEP_OVERSHOOT of the step with solver.mu_stabilisation = 1; plain
    Galerkin (the Crank test above) dips by more than half the step."""
    # the dip comes while dt is below an element's diffusion time (0.6 s; h^2 / D_eff = 40 s): 2 s
    scene = resolve({**CONFINED, "solver": {**CONFINED["solver"], "mu_stabilisation": 1.0},
                     "load": {**CONFINED["load"], "end_time": 2.0}})
    summary = run_scene(scene, tmp_path, render=False)
    assert summary["converged"], summary.get("error")
    history = pd.read_csv(tmp_path / "history.csv")
    mu0, mu_ext = scene["environment"]["mu0"], scene["load"]["mu_ext"]
    span = abs(mu_ext - mu0)
    assert not history[["mu_min", "mu_max"]].isna().any().any()
    assert history["mu_min"].min() >= min(mu0, mu_ext) - STEP_OVERSHOOT * span
    assert history["mu_max"].max() <= max(mu0, mu_ext) + STEP_OVERSHOOT * span
    element = scene["geometry"]["thickness_top"] / scene["mesh"]["elements_top"]
    assert history["dt"].iloc[0] < 0.1 * element**2 / scene["layers"]["top"]["diffusivity"]


# A step of mu_ext on the clamped bending strip (cases/hard/step.toml on the short strip): the
# exposed faces swell at once, which Newton cannot take from the flat state in one solve.
STEP_JUMP = {**STEP_SCENE, "name": "step-jump",
             "load": {"kind": "transient", "profile": "step", "mu_ext": -60.0, "end_time": 0.5},
             "solver": {"initial_time_step": 0.01, "time_tolerance": 1e-2, "transient_mode": "coupled",
                        "boundary_homotopy": 1, "mu_stabilisation": 1.0}}


@pytest.mark.cost(7)
def test_a_step_of_mu_ext_on_the_clamped_strip_goes_through_the_boundary_homotopy(tmp_path):
    """The first step takes the jump through intermediate boundary values (the equations solved
    at its end are unchanged), every later step converges, and mu stays within [mu0, mu_ext] up
    to STEP_OVERSHOOT with the stabilisation, with no NaN and det F > 0."""
    scene = resolve(STEP_JUMP)
    summary = run_scene(scene, tmp_path, render=False)
    assert summary["converged"], summary.get("error")
    assert "homotopy" in (tmp_path / "log.txt").read_text()
    history = pd.read_csv(tmp_path / "history.csv")
    assert not history.isna().any().any() and summary["min_det_F"] > 0
    assert history["mu_ext"].iloc[0] == pytest.approx(MU_EXT) and history["t"].iloc[-1] == pytest.approx(0.5)
    span = abs(MU_EXT - MU0)
    assert history["mu_min"].min() >= MU0 - STEP_OVERSHOOT * span
    assert history["mu_max"].max() <= MU_EXT + STEP_OVERSHOOT * span
    # the faces swelled at once: the strip has bent in the first step already
    assert abs(history["tip_uz"].iloc[0]) > 1e-5


def test_quasi_static_mode_writes_a_time_series_too(both_modes):
    """Shapes at output.frames states spread over the ramp, with their times and mu_ext, for
    ParaView and for the transient figures."""
    out, load = both_modes["quasi-static folder"], both_modes["scene"]["load"]
    frames = pd.read_csv(out / "series.csv")
    assert len(frames) >= 2 and frames["t"].is_monotonic_increasing
    assert frames["t"].iloc[-1] == pytest.approx(load["ramp_time"]) and frames["mu_ext"].iloc[-1] == pytest.approx(load["mu_ext"])
    assert all((out / "series" / f).exists() for f in frames["file"])
    history = pd.read_csv(out / "history.csv")
    assert {"t", "mu_ext", "curvature_k1", "twist"} <= set(history.columns)
