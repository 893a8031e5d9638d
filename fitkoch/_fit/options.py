"""`FitOptions`: the switches that change what a fit's compiled programs compute.

An options object travels into the traced programs as a static part of the problem's
description (`coords._Spec.options`): two different options compile two different
programs, and nothing reads a module setting while JAX traces. The tunables that stay
fixed (capacities, caps, grid, thresholds) are module constants of their topic's module.
"""

from __future__ import annotations

import dataclasses
import math

from .._params import ParameterError

# The solvers by name (`fit_hem(solver=...)`; `lm.SOLVERS` makes them): here, so that a
# name is checked without importing optimistix.
SOLVER_NAMES = ("lm", "dogleg", "bfgs")

__all__ = ["FitOptions"]


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """How the fits compute (hashable, compared by value; `fit_hem(..., options=...)`).

    - `across` (default `True`): nearest-point residuals are taken across their segments
      (`residuals._across`, the point-to-plane form of the matching): a point that slides
      along the curve keeps its distance, and the Gauss–Newton model does not charge the
      solver for the slide. `False`: plain point-to-point vectors (the same cost and
      gradient, another Gauss–Newton model; for comparison).
    - `normal_lm` (default `True`): Levenberg–Marquardt is fitkoch's own optimistix solver
      (`lm._NormalLevenbergMarquardt`: the residuals alone at each point tried, normal
      equations formed once per accepted point). `False`: `optx.LevenbergMarquardt` (the
      same iterates to rounding; for comparison).
    - `lm_trust` (default `(0.75, 10.0)`): Levenberg–Marquardt's trust region, `(ratio
      above which a step counts as good, factor by which the region then grows)`
      (`optx.ClassicalTrustRegion`'s `high_cutoff`, `high_constant`). `None`:
      optimistix's defaults, `(0.99, 3.5)`.
    - `structured_jacobian` (default `True`): Levenberg–Marquardt's `J` of a fixed-count
      nearest-point problem is built from the residuals' structure
      (`residuals._jacobian`: the control points' Jacobian times the matched rows of the
      sampling matrix, then the placing and the across projection as 2×2 maps). `False`:
      one forward pass of the whole model per coordinate (the same `J` to rounding; for
      comparison).
    - `tol` (default `(1e-6, 1e-6)`): `(rtol, atol)` of the solvers' Cauchy termination
      test, on the fit coordinates and the cost.
    """

    across: bool = True
    normal_lm: bool = True
    lm_trust: tuple[float, float] | None = (0.75, 10.0)
    tol: tuple[float, float] = (1e-6, 1e-6)
    structured_jacobian: bool = True

    def __post_init__(self):
        # Canonical values (bools, tuples of floats), so that equal options are one program.
        for name in ("across", "normal_lm", "structured_jacobian"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ParameterError(f"FitOptions.{name} = {value!r}; give True or False")
        if self.lm_trust is not None:
            trust = _pair(self.lm_trust, "lm_trust")
            if not (0 < trust[0] < 1 and trust[1] > 1):
                raise ParameterError(f"FitOptions.lm_trust = {self.lm_trust!r}; give "
                                     "(cutoff in (0, 1), growth > 1) or None")
            object.__setattr__(self, "lm_trust", trust)
        tol = _pair(self.tol, "tol")
        if not (tol[0] >= 0 and tol[1] >= 0):
            raise ParameterError(f"FitOptions.tol = {self.tol!r}; give (rtol, atol) >= 0")
        object.__setattr__(self, "tol", tol)


def _pair(value, name: str) -> tuple[float, float]:
    """`value` as a pair of finite floats."""
    try:
        pair = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        pair = ()
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair) or isinstance(value, str):
        raise ParameterError(f"FitOptions.{name} = {value!r}; give a pair of numbers")
    return pair


def _checked(options) -> FitOptions:
    """A fit's `options` argument: a `FitOptions`, or `None` for the defaults."""
    if options is None:
        return FitOptions()
    if not isinstance(options, FitOptions):
        raise ParameterError(f"options = {options!r}; give a fitkoch.FitOptions or None")
    return options
