"""A plain numpy/scipy version of fitkoch's free-mode hem generator (no JAX): the baseline
that `benchmarks/run.py` measures fitkoch against.

Same model, same standard draws (docs/model.md, "One buckling curve"; fitkoch/_koch.py):

1. division points `a_i = i·l/n + k·ξ_i`, `b_i = i·L/n + k·ξ_i` (`ξ_0 = ξ_n = 0`);
2. level 1: apex at the base's midpoint + `(1 - e1)·v0·ν`, `v0 = ½·sqrt(L_i² - s_i²)`, `ν` the
   fold's unit normal `(0, σ_i)` turned by `f·turn[i, 0]`; `σ_i = +1, -1, +1, ...`;
3. level 2, on the left and right legs: apex at the leg's midpoint +
   `(1 - e1)·h/2 · σ_i·(-dy, dx)` turned by `f·turn[i, 1]` (left leg) or `f·turn[i, 2]` (right);
4. interference: folds `i` and `i + 2` (same side) overlap when the convex hulls of their five
   points intersect (separating-axis test on the normals of every pair of points); both are
   then redrawn, with the division points at their ends, until none overlap;
5. a clamped uniform cubic B-spline on the `4n + 1` control points, knots
   `[0, 0, 0, linspace(0, 1, N - 2), 1, 1, 1]`, sampled at `points` parameters over [0, 1].

Open curves only. `baseline_hem` takes the standard draws (as `fitkoch.StandardDraws` holds
them) and does no interference check, like `fitkoch.generate_curve(params, draws=...)` without
a key; `baseline_hems` draws with numpy and generates hems one at a time in a Python loop.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.interpolate import BSpline

__all__ = [
    "baseline_control",
    "baseline_interference",
    "baseline_hem",
    "baseline_folds",
    "baseline_hems",
    "clamped_knots",
]

DEGREE = 3


def _rotate(v, theta):
    """Rotate 2-vectors `v` (..., 2) counter-clockwise by `theta` (...)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def baseline_control(n, chord, fabric, h, e1, k, f, div, turn):
    """Control points `(4n + 1, 2)` of an open free hem and each fold's five hull points
    `(n, 5, 2)` (left crossing, left-leg apex, level-1 apex, right-leg apex, right crossing)."""
    div = np.asarray(div, dtype=float)
    turn = np.asarray(turn, dtype=float)
    i = np.arange(n + 1)
    shift = np.concatenate([[0.0], k * div, [0.0]])
    a = i * (chord / n) + shift
    b = i * (fabric / n) + shift
    base = a[1:] - a[:-1]
    fab = b[1:] - b[:-1]
    sigma = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    zeros = np.zeros(n)
    p0 = np.stack([a[:-1], zeros], axis=-1)
    p1 = np.stack([a[1:], zeros], axis=-1)
    # Level 1: the isosceles apex.
    v0 = 0.5 * np.sqrt(np.maximum(fab * fab - base * base, 0.0))
    nu = _rotate(np.stack([zeros, sigma], axis=-1), f * turn[:, 0])
    apex = 0.5 * (p0 + p1) + ((1 - e1) * v0)[:, None] * nu
    # Level 2: an apex on each leg, outward on the fold's side.
    scale = (1 - e1) * h / 2
    hull = np.empty((n, 5, 2))
    hull[:, 0], hull[:, 2], hull[:, 4] = p0, apex, p1
    for leg, (p, q) in enumerate(((p0, apex), (apex, p1))):
        d = q - p
        normal = sigma[:, None] * np.stack([-d[:, 1], d[:, 0]], axis=-1)
        hull[:, 1 + 2 * leg] = 0.5 * (p + q) + scale * _rotate(normal, f * turn[:, 1 + leg])
    ctrl = np.concatenate([hull[:, :-1].reshape(-1, 2), hull[-1:, -1]], axis=0)
    return ctrl, hull


@functools.lru_cache(maxsize=8)
def _pairs(p: int):
    return np.triu_indices(p, 1)


def _pair_normals(p):
    """Normals of the lines through every pair of points of `p` (..., P, 2): (..., A, 2)."""
    r, c = _pairs(p.shape[-2])
    e = p[..., c, :] - p[..., r, :]
    return np.stack([-e[..., 1], e[..., 0]], axis=-1)


def _separated(pa, pb):
    """True where the convex hulls of the point sets `pa`, `pb` (..., P, 2) are disjoint:
    separating-axis test on the normals of every pair of points of either set."""
    ax = np.concatenate([_pair_normals(pa), _pair_normals(pb)], axis=-2)   # (..., A, 2)
    proj_a = pa @ np.swapaxes(ax, -1, -2)                                  # (..., P, A)
    proj_b = pb @ np.swapaxes(ax, -1, -2)
    gap = (proj_b.min(-2) > proj_a.max(-2)) | (proj_a.min(-2) > proj_b.max(-2))
    return np.any(gap, axis=-1)


def baseline_interference(hull):
    """Boolean `(n,)`: fold `i` overlaps a same-side neighbour (`i - 2` or `i + 2`)."""
    n = len(hull)
    bad = np.zeros(n, bool)
    if n < 3:
        return bad
    hit = ~_separated(hull[:-2], hull[2:])          # pairs (i, i + 2), all at once
    bad[:-2] |= hit
    bad[2:] |= hit
    return bad


@functools.lru_cache(maxsize=64)
def clamped_knots(n_ctrl: int) -> np.ndarray:
    """fitkoch's clamped uniform cubic knots on [0, 1] for `n_ctrl` control points."""
    return np.concatenate([np.zeros(DEGREE), np.linspace(0.0, 1.0, n_ctrl - DEGREE + 1),
                           np.ones(DEGREE)])


@functools.lru_cache(maxsize=64)
def _params(points: int) -> np.ndarray:
    return np.linspace(0.0, 1.0, points)


def _spline(ctrl, points):
    return BSpline(clamped_knots(len(ctrl)), ctrl, DEGREE, extrapolate=False)(_params(points))


def baseline_hem(n, chord, fabric, h, e1, k, f, div, turn, points=1000):
    """One open free hem `(points, 2)` from given standard draws `div` `(n - 1,)` and `turn`
    `(n, 3)` in [-1, 1]; no interference check (as `fitkoch.generate_curve(params, draws=d)`)."""
    ctrl, _ = baseline_control(n, chord, fabric, h, e1, k, f, div, turn)
    return _spline(ctrl, points)


def _draw(rng, n):
    xi = rng.uniform(-1.0, 1.0, size=n - 1 + 3 * n)
    return xi[: n - 1], xi[n - 1:].reshape(n, 3)


def baseline_folds(count, rng, n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3,
                   max_tries=100):
    """The free folds of `count` open hems, one by one: numpy draws, interference check, fresh
    draws for overlapping folds (and the division points at their ends) until none overlap.

    Yields `(ctrl, hull, tries)` as `baseline_control` gives them, and the number of redraws.
    Raises `RuntimeError` when folds still overlap after `max_tries` redraws."""
    for _ in range(count):
        div, turn = _draw(rng, n)
        ctrl, hull = baseline_control(n, chord, fabric, h, e1, k, f, div, turn)
        bad = baseline_interference(hull)
        tries = 0
        while bad.any():
            if tries == max_tries:
                raise RuntimeError(f"folds still overlap after {max_tries} fresh draws")
            tries += 1
            fdiv, fturn = _draw(rng, n)
            turn = np.where(bad[:, None], fturn, turn)
            div = np.where(bad[:-1] | bad[1:], fdiv, div)
            ctrl, hull = baseline_control(n, chord, fabric, h, e1, k, f, div, turn)
            bad = baseline_interference(hull)
        yield ctrl, hull, tries


def baseline_hems(count, rng, n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3,
                  points=1000, max_tries=100):
    """Generate `count` open free hems one by one in a Python loop (`baseline_folds`, then the
    B-spline). `rng` is a `numpy.random.Generator`. Yields `(points, 2)` arrays."""
    for ctrl, _, _ in baseline_folds(count, rng, n, chord, fabric, h, e1, k, f, max_tries):
        yield _spline(ctrl, points)
