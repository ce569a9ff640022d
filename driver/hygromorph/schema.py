"""The scene schema: every key a scene may set, its type, default, unit and allowed range.

This is the one place where defaults live. The FreeFEM scripts carry the same defaults for
by-hand runs (edp/hm_params.idp); tests/test_scene.py keeps the two equal. Units are SI
(m, Pa, J/mol, K, s) with angles in degrees.

The default scene is the paper's Fig. 3(b): a 50 mm x 5 mm x 200 um bilayer, active top layer
with fibers at 45 degrees and a freely assigned target lambda_par = 1.04, lambda_perp = 1 on a
passive bottom layer, clamped at x = 0 (Table 1, with R = 8.314 J/(mol K); docs/model.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .errors import HygromorphError


@dataclass(frozen=True)
class Key:
    """One scene key: type, default, unit, bounds (inclusive unless open), choices, meaning."""

    kind: type
    default: Any
    unit: str = ""
    doc: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()

    def describe_range(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        rng = " and ".join(parts) if parts else "any value"
        return f"{self.kind.__name__} {rng}" + (f" ({self.unit})" if self.unit else "")


def positive(default: float, unit: str, doc: str, high: float | None = None) -> Key:
    return Key(float, default, unit, doc, low=0.0, low_open=True, high=high)


# Layer models. A layer's table holds only the keys its model uses.
ACTIVE_KEYS = {
    "model": Key(str, "active", doc="layer model", choices=("active", "passive")),
    "shear_modulus": positive(30e6, "Pa", "shear modulus G of the dry network (2.2)", high=1e12),
    "anisotropy": Key(float, 0.2, "", "fiber stiffening gamma (2.2)", low=0.0, high=100.0),
    "flory_chi": Key(float, 0.2, "", "Flory-Huggins interaction parameter chi (2.3)", low=0.0, high=1.0),
    "fiber_angle": Key(float, 45.0, "deg", "fiber angle theta from the x axis, about +z", low=-360.0, high=360.0),
    "diffusivity": positive(1e-5, "m^2/s", "solvent diffusivity D (load.kind = transient)", high=1.0),
    "mobility": Key(str, "deformation", doc="mobility M (load.kind = transient): deformation, M = D c / (R T) C^-1 "
                    "(docs/model.md); constant, M = D c0 / (R T) I", choices=("deformation", "constant")),
}
PASSIVE_KEYS = {
    "model": Key(str, "passive", doc="layer model", choices=("active", "passive")),
    "shear_modulus": positive(50e6, "Pa", "shear modulus G (5.2)", high=1e12),
    "lame_modulus": Key(float, 500e6, "Pa", "Lame modulus k (5.2)", low=0.0, high=1e13),
}
LAYER_DEFAULTS = {
    # per layer: the model it has by default and the values its keys take under either model
    "top": {"model": "active",
            "active": {"shear_modulus": 30e6, "anisotropy": 0.2, "flory_chi": 0.2, "fiber_angle": 45.0,
                       "diffusivity": 1e-5, "mobility": "deformation"},
            "passive": {"shear_modulus": 30e6, "lame_modulus": 500e6}},
    "bottom": {"model": "passive",
               "active": {"shear_modulus": 50e6, "anisotropy": 0.0, "flory_chi": 0.2, "fiber_angle": 0.0,
                          "diffusivity": 1e-5, "mobility": "deformation"},
               "passive": {"shear_modulus": 50e6, "lame_modulus": 500e6}},
}

SCHEMA: dict[str, dict[str, Key]] = {
    "geometry": {
        "length": positive(0.05, "m", "strip length L along x", high=10.0),
        "width": positive(0.005, "m", "strip width W along y", high=10.0),
        "thickness_top": positive(1e-4, "m", "thickness of the top layer (z > 0)", high=1.0),
        "thickness_bottom": positive(1e-4, "m", "thickness of the bottom layer (z < 0)", high=1.0),
    },
    "environment": {
        "mu0": Key(float, -100.0, "J/mol", "chemical potential of the reference state", low=-1e5, high=0.0, high_open=True),
        "temperature": positive(293.0, "K", "temperature T", high=1000.0),
        "gas_constant": positive(8.314, "J/(mol K)", "gas constant R (Table 1 prints 8.134, a typo)", high=100.0),
        "molar_volume": positive(1e-5, "m^3/mol", "solvent molar volume Omega", high=1.0),
    },
    "load": {
        "kind": Key(str, "target", doc="target: prescribed Cbar (7.1); steady: uniform mu_ext (7.2); transient: "
                    "mu_ext(t) on the active layer's boundary, diffusion coupled to deformation (7.3)",
                    choices=("target", "steady", "transient")),
        "lambda_par": Key(float, 1.04, "", "target stretch along the fibers (kind = target)", low=0.5, high=2.0),
        "lambda_perp": Key(float, 1.0, "", "target stretch across the fibers (kind = target)", low=0.5, high=2.0),
        "mu_ext": Key(float, -30.0, "J/mol", "external chemical potential (kind = steady); mu = RT ln(humidity) <= 0",
                      low=-1e4, high=0.0),
        "profile": Key(str, "ramp", doc="mu_ext(t) (kind = transient): ramp, linear from mu0 to mu_ext over ramp_time; "
                       "step, mu_ext from t = 0; sine, mu0 + (mu_ext - mu0) sin^2(pi t / period)",
                       choices=("ramp", "step", "sine")),
        "ramp_time": positive(600.0, "s", "duration of the ramp (profile = ramp)", high=1e9),
        "period": positive(86400.0, "s", "period of the humidity cycle (profile = sine)", high=1e9),
        "end_time": positive(3600.0, "s", "last time; ramps and steps stop earlier once mu has settled", high=1e10),
    },
    "boundary": {
        "support": Key(str, "clamp", doc="clamp: face x = 0 fixed; free: 3-2-1 point supports (no stress); confined "
                       "(transient only): rollers on the side and bottom faces, solvent through the active layer's top "
                       "face and the interface only (one-dimensional swelling)", choices=("clamp", "free", "confined")),
    },
    "mesh": {
        "quality": Key(str, "standard", doc="preset discretisation (see QUALITY); custom: the explicit sizes below",
                       choices=("draft", "standard", "fine", "custom")),
        "elements_length": Key(int, 25, "", "elements along the length (quality = custom)", low=1, high=5000),
        "elements_width": Key(int, 4, "", "elements across the width, even (quality = custom)", low=2, high=1000),
        "elements_top": Key(int, 1, "", "elements through the top layer (quality = custom)", low=1, high=100),
        "elements_bottom": Key(int, 1, "", "elements through the bottom layer (quality = custom)", low=1, high=100),
        "clamp_grading": Key(float, 1.0, "", "last-to-first element length ratio along x (1 = uniform); unless set, the "
                              "presets choose it on clamped strips (docs/numerics.md, Quality presets)", low=1.0, high=100.0),
        "edge_grading": Key(float, 1.0, "", "middle-to-edge element width ratio across y, graded towards both free "
                             "edges (1 = uniform); unless set, the fine preset chooses it (docs/numerics.md, Quality "
                             "presets)", low=1.0, high=100.0),
        "order": Key(int, 2, "", "polynomial order of the displacement (1 locks in bending; 2 or 3) (quality = custom)",
                     choices=(1, 2, 3)),
        "refine": Key(int, 1, "", "the final mesh splits each element of the base mesh refine^3 times; the load path "
                      "is followed on the base mesh (quality = custom)", low=1, high=4),
        "path_elements_length": Key(int, 0, "", "steady scenes: elements along the length of a coarser mesh on which "
                                    "the load path is followed before a full-load Newton solve on the mesh above "
                                    "(0: the path on that mesh) (quality = custom)", low=0, high=5000),
        "path_elements_width": Key(int, 0, "", "steady scenes: elements across the width of the load path's mesh, even "
                                   "(0: elements_width) (quality = custom)", low=0, high=1000),
    },
    "solver": {
        "tolerance": Key(float, 1e-9, "", "final Newton tolerance on ||R|| relative to the full-load residual of the flat strip",
                         low=1e-14, high=1e-3),
        "path_tolerance": Key(float, 1e-6, "", "Newton tolerance on the intermediate load steps and on every time step "
                              "of a coupled transient but the last", low=1e-14, high=1e-2),
        "increment_tolerance": Key(float, 1e-6, "", "final Newton: largest last correction of the displacement, "
                                   "relative to the largest displacement", low=1e-12, high=1e-2),
        "max_iterations": Key(int, 15, "", "Newton iterations per load step before the step is cut", low=1, high=200),
        "final_max_iterations": Key(int, 30, "", "nested runs: Newton iterations of the full-load solve on the final "
                                    "discretisation before the load path is taken up there (0: max_iterations); "
                                    "more than a load step's, since the path it saves costs more", low=0, high=200),
        "final_stall_iterations": Key(int, 10, "", "nested runs: the full-load solve on the final discretisation "
                                      "stops once its best residual has not halved in this many iterations "
                                      "(0: never)", low=0, high=200),
        "initial_step": Key(float, 0.01, "", "first load increment (fraction of the load)", low=1e-6, high=1.0),
        "min_step": Key(float, 1e-4, "", "smallest load increment before the run gives up", low=1e-9, high=1.0),
        "max_step": Key(float, 0.5, "", "largest load increment", low=1e-6, high=1.0),
        "max_steps": Key(int, 400, "", "load steps (accepted and rejected) before the run gives up", low=1, high=100000),
        "predictor": Key(str, "corotational", doc="predictor of each load step",
                         choices=("corotational", "secant", "none")),
        "start": Key(str, "reduced", doc="steady scenes: where Newton starts, the flat strip followed along the load path "
                     "(path), or first a full-load solve from the reduced model's shape (reduced: `hygromorph estimate`'s "
                     "helix or roll; the run falls back to the path when that solve does not converge within a few "
                     "iterations or ends on another branch; summary.json's start_used says which)",
                     choices=("path", "reduced")),
        "predictor_stations": Key(int, 100, "", "stations along the strip for the corotational predictor", low=4, high=10000),
        "line_search": Key(str, "energy", doc="Newton line search: accept a step that lowers the energy or the residual "
                           "(energy), or the residual only (residual)", choices=("energy", "residual")),
        "update": Key(str, "corotational", doc="Newton update: u - w (additive), or the correction applied through the "
                      "strip's centre-line rotations (corotational: a correction that turns part of the strip does not "
                      "also stretch it)", choices=("additive", "corotational")),
        "newton": Key(str, "mixed", doc="Newton's tangent: the exact one at every iterate (standard), or with its "
                      "geometric stiffness from the stress the last correction predicts to first order (mixed: the "
                      "mixed-integration-point Newton of Magisano, Leonetti and Garcea 2017; the same solution in "
                      "about half the iterations on the hard cases)", choices=("mixed", "standard")),
        "chord": Key(int, 0, "", "1: after a step that cuts the residual fourfold, reuse the factorised tangent "
                     "(chord steps, never on the last iterations); 0: always a fresh tangent", choices=(0, 1)),
        "boundary_homotopy": Key(int, 0, "", "transient, coupled: 1 takes a jump of mu_ext (profile step) and retries a "
                                 "time step whose Newton solve fails through intermediate boundary values of mu before "
                                 "the step is cut (each intermediate value is a full coupled solve); 0: cut the step",
                                 choices=(0, 1)),
        "mu_stabilisation": Key(float, 0.0, "", "transient, coupled: weight of the early-time stabilisation of mu "
                                "(a term (tau / dt) grad(mu - mu_n) . grad q, tau = weight x the free-swelling "
                                "compliance x (node spacing)^2 / 4, that keeps mu between its bounds when a step is "
                                "shorter than one element's diffusion time); 0: plain Galerkin", low=0.0, high=100.0),
        "transient_mode": Key(str, "auto", doc="transient: coupled (diffusion and deformation), quasi-static (a "
                              "sequence of steady solves at mu_ext(t), for ramps and steps), or auto (quasi-static "
                              "when the diffusion time h_top^2/D is below 1e-3 of the ramp time)",
                              choices=("auto", "coupled", "quasi-static")),
        "time_tolerance": Key(float, 1e-3, "", "transient: local error per time step (of the time scheme), on mu relative "
                              "to |mu_ext - mu0| and on J relative to its free-swelling change", low=1e-8, high=0.5),
        "time_scheme": Key(str, "bdf2", doc="transient, coupled: time integration, bdf2 (variable-step second-order "
                           "BDF; backward Euler on the first step and the first step after a step of mu_ext or the end "
                           "of a ramp; its steps are solved to at most 1e-2 time_tolerance) or bdf1 (backward Euler)",
                           choices=("bdf2", "bdf1")),
        "initial_time_step": positive(1.0, "s", "transient: first time step", high=1e9),
        "min_time_step": positive(1e-6, "s", "transient: smallest time step before the run gives up", high=1e9),
        "max_time_step": positive(600.0, "s", "transient: largest time step", high=1e10),
        "settle_tolerance": Key(float, 1e-4, "", "transient: mu has settled when max |mu - mu_ext| <= this times "
                                "|mu_ext - mu0| (after the ramp)", low=1e-12, high=0.5),
    },
    "contact": {
        "self": Key(str, "off", doc="steady scenes: frictionless self-contact of the strip's outer surfaces by a "
                    "penalty (docs/contact.md); on: from the flat strip on; auto: switched on where the contact-free "
                    "load path first enters itself, from the last state that did not; off: the strip may pass "
                    "through itself (self_overlap in summary.json says where)", choices=("off", "auto", "on")),
        "penalty": positive(10.0, "", "contact penalty over the larger shear modulus: a depth of one contact "
                            "element's height h_n costs a pressure of penalty * G (docs/contact.md's ladder)",
                            high=1e6),
        "exclusion": positive(3.0, "", "surface points closer than this many strip thicknesses in the reference "
                              "configuration are not tested against each other", high=1e3),
        "formulation": Key(str, "smooth", doc="smooth: the layers' interface seen as a smooth surface through its "
                           "triangles, the layers' thicknesses as the clearance, so that a point's force does not jump "
                           "from one triangle to the next (the one that closes the coils); faces: the outer faces' points "
                           "against their facets (sharp edges: "
                           "an edge meeting an edge head-on stops the path); midsurface: the layers' interface against "
                           "itself, the layers' thicknesses as the clearance and its rims rounded, so that edges and "
                           "tips slide over one another (docs/contact.md)",
                           choices=("smooth", "faces", "midsurface")),
        "max_iterations": Key(int, 2000, "", "Newton iterations per load step with the contact on (or "
                              "solver.max_iterations if larger), and of a nested run's full-load solve on the final "
                              "discretisation (or solver.final_max_iterations if larger): a coil's full-load step is a "
                              "slide of its turns on one another, hundreds of trust-region iterations at draft "
                              "(docs/contact.md)", low=1, high=10000),
        "path_tolerance": Key(float, 1e-4, "", "Newton tolerance on the intermediate load steps while the contact "
                              "is on (instead of solver.path_tolerance): they only set a coil's turns in order, and the "
                              "full-load step slides them into place (docs/contact.md)", low=1e-14, high=1e-2),
        "offset": positive(0.05, "", "midsurface and smooth: parts touch this many strip thicknesses apart (their layers' "
                           "thicknesses plus this)", high=1.0),
    },
    "output": {
        "line_samples": Key(int, 201, "", "points sampled along the mid-line and edge lines", low=11, high=100001),
        "frames": Key(int, 12, "", "transient: states saved for ParaView (series.pvd), evenly spaced in time over a "
                      "ramp (over the run for a step or a cycle), then at doubling times while it settles, and the "
                      "last state", low=2, high=10000),
    },
}

# Relative humidity as users think of it: a key that may stand instead of a chemical potential,
# mu = R T ln(RH) with the scene's environment.gas_constant and temperature. A resolved scene holds
# the chemical potential only (one identity whichever form was given); summary.json reports both.
HUMIDITY_KEYS: dict[tuple[str, str], tuple[Key, str]] = {
    ("load", "relative_humidity"): (
        Key(float, None, "", "relative humidity of the surroundings, 0 < RH <= 1, instead of load.mu_ext "
            "(kind = steady; the end value of a transient profile): mu_ext = R T ln(RH)",
            low=0.0, low_open=True, high=1.0), "mu_ext"),
    ("environment", "relative_humidity0"): (
        Key(float, None, "", "relative humidity of the reference state, 0 < RH <= 1, instead of environment.mu0: "
            "mu0 = R T ln(RH)", low=0.0, low_open=True, high=1.0), "mu0"),
}

# Quality presets: the mesh (elements along the length, across the width, through each layer),
# the element order, the refinement of the final mesh and the mesh of the load path (steady
# scenes: standard follows it on draft's mesh and fine on standard's, then each solves once at
# full load: the two solutions give the run's error estimate). Chosen for the paper's
# 50 mm x 5 mm x 2 x 100 um strips; see docs/performance.md's accuracy table.
QUALITY_KEYS = ("elements_length", "elements_width", "elements_top", "elements_bottom", "order", "refine",
                "path_elements_length", "path_elements_width")
_LAYERS = {"elements_top": 1, "elements_bottom": 1, "order": 3, "refine": 1}
QUALITY: dict[str, dict[str, int]] = {
    "draft": {"elements_length": 20, "elements_width": 2, **_LAYERS, "path_elements_length": 0, "path_elements_width": 0},
    "standard": {"elements_length": 40, "elements_width": 4, **_LAYERS, "path_elements_length": 20, "path_elements_width": 2},
    "fine": {"elements_length": 80, "elements_width": 4, **_LAYERS, "path_elements_length": 40, "path_elements_width": 4},
}
# The presets on a clamp-driven barrel (reduced.clamp_driven_barrel: fig3c, fig4a), whose bend
# along the strip is all in the clamp's boundary layer, about sqrt(R H) = 0.8 mm long, and at the
# clamp's corners: elements graded 30:1 towards the clamp and twice as many across the width
# (four times at fine), so that each preset keeps its promise there too (docs/performance.md,
# "make accuracy"). A scene that sets mesh.clamp_grading itself keeps its own.
BARREL_QUALITY: dict[str, dict[str, Any]] = {
    "draft": {"elements_width": 4, "clamp_grading": 30.0},
    "standard": {"elements_width": 8, "clamp_grading": 30.0},
    "fine": {"elements_width": 16, "clamp_grading": 30.0},
}
# Elements along the length per turn of the reduced model's helix that each preset keeps at least
# (fig5b's 5 turns: draft 25 elements, 6.1 % off in the tip with 20; standard and fine keep 40
# and 80 up to 5 turns).
ELEMENTS_PER_TURN: dict[str, int] = {"draft": 5, "standard": 8, "fine": 16}
# The fine preset on the other clamped strips: graded towards the clamp (its bending boundary layer
# moved fig3b's tip by 0.4 % at 80 x 4 uniform) as far as its coarsest element keeps
# ELEMENTS_PER_TURN["fine"] elements per turn, and at most MAX_CLAMP_GRADING (fig5b's coil of 5
# turns stays uniform; fig3b's 1.7 turns grade 17:1).
MAX_CLAMP_GRADING = 30.0
# The fine preset across the width: where the bilayer's interface meets a free edge, its stresses
# are singular (the free-edge effect of laminates), in a layer about one strip thickness wide.
# Fine keeps the elements at the edges at most EDGE_ELEMENT strip thicknesses wide, its elements
# graded EDGE_GRADING:1 towards both edges where a uniform row is too coarse, with more elements
# across where that is not enough (fig4b: 80 x 4 uniform, 6 thicknesses at the edge, is 0.7 %
# off in the twist; 40 x 8 graded 4:1 is within 0.1 % of 40 x 16 graded).
EDGE_ELEMENT = 2.0
EDGE_GRADING = 4.0
# At most this many elements across: graded 4:1, their edge elements are W / 70, so a strip more
# than 140 times wider than thick keeps edge elements wider than EDGE_ELEMENT thicknesses.
EDGE_MOST_ACROSS = 32
# A coupled transient whose water has not crossed the active layer by its end: the diffusion
# length sqrt(D t) (t the end time; a humidity cycle's period / pi, its penetration depth) is
# shorter than h_top. mu = mu_ext holds at the nodes of every face of the layer (the clamp's and
# the interface included), so an element at such a face spreads the wetted skin, sqrt(D t) thick,
# over its whole width. slow-wetting on 10 mm x 2 mm at t = 5 s (70 um into 100 um), P3, the tip
# over |u_tip|: from 2 to 4 rows across (graded 4:1 towards the edges) it moves by 7 %, from 4
# to 8 by 0.4 %; 20 uniform elements along are 1.2 % from 20 graded 10:1 towards the clamp, and
# those within 0.14 % of the length's limit; from one element per layer to two it moves by
# 0.9 %, from two to four by 0.01 % (docs/performance.md).
# The presets then grade the rows across EDGE_GRADING:1 (at least FRONT_ACROSS of them: fine's
# 0.3 % needs 8), grade the length FRONT_CLAMP_GRADING:1 towards the clamp (as far as the turns
# allow), and put FRONT_LAYERS elements per diffusion length through the active layer (draft's
# 5 % allows the one it has).
FRONT_ACROSS: dict[str, int] = {"draft": 4, "standard": 4, "fine": 8}
FRONT_CLAMP_GRADING = 10.0
FRONT_LAYERS: dict[str, float] = {"draft": 0.0, "standard": 1.0, "fine": 1.0}
# Keys added after runs were first cached whose default (in SCHEMA) reproduces what runs did
# before: left out of a scene's hash while at that default, so that adding them keeps cached runs
# valid.
# (solver.final_max_iterations left this list on 16 Dec, when its default changed from 0 to 30;
# solver.start and solver.time_scheme on 18 Dec, when their defaults became "reduced" and "bdf2".)
HASH_NEUTRAL_KEYS: tuple[tuple[str, str], ...] = (("mesh", "path_elements_length"), ("mesh", "path_elements_width"),
                                                  ("mesh", "edge_grading"),
                                                  ("solver", "mu_stabilisation"), ("contact", "self"),
                                                  ("contact", "penalty"), ("contact", "exclusion"),
                                                  ("contact", "formulation"), ("contact", "offset"),
                                                  ("contact", "max_iterations"), ("contact", "path_tolerance"))

# Largest in-plane element size over the layer thickness that P2 elements take without locking
# or ill-conditioning getting out of hand.
MAX_ASPECT_RATIO = 60.0


def layer_keys(model: str) -> dict[str, Key]:
    return ACTIVE_KEYS if model == "active" else PASSIVE_KEYS


def layer_defaults(layer: str, model: str) -> dict[str, Any]:
    values = {"model": model}
    values.update(LAYER_DEFAULTS[layer][model])
    return values


def default_scene() -> dict[str, Any]:
    """The fully resolved default scene (Fig. 3(b))."""
    scene: dict[str, Any] = {section: {k: key.default for k, key in keys.items()} for section, keys in SCHEMA.items()}
    scene["layers"] = {layer: layer_defaults(layer, spec["model"]) for layer, spec in LAYER_DEFAULTS.items()}
    return scene


def flag(section: str, *keys: str) -> str:
    """FreeFEM flag of a dotted scene key: layers.top.shear_modulus -> -hm_layers_top_shear_modulus."""
    return "-hm_" + "_".join((section, *keys))


@dataclass
class SceneError(HygromorphError):
    """A scene that cannot be run; `key` names what to change."""

    key: str
    message: str
    hint: str = field(default="")

    def __str__(self) -> str:
        text = f"{self.key}: {self.message}"
        return text + (f" ({self.hint})" if self.hint else "")
