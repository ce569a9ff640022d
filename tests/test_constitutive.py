"""Constitutive relations (edp/constitutive.idp) against the full Flory-Rehner energy (2.1)-(2.3).

The solver's law S_c = C(mu) E must be the second derivative 4 d2W/dC2 of the full energy at the
target state; finite differences of that energy are the check that counts (docs/model.md): they catch
the typos of Appendix B as printed.
"""
from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest

from conftest import run_check

MU = (-350.0, -100.0, -30.0)


@pytest.fixture(scope="module")
def checks(tmp_path_factory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("constitutive")
    run_check("checks/constitutive_fd.edp", ["-hm_check_mu", ":".join(map(str, MU)), "-hm_check_angle", "30",
                                              "-hm_check_out", str(out / "fd.csv")], out)
    table = pd.read_csv(out / "fd.csv")
    table["error"] = (table["computed"] - table["reference"]).abs() / table["scale"]
    return table


def test_reference_state_solves_3_2_and_3_3_to_round_off(checks):
    rows = checks[checks["check"] == "reference_mu"]
    assert len(rows) == len(MU)
    assert rows["error"].max() < 1e-12


def test_target_at_mu0_is_the_identity(checks):
    rows = checks[checks["check"] == "target_at_mu0"]
    assert rows["error"].max() < 1e-13


def test_energy_is_stationary_at_the_target_state(checks):
    """dW/dC vanishes at Cbar(mu) (finite differences of (2.1)), relative to the shear modulus."""
    rows = checks[checks["check"] == "gradient"]
    assert len(rows) == 6 * len(MU)
    assert rows["error"].max() < 1e-6


@pytest.mark.parametrize("mu", MU)
def test_moduli_equal_the_finite_difference_hessian_of_the_full_energy(checks, mu):
    """C(mu) = 4 d2W/dC2 at Cbar(mu) to 1e-5 relative, fibers at 30 deg (lab frame)."""
    rows = checks[(checks["check"] == "moduli") & (checks["mu"] == mu)]
    assert len(rows) == 36
    assert rows["error"].max() < 1e-5


def test_swelling_potential_derivative_matches_finite_differences(checks):
    """d mu / d lambda along the target relation, used to differentiate lambdabar(mu)."""
    rows = checks[checks["check"] == "potential_derivative"]
    assert len(rows) == len(MU)
    assert rows["error"].max() < 1e-7


def test_the_field_law_of_the_coupled_solver_equals_the_scalar_law(checks):
    """The active law on quadrature-point fields (array arithmetic, the coupled solver's path)
    gives the scalar law's target stretches, moduli and beta to the accuracy of the two root
    solves of (3.7) (each to |mu(L) - mu| <= 1e-12 RT, which moves sigma1 by up to ~1e-11
    relative), and mu-derivatives equal to central differences of the scalar law (step 1e-4 RT:
    truncation ~1e-7)."""
    rows = checks[checks["check"] == "field_law"]
    assert set(rows["mu"]) == set(MU)
    values, derivatives = rows[~rows["i"].between(5, 8)], rows[rows["i"].between(5, 8)]
    assert len(values) and len(derivatives)
    assert values["error"].max() < 1e-10
    assert derivatives["error"].max() < 1e-5


def test_the_moduli_check_catches_the_missing_factor_4_of_printed_B1(tmp_path):
    """With the fiber term of (B.1) as printed (no factor 4), the same check fails by far."""
    run_check("checks/constitutive_fd.edp", ["-hm_check_mu", "-100", "-hm_check_angle", "30", "-hm_check_beta_factor", "0.25",
                                              "-hm_check_out", str(tmp_path / "fd.csv")], tmp_path)
    table = pd.read_csv(tmp_path / "fd.csv")
    rows = table[table["check"] == "moduli"]
    error = ((rows["computed"] - rows["reference"]).abs() / rows["scale"]).max()
    assert error > 1e-2


def test_material_command_reports_the_reference_swelling_of_model_md():
    """hygromorph material: lambda0_par ~ 1.1944, lambda0_perp ~ 1.2924 with R = 8.314 (docs/model.md)."""
    out = subprocess.run([sys.executable, "-m", "hygromorph", "material", "--mu", "-100", "--mu", "-30", "--format", "csv"],
                         capture_output=True, text=True, check=True).stdout
    from io import StringIO
    table = pd.read_csv(StringIO(out))
    assert list(table["mu"]) == [-100.0, -30.0]
    assert table["lambda0_par"].iloc[0] == pytest.approx(1.1944, abs=1e-4)
    assert table["lambda0_perp"].iloc[0] == pytest.approx(1.2924, abs=1e-4)
    assert table["lambda_par"].iloc[0] == pytest.approx(1.0, abs=1e-14)
    # wetting swells more across the fibers than along them (gamma > 0)
    assert table["lambda_perp"].iloc[1] > table["lambda_par"].iloc[1] > 1.0
    # Voigt 6x6 in the fiber frame: symmetric, transversely isotropic about the fiber
    row = table.iloc[1]
    assert row["C1122"] == pytest.approx(row["C2211"], rel=1e-12)
    assert row["C2222"] == pytest.approx(row["C3333"], rel=1e-12)
    assert row["C1212"] == pytest.approx(row["C1313"], rel=1e-12)
    assert row["C2323"] == pytest.approx(0.5 * (row["C2222"] - row["C2233"]), rel=1e-10)
