"""A plain numpy/scipy version of fitkoch's fixed-fold-count fit of an open hem (no JAX): the
baseline that `benchmarks/run.py` times `fitkoch._fit.fit_hem(..., n=n, fabric=fabric,
polish=False)` against.

The least-squares problem is fitkoch's arc-length fit at a given fold count `n` and fabric
length (fitkoch/_fit.py), built on `benchmarks/baseline.py`'s generator:

- the target is already aligned, its ends at `(0, 0)` and `(chord, 0)` (as
  `fitkoch._fit.prepare_target` leaves it), ordered along the curve;
- unknowns `x = (u_h, u_e1, z (n - 1), w (n, 3))`: `h = sigmoid(u_h)`, `e1 = sigmoid(u_e1)`,
  standard draws `div = tanh(z)`, `turn = tanh(w)`; the generator gets `k = 0.45·chord/n`
  and `f = 1.2`, i.e. division shifts `k·tanh(z)` and apex turns `1.2·tanh(w)`;
- model curve: `baseline_control`'s `4n + 1` control points -> the clamped uniform cubic
  B-spline sampled at `4·S` parameters evenly over [0, 1] -> `S` points evenly by arc length
  (piecewise linear, both ends included). The target is resampled the same way to `S` points
  (a target of exactly `S` points, such as `prepare_target(points).resampled`, is used as is);
- residuals: `(model_S - target_S·[1, sign])` flattened (`sign = ±1` flips the target's `y`:
  the side fold 1 is on), then the prior residuals `0.05·tanh(z)` and `0.05·tanh(w)`.

`scipy.optimize.least_squares` solves it with a finite-difference Jacobian (`jac="2-point"`).
The spline's sampling matrix depends only on `n` and `S`, so it is built once per problem (as
any sensible numpy implementation would) and each residual evaluation is `baseline_control`,
one matrix product and the arc-length resampling.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import least_squares

from baseline import DEGREE, baseline_control, clamped_knots

__all__ = ["K_CAP", "F_CAP", "DENSE", "PRIOR", "FitProblem", "BaselineFit", "baseline_fit",
           "baseline_multistart", "resample_arclength", "nearest_rms"]

K_CAP = 0.45     # division shifts k·tanh(z), k = K_CAP·chord/n (as fitkoch/_fit.py)
F_CAP = 1.2      # apex turns F_CAP·tanh(w), radians
DENSE = 4        # spline samples per resampled point
PRIOR = 0.05     # weight of the prior residuals on tanh(z), tanh(w)


def _sigmoid(x):
    return 1.0 / (1.0 + math.exp(-x))


def _logit(p):
    return math.log(p / (1.0 - p))


def resample_arclength(points, m: int) -> np.ndarray:
    """`m` points evenly spaced by arc length along the open polyline `points` (N, 2), from the
    first point to the last, both included (as `fitkoch.resample_arclength`)."""
    p = np.asarray(points, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    t = np.arange(m) / (m - 1) * s[-1]
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=-1)


def _spline_matrix(n_ctrl: int, points: int) -> np.ndarray:
    """`(points, n_ctrl)`: the clamped uniform cubic B-spline on `n_ctrl` control points at
    `points` parameters evenly over [0, 1] (`baseline._spline`, as a matrix)."""
    u = np.linspace(0.0, 1.0, points)
    return BSpline(clamped_knots(n_ctrl), np.eye(n_ctrl), DEGREE, extrapolate=False)(u)


def nearest_rms(points, curve) -> float:
    """Root mean square distance from each of `points` (N, 2) to the polyline `curve` (M, 2)
    (point to segment), the figure `fitkoch`'s `FitResult.rms` reports."""
    p = np.asarray(points, dtype=float)
    a, b = curve[:-1], curve[1:]
    ab = b - a
    best = np.full(len(p), np.inf)
    for lo in range(0, len(p), 256):  # in blocks: (256, M, 2) at a time
        q = p[lo:lo + 256, None, :]
        t = np.clip(np.sum((q - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
        d = np.linalg.norm(q - (a + t[..., None] * ab), axis=-1)
        best[lo:lo + 256] = d.min(axis=1)
    return float(np.sqrt(np.mean(best**2)))


class FitProblem:
    """The fixed-`n` arc-length least-squares problem of one aligned open hem.

    **Arguments:** `target_aligned` `(N, 2)` ordered points with ends at `(0, 0)` and
    `(chord, 0)`; `n`, the fold count; `chord`, `fabric` (cm); `sign` (±1), the side of
    fold 1; `samples` `S`; `prior`, the weight of the latent prior."""

    def __init__(self, target_aligned, n: int, chord: float, fabric: float, sign: float,
                 samples: int = 256, prior: float = PRIOR):
        self.n, self.chord, self.fabric = int(n), float(chord), float(fabric)
        self.sign, self.samples, self.prior = float(sign), int(samples), float(prior)
        self.points = np.asarray(target_aligned, dtype=float)
        # As fitkoch: a target of exactly S points is taken as resampled already (resampling
        # an evenly resampled polyline again would cut its corners a little more).
        res = self.points if len(self.points) == self.samples else resample_arclength(
            self.points, self.samples)
        self.target = res * [1.0, self.sign]
        self.k = K_CAP * self.chord / self.n
        self.basis = _spline_matrix(4 * self.n + 1, DENSE * self.samples)
        self.size = 2 + (self.n - 1) + 3 * self.n
        self.calls = 0   # residual evaluations so far (finite differences included)

    def x0(self, h: float, e1: float) -> np.ndarray:
        """The start at `(h, e1)` with zero latents (regular folds)."""
        x = np.zeros(self.size)
        x[0], x[1] = _logit(h), _logit(e1)
        return x

    def unpack(self, x):
        """`(h, e1, div (n - 1,), turn (n, 3))` of a parameter vector."""
        n = self.n
        return (_sigmoid(x[0]), _sigmoid(x[1]), np.tanh(x[2:n + 1]),
                np.tanh(x[n + 1:]).reshape(n, 3))

    def pack(self, h, e1, div, turn) -> np.ndarray:
        """The parameter vector of natural parameters and standard draws in (-1, 1)."""
        inside = np.nextafter(1.0, 0.0)   # a draw of exactly ±1 (tanh saturated) stays finite
        draws = np.clip(np.concatenate([np.ravel(div), np.ravel(turn)]), -inside, inside)
        return np.concatenate([[_logit(h), _logit(e1)], np.arctanh(draws)])

    def control(self, x) -> np.ndarray:
        h, e1, div, turn = self.unpack(x)
        ctrl, _ = baseline_control(self.n, self.chord, self.fabric, h, e1, self.k, F_CAP,
                                   div, turn)
        return ctrl

    def model(self, x) -> np.ndarray:
        """The model curve `(S, 2)`, evenly by arc length (not flipped)."""
        return resample_arclength(self.basis @ self.control(x), self.samples)

    def curve(self, x, points: int | None = None) -> np.ndarray:
        """The model curve in the target's frame (flipped by `sign`), sampled at `points`
        spline parameters (default `8·S`, as fitkoch's fitted curve)."""
        points = 8 * self.samples if points is None else int(points)
        ctrl = self.control(x)
        dense = BSpline(clamped_knots(len(ctrl)), ctrl, DEGREE, extrapolate=False)(
            np.linspace(0.0, 1.0, points))
        return dense * [1.0, self.sign]

    def residuals(self, x) -> np.ndarray:
        self.calls += 1
        n = self.n
        data = (self.model(x) - self.target).ravel()
        return np.concatenate([data, self.prior * np.tanh(x[2:n + 1]),
                               self.prior * np.tanh(x[n + 1:])])

    def cost(self, x) -> float:
        """Sum of squares of every residual (data and prior), fitkoch's `cost`."""
        return float(np.sum(self.residuals(x) ** 2))

    def data_rms(self, x) -> float:
        """Root mean square of the arc-length point distances (data residuals only)."""
        d = self.model(x) - self.target
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


class BaselineFit(NamedTuple):
    h: float
    e1: float
    div: np.ndarray        # standard draws tanh(z), (n - 1,)
    turn: np.ndarray       # standard draws tanh(w), (n, 3)
    x: np.ndarray          # the solution's unconstrained coordinates
    cost: float            # sum of squares of all residuals (data + prior)
    data_rms: float        # rms of the arc-length point distances
    rms: float             # rms distance of the target points to the fitted curve
    nfev: int              # as scipy counts them
    njev: int
    calls: int             # residual evaluations of the solve, finite differences included
    status: int
    success: bool
    message: str
    seconds: float         # wall time of the solve (of every start, for the multi-start)
    start: tuple
    problem: FitProblem


def baseline_fit(target_aligned, n: int, chord: float, fabric: float, sign: float, *,
                 start=(0.5, 0.2), samples: int = 256, method: str = "trf",
                 prior: float = PRIOR, problem: FitProblem | None = None,
                 **options) -> BaselineFit:
    """Fit the fixed-`n` problem from one `(h, e1)` start (zero latents) by
    `scipy.optimize.least_squares(jac="2-point", method=method, **options)`.

    `rms`, the figure compared with fitkoch's `FitResult.rms`, is measured outside the timed
    solve (nearest-point distances of `target_aligned` to the curve at `8·S` parameters)."""
    t0 = time.perf_counter()
    prob = problem or FitProblem(target_aligned, n, chord, fabric, sign, samples, prior)
    calls = prob.calls
    sol = least_squares(prob.residuals, prob.x0(*start), jac="2-point", method=method,
                        **options)
    seconds = time.perf_counter() - t0
    calls = prob.calls - calls
    h, e1, div, turn = prob.unpack(sol.x)
    return BaselineFit(
        h=h, e1=e1, div=div, turn=turn, x=sol.x, cost=float(2 * sol.cost),
        data_rms=prob.data_rms(sol.x), rms=nearest_rms(prob.points, prob.curve(sol.x)),
        nfev=int(sol.nfev), njev=int(sol.njev or 0), calls=calls, status=int(sol.status),
        success=bool(sol.success), message=str(sol.message), seconds=seconds,
        start=tuple(start), problem=prob)


def baseline_multistart(target_aligned, n: int, chord: float, fabric: float, sign: float, *,
                        starts, samples: int = 256, method: str = "trf", prior: float = PRIOR,
                        **options):
    """`baseline_fit` from each `(h, e1)` of `starts`, one after another, on one problem.

    **Returns:** `(best, fits)`: the fit of least `cost`, its `seconds` replaced by the wall
    time of the problem's set-up and all the solves, and every start's fit."""
    t0 = time.perf_counter()
    prob = FitProblem(target_aligned, n, chord, fabric, sign, samples, prior)
    setup = time.perf_counter() - t0
    fits = [baseline_fit(None, n, chord, fabric, sign, start=s, method=method, problem=prob,
                         **options) for s in starts]
    best = min(fits, key=lambda r: r.cost if np.isfinite(r.cost) else np.inf)
    # The set-up and every solve; each start's rms is measured outside its timed solve.
    return best._replace(seconds=setup + sum(r.seconds for r in fits)), fits
