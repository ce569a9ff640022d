"""Inverse design (hygromorph.design): the outputs a design can aim at, its constants, the
design problem (scene, targets, box of the varied keys) and the parsing of --target / --vary."""
from __future__ import annotations

import copy
import difflib
import math
import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Union

import numpy as np
import pandas as pd

from ..errors import HygromorphError
from ..scene import apply_overrides, resolve, set_dotted
from ..schema import SceneError

PathLike = Union[str, os.PathLike]

# The outputs a design can aim at: sweep table column -> (summary key, component or None)
OUTPUTS: dict[str, tuple[str, int | None]] = {
    "helix_pitch_m": ("helix_pitch", None), "helix_radius_m": ("helix_radius", None), "turns": ("turns", None),
    "twist_per_m": ("twist", None), "curvature_k1_per_m": ("curvature", 0), "curvature_k2_per_m": ("curvature", 1),
    "width_curvature_per_m": ("width_curvature", None), "tip_ux_m": ("tip_displacement", 0),
    "tip_uy_m": ("tip_displacement", 1), "tip_uz_m": ("tip_displacement", 2), "axial_width_m": ("axial_width", None),
    "elastic_energy_J": ("elastic_energy", None), "min_det_F": ("min_det_F", None), "max_strain": ("max_strain", None),
}
REDUCED_OUTPUTS = {"helix_pitch_m", "helix_radius_m", "turns", "twist_per_m", "curvature_k1_per_m", "curvature_k2_per_m",
                   "width_curvature_per_m", "tip_ux_m", "tip_uy_m", "tip_uz_m", "axial_width_m"}
ALIASES: dict[str, str] = {}
for _column, (_key, _index) in OUTPUTS.items():
    ALIASES[_column] = _column
    ALIASES[_key if _index is None else f"{_key}[{_index}]"] = _column
    ALIASES[_column.removesuffix("_per_m").removesuffix("_m").removesuffix("_J")] = _column

GRID = {1: 9, 2: 7, 3: 5, 4: 4}  # grid points per varied key of the reduced model's coarse grid
STARTS = 3  # the best grid points the reduced search starts from
DIGITS = 6  # significant digits of a varied value (the points' scenes, their hashes, the table)
MIN_STEP = 1e-4  # a step shorter than this (in box units) is a stall: the box holds nothing better
DEFAULT_MAX_RUNS = 8


class TargetUnreachable(HygromorphError):
    """The targets are not met within the ranges (the CLI's exit code 3): `nearest` holds the best
    shape found and its parameters, `table` the design's table."""

    def __init__(self, message: str, table: pd.DataFrame, nearest: dict[str, Any]) -> None:
        super().__init__(message)
        self.table = table
        self.nearest = nearest


@dataclass
class Problem:
    """A design: the base scene (raw, overrides applied), the targets and the box of the varied keys."""

    raw: dict[str, Any]
    name: str
    targets: dict[str, float]
    keys: list[str]
    lo: np.ndarray
    hi: np.ndarray
    tol: float = 0.01
    scale: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def x(self, u: np.ndarray) -> np.ndarray:
        """Parameters of box coordinates u in [0, 1]^n, rounded to DIGITS significant digits."""
        return np.array([float(f"{v:.{DIGITS}g}") for v in self.lo + np.clip(u, 0.0, 1.0) * (self.hi - self.lo)])

    def u(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.lo) / (self.hi - self.lo)

    def values(self, x: np.ndarray) -> dict[str, float]:
        return {key: float(v) for key, v in zip(self.keys, x)}

    def scene(self, x: np.ndarray) -> dict[str, Any]:
        raw = copy.deepcopy(self.raw)
        for key, value in self.values(x).items():
            set_dotted(raw, key, value)
        return resolve(raw)

    def residual(self, outputs: Mapping[str, float]) -> np.ndarray:
        """Relative errors (output - target) / scale, in the order of `targets`; NaN for a missing output."""
        return np.array([(outputs.get(c, math.nan) - t) / s for (c, t), s in zip(self.targets.items(), self.scale)])


# ---------------------------------------------------------------- arguments


def output_column(name: str) -> str:
    """The table column of an output name (a column, a summary key, or key[i]); SceneError if none."""
    column = ALIASES.get(name.strip())
    if column is None:
        close = difflib.get_close_matches(name, list(ALIASES), n=1)
        raise SceneError(f"--target {name}", "not an output a design can aim at",
                         (f"did you mean '{close[0]}'? " if close else "") + "one of: " + ", ".join(OUTPUTS))
    return column


def parse_targets(items: Iterable[str] | Mapping[str, float]) -> dict[str, float]:
    """--target NAME=VALUE texts (or a mapping of names to values) -> {column: value} (SI units)."""
    pairs = list(items.items()) if isinstance(items, Mapping) else []
    if not isinstance(items, Mapping):
        for text in items:
            if "=" not in text:
                raise SceneError(f"--target {text}", "a target reads NAME=VALUE", "e.g. --target helix_pitch=0.002 (SI units)")
            name, _, value = text.partition("=")
            pairs.append((name, value))
    targets: dict[str, float] = {}
    for name, value in pairs:
        column = output_column(str(name))
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number):
            raise SceneError(f"--target {name}", f"{value!r} is not a finite number", "give the value in SI units, e.g. 0.002")
        if column in targets:
            raise SceneError(f"--target {name}", "given twice", "give each output once")
        targets[column] = number
    if not targets:
        raise SceneError("--target", "no target", "e.g. --target helix_pitch=0.002 --target helix_radius=0.003")
    return targets


def parse_vary(items: Iterable[str] | Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """--vary KEY=LO:HI texts (or a mapping of keys to (LO, HI)) -> {key: (lo, hi)}."""
    pairs: list[tuple[str, Any]] = list(items.items()) if isinstance(items, Mapping) else []
    if not isinstance(items, Mapping):
        for text in items:
            key, _, spec = text.partition("=")
            if not _ or spec.count(":") != 1:
                raise SceneError(f"--vary {text}", "a varied key reads KEY=LO:HI", "e.g. --vary layers.top.fiber_angle=30:90")
            pairs.append((key, tuple(spec.split(":"))))
    box: dict[str, tuple[float, float]] = {}
    for key, bounds in pairs:
        key = key.strip()
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise SceneError(f"--vary {key}", f"bounds {bounds!r} are not two numbers LO:HI",
                             "e.g. --vary geometry.width=0.0005:0.003") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SceneError(f"--vary {key}", "bounds must be finite numbers")
        if lo >= hi:
            raise SceneError(f"--vary {key}", f"LO = {lo:g} is not below HI = {hi:g}", "give LO:HI with LO < HI")
        if key in box:
            raise SceneError(f"--vary {key}", "given twice", "vary each key once")
        box[key] = (lo, hi)
    if not box:
        raise SceneError("--vary", "nothing is varied", "e.g. --vary layers.top.fiber_angle=30:90")
    return box


def make_problem(raw: dict[str, Any], targets: dict[str, float], box: dict[str, tuple[float, float]],
                 overrides: Iterable[str] = (), quality: str | None = None, tol: float = 0.01) -> Problem:
    """Checks every key and both bounds of each (the scene at each corner of the box resolves) before anything runs."""
    from .search import reduced_outputs  # (search.py imports this module)

    if not 0 < tol < 1:
        raise SceneError("--tol", f"{tol:g} is not a relative tolerance", "give 0 < tol < 1, e.g. 0.01 for 1 %")
    assignments = [*([f'mesh.quality="{quality}"'] if quality else []), *overrides]
    base = apply_overrides(raw, assignments)
    problem = Problem(base, str(base.get("name", "design")), targets, list(box),
                      np.array([b[0] for b in box.values()]), np.array([b[1] for b in box.values()]), tol)
    n = len(problem.keys)
    corners = [np.array([(i >> j) & 1 for j in range(n)], float) for i in range(2 ** n)] if n <= 4 else \
        [np.eye(n)[i] * side for i in range(n) for side in (0.0, 1.0)]
    for corner in corners:
        try:
            problem.scene(problem.x(corner))
        except SceneError as err:
            where = ", ".join(f"{k}={v:g}" for k, v in problem.values(problem.x(corner)).items())
            raise SceneError(err.key, f"{err.message} (at the corner {where} of the --vary box)",
                             err.hint or "narrow the --vary range") from None
    resolved = problem.scene(problem.x(np.zeros(n)))
    for key in problem.keys:
        node: Any = resolved
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, float):
            raise SceneError(f"--vary {key}", "not a real-valued scene key" if node is not None else "unknown scene key",
                             "vary a key whose value is a number with a unit, e.g. geometry.width (see `hygromorph keys`)")
    # errors relative to |target|; a target of 0: to the output's magnitude at the box's centre
    centre = reduced_outputs(problem, problem.x(np.full(n, 0.5)))
    problem.scale = np.array([abs(t) if t else (abs(centre[c]) if math.isfinite(centre[c]) and centre[c] else 1.0)
                              for c, t in targets.items()])
    return problem
