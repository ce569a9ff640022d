"""Shared fixtures: FreeFEM check scripts and the paper's scenes at draft quality, run once."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from hygromorph.freefem import run_script
from hygromorph.regression import STEADY_SCENES, run_scenes

REPO = Path(__file__).resolve().parents[1]
REFERENCES = REPO / "tests" / "references"

# A 10 mm x 2 mm strip on 6 x 2 P2 elements: a few seconds, a dozen load steps.
SMALL_SCENE = """
name = "small"
[geometry]
length = 0.01
width = 0.002
[layers.top]
fiber_angle = 45.0
[mesh]
quality = "custom"
elements_length = 6
elements_width = 2
order = 2
"""


QUADRATIC_CONSTANT = 100.0  # |du_k+1| <= C |du_k|^2, corrections in thicknesses H


def asymptotic_pair(corrections: list[float]) -> tuple[float, float]:
    """The last pair of successive Newton corrections in the asymptotic regime (|du_k| <= 1e-2 H)."""
    pairs = [(a, b) for a, b in zip(corrections[:-1], corrections[1:]) if b < a <= 1e-2]
    assert pairs, f"no Newton iteration in the asymptotic regime: {corrections}"
    return pairs[-1]


def _shared_fixture_names(item: pytest.Item) -> list[str]:
    """The module- or session-scoped fixtures of this suite (not of pytest or a plugin) an item uses."""
    names = []
    params = item.callspec.params if hasattr(item, "callspec") else {}
    for name in item.fixturenames:
        definitions = item._fixtureinfo.name2fixturedefs.get(name)
        if definitions and definitions[-1].scope in ("module", "session") and definitions[-1].baseid:
            # each parameter of a parametrised fixture is a run of its own
            names.append(f"{name}[{params[name]}]" if name in params else name)
    return names


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist (`make check` runs `-n auto --dist loadgroup`), the tests that share an
    expensive fixture (the draft runs of the paper's scenes, a transient run) go to one worker, so
    that each fixture is computed once; the other tests are spread freely. The units of work
    (a group, or a test on its own) are queued longest first by their `cost` marks (measured CPU
    seconds), so that no long unit is left for the end while the other worker idles."""
    parent: dict[str, str] = {}

    def root(name: str) -> str:
        while parent.setdefault(name, name) != name:
            name = parent[name]
        return name

    shared = {item.nodeid: _shared_fixture_names(item) for item in items}
    for names in shared.values():
        for other in names[1:]:
            parent[root(other)] = root(names[0])
    unit: dict[str, str] = {}
    cost: dict[str, float] = {}
    for item in items:
        names = shared[item.nodeid]
        unit[item.nodeid] = key = root(names[0]) if names else item.nodeid
        if names:
            item.add_marker(pytest.mark.xdist_group(key))
        mark = item.get_closest_marker("cost")
        cost[key] = max(cost.get(key, 0.0), mark.args[0] if mark else 0.0)
    items.sort(key=lambda item: -cost[unit[item.nodeid]])  # stable: collection order within a cost


def freefem_processes(marker: str) -> list[int]:
    """Pids of the FreeFem++ processes whose command line contains `marker` (e.g. an output folder)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cmdline = (proc / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if "FreeFem++" in cmdline and marker in cmdline:
                pids.append(int(proc.name))
    return pids


def confined_layer_linearised(scene: dict) -> tuple[float, float]:
    """The confined active layer after a small step of mu_ext, linearised at mu0: its effective
    diffusivity D_eff (m^2/s) and its final uptake alpha dmu V / Omega (mol). The vertical stress
    S_c33 = C3333 eps - (C3311 l_par' + (C3322 + C3333) l_perp') dmu = 0 gives J - 1 = alpha dmu
    (fiber frame, l' = d lambda / d mu, from hygromorph material by central differences)."""
    from hygromorph.material import material_table

    mu0, dmu = scene["environment"]["mu0"], scene["load"]["mu_ext"] - scene["environment"]["mu0"]
    table = material_table(scene, [mu0 - 0.01, mu0, mu0 + 0.01])
    dlpar = (table["lambda_par"].iloc[2] - table["lambda_par"].iloc[0]) / 0.02
    dlperp = (table["lambda_perp"].iloc[2] - table["lambda_perp"].iloc[0]) / 0.02
    c = table.iloc[1]
    alpha = (c["C3311"] * dlpar + (c["C3322"] + c["C3333"]) * dlperp) / c["C3333"]
    j0 = c["lambda0_par"] * c["lambda0_perp"] ** 2
    env, g = scene["environment"], scene["geometry"]
    d_eff = scene["layers"]["top"]["diffusivity"] * (1 - 1 / j0) / (env["gas_constant"] * env["temperature"] * alpha)
    volume = g["length"] * g["width"] * g["thickness_top"]
    return float(d_eff), float(alpha * dmu * volume / env["molar_volume"])


def crank_uptake_fraction(d_eff: float, h: float, t, terms: int = 2000):
    """Crank's series for the uptake fraction M(t)/M_inf of a layer of thickness h sealed on one face
    (eq. 4.18), at the times t (a number or an array)."""
    import numpy as np

    n = np.arange(terms)[:, None]
    times = np.atleast_1d(np.asarray(t, dtype=float))[None, :]
    fraction = 1 - (8 / ((2 * n + 1) ** 2 * np.pi ** 2) * np.exp(-((2 * n + 1) ** 2) * np.pi ** 2 * d_eff * times / h ** 2)).sum(axis=0)
    return fraction if np.ndim(t) else float(fraction[0])


def run_check(script: str, args: list[str], workdir: Path) -> None:
    """Runs an edp/ script; fails the test with the end of its log if it does not exit cleanly."""
    log = workdir / f"{Path(script).stem}.log"
    ff = run_script(script, args, workdir, log)
    if ff.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-30:])
        pytest.fail(f"{script} failed with exit code {ff.returncode}: {ff.error_line}\n{tail}")


@pytest.fixture(scope="session")
def steady_draft(tmp_path_factory) -> tuple[pd.DataFrame, Path]:
    """The eight steady scenes of Figs. 3-5 at draft quality: (regression rows, folder of runs)."""
    out = tmp_path_factory.mktemp("steady_draft")
    return run_scenes(STEADY_SCENES, "draft", out), out


@pytest.fixture(scope="session")
def steady_summaries(steady_draft) -> dict[str, dict]:
    _, out = steady_draft
    return {name: json.loads((out / name / "summary.json").read_text()) for name in STEADY_SCENES}
