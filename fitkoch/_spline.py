"""Cubic B-splines (clamped and periodic), Bernstein/Bézier blending, arc-length resampling.

The B-spline basis is computed by the Cox–de Boor recursion written once against the array
API (`xp` is `numpy` or `jax.numpy`). Knot vectors here depend only on the number of control
points, so a curve sampled at fixed parameters is a fixed sparse matrix (4 non-zeros a row)
times the control points: `sample_matrix` builds it once with numpy and `apply_samples`
applies it in JAX, which keeps the generator fast under `jit` and `vmap`.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

__all__ = [
    "clamped_knots",
    "periodic_knots",
    "relaxed_clamped_knots",
    "periodic_coefficients",
    "bspline_basis",
    "bspline_eval",
    "sample_matrix",
    "apply_samples",
    "bspline_curve",
    "bernstein",
    "bezier_blend",
    "resample_arclength",
    "resample_spline",
    "polyline_length",
]

DEGREE = 3


def clamped_knots(n_ctrl: int, degree: int = DEGREE) -> np.ndarray:
    """Uniform clamped (open) knots on [0, 1]: the end knots repeat `degree + 1` times, so the
    curve passes through its first and last control points."""
    if n_ctrl < degree + 1:
        raise ValueError(f"a clamped degree-{degree} B-spline needs at least {degree + 1} "
                         f"control points, got {n_ctrl}")
    inner = np.linspace(0.0, 1.0, n_ctrl - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def relaxed_clamped_knots(capacity: int, active, degree: int = DEGREE):
    """Clamped uniform knots for the first `active` of `capacity` control points (JAX).

    `active` may be real and traced: the interior knots sit at `j / (active - degree)`,
    clipped to [0, 1], so the control points past `active` have zero basis functions and the
    curve moves continuously with `active`. At `active == capacity` these are exactly
    `clamped_knots(capacity)`."""
    active = jnp.asarray(active)
    j = jnp.arange(capacity - degree + 1, dtype=active.dtype)
    inner = jnp.clip(j / (active - degree), 0, 1)
    return jnp.concatenate([jnp.zeros(degree, active.dtype), inner, jnp.ones(degree, active.dtype)])


def periodic_knots(n_ctrl: int, degree: int = DEGREE) -> np.ndarray:
    """Uniform knots for a closed curve on `n_ctrl` control points; the parameter domain is
    `[degree, n_ctrl + degree]` (one unit per control point)."""
    return np.arange(n_ctrl + 2 * degree + 1, dtype=float)


def periodic_coefficients(ctrl, degree: int = DEGREE):
    """Control points of a closed curve extended by wrapping the first `degree` of them."""
    xp = jnp if isinstance(ctrl, jax.Array) else np
    return xp.concatenate([ctrl, ctrl[:degree]], axis=0)


def bspline_basis(u, knots, degree: int = DEGREE, xp=np):
    """All B-spline basis functions of `degree` on `knots`, at parameters `u`.

    Cox–de Boor recursion; `0/0` terms are taken as 0. The basis is right-continuous, except
    that `u` equal to the last non-degenerate knot belongs to the last interval (so a clamped
    curve reaches its end point).

    **Returns:** an array of shape `(len(u), len(knots) - degree - 1)`.
    """
    u = xp.asarray(u)
    if not xp.issubdtype(u.dtype, xp.floating):
        u = u.astype(float)
    u = u[:, None]
    t = xp.asarray(knots, dtype=u.dtype)
    lo, hi = t[degree], t[t.shape[0] - degree - 1]
    u = xp.clip(u, lo, hi)
    # Right-continuous indicators, except that at u == hi the interval that ends there holds
    # u (so a clamped curve reaches its end point). Written without inspecting the knots'
    # values, so that knots may be traced (the relaxed fold count moves them).
    standard = (t[:-1] <= u) & (u < t[1:])
    ending = (t[:-1] < t[1:]) & (t[1:] == hi)
    b = xp.where(u == hi, ending, standard)
    b = b.astype(u.dtype)
    for p in range(1, degree + 1):
        left_den = t[p:-1] - t[: -p - 1]
        right_den = t[p + 1:] - t[1:-p]
        left = xp.where(left_den > 0, (u - t[: -p - 1]) / xp.where(left_den > 0, left_den, 1), 0)
        right = xp.where(right_den > 0, (t[p + 1:] - u) / xp.where(right_den > 0, right_den, 1), 0)
        b = left * b[:, :-1] + right * b[:, 1:]
    return b


def bspline_eval(coef, knots, u, degree: int = DEGREE):
    """Evaluate the B-spline with coefficients `coef` (N, d) on `knots` at `u` (JAX)."""
    basis = bspline_basis(u, knots, degree, xp=jnp).astype(coef.dtype)
    return basis @ coef


@functools.lru_cache(maxsize=256)
def sample_matrix(n_ctrl: int, points: int, closed: bool, degree: int = DEGREE):
    """The sparse sampling matrix of a uniform cubic B-spline on `n_ctrl` control points.

    Open curves: clamped knots, `points` parameters spread evenly over [0, 1] from end to end.
    Closed curves: periodic knots, `points` parameters spread evenly round the loop, the first
    at the start of the loop (its end is not repeated).

    **Returns:** `(index, weight)`, numpy arrays of shape `(points, degree + 1)`: sample `i` is
    `sum_j weight[i, j] * ctrl[index[i, j]]` (indices into the control points, wrapped for
    closed curves).
    """
    if closed:
        knots = periodic_knots(n_ctrl, degree)
        u = degree + n_ctrl * np.arange(points) / points
    else:
        knots = clamped_knots(n_ctrl, degree)
        u = np.linspace(0.0, 1.0, points)
    dense = bspline_basis(u, knots, degree, xp=np)
    first = np.clip(np.argmax(dense > 0, axis=1), 0, dense.shape[1] - degree - 1)
    index = first[:, None] + np.arange(degree + 1)
    weight = np.take_along_axis(dense, index, axis=1)
    if closed:
        index = index % n_ctrl
    return index, weight


@functools.lru_cache(maxsize=64)
def _dense_interleaved(n_ctrl: int, points: int, closed: bool) -> np.ndarray:
    """The sampling matrix acting on flattened `(x0, y0, x1, y1, ...)` control points,
    `(2·n_ctrl, 2·points)`: one matrix-vector product per curve, one GEMM per batch."""
    index, weight = sample_matrix(n_ctrl, points, closed)
    dense = np.zeros((points, n_ctrl))
    np.add.at(dense, (np.arange(points)[:, None], index), weight)
    return np.kron(dense.T, np.eye(2))


# Up to this many entries the dense form is used: under vmap it is one GEMM, far faster on
# CPUs than the 4-point gather it replaces; beyond it the sparse gather saves memory.
_DENSE_LIMIT = 1 << 20


def apply_samples(ctrl, index, weight):
    """Samples `sum_j weight[:, j] * ctrl[index[:, j]]` of a spline (JAX, any float dtype)."""
    w = jnp.asarray(weight, dtype=ctrl.dtype)
    return jnp.einsum("mj,mjd->md", w, ctrl[jnp.asarray(index)])


def bspline_curve(ctrl, points: int, closed: bool):
    """A uniform cubic B-spline through the control polygon `ctrl` (N, d), sampled at `points`
    parameters (clamped for an open curve, periodic for a closed one)."""
    n_ctrl, points, closed = int(ctrl.shape[0]), int(points), bool(closed)
    if ctrl.shape[-1] == 2 and 4 * n_ctrl * points <= _DENSE_LIMIT:
        mat = jnp.asarray(_dense_interleaved(n_ctrl, points, closed), dtype=ctrl.dtype)
        return (ctrl.reshape(-1) @ mat).reshape(points, 2)
    index, weight = sample_matrix(n_ctrl, points, closed)
    return apply_samples(ctrl, index, weight)


def bernstein(m: int, t):
    """Bernstein polynomials `B_i^m(t)`, `i = 0..m`, at `t`; shape `(len(t), m + 1)`."""
    t = jnp.asarray(t)[:, None]
    i = np.arange(m + 1)
    binom = np.array([math.comb(m, int(j)) for j in i], dtype=float)
    return (jnp.asarray(binom, dtype=t.dtype) * t ** jnp.asarray(i, dtype=t.dtype)
            * (1 - t) ** jnp.asarray(m - i, dtype=t.dtype))


def bezier_blend(curves, t):
    """The Bézier loft `S(u, t) = Σ_i B_i^m(t) Q_i(u)` of the stack `curves` (m+1, U, d).

    **Returns:** the surface points, shape `(len(t), U, d)`."""
    m = curves.shape[0] - 1
    basis = bernstein(m, jnp.asarray(t, dtype=curves.dtype))
    return jnp.einsum("ti,iud->tud", basis, curves)


def _seg_lengths(points, closed: bool, xp=jnp):
    nxt = xp.roll(points, -1, axis=0) if closed else points[1:]
    d = nxt - points[: nxt.shape[0]]
    sq = xp.sum(d * d, axis=-1)
    safe = xp.where(sq > 0, sq, 1)
    return xp.where(sq > 0, xp.sqrt(safe), 0)


def polyline_length(points, closed: bool = False):
    """Length of a polyline (N, d); closed adds the segment back to the start."""
    return jnp.sum(_seg_lengths(points, closed))


def _arclength_grid(points, m: int, closed: bool, xp):
    """The segment lengths `seg` of the polyline `points`, its running lengths `s` (from 0),
    and the `m` evenly spaced fractions `frac` of its length and their lengths `target`."""
    seg = _seg_lengths(points, closed, xp)
    s = xp.concatenate([xp.zeros((1,), seg.dtype), xp.cumsum(seg)])
    frac = xp.arange(m, dtype=seg.dtype) / (m if closed else m - 1)
    return seg, s, frac, frac * s[-1]


def _interpolated(points, s, target, closed: bool, xp):
    """The points at lengths `target` along the polyline `points` with running lengths `s`,
    by `interp` per coordinate."""
    pts = xp.concatenate([points, points[:1]], axis=0) if closed else points
    return xp.stack([xp.interp(target, s, pts[:, c]) for c in range(pts.shape[1])], axis=-1)


def _arclength_places(s, target, xp):
    """Where the points at lengths `target` along a polyline of running lengths `s` lie:
    `(a, b, w)`, the segments' ends `a -> b` and the places `w` along them. The segments are
    `interp`'s (`searchsorted(s, target, 'right')` kept within the polyline), a zero-length
    segment's place 0. (The values themselves come from `interp`, which keeps them to the
    last bit: the committed synthetic data are regenerated byte for byte.)"""
    b = xp.clip(xp.searchsorted(s, target, side="right"), 1, s.shape[0] - 1)
    a = b - 1
    dx = s[b] - s[a]
    flat = dx <= np.spacing(np.finfo(s.dtype).eps)
    w = xp.where(flat, 0.0, (target - s[a]) / xp.where(flat, 1.0, dx))
    return a, b, w


def resample_arclength(points, m: int, closed: bool = False, xp=jnp):
    """`m` points evenly spaced by arc length along the polyline `points` (N, d).

    Open: from the first to the last point, both included. Closed: round the loop from the first
    point, which is kept; the end is not repeated. `xp=numpy` computes it in numpy (a target's
    points: eager JAX would compile its every operation anew for each number of points)."""
    _, s, _, target = _arclength_grid(points, m, closed, xp)
    return _interpolated(points, s, target, closed, xp)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def resample_spline(ctrl, basis, m: int):
    """`resample_arclength(basis @ ctrl, m)`: the open curve sampled densely by the matrix
    `basis` (N, C) from its control points `ctrl` (C, d), resampled evenly by arc length.
    Same values; its derivative with respect to `ctrl` is written out as one `(m, C)` matrix
    per pair of coordinates, built once from the primal, so that a forward-mode Jacobian
    pushes each of its columns through a few small matrix products instead of the dense
    samples and their running lengths (a fit's Jacobian 4-5x faster)."""
    return resample_arclength(basis @ ctrl, m)


def _running_sum(x):
    """The sum of the rows of `x` (K, C) and their running sums before each row (exclusive),
    by a scan: XLA's cumulative sum on CPUs is a reduce-window of K² work, and a scan of K row
    additions is several times faster at these sizes."""
    return jax.lax.scan(lambda c, row: (c + row, c), jnp.zeros(x.shape[1:], x.dtype), x)


def _resample_spline_jvp(m, primals, tangents):
    ctrl, basis = primals[0], jnp.asarray(primals[1])
    dctrl, dbasis = tangents
    dense = basis @ ctrl
    seg, s, frac, target = _arclength_grid(dense, m, False, jnp)
    out = _interpolated(dense, s, target, False, jnp)     # resample_arclength(dense, m)
    a, b, w = _arclength_places(s, target, jnp)
    d = dense[1:] - dense[:-1]
    unit = jnp.where(seg[:, None] > 0, d / jnp.where(seg > 0, seg, 1.0)[:, None], 0.0)
    dx = seg[a]
    flat = dx <= np.spacing(np.finfo(seg.dtype).eps)
    inv = jnp.where(flat, 0.0, 1.0 / jnp.where(flat, 1.0, dx))
    rows = (1 - w)[:, None] * basis[a] + w[:, None] * basis[b]   # (m, C)
    span = dense[b] - dense[a]                                    # (m, d)
    tangent_out = 0.0
    if not isinstance(dctrl, SymbolicZero):
        # A segment's length changes by unit·(dp[k+1] - dp[k]), linear in the control points
        # through `grow` (N-1, d·C: coordinate-major columns, as `dctrl.T` flattened; side by
        # side rather than an (N-1, d, C) product, a fifth faster); a place w by the change
        # of its distance along the curve, frac·dL - ds[a], less w times its own segment's
        # change, over the segment's length.
        step = basis[1:] - basis[:-1]
        grow = jnp.concatenate([unit[:, c:c + 1] * step for c in range(ctrl.shape[1])], 1)
        total, run = _running_sum(grow)
        sens = inv[:, None] * (frac[:, None] * total - run[a] - w[:, None] * grow[a])
        dw = sens @ dctrl.T.reshape(-1)
        tangent_out = rows @ dctrl + span * dw[:, None]
    if not isinstance(dbasis, SymbolicZero):
        _, extra = jax.jvp(lambda p: resample_arclength(p, m), (dense,), (dbasis @ ctrl,))
        tangent_out = tangent_out + extra
    if isinstance(tangent_out, float):
        tangent_out = jnp.zeros_like(out)
    return out, tangent_out


resample_spline.defjvp(_resample_spline_jvp, symbolic_zeros=True)
