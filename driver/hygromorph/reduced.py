"""A closed-form reduced model: the strip as a laminated bilayer plate (docs/reduced-model.md).

`estimate(scene)` answers in milliseconds, without FreeFEM, what shape a resolved scene's strip
takes: each layer's natural (stress-free) in-plane Green-Lagrange strain e* = (Cbar - I)/2 and
plane-stress stiffness Q (from the same law as the solver, S_c = C (E - e*); the active layer's
Cbar and C(mu) come from hygromorph/swelling.py, a port of edp/constitutive.idp checked against
FreeFEM in tests/test_reduced.py), the laminate's A, B, D matrices about the interface z = 0,
and the natural mid-plane strain e0 and curvature tensor K0 that make the resultants vanish.
A strip of width W then takes one uniform curvature K, minimising the bending energy about K0
plus the stretching that a Gaussian curvature det K forces across the width: K = K0 for a narrow
ribbon, a cylinder (det K = 0) for a wide strip; `ribbon_parameter` = W^2 |K0| / H says which.
The mid-line's Darboux vector is k1 = K_xx / lambda, tau = -K_xy / lambda (lambda the mid-line's
stretch; shapes.py's signs), k2 = 0, and K_yy is the `width_curvature`. The mid-line is the ideal
helix clamped at x = 0 with frame d3 = x, d1 = y, d2 = z, integrated in closed form (Rodrigues),
after a clamp layer of W/2 where the clamp keeps the cross-section flat.

    python -m hygromorph.reduced --compare tests/references/steady_draft.csv
prints the reduced model against recorded 3D values (the table of docs/reduced-model.md).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .swelling import active_state, fiber_projector, law_moduli, transverse

UNITS = {"tip_displacement": "m", "curvature": "1/m", "twist": "1/m", "width_curvature": "1/m", "helix_radius": "m",
         "helix_pitch": "m", "axial_width": "m", "natural_curvature": "1/m", "clamp_curvature": "1/m"}
IN_PLANE = ((0, 0), (1, 1), (0, 1))  # Voigt order 11, 22, 12 (engineering shear 2 E12)
DECOUPLING_TOL = 1e-12


@dataclass(frozen=True)
class Layer:
    """One layer of the laminate: C_IJKL (Pa), natural strain e* (3x3), reference z range (m)."""

    moduli: np.ndarray
    eigenstrain: np.ndarray
    z_bottom: float
    z_top: float


def layer_law(layer: dict[str, Any], scene: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(C_IJKL, Cbar) of a layer at the end of the scene's load, as edp/hm_load.idp builds them.

    Passive: S_c = 2 G E + k tr(E) I, Cbar = I. Active, target load: Cbar = lambda_par^2 A +
    lambda_perp^2 P with C(mu0) (Chat = I). Active, steady (and a transient's end state): free
    swelling at mu_ext from the reference at mu0, Cbar = lambda_par^2 A + lambda_perp^2 P with
    C(mu_ext) taken at Chat = Cbar^-1.
    """
    if layer["model"] == "passive":
        eye = np.eye(3)
        return law_moduli(eye, eye, 0.0, layer["lame_modulus"], 2.0 * layer["shear_modulus"]), eye
    env, load = scene["environment"], scene["load"]
    mu0 = env["mu0"]
    mu = mu0 if load["kind"] == "target" else load["mu_ext"]
    state = active_state(mu, mu0, layer["shear_modulus"], layer["anisotropy"], layer["flory_chi"],
                         env["molar_volume"], env["gas_constant"] * env["temperature"])
    A = fiber_projector(layer["fiber_angle"])
    chat = transverse(state.lambda_par ** -2, state.lambda_perp ** -2, A)
    if load["kind"] == "target":
        cbar = transverse(load["lambda_par"] ** 2, load["lambda_perp"] ** 2, A)
    else:
        cbar = transverse(state.lambda_par ** 2, state.lambda_perp ** 2, A)
    return law_moduli(A, chat, state.beta, state.sigma1, state.sigma2), cbar


def plane_stress(C: np.ndarray) -> np.ndarray:
    """In-plane stiffness Q (3x3 on (E11, E22, 2 E12)) with S_33 = 0 condensed.

    For a law built from A, Chat (principal axes in the plane and along z) and I, the in-plane
    components do not couple to E13, E23 (C_ijc3 = 0 for ij in 11, 22, 12, 33 and c = 1, 2, checked here), so S_13 = S_23 = 0 leaves
    them free and only S_33 = 0 needs condensing.
    """
    pairs = [(0, 0), (1, 1), (0, 1), (2, 2)]  # in-plane and 33 strains, against E13, E23
    coupling = max(abs(C[i, j, c, 2]) for (i, j) in pairs for c in range(2))
    if coupling > DECOUPLING_TOL * np.abs(C).max():
        raise ValueError("the out-of-plane shear couples to the in-plane strains: not a plate law")
    Q = np.empty((3, 3))
    for r, (i, j) in enumerate(IN_PLANE):
        for c, (k, l) in enumerate(IN_PLANE):
            Q[r, c] = C[i, j, k, l] - C[i, j, 2, 2] * C[2, 2, k, l] / C[2, 2, 2, 2]
    return Q


def strain_vector(E: np.ndarray) -> np.ndarray:
    return np.array([E[0, 0], E[1, 1], 2.0 * E[0, 1]])


def isotropic_layer(young: float, poisson: float, eigenstrain: float, z_bottom: float, z_top: float) -> Layer:
    """An isotropic layer with an isotropic natural strain (for Timoshenko's bimetal)."""
    lame = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    shear = young / (2 * (1 + poisson))
    eye = np.eye(3)
    return Layer(law_moduli(eye, eye, 0.0, lame, 2.0 * shear), eigenstrain * eye, z_bottom, z_top)


def scene_layers(scene: dict[str, Any]) -> list[Layer]:
    """The two layers: top z in [0, h_top], bottom z in [-h_bottom, 0] (reference)."""
    g = scene["geometry"]
    out = []
    for name, z0, z1 in (("top", 0.0, g["thickness_top"]), ("bottom", -g["thickness_bottom"], 0.0)):
        C, cbar = layer_law(scene["layers"][name], scene)
        out.append(Layer(C, 0.5 * (cbar - np.eye(3)), z0, z1))
    return out


def laminate(layers: list[Layer]) -> tuple[np.ndarray, np.ndarray]:
    """The 6x6 [[A, B], [B, D]] on (e0, K) (Voigt, engineering shear and twist 2 K12) and the
    natural resultants (N0, M0) = sum over layers of int Q e* (1, z) dz, z from the interface."""
    ABD = np.zeros((6, 6))
    NM0 = np.zeros(6)
    for layer in layers:
        Q = plane_stress(layer.moduli)
        z0, z1 = layer.z_bottom, layer.z_top
        w = [z1 - z0, (z1 ** 2 - z0 ** 2) / 2, (z1 ** 3 - z0 ** 3) / 3]
        ABD[:3, :3] += Q * w[0]
        ABD[:3, 3:] += Q * w[1]
        ABD[3:, :3] += Q * w[1]
        ABD[3:, 3:] += Q * w[2]
        n0 = Q @ strain_vector(layer.eigenstrain)
        NM0[:3] += n0 * w[0]
        NM0[3:] += n0 * w[1]
    return ABD, NM0


def tensor(v: np.ndarray) -> np.ndarray:
    """(v11, v22, 2 v12) -> the symmetric 2x2 tensor."""
    return np.array([[v[0], v[2] / 2], [v[2] / 2, v[1]]])


def natural_state(layers: list[Layer]) -> tuple[np.ndarray, np.ndarray]:
    """(e0, K0), 2x2 lab-frame tensors: E = e0 + z K0 makes N = M = 0 (the stress-free plate)."""
    ABD, NM0 = laminate(layers)
    sol = np.linalg.solve(ABD, NM0)
    return tensor(sol[:3]), tensor(sol[3:])


_HESS_DET = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -0.5]])  # of det K in (K11, K22, 2 K12)


def bending_stiffness(ABD: np.ndarray) -> np.ndarray:
    """D* = D - B A^-1 B: the bending stiffness with the mid-plane strain relaxed."""
    A, B, D = ABD[:3, :3], ABD[:3, 3:], ABD[3:, 3:]
    return D - B.T @ np.linalg.solve(A, B)


def strip_curvature(ABD: np.ndarray, NM0: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """(e0, K) of a strip of width W with a uniform curvature K: the minimiser of
        f(K) = 1/2 (K - K0) . D* (K - K0) + 1/2 S W^4 / 720 (det K)^2,
    D* = D - B A^-1 B the bending stiffness at relaxed mid-plane strain, S = 1 / (ABD^-1)_11 the
    strip's axial membrane stiffness: a Gaussian curvature det K forces the axial strain
    det K (y^2 - W^2/12) / 2 across the width, whose energy is the second term. W -> 0: K = K0
    (a narrow ribbon takes its natural curvature); W^2 |K0| / H >> 1: det K -> 0, a cylinder
    (a wide strip is developable). Damped Newton from K0 and from the best cylinder in each of
    36 directions; the lowest minimum found wins."""
    sol = np.linalg.solve(ABD, NM0)
    A, B = ABD[:3, :3], ABD[:3, 3:]
    e00, k0 = sol[:3], sol[3:]
    Ds = bending_stiffness(ABD)
    stiff = width ** 4 / 720.0 / np.linalg.inv(ABD)[0, 0]
    scale = max(float(np.abs(k0).max()), 1e-300)

    def energy(k: np.ndarray) -> float:
        g = k[0] * k[1] - k[2] ** 2 / 4
        return float(0.5 * (k - k0) @ Ds @ (k - k0) + 0.5 * stiff * g * g)

    def newton(k: np.ndarray) -> np.ndarray:
        for _ in range(200):
            g = k[0] * k[1] - k[2] ** 2 / 4
            dg = np.array([k[1], k[0], -k[2] / 2])
            grad = Ds @ (k - k0) + stiff * g * dg
            hess = Ds + stiff * (np.outer(dg, dg) + g * _HESS_DET)
            shift = 0.0  # Levenberg shift until the Hessian is positive definite, and not nearly singular
            while np.linalg.eigvalsh(hess + shift * np.eye(3)).min() <= 1e-12 * np.abs(hess).max():
                shift = max(2 * shift, 1e-8 * np.abs(hess).max())
            step = -np.linalg.solve(hess + shift * np.eye(3), grad)
            t, f0 = 1.0, energy(k)
            while energy(k + t * step) > f0 + 1e-4 * t * (grad @ step) and t > 1e-12:
                t /= 2
            k = k + t * step
            if np.abs(t * step).max() < 1e-13 * scale:
                break
        return k

    starts = [k0.copy()]
    for phi in np.linspace(0.0, math.pi, 36, endpoint=False):
        v = np.array([math.cos(phi) ** 2, math.sin(phi) ** 2, math.sin(2 * phi)])  # a cylinder along phi
        starts.append(v * (v @ Ds @ k0) / (v @ Ds @ v))
    best = min((newton(k) for k in starts), key=energy)
    e0 = e00 - np.linalg.solve(A, B @ (best - k0))
    return tensor(e0), tensor(best)


def rod_position(darboux: tuple[float, float, float], s: float) -> np.ndarray:
    """Position at arc length s of the rod with constant material Darboux components (k1, k2, tau),
    from the origin with d3 = x, d1 = y, d2 = z: r(s) = int_0^s exp(t [w]x) x dt, w = k1 y + k2 z + tau x."""
    k1, k2, tau = darboux
    omega = np.array([tau, k1, k2])
    w = float(np.linalg.norm(omega))
    e = np.array([1.0, 0.0, 0.0])
    if w * s < 1e-8:
        return s * e
    n = omega / w
    return (e * math.sin(w * s) + np.cross(n, e) * (1 - math.cos(w * s)) + n * (n @ e) * (w * s - math.sin(w * s))) / w


def rod_rotation(darboux: tuple[float, float, float], s: float) -> np.ndarray:
    """The frame's rotation exp(s [w]x) after arc length s (columns: d3, d1, d2 in the lab frame's x, y, z order)."""
    k1, k2, tau = darboux
    omega = np.array([tau, k1, k2])
    w = float(np.linalg.norm(omega))
    if w * s < 1e-12:
        return np.eye(3)
    n = omega / w
    cross = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(w * s) * cross + (1 - math.cos(w * s)) * cross @ cross


CLAMP_LAYER = 0.5  # length of the clamp's boundary layer, in widths (fig3b draft: the twist is half-grown at 0.4 W)


def clamped_tip(clamp: tuple[float, float, float], helix: tuple[float, float, float], length: float,
                layer: float) -> np.ndarray:
    """Position of the end of a rod of the Darboux vector `clamp` over [0, layer], then `helix`."""
    return rod_position(clamp, layer) + rod_rotation(clamp, layer) @ rod_position(helix, length - layer)


def estimate(scene: dict[str, Any]) -> dict[str, Any]:
    """The reduced model's outputs for a resolved scene, with summary.json's key names (SI units)."""
    g = scene["geometry"]
    ABD, NM0 = laminate(scene_layers(scene))
    K0 = tensor(np.linalg.solve(ABD, NM0)[3:])
    e0, K = strip_curvature(ABD, NM0, g["width"])
    stretch = math.sqrt(1.0 + 2.0 * e0[0, 0])  # of the mid-line (the interface), E = (C - I)/2
    k1, tau = float(K[0, 0]) / stretch, -float(K[0, 1]) / stretch  # per reference length (shapes.py)
    length, H = g["length"], g["thickness_top"] + g["thickness_bottom"]
    omega2 = k1 ** 2 + tau ** 2
    # the clamp keeps the cross-section flat (K_yy = K_xy = 0) at x = 0: over a layer of W/2 the strip
    # bends with the K_xx that minimises (K - K0) . D* (K - K0) under that constraint
    k0v, Ds = np.linalg.solve(ABD, NM0)[3:], bending_stiffness(ABD)
    k1_clamp = float((Ds @ k0v)[0] / Ds[0, 0]) / stretch
    layer = min(CLAMP_LAYER * g["width"], length)
    tip = stretch * clamped_tip((k1_clamp, 0.0, 0.0), (k1, 0.0, tau), length, layer) - np.array([length, 0.0, 0.0])
    out: dict[str, Any] = {
        "scene": scene["name"],
        "model": "reduced: laminated bilayer plate, uniform-curvature strip (docs/reduced-model.md)",
        "tip_displacement": [float(v) for v in tip],
        "curvature": [float(k1), 0.0],
        "twist": float(tau),
        "width_curvature": float(K[1, 1]),
        "helix_radius": None, "helix_pitch": None, "turns": None, "axial_width": None, "self_overlap": False,
        "midline_stretch": stretch,
        "clamp_curvature": k1_clamp,
        "natural_curvature": [float(K0[0, 0]), float(K0[1, 1]), float(K0[0, 1])],
        "ribbon_parameter": float(g["width"] ** 2 * np.abs(np.linalg.eigvalsh(K0)).max() / H),
    }
    if omega2 * length ** 2 > 1e-6:  # as shapes.py: bent or twisted
        out["helix_radius"] = float(abs(k1) / omega2)
        out["helix_pitch"] = float(2 * math.pi * abs(tau) / omega2)
        out["turns"] = float(math.sqrt(omega2) * length / (2 * math.pi))
        out["axial_width"] = float(g["width"] * abs(k1) / math.sqrt(omega2))  # W |d1 . axis|, axis along (tau, k1, 0)
        out["self_overlap"] = bool(out["turns"] > 1 and out["helix_pitch"] < out["axial_width"])
    out["regime"] = regime(out["ribbon_parameter"])
    out["warnings"] = known_failures(out, np.linalg.eigvalsh(K0))
    if not out["warnings"]:
        del out["warnings"]
    out["units"] = UNITS
    return out


# A clamp-driven barrel: the width curls (|K_yy|) more than BARREL times the mid-line bends or twists,
# so that the strip's bending along its length is all in the clamp's boundary layer (fig3c, fig4a).
BARREL = 3.0


def clamp_driven_barrel(out: dict[str, Any]) -> bool:
    """Whether an estimate (estimate()) is a barrel whose bend comes from the clamp alone."""
    k1, tau, kw = out["curvature"][0], out["twist"], out["width_curvature"]
    return abs(kw) > BARREL * max(abs(k1), abs(tau))


NARROW, WIDE = 3.0, 30.0  # ribbon parameter W^2 |K0| / H: Gaussian-curvature energy ~ parameter^2 / 60


def regime(ribbon_parameter: float) -> str:
    if ribbon_parameter < NARROW:
        return "narrow"
    return "wide" if ribbon_parameter > WIDE else "transition"


def known_failures(out: dict[str, Any], principal: np.ndarray) -> list[str]:
    """Where the estimate is known to be off the 3D model (docs/reduced-model.md)."""
    notes = []
    k1, wc = out["curvature"][0], out["width_curvature"]
    if abs(wc) > 3 * max(abs(k1), abs(out["twist"])):
        notes.append("a barrel (the width curls, the mid-line stays straight): the clamp, which keeps the cross-section "
                     "flat at x = 0, bends it along x near x = 0; the tip takes that from a clamp layer of W/2, a rough "
                     "rule")
    if out["regime"] != "narrow" and principal[0] * principal[1] > 0 and min(abs(principal)) > 0.5 * max(abs(principal)):
        notes.append("the natural curvature is nearly spherical (principal curvatures of one sign, within a factor 2) "
                     "on a strip that is not narrow: which direction it rolls in is set by its free edges (a free "
                     "strip rolls as a clamped one), not by this uniform-curvature estimate")
    if out["self_overlap"]:
        notes.append(f"{out['turns']:.2f} turns with a pitch below the strip's axial width: the turns pass through "
                     "each other (no contact, as in the 3D model)")
    return notes


def csv_row(summary: dict[str, Any]) -> dict[str, Any]:
    """One table row with the sweep tables' column names (tip_ux_m, curvature_k1_per_m, ...)."""
    from .sweep import summary_columns

    return summary_columns({k: v for k, v in summary.items() if k != "model"})


def format_estimate(summary: dict[str, Any], fmt: str) -> str:
    """The estimate as `hygromorph run` prints a summary (table), as JSON, or as one CSV row."""
    if fmt == "json":
        return json.dumps(summary, indent=2)
    if fmt == "csv":
        row = csv_row(summary)
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(row)
        writer.writerow("" if v is None else repr(v) if isinstance(v, float) else v for v in row.values())
        return text.getvalue().rstrip("\n")
    from .cli import format_summary

    rows = {k: v for k, v in summary.items() if k not in ("model", "scene")}
    return f"{summary['scene']}: {summary['model']}\n" + format_summary(rows)




def compare(reference: Path, cases: Path) -> list[dict[str, Any]]:
    """Reduced model against a table of 3D runs with columns scene, tip_ux, tip_uy, tip_uz, k1, k2, tau,
    width_curvature (tests/references/steady_draft.csv); the scenes are cases/<scene>.toml."""
    from .scene import load_scene_file, resolve

    rows = []
    with open(reference, newline="") as f:
        for ref in csv.DictReader(f):
            est = estimate(resolve(load_scene_file(cases / f"{ref['scene']}.toml")))
            r = {k: float(v) for k, v in ref.items() if k != "scene"}
            omega2 = r["k1"] ** 2 + r["k2"] ** 2 + r["tau"] ** 2
            tip3d = np.array([r["tip_ux"], r["tip_uy"], r["tip_uz"]])
            rows.append({
                "scene": ref["scene"], "k1_3d": r["k1"], "k1": est["curvature"][0],
                "twist_3d": r["tau"], "twist": est["twist"],
                "pitch_3d": 2 * math.pi * abs(r["tau"]) / omega2, "turns_3d": r["turns"], "pitch": est["helix_pitch"] or 0.0,
                "width_curvature_3d": r["width_curvature"], "width_curvature": est["width_curvature"],
                "tip_3d": tip3d, "tip": np.array(est["tip_displacement"]),
                "tip_error": float(np.linalg.norm(np.array(est["tip_displacement"]) - tip3d) / np.linalg.norm(tip3d)),
                "ribbon_parameter": est["ribbon_parameter"],
            })
    return rows


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """A Markdown table: 3D, reduced and relative error per output (errors of near-zero values as '-')."""

    def err(a: float, b: float, scale: float) -> str:
        return "-" if abs(a) < 1e-2 * scale else f"{100 * (b - a) / abs(a):+.1f} %"

    lines = ["| scene | k1 3D / reduced (1/m) | err | twist 3D / reduced (1/m) | err | pitch 3D / reduced (mm) | err "
             "| tip 3D / reduced (mm) | err | width curv. 3D / reduced (1/m) | W^2 abs(K)/H |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        scale = max(abs(r["k1_3d"]), abs(r["twist_3d"]), abs(r["width_curvature_3d"]))
        tips = "(" + ", ".join(f"{1e3 * v:.1f}" for v in r["tip_3d"]) + ") / (" + \
               ", ".join(f"{1e3 * v:.1f}" for v in r["tip"]) + ")"
        lines.append(
            f"| {r['scene']} | {r['k1_3d']:.1f} / {r['k1']:.1f} | {err(r['k1_3d'], r['k1'], scale)} "
            f"| {r['twist_3d']:.1f} / {r['twist']:.1f} | {err(r['twist_3d'], r['twist'], scale)} "
            + (f"| {1e3 * r['pitch_3d']:.2f} / {1e3 * r['pitch']:.2f} | {err(r['pitch_3d'], r['pitch'], 1e-3)} "
               if r["turns_3d"] > 0.25 else "| - (no helix) | - ")
            + f"| {tips} | {100 * r['tip_error']:.0f} % "
            f"| {r['width_curvature_3d']:.1f} / {r['width_curvature']:.1f} | {r['ribbon_parameter']:.2g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.reduced", description=__doc__.splitlines()[0])
    parser.add_argument("--compare", required=True, metavar="CSV", help="3D results, e.g. tests/references/steady_draft.csv")
    parser.add_argument("--cases", default="cases", help="folder of the scenes named in the table")
    args = parser.parse_args(argv)
    print(format_comparison(compare(Path(args.compare), Path(args.cases))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
