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
from typing import NamedTuple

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
    "spline_band",
    "SplineBand",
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
    flat, dx = _flat_segments(s[b] - s[a], xp)
    return a, b, xp.where(flat, 0.0, (target - s[a]) / dx)


def _flat_segments(dx, xp=jnp):
    """Which segment lengths `dx` count as zero (at most the spacing of `eps`), and the
    lengths with those set to 1, safe to divide by (no NaN in values or derivatives)."""
    flat = dx <= np.spacing(np.finfo(dx.dtype).eps)
    return flat, xp.where(flat, 1.0, dx)


def resample_arclength(points, m: int, closed: bool = False, xp=jnp):
    """`m` points evenly spaced by arc length along the polyline `points` (N, d).

    Open: from the first to the last point, both included. Closed: round the loop from the first
    point, which is kept; the end is not repeated. `xp=numpy` computes it in numpy (a target's
    points: eager JAX would compile its every operation anew for each number of points)."""
    _, s, _, target = _arclength_grid(points, m, closed, xp)
    return _interpolated(points, s, target, closed, xp)


class SplineBand(NamedTuple):
    """Where the non-zeros of a B-spline sampling matrix `basis` (N, C) lie, for
    `resample_spline`: row `i` has them within columns `first[i] .. first[i] + DEGREE`
    (`first` non-decreasing), and the rows with `first == k` are `lo[k] .. lo[k + 1] - 1`
    (`lo` of length `C - DEGREE + 1`, ending at N)."""

    first: jax.Array
    lo: jax.Array


def spline_band(basis, xp=jnp) -> SplineBand:
    """The `SplineBand` of a B-spline sampling matrix (JAX, the matrix may be traced; or
    `xp=numpy`): each row's first non-zero column, kept within `C - DEGREE - 1`. Any cubic
    (or lower degree) B-spline's matrix qualifies, whatever its knots: `DEGREE + 1`
    consecutive basis functions at most are non-zero at a parameter, and they move right as
    it grows."""
    basis = xp.asarray(basis)
    n_cols = basis.shape[1]
    first = xp.minimum(xp.argmax(basis != 0, axis=1), n_cols - DEGREE - 1).astype(int)
    runs = xp.arange(n_cols - DEGREE, dtype=first.dtype)
    lo = xp.searchsorted(first, runs, side="left").astype(first.dtype)
    return SplineBand(first, xp.concatenate([lo, xp.full((1,), basis.shape[0], first.dtype)]))


def resample_spline(ctrl, basis, m: int, band: SplineBand | None = None):
    """`resample_arclength(basis @ ctrl, m)`: the open curve sampled densely by the matrix
    `basis` (N, C) from its control points `ctrl` (C, d), resampled evenly by arc length.

    Same values; its derivative with respect to `ctrl` is written out from the primal, so
    that a forward-mode Jacobian pushes each of its columns through two small matrix products
    instead of the dense samples and their running lengths (a fit's Jacobian 4-5x faster).
    With `band` (`spline_band(basis)`: `basis` is a B-spline's sampling matrix) the running
    sums that this needs are taken over each row's few non-zeros, not over all its columns
    (a fixed-n fit 1.15-1.2 times faster on a 2-core CPU); without it, any `basis`."""
    if band is None or basis.shape[-1] <= DEGREE + 1:
        zeros = jnp.zeros(basis.shape[0], int)
        # The whole row as one band: a single run of every row.
        band = SplineBand(zeros, jnp.asarray([0, basis.shape[0]], zeros.dtype))
        width = basis.shape[-1]
    else:
        width = DEGREE + 1
    return _resample_spline(ctrl, basis, band, m, width)


@functools.partial(jax.custom_jvp, nondiff_argnums=(3, 4))
def _resample_spline(ctrl, basis, band, m: int, width: int):
    return resample_arclength(basis @ ctrl, m)


def _running_sum(x):
    """The sum of the rows of `x` (K, ...) and their running sums before each row
    (exclusive), by a scan: XLA's cumulative sum on CPUs is several times slower at these
    sizes."""
    return jax.lax.scan(lambda c, row: (c + row, c), jnp.zeros(x.shape[1:], x.dtype), x)


def _resample_spline_jvp(m, width, primals, tangents):
    ctrl, basis, band = primals[0], jnp.asarray(primals[1]), primals[2]
    dctrl, dbasis = tangents[0], tangents[1]
    dense = basis @ ctrl
    seg, s, frac, target = _arclength_grid(dense, m, False, jnp)
    out = _interpolated(dense, s, target, False, jnp)     # resample_arclength(dense, m)
    a, b, w = _arclength_places(s, target, jnp)
    tangent_out = 0.0
    if not isinstance(dctrl, SymbolicZero):
        tangent_out = _ctrl_tangent(dense, seg, frac, a, b, w, basis, band, width, dctrl)
    if not isinstance(dbasis, SymbolicZero):
        _, extra = jax.jvp(lambda p: resample_arclength(p, m), (dense,), (dbasis @ ctrl,))
        tangent_out = tangent_out + extra
    if isinstance(tangent_out, float):
        tangent_out = jnp.zeros_like(out)
    return out, tangent_out


def _ctrl_tangent(dense, seg, frac, a, b, w, basis, band: SplineBand, width: int, dctrl):
    """The change of the resampled points for a change `dctrl` of the control points.

    A point at place `w` of segment `a -> b` moves with the dense samples it lies between
    (`rows @ dctrl`) and slides along its segment as its distance along the curve changes:
    `dw = (frac·dL - dS[a] - w·dl[a]) / l[a]`, with `l` the segments' lengths, `S` their
    running sums and `L` the whole length. Each is linear in the control points:
    `dl[i] = u[i]·(dp[i+1] - dp[i])` with `u` the segments' unit vectors, so (summed by
    parts) `dS[a] = Σ_{r<a} κ[r]·dp[r] + u[a-1]·dp[a]`, `κ[r] = u[r-1] - u[r]`.

    The matrix of `Σ_{r<a} κ[r]·dp[r]` is built from the rows' bands (`width` entries from
    `band.first`): one running sum of the band entries `κ[r]·basis[r, first[r] + q]` down
    the rows; the rows with the same `first` (a run) share their columns, so a run's total
    is spread to its columns once, the runs before `a`'s are summed whole (`before`) and
    `a`'s own run up to `a`. Coordinate-major columns, as `dctrl.T` flattened."""
    n_cols = basis.shape[1]
    first, lo = band
    d = dense[1:] - dense[:-1]
    z = jnp.zeros((1, dense.shape[1]), dense.dtype)
    unit = jnp.concatenate(                                  # unit[r] = u[r - 1], 0 at the ends
        [z, jnp.where(seg[:, None] > 0, d / jnp.where(seg > 0, seg, 1.0)[:, None], 0.0), z])
    kappa = unit[:-1] - unit[1:]                                               # (N, d)
    entries = jnp.take_along_axis(basis, first[:, None] + jnp.arange(width, dtype=first.dtype),
                                  axis=1)                                       # (N, B)
    total_h, run_h = _running_sum(kappa[:, :, None] * entries[:, None, :])    # (N, d, B)
    run_h = jnp.concatenate([run_h, total_h[None]])                            # (N+1, d, B)
    runs = n_cols - width + 1
    whole = _spread(run_h[lo[1:]] - run_h[lo[:-1]], jnp.arange(runs, dtype=first.dtype),
                    n_cols)                                                   # (K, d, C)
    # The runs before each run, and (last row) all of them: one product with a triangle.
    # (A sum over the runs instead gets fused into the consumers and done again for each
    # of their entries: half the time of a fit's step at 12 folds.)
    tri = jnp.asarray(np.tril(np.ones((runs + 1, runs)), -1), whole.dtype)
    before = (tri @ whole.reshape(runs, -1)).reshape((runs + 1,) + whole.shape[1:])
    total = before[runs]
    fa = first[a]
    part = run_h[a] - run_h[lo[fa]] + unit[a][:, :, None] * entries[a][:, None, :]
    run_a = before[fa] + _spread(part, fa, n_cols)                   # (m, d, C)
    grow_a = unit[b][:, :, None] * (basis[b] - basis[a])[:, None, :]
    flat, dx = _flat_segments(seg[a])
    inv = jnp.where(flat, 0.0, 1.0 / dx)
    sens = inv[:, None, None] * (frac[:, None, None] * total - run_a - w[:, None, None] * grow_a)
    dw = sens.reshape(sens.shape[0], -1) @ dctrl.T.reshape(-1)
    rows = (1 - w)[:, None] * basis[a] + w[:, None] * basis[b]                # (m, C)
    span = dense[b] - dense[a]                                                 # (m, d)
    return rows @ dctrl + span * dw[:, None]


def _spread(vals, first, n_cols: int):
    """Bands `vals` (..., d, B) placed at columns `first .. first + B - 1` of rows of
    `n_cols` (zeros elsewhere); `first` (...) one per band. (A gather from the band padded
    with a zero: three times faster on CPUs than a select per place.)"""
    width = vals.shape[-1]
    if width == n_cols:
        return vals
    at = jnp.arange(n_cols, dtype=first.dtype) - first[..., None]
    at = jnp.where((at >= 0) & (at < width), at, width)
    padded = jnp.concatenate([vals, jnp.zeros(vals.shape[:-1] + (1,), vals.dtype)], -1)
    at = jnp.broadcast_to(at[..., None, :], vals.shape[:-1] + (n_cols,))
    return jnp.take_along_axis(padded, at, axis=-1)


_resample_spline.defjvp(_resample_spline_jvp, symbolic_zeros=True)
