"""The active layer's swelling states and moduli, computed by FreeFEM from edp/constitutive.idp."""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import pandas as pd

from .freefem import FreeFemError, run_script
from .scene import freefem_arguments, relative_humidity

VOIGT = ("11", "22", "33", "23", "13", "12")


def material_table(scene: dict[str, Any], mu_values: list[float], layer: str = "top") -> pd.DataFrame:
    """One row per chemical potential: its relative humidity, stretches, J, c/c0 and the 36 moduli
    C_IJKL (Pa, fiber frame)."""
    if scene["layers"][layer]["model"] != "active":
        raise FreeFemError(f"layers.{layer} is passive: its law (5.2) does not depend on mu")
    args = freefem_arguments(scene)
    if layer != "top":  # material.edp reads the top layer's keys
        for key, value in scene["layers"][layer].items():
            args += [f"-hm_layers_top_{key}", value if isinstance(value, str) else repr(value)]
    with tempfile.TemporaryDirectory(prefix="hygromorph-material-") as tmp:
        out = Path(tmp) / "material.csv"
        mu_list = ":".join(repr(float(m)) for m in mu_values)
        ff = run_script("material.edp", args + ["-hm_material_mu", mu_list, "-hm_material_out", str(out)],
                        Path(tmp), Path(tmp) / "log.txt")
        if ff.returncode != 0 or not out.exists():
            raise FreeFemError(ff.error_line or f"material.edp failed (exit code {ff.returncode})")
        table = pd.read_csv(out)
    table.insert(1, "relative_humidity", [relative_humidity(m, scene["environment"]) for m in table["mu"]])
    return table


def format_material(table: pd.DataFrame) -> str:
    """Readable text: per chemical potential, the stretches and the 6x6 moduli in MPa."""
    lines = []
    for _, row in table.iterrows():
        lines.append(f"mu = {row['mu']:g} J/mol   (relative humidity {row['relative_humidity']:.5f})")
        lines.append(f"  lambda0_par = {row['lambda0_par']:.6f}   lambda0_perp = {row['lambda0_perp']:.6f}   (reference state)")
        lines.append(f"  lambda_par  = {row['lambda_par']:.6f}   lambda_perp  = {row['lambda_perp']:.6f}   "
                     f"J = {row['J']:.6f}   c/c0 = {row['c_over_c0']:.6f}")
        lines.append("  moduli C(mu) in the fiber frame (MPa), Voigt order 11 22 33 23 13 12:")
        for r in VOIGT:
            lines.append("    " + " ".join(f"{row[f'C{r}{c}'] / 1e6:11.4f}" for c in VOIGT))
    return "\n".join(lines)
