"""Free swelling and the moduli C(mu) of an active layer, in numpy: the reduced model's own input.

The project's constitutive formulas live in edp/constitutive.idp; this is a line-by-line port of
its scalar layer (the reference relation (3.2)-(3.3), the target (3.6)-(3.7), the moduli of
Appendix B as corrected in docs/model.md: beta = 4 gamma G lambda0_par^4 / J0, sigma1 = J f'(J) +
J^2 W''_mix(J), sigma2 = -2 J f'(J), f' = W'_mix - mu / Omega) and of the law the solver builds
from them (S_c = beta (A:E) A + sigma1 (Chat:E) Chat + sigma2 Chat E Chat, edp/hm_load.idp), kept
only so that `hygromorph estimate` (hygromorph/reduced.py) needs no FreeFEM. It is not a second
source of truth: tests/test_reduced.py checks it against FreeFEM's own `material_table`
(stretches and all 36 moduli, to 1e-9 relative, at several mu); change constitutive.idp and that
test says this copy must follow.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def mix_energy_dj(J: float, J0: float, chi: float, omega: float, rt: float) -> float:
    """W'_mix(J), (A.8)."""
    phi = J * J0
    return rt / omega * (math.log((phi - 1.0) / phi) + 1.0 / phi + chi / phi ** 2)


def mix_energy_djj(J: float, J0: float, chi: float, omega: float, rt: float) -> float:
    """W''_mix(J)."""
    phi = J * J0
    return rt / omega * J0 * (1.0 / (phi * (phi - 1.0)) - 1.0 / phi ** 2 - 2.0 * chi / phi ** 3)


def dry_stretch_perp(l_par: float, gamma: float) -> float:
    """(3.2) / (3.6): the dry-frame perpendicular stretch that goes with a parallel one."""
    return l_par * math.sqrt(1.0 + 2.0 * gamma * (l_par ** 2 - 1.0))


def swelling_potential(l_par: float, G: float, gamma: float, chi: float, omega: float, rt: float) -> float:
    """(3.3) / (3.7): the chemical potential of free swelling to the dry-frame stretch l_par."""
    phi = l_par * dry_stretch_perp(l_par, gamma) ** 2
    return G * omega / l_par + rt * (math.log((phi - 1.0) / phi) + 1.0 / phi + chi / phi ** 2)


def dry_limit_stretch(gamma: float) -> float:
    """The parallel stretch at which phi = 1 (bisection, as hmDryLimitStretch)."""
    lo, hi = 1e-3, 1.0
    while hi * dry_stretch_perp(hi, gamma) ** 2 <= 1.0:
        hi *= 2.0
    it = 0
    while it < 200 and hi - lo > 1e-16 * hi:
        mid = 0.5 * (lo + hi)
        sq = 1.0 + 2.0 * gamma * (mid ** 2 - 1.0)
        if sq > 0 and mid ** 3 * sq > 1.0:
            hi = mid
        else:
            lo = mid
        it += 1
    return hi


def dry_stretch_par(mu: float, G: float, gamma: float, chi: float, omega: float, rt: float) -> float | None:
    """Dry-frame parallel stretch of free swelling at mu (bisection, as hmDryStretchPar); None: no root."""
    dry = dry_limit_stretch(gamma)
    lo, hi, grow = dry, 2.0 * dry, 0
    while swelling_potential(hi, G, gamma, chi, omega, rt) < mu and grow < 80:
        lo, hi, grow = hi, 2.0 * hi, grow + 1
    if grow >= 80:
        return None
    it = 0
    while it < 300 and hi - lo > 2e-16 * hi:
        mid = 0.5 * (lo + hi)
        if mid * dry_stretch_perp(mid, gamma) ** 2 <= 1.0:
            lo = mid
        elif swelling_potential(mid, G, gamma, chi, omega, rt) < mu:
            lo = mid
        else:
            hi = mid
        it += 1
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class ActiveState:
    """hmActiveState: the reference (dry-frame) stretches, the target from the reference, the moduli."""

    lambda0_par: float
    lambda0_perp: float
    lambda_par: float
    lambda_perp: float
    beta: float
    sigma1: float
    sigma2: float

    @property
    def J(self) -> float:
        return self.lambda_par * self.lambda_perp ** 2

    @property
    def J0(self) -> float:
        return self.lambda0_par * self.lambda0_perp ** 2


class SwellingError(ValueError):
    """(3.3) or (3.7) has no root for these parameters."""


def active_state(mu: float, mu0: float, G: float, gamma: float, chi: float, omega: float, rt: float) -> ActiveState:
    """The state of an active layer at chemical potential mu (as hmActiveState)."""
    l0par = dry_stretch_par(mu0, G, gamma, chi, omega, rt)
    lpar_dry = dry_stretch_par(mu, G, gamma, chi, omega, rt)
    if l0par is None or lpar_dry is None or l0par <= 0 or lpar_dry <= 0:
        raise SwellingError(f"no swelling state at mu = {mu:g} J/mol (equations (3.6)-(3.7) have no root)")
    l0perp = dry_stretch_perp(l0par, gamma)
    lpar, lperp = lpar_dry / l0par, dry_stretch_perp(lpar_dry, gamma) / l0perp
    J0, J = l0par * l0perp ** 2, lpar * lperp ** 2
    fj = mix_energy_dj(J, J0, chi, omega, rt) - mu / omega
    return ActiveState(
        lambda0_par=l0par, lambda0_perp=l0perp, lambda_par=lpar, lambda_perp=lperp,
        beta=4.0 * gamma * G * l0par ** 4 / J0,
        sigma1=J * fj + J ** 2 * mix_energy_djj(J, J0, chi, omega, rt),
        sigma2=-2.0 * J * fj,
    )


def fiber_projector(theta_deg: float) -> np.ndarray:
    """A = a (x) a with a = (cos theta, sin theta, 0)."""
    t = math.radians(theta_deg)
    a = np.array([math.cos(t), math.sin(t), 0.0])
    return np.outer(a, a)


def transverse(par: float, perp: float, A: np.ndarray) -> np.ndarray:
    """par A + perp P with P = I - A (hmLawSetSym)."""
    return perp * np.eye(3) + (par - perp) * A


def law_moduli(A: np.ndarray, chat: np.ndarray, beta: float, sigma1: float, sigma2: float) -> np.ndarray:
    """C_IJKL of S_c = beta (A:E) A + sigma1 (Chat:E) Chat + sigma2 Chat E Chat (3x3x3x3, Pa)."""
    return (beta * np.einsum("ij,kl->ijkl", A, A) + sigma1 * np.einsum("ij,kl->ijkl", chat, chat)
            + 0.5 * sigma2 * (np.einsum("ik,jl->ijkl", chat, chat) + np.einsum("il,jk->ijkl", chat, chat)))


VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))  # 11 22 33 23 13 12, as material.edp


def voigt_table(C: np.ndarray) -> np.ndarray:
    """The 6x6 tensor components C_IJKL in material.edp's order (not engineering-shear Voigt)."""
    return np.array([[C[i, j, k, l] for (k, l) in VOIGT] for (i, j) in VOIGT])
