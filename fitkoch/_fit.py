"""Fitting the modified Koch model to hem curves (open curves).

The way through: target points -> alignment (`prepare_target`) -> residuals of the *same*
generator (`free_control_points` with a real fold count inside a padded capacity, the B-spline
on relaxed knots) -> optimistix Levenberg–Marquardt, many starts in one compiled call ->
fitted parameters, a fold count chosen by an information criterion, Gauss–Newton standard
errors.

Parameters are fitted through unconstrained coordinates: `h = sigmoid(u_h)`,
`e1 = sigmoid(u_e1)`, `fabric = chord·(1 + softplus(u_L))` (when free), division shifts
`k_cap·tanh(z)` with `k_cap = 0.45·chord/n` (so the crossings stay in order) and apex turns
`f_cap·tanh(w)`. The shifts and turns of the target (its standard draws) are latent
parameters with a Gaussian prior; `k` and `f` are reported as the uniform-equivalent
amplitudes `sqrt(3)·rms` of the fitted shifts and turns.

Departure from the paper, closed curves only: the folds' widths are free (`z` are their
log-widths, `_free_spacing`), not the paper's crossings jittered by less than half a fold,
since real drapes bunch their nodes further than that (see the README).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from ._koch import FREE_DEPTH, KochParams, StandardDraws, free_control_points
from . import _traced
from ._params import ParameterError
from ._spline import (apply_samples, bspline_basis, relaxed_clamped_knots,
                      resample_arclength, resample_spline, sample_matrix, SplineBand,
                      spline_band)

__all__ = ["HemTarget", "ClosedTarget", "prepare_target", "prepare_closed_target", "FitResult",
           "FitError", "fit_hem", "fit_closed", "fold_search", "relaxed_fold_search",
           "loss_landscape", "polyline_distance"]

K_CAP = 0.45     # division shifts stay within K_CAP·chord/n (open curves)
F_CAP = 1.2      # apex turns stay within F_CAP radians
DENSE = 4        # model samples per target sample
LEASH = 0.1      # the prior's weight on the latents' coordinates, relative to the draws'
CHUNK = 50       # steps per round of a nearest-point fit ...
STATIONARY = 1e-3  # ... which has converged when a round lowers its cost by less than this
SAMPLES = 128    # arc-length samples of a target (and DENSE times as many of the model)
TOL = (1e-6, 1e-6)  # (rtol, atol) of the solver's Cauchy test, on the fit coordinates and cost


class _Target(eqx.Module):
    """What every target has: its points (in the model's frame), the points resampled
    evenly by arc length, the outline, and whether they were taken as ordered along the
    curve."""

    points: jax.Array
    resampled: jax.Array
    outline: jax.Array
    ordered: bool = eqx.field(static=True)


class HemTarget(_Target):
    """An open hem target in the model's frame: its ends at `(0, 0)` and `(chord, 0)`.

    - `points`: the target's points in the model frame, `(N, 2)`.
    - `resampled`: the ordered points resampled evenly by arc length, `(M, 2)`.
    - `outline`: the same polyline resampled `DENSE` times as densely, `(DENSE·M, 2)`: what
      the model's samples are matched to (`_matches`).
    - `chord`: the distance between the ends.
    - `origin`, `angle`: the model frame in the target's coordinates: a model point `q` is
      `origin + R(angle)·q` there.
    - `ordered`: whether the points were taken as ordered along the curve.
    - `gaps`: the stretches of the ordered polyline that bridge a gap in the points
      (`_gaps`), as `(G, 2)` fractions of its arc length: no residual is taken there.
    - `dropped`: the indices (into the points given) of the stray points left out
      (`_strays`); `points` holds the others.
    """

    chord: jax.Array
    origin: jax.Array
    angle: jax.Array
    gaps: np.ndarray = eqx.field(static=False, default_factory=lambda: np.zeros((0, 2)))
    dropped: tuple = eqx.field(static=True, default=())

    def to_target_frame(self, q):
        c, s = jnp.cos(self.angle), jnp.sin(self.angle)
        rot = jnp.array([[c, -s], [s, c]])
        return self.origin + q @ rot.T


def _looks_ordered(p: np.ndarray) -> bool:
    """Consecutive points of an ordered curve are about as close as nearest neighbours."""
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    sample = p[np.linspace(0, len(p) - 1, min(len(p), 400)).astype(int)]
    d = np.linalg.norm(sample[:, None] - p[None], axis=-1)
    d[d == 0] = np.inf
    return float(np.median(step)) <= 3.0 * float(np.median(d.min(axis=1)))


def _checked_points(points, minimum: int, what: str, ordered):
    """A target's points as float64 `(N, 2)`, checked (shape, count, finite), and whether
    they are ordered (decided from their spacing when `ordered` is None)."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < minimum:
        raise ParameterError(f"{what} needs at least {minimum} points (N, 2); got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ParameterError("the hem target contains values that are not finite")
    return p, _looks_ordered(p) if ordered is None else ordered


STRAY_RATIO = 1.0   # a stray point stands off its neighbours' chord by this many chord lengths ...
STRAY_SIGMAS = 6.0  # ... and by this many robust standard deviations of those distances


def _strays(p: np.ndarray, closed: bool) -> np.ndarray:
    """The stray points of an ordered curve (dust, a loose thread, a speck): a point that
    stands off the chord between its two neighbours by more than `STRAY_RATIO` times the
    chord's length (a smooth curve, however sparsely sampled, stands off it by a fraction of
    it) and by `STRAY_SIGMAS` robust standard deviations (`1.4826·MAD`) of those distances
    above their median (noise).
    Removed one at a time, worst first, and the distances made again, so that a stray's
    neighbours (which stand off their chord through it) are not taken with it. The chords
    are those of the neighbours one and two places away (the larger distance), so that two
    strays side by side are found too. The ends of an open curve are kept.
    **Returns:** the indices of the strays (sorted)."""
    keep = np.arange(len(p))
    out = []
    while len(keep) > 8:
        q = p[keep]
        (d1, c1), (d2, c2) = _off_chord(q, 1, closed), _off_chord(q, 2, closed)
        d = np.maximum(d1, d2)
        sigma = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        score = np.maximum(d1 / np.maximum(c1, 1e-300), d2 / np.maximum(c2, 1e-300))
        score = np.where(d > STRAY_SIGMAS * sigma + np.median(d), score, 0.0)
        i = int(np.argmax(score))
        if not score[i] > STRAY_RATIO:
            break
        j = i if closed else i + 1
        out.append(int(keep[j]))
        keep = np.delete(keep, j)
    return np.sort(np.asarray(out, int))


def _off_chord(q: np.ndarray, w: int, closed: bool) -> np.ndarray:
    """The distance of each point of `q` (an open curve's interior points) from the chord
    between its neighbours `w` places before and after (an open curve's points within `w`
    of an end: from the chord between the end and the point `w` beyond), and the chord's
    length: `(distance, length)`."""
    idx = np.arange(len(q))
    if closed:
        lo, hi = (idx - w) % len(q), (idx + w) % len(q)
    else:
        lo, hi = np.maximum(idx - w, 0), np.minimum(idx + w, len(q) - 1)
        lo = np.where(lo == idx, 0, lo)
        hi = np.where(hi == idx, len(q) - 1, hi)
    a, ab = q[lo], q[hi] - q[lo]
    t = np.clip(np.sum((q - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    d = np.linalg.norm(q - (a + t[:, None] * ab), axis=1)
    c = np.linalg.norm(ab, axis=1)
    return (d, c) if closed else (d[1:-1], c[1:-1])


GAP_STEPS = 4.0   # a gap: a step this many times its neighbourhood's median step ...
GAP_WINDOW = 10   # ... (the steps within this many places either side) ...
GAP_GLOBAL = 3.0  # ... and this many times the curve's median step


def _gaps(line: np.ndarray) -> np.ndarray:
    """The gaps of an ordered open polyline (part of the hem hidden, or cut from an image):
    steps much longer than the steps about them (`GAP_STEPS`, `GAP_WINDOW`) and than the
    curve's median step (`GAP_GLOBAL`), so that sampling whose spacing varies smoothly is
    no gap. **Returns:** `(G, 2)`, each gap's start and end as fractions of the polyline's
    arc length."""
    step = np.linalg.norm(np.diff(line, axis=0), axis=1)
    if step.size < 3:
        return np.zeros((0, 2))
    pad = np.pad(step, GAP_WINDOW, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * GAP_WINDOW + 1)
    local = np.median(win, axis=1)
    gap = (step > GAP_STEPS * local) & (step > GAP_GLOBAL * np.median(step))
    cum = np.concatenate([[0.0], np.cumsum(step)]) / max(float(step.sum()), 1e-300)
    i = np.flatnonzero(gap)
    return np.stack([cum[i], cum[i + 1]], axis=1) if i.size else np.zeros((0, 2))


def _live(gaps, m: int, dtype=float) -> np.ndarray:
    """Weights of `m` points spread evenly by arc length along a polyline with `gaps`
    (fractions): 0 for a point strictly inside a gap, else 1."""
    t = np.linspace(0.0, 1.0, m)
    gaps = np.asarray(gaps, float).reshape(-1, 2)
    inside = np.any((t[:, None] > gaps[None, :, 0] + 1e-9)
                    & (t[:, None] < gaps[None, :, 1] - 1e-9), axis=1)
    return (~inside).astype(dtype)


def prepare_target(points, *, ordered: bool | None = None, samples: int = SAMPLES,
                   drop=None) -> HemTarget:
    """Align an open hem target: chord from its end points, the first end at the origin, the
    other on the +x axis.

    Ordered points are cleaned first: stray points (`_strays`) are left out, and gaps
    (`_gaps`) are marked so that no residual is taken across them.

    **Arguments:** `points` `(N, 2)`; `ordered` (default: decide from the spacing) — ordered
    points run along the curve (either direction); unordered ones take as ends the two
    extremes along their principal axis; `samples`, the arc-length resampling size; `drop`,
    indices of points to leave out as well (a robust fit's outliers), or `False`: keep every
    point (no stray search).
    """
    p, ordered = _checked_points(points, 4, "a hem target", ordered)
    dropped = _dropped(p, ordered, False, drop)
    p = np.delete(p, dropped, axis=0)
    if ordered:
        a, b = p[0], p[-1]
    else:
        centred = p - p.mean(0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        t = centred @ axis
        a, b = p[np.argmin(t)], p[np.argmax(t)]
    chord = float(np.linalg.norm(b - a))
    if not chord > 0:
        raise ParameterError("the hem target's end points coincide: no chord to fit")
    angle = math.atan2(b[1] - a[1], b[0] - a[0])
    c, s = math.cos(angle), math.sin(angle)
    local = (p - a) @ np.array([[c, -s], [s, c]])
    line = local if ordered else local[np.argsort(local[:, 0])]
    res = resample_arclength(line, samples, xp=np)
    return HemTarget(points=jnp.asarray(local), resampled=jnp.asarray(res),
                     outline=jnp.asarray(resample_arclength(line, DENSE * samples, xp=np)),
                     chord=jnp.asarray(chord), origin=jnp.asarray(a), angle=jnp.asarray(angle),
                     ordered=bool(ordered), gaps=_gaps(line) if ordered else np.zeros((0, 2)),
                     dropped=tuple(int(i) for i in dropped))


def _dropped(p: np.ndarray, ordered: bool, closed: bool, drop) -> np.ndarray:
    """The indices of `p` to leave out: its strays (ordered points) and `drop`."""
    if drop is False:
        return np.zeros(0, int)
    out = _strays(p, closed) if ordered else np.zeros(0, int)
    if drop is not None:
        out = np.union1d(out, np.asarray(drop, int))
    if len(p) - out.size < (8 if closed else 4):
        raise ParameterError(f"too few points are left ({len(p) - out.size} of {len(p)}) "
                             "once the stray points are left out")
    return out.astype(int)


class _Spec(NamedTuple):
    """Static description of one fit problem (its shapes and the branches taken)."""

    capacity: int      # folds held (padded past the fold count)
    samples: int       # arc-length samples of the target; the model has DENSE times as many
    loss: str          # "arclength" or "chamfer"
    fabric_free: bool
    turns: int         # apex turns fitted per fold: 0 (none), 1 (level 1) or 3 (all)
    closed: bool = False
    relaxed: bool = False   # the fold count is a fitted real number (open curves)
    solver: str = "lm"
    polyline: bool = True   # the target's points are ordered (chamfer: match to segments)
    ends_free: bool = False  # open curves: the target's ends lie somewhere on the model hem


def _chord(theta, args, spec: _Spec):
    """The chord: given by an open target's ends (free ends: fitted as `chord·exp(u_span)`,
    the whole hem's span); a closed curve's base circumference is fitted as
    `2π·R0·exp(u_R)`."""
    if spec.closed:
        return 2 * math.pi * args["radius0"] * jnp.exp(theta["radius"])
    if spec.ends_free:
        return args["chord"] * jnp.exp(theta["span"])
    return args["chord"]


def _folds(theta, args, spec: _Spec):
    """The fold count: given (`args`), or fitted in `[n_lo, n_hi]` through a sigmoid."""
    if spec.relaxed:
        return args["n_lo"] + (args["n_hi"] - args["n_lo"]) * jax.nn.sigmoid(theta["folds"])
    return args["folds"]


def _unpack(theta, args, spec: _Spec):
    """The natural parameters, standard draws and fold count of a parameter vector."""
    chord, fabric, folds = _chord(theta, args, spec), args["fabric"], _folds(theta, args, spec)
    h = jax.nn.sigmoid(theta["h"])
    e1 = jax.nn.sigmoid(theta["e1"])
    if spec.fabric_free:
        fabric = chord * (1 + jax.nn.softplus(theta["fabric"]))
    kscale = _shift_scale(chord, folds, spec)
    div = _free_spacing(theta["div"], folds, spec) if spec.closed else jnp.tanh(theta["div"])
    turn = jnp.tanh(theta["turn"]) * args["turns_on"]  # 0: the turns are held at zero
    if spec.turns < 2**FREE_DEPTH - 1:
        turn = jnp.concatenate(
            [turn, jnp.zeros((spec.capacity, 2**FREE_DEPTH - 1 - spec.turns), turn.dtype)], 1)
    params = KochParams(n=spec.capacity, chord=chord, fabric=fabric, h=h, e1=e1, k=kscale,
                        f=F_CAP, closed=spec.closed)
    return params, StandardDraws(div=div, turn=turn), folds


def _shift_scale(chord, folds, spec: _Spec):
    """The unit of the standard draws of the shifts: the fold width `chord/n` of a closed
    curve, the cap `K_CAP·chord/n` of an open one."""
    return chord / folds if spec.closed else K_CAP * chord / folds


def _free_spacing(z, folds, spec: _Spec):
    """Closed curves: the division points from the folds' log-widths. Fold `j`'s width is
    `l·exp(s_j)/Σ exp(s)` over the active folds, `s_j = z_j` and the last active fold's
    `s = 0`; the crossings are the running sums. Any ordered set of crossings round the loop
    is reached (with the phase), so a drape whose nodes bunch on one side, further than the
    paper's bounded jitter (`|shift| < l/(2n)`) allows, is still fitted. **Returns:** the
    standard draws `ξ` of `division_points` for `k = l/n`: the crossings' shifts from their
    regular places in units of `l/n` (not bounded by 1)."""
    i = jnp.arange(spec.capacity, dtype=z.dtype)
    s = jnp.where(i == folds - 1, 0.0, jnp.concatenate([z, jnp.zeros((1,), z.dtype)]))
    active = i < folds
    e = jnp.where(active, jnp.exp(jnp.where(active, jnp.clip(s, -30, 30), 0.0)), 0.0)
    cross = jnp.cumsum(e / jnp.sum(e))[:-1]            # crossings 1 .. capacity-1 (fractions)
    return (cross - i[1:] / folds) * folds


def _relaxed_basis(folds, spec: _Spec, dtype):
    """The dense sampling matrix of the padded open spline for a real fold count (its knots
    move with the count; Cox–de Boor on traced knots)."""
    return _moving_knot_basis(folds, spec.capacity, DENSE * spec.samples)


def _knot_basis(folds, capacity: int, samples: int):
    u = jnp.linspace(0, 1, samples, dtype=folds.dtype)
    knots = relaxed_clamped_knots(4 * capacity + 1, 4 * folds + 1)
    return bspline_basis(u, knots, xp=jnp)


_moving_knot_basis = jax.custom_jvp(_knot_basis, nondiff_argnums=(1, 2))


@_moving_knot_basis.defjvp
def _moving_knot_basis_jvp(capacity, samples, primals, tangents):
    # The basis depends on the fold count alone: its derivative is one matrix, taken once
    # (forward mode, one tangent) and scaled by each tangent. Without this rule the solver's
    # forward-mode Jacobian pushes every one of its columns through the Cox–de Boor recursion
    # (all but the fold count's are zero), which made a relaxed fit some 10× slower.
    (folds,), (dfolds,) = primals, tangents
    basis, slope = jax.jvp(lambda m: _knot_basis(m, capacity, samples), (folds,),
                           (jnp.ones_like(folds),))
    return basis, slope * dfolds


def _sampling(n: int, spec: _Spec, dtype):
    """The sparse sampling matrix of the spline of `n` folds (its first `4n + 1` control points,
    or the ring of `4n` for a closed curve) at `DENSE·samples` parameters."""
    n_ctrl = 4 * n if spec.closed else 4 * n + 1
    index, weight = sample_matrix(n_ctrl, DENSE * spec.samples, spec.closed)
    return index, weight.astype(dtype)


def _basis_matrix(n: int, spec: _Spec, dtype) -> np.ndarray:
    """The sampling matrix of `_sampling` as a dense `(DENSE·samples, capacity control points)`
    array (the padded folds' columns zero); precomputed per fold count. Dense on purpose: in
    the solver's forward-mode Jacobian every column pushes the control points' tangents
    through it, and one matrix product does that far faster on CPUs than a batched gather."""
    index, weight = _sampling(n, spec, dtype)
    cols = 4 * spec.capacity if spec.closed else 4 * spec.capacity + 1
    out = np.zeros((index.shape[0], cols), dtype)
    np.add.at(out, (np.arange(index.shape[0])[:, None], index), weight)
    return out


def _sampling_args(ns, spec: _Spec, dtype) -> dict:
    """The dense sampling matrices of the fold counts `ns` (`_basis_matrix`, numpy, one per
    entry) and their bands (`spline_band`, for `resample_spline`'s derivative), each made
    once per distinct count: `basis` `(len(ns), N, C)` and the band's `band_first`,
    `band_lo` (plain arrays: the exported programs of `_traced` take no named tuples)."""
    ns = [int(m) for m in np.asarray(ns)]
    mats = {m: _basis_matrix(m, spec, dtype) for m in dict.fromkeys(ns)}
    bands = {m: spline_band(b, xp=np) for m, b in mats.items()}
    return {"basis": np.stack([mats[m] for m in ns]),
            "band_first": np.stack([bands[m].first for m in ns]),
            "band_lo": np.stack([bands[m].lo for m in ns])}


def _place(curve, theta, spec: _Spec):
    """Closed curves and open ones with free ends: turn the model by the fitted phase and move
    it by the fitted centre (open: the model's first end from the target's)."""
    if not (spec.closed or spec.ends_free):
        return curve
    c, s = jnp.cos(theta["phase"]), jnp.sin(theta["phase"])
    return curve @ jnp.stack([jnp.stack([c, s]), jnp.stack([-s, c])]) + theta["centre"]


def _control(theta, args, spec: _Spec):
    """The model's control points (in its own frame) and its dense sampling matrix (the
    precomputed one of the fold count, or the relaxed count's moving-knot basis)."""
    params, draws, folds = _unpack(theta, args, spec)
    ctrl, _ = free_control_points(params, draws, folds=folds)
    basis = _relaxed_basis(folds, spec, ctrl.dtype) if spec.relaxed else args["basis"]
    return ctrl, basis


def _model(theta, args, spec: _Spec):
    """Dense samples of the model curve (uniform in the spline parameter)."""
    ctrl, basis = _control(theta, args, spec)
    return _place(basis @ ctrl, theta, spec)


def _nearest_index(pts, curve):
    """For each of `pts` (N, 2), the index of the nearest of `curve` (M, 2). The (M, N) table
    is built per coordinate and reduced over its major axis, which XLA vectorises on CPUs
    (twice as fast as the (N, M, 2) form reduced over its minor axis)."""
    table = ((curve[:, None, 0] - pts[None, :, 0]) ** 2
             + (curve[:, None, 1] - pts[None, :, 1]) ** 2)
    return jnp.argmin(table, axis=0)


def _match(pts, curve, closed: bool, stride: int = 1):
    """Where each of `pts` is nearest to the polyline `curve`: `(j0, j1, t)`, the segment's
    ends and the place along it (`(1 - t)·curve[j0] + t·curve[j1]`). No derivative flows
    through the match. With `stride > 1` the nearest vertex is looked for among every
    `stride`-th vertex first, then among the `2·stride + 1` around it (a quarter of the
    work for a curve sampled `stride` times denser than the points; the same vertex unless
    two stretches of the curve come within a few samples of each other)."""
    fixed = jax.lax.stop_gradient(curve)
    m = curve.shape[0]
    if stride > 1:
        rough = stride * _nearest_index(pts, fixed[::stride])
        window = rough[:, None] + jnp.arange(-stride, stride + 1)
        window = window % m if closed else jnp.clip(window, 0, m - 1)
        d = jnp.sum((fixed[window] - pts[:, None, :]) ** 2, -1)
        i = jnp.take_along_axis(window, jnp.argmin(d, axis=1)[:, None], axis=1)[:, 0]
    else:
        i = _nearest_index(pts, fixed)
    if closed:
        lo, hi = (i - 1) % m, (i + 1) % m
    else:
        lo, hi = jnp.maximum(i - 1, 0), jnp.minimum(i + 1, m - 1)

    def on_segment(j0, j1):
        a, b = fixed[j0], fixed[j1]
        ab = b - a
        t = jnp.clip(jnp.sum((pts - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-300),
                     0, 1)
        return t, jnp.sum((a + t[:, None] * ab - pts) ** 2, -1)

    t_lo, d_lo = on_segment(lo, i)
    t_hi, d_hi = on_segment(i, hi)
    use_lo = d_lo <= d_hi
    return (jnp.where(use_lo, lo, i), jnp.where(use_lo, i, hi),
            jax.lax.stop_gradient(jnp.where(use_lo, t_lo, t_hi)))


def _at(curve, j0, j1, t):
    return (1 - t)[:, None] * curve[j0] + t[:, None] * curve[j1]


def _target_points(args, spec: _Spec, name: str = "points"):
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    return args[name] if spec.closed else args[name] * flip


def _matches(dense, args, spec: _Spec):
    """The nearest-point matches both ways at the model curve `dense`: each target point to
    the model's polyline, and each of `samples` model points to the target's outline (`DENSE`
    times as dense as its points; or its nearest point, unordered targets). Each match keeps
    its segment's ends (fixed) and its place `t` along it, for `_across`."""
    pts = _target_points(args, spec)
    fixed = jax.lax.stop_gradient(dense)
    coarse = fixed[::DENSE]
    j0, j1, t = _match(pts, dense, spec.closed, stride=DENSE)
    out = {"near_j0": j0, "near_j1": j1, "near_t": t, "near_a": fixed[j0], "near_b": fixed[j1]}
    if spec.polyline:
        line = _target_points(args, spec, "outline")
        b0, b1, tb = _match(coarse, line, spec.closed)
        out.update(back=_at(line, b0, b1, tb), back_a=line[b0], back_b=line[b1], back_t=tb,
                   back_j0=b0, back_j1=b1)
    else:
        out["back"] = pts[_nearest_index(coarse, pts)]
    return out


# Free ends: the weight (cm) of the prior that pulls the whole hem's span, turn and shift
# towards the target's own, per 5 % of the chord (or 0.05 rad): a ridge that keeps a model
# hem reaching past the target's ends from drifting, far below what the data say.
PLACE_WEIGHT = 0.01

ACROSS = True   # nearest-point residuals across their segments (`_across`); False: plain vectors


def _across(r, a, b, t):
    """The residual vectors `r` (K, 2) of matches at `t` on the fixed segments `a -> b`:
    where the match lies inside its segment, `r`'s part across the segment (the same value:
    a nearest point inside a segment is straight across from the point); at a segment's end,
    `r` itself. What changes is the Jacobian: a point that slides along the curve keeps its
    distance, and the Gauss–Newton model no longer charges the solver for the slide (the
    point-to-plane form of the matching). With plain point-to-point vectors the solver
    crept along the curve in small steps and seldom met its tolerance."""
    if not ACROSS:
        return r
    e = b - a
    sq = jnp.sum(e * e, -1)
    inside = (t > 0) & (t < 1) & (sq > 0)
    normal = jnp.stack([-e[:, 1], e[:, 0]], -1) / jnp.sqrt(jnp.where(sq > 0, sq, 1.0))[:, None]
    across = normal * jnp.sum(normal * r, -1)[:, None]
    return jnp.where(inside[:, None], across, r)


def _data_residuals(theta, args, spec: _Spec):
    ctrl, basis = _control(theta, args, spec)
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    if spec.loss == "arclength":  # open curves (no placing)
        # A relaxed count's matrix moves with the count; a fixed count's band comes with it.
        band = (spline_band(basis) if spec.relaxed
                else SplineBand(args["band_first"], args["band_lo"]))
        model = resample_spline(ctrl, basis, spec.samples, band)
        return (model - args["resampled"] * flip).reshape(-1)
    dense = _place(basis @ ctrl, theta, spec)
    # Nearest-point residuals both ways: from the target's points to the model curve, and
    # from `samples` points of the model to the target, matched at every evaluation. The
    # matched model points are rows of the sampling matrix times the control points (the
    # rows sum to one, so placing commutes), which keeps the Jacobian a matrix product.
    pts = _target_points(args, spec)
    m = _matches(dense, args, spec)
    t = m["near_t"][:, None]
    rows = (1 - t) * basis[m["near_j0"]] + t * basis[m["near_j1"]]
    near = _place(rows @ ctrl, theta, spec)
    coarse = _place(basis[::DENSE] @ ctrl, theta, spec)
    fwd = _across(pts - near, m["near_a"], m["near_b"], m["near_t"]) * args["live"][:, None]
    back = coarse - m["back"]
    if spec.polyline:
        back = _across(back, m["back_a"], m["back_b"], m["back_t"])
    return jnp.concatenate([fwd.reshape(-1), (back * _back_weights(m, args, spec)[:, None]
                                              ).reshape(-1)])


def _back_weights(m, args, spec: _Spec):
    """Which of the model's `samples` points are matched back to the target: not those
    matched into a gap of the target's outline (its bridging segments), and, with free
    ends, only those between the model places that the target's live points match (the
    rest of the model hem lies beyond the target's ends). Piecewise constant: no
    derivative."""
    w = jnp.ones(m["back"].shape[0], m["back"].dtype)
    if spec.polyline and not spec.closed:
        w = w * args["outline_live"][m["back_j0"]] * args["outline_live"][m["back_j1"]]
    if spec.ends_free:
        j = jnp.arange(w.shape[0]) * DENSE
        live = args["live"] > 0
        big = jnp.iinfo(m["near_j0"].dtype).max
        lo = jnp.min(jnp.where(live, m["near_j0"], big))
        hi = jnp.max(jnp.where(live, m["near_j1"], -1))
        w = w * ((j >= lo) & (j <= hi)).astype(w.dtype)
    return jax.lax.stop_gradient(w)


def _prior_residuals(theta, folds, args, spec: _Spec):
    """Gaussian prior on the shifts and turns, as residuals (active folds only): weights
    `prior = (w_shift, w_turn)` on the standard draws `tanh(z)`, and `LEASH` times those on
    the coordinates `z` themselves, which keeps a draw that runs into the cap from drifting
    off to infinity (where its gradient vanishes and the solver never settles)."""
    i = jnp.arange(spec.capacity, dtype=theta["div"].dtype)
    w_div = jnp.clip(folds - 1 - i[:-1], 0, 1)
    w_turn = jnp.clip(folds - i, 0, 1)[:, None]

    def prior(z, w, scale):
        return jnp.concatenate([(scale * w * jnp.tanh(z)).reshape(-1),
                                (LEASH * scale * w * z).reshape(-1)])

    out = [prior(theta["div"], w_div, args["prior"][0]),
           prior(theta["turn"], w_turn, args["prior"][1])]
    if spec.ends_free:  # a weak pull of the hem's ends towards the target's (a ridge)
        out.append(PLACE_WEIGHT * jnp.concatenate([
            theta["span"][None] / 0.05, theta["phase"][None] / 0.05,
            theta["centre"] / (0.05 * args["chord"])]))
    if spec.relaxed:  # what each fold costs in the criterion, as a residual
        out.append((jnp.sqrt(args["penalty"]) * jnp.sqrt(folds))[None])  # finite at penalty 0
    return jnp.concatenate(out)


def _residuals(theta, args, spec: _Spec):
    return jnp.concatenate([_data_residuals(theta, args, spec),
                            _prior_residuals(theta, _folds(theta, args, spec), args, spec)])


def _logit(x: float) -> float:
    return math.log(x / (1 - x))


def _thetas(spec: _Spec, h, e1, fabric_ratio: float, phase, dtype):
    """Starting parameter vectors, one per entry of the arrays `h`, `e1`, `phase` (numpy, with
    a leading batch axis): the given `h`, `e1`, regular folds (latents zero), the fabric
    ratio, a closed curve at the target's size and centre turned by `phase`."""
    h, e1, phase = (np.asarray(x, dtype=dtype) for x in (h, e1, phase))
    b = h.shape[0]
    theta = {"h": np.log(h / (1 - h)), "e1": np.log(e1 / (1 - e1)),
             "div": np.zeros((b, spec.capacity - 1), dtype),
             "turn": np.zeros((b, spec.capacity, spec.turns), dtype)}
    if spec.fabric_free:
        theta["fabric"] = np.full(b, math.log(math.expm1(fabric_ratio - 1)), dtype)
    if spec.closed:
        theta.update(radius=np.zeros(b, dtype), phase=phase, centre=np.zeros((b, 2), dtype))
    elif spec.ends_free:
        theta.update(span=np.zeros(b, dtype), phase=np.zeros(b, dtype),
                     centre=np.zeros((b, 2), dtype))
    return theta


def _resize(theta, spec: _Spec):
    """A solution carried to another capacity or number of fitted turns: the first folds'
    latents kept, new ones zero (regular), the rest dropped."""
    out = dict(theta)
    div = theta["div"][: spec.capacity - 1]
    out["div"] = jnp.pad(div, (0, spec.capacity - 1 - div.shape[0]))
    turn = theta["turn"][: spec.capacity, : spec.turns]
    out["turn"] = jnp.pad(turn, ((0, spec.capacity - turn.shape[0]),
                                 (0, spec.turns - turn.shape[1])))
    out.pop("folds", None)
    return out


# ------------------------------------------------------------------------ targets


class ClosedTarget(_Target):
    """A closed hem target, centred: `points` (N, 2) relative to `centre`, `resampled` (M, 2)
    evenly by arc length round the loop, `radius0` the mean distance from the centre."""

    centre: jax.Array
    radius0: jax.Array
    dropped: tuple = eqx.field(static=True, default=())

    def to_target_frame(self, q):
        return q + self.centre


def prepare_closed_target(points, *, ordered: bool | None = None,
                          samples: int = SAMPLES, drop=None) -> ClosedTarget:
    """Centre a closed hem target (the centroid of its outline) and resample it by arc length
    round the loop; unordered points are put in order of their angle about the centre.
    Stray points of ordered ones (`_strays`) and the points `drop` are left out (`dropped`);
    `drop=False` keeps every point."""
    p, ordered = _checked_points(points, 8, "a closed hem target", ordered)
    dropped = _dropped(p, ordered, True, drop)
    p = np.delete(p, dropped, axis=0)
    loop = p
    if not ordered:
        m = p.mean(0)
        loop = p[np.argsort(np.arctan2(p[:, 1] - m[1], p[:, 0] - m[0]))]
    x, y = loop[:, 0], loop[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if not abs(area) > 0:
        raise ParameterError("the closed hem target encloses no area")
    centre = np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)
    local = loop - centre
    res = resample_arclength(local, samples, closed=True, xp=np)
    return ClosedTarget(points=jnp.asarray(p - centre), resampled=jnp.asarray(res),
                        outline=jnp.asarray(resample_arclength(local, DENSE * samples,
                                                               closed=True, xp=np)),
                        centre=jnp.asarray(centre),
                        radius0=jnp.asarray(float(np.mean(np.linalg.norm(res, axis=1)))),
                        ordered=bool(ordered), dropped=tuple(int(i) for i in dropped))


def _node_phase(resampled: np.ndarray, n: int) -> float:
    """The model's turn that puts its outward folds on the target's: the phase of the target
    radius's `n/2`-th harmonic, against fold 1 (outward) centred at angle `π/n`."""
    ang = np.arctan2(resampled[:, 1], resampled[:, 0])
    r = np.linalg.norm(resampled, axis=1)
    q = n // 2
    peak = -np.angle(np.sum((r - r.mean()) * np.exp(-1j * q * ang))) / q
    return float(peak - math.pi / n)




def _profile_peaks(resampled: np.ndarray):
    """The radius profile of a centred closed target (model angles, counter-clockwise) and
    its peaks, most prominent first: `(angles, profile, peaks)`."""
    import scipy.signal

    from ._image import radius_profile

    ang, prof, _ = radius_profile(resampled * np.array([1.0, -1.0]), centre=np.zeros(2))
    bins = prof.size
    peaks, props = scipy.signal.find_peaks(np.concatenate([prof, prof, prof]), prominence=0)
    mid = (peaks >= bins) & (peaks < 2 * bins)
    order = np.argsort(props["prominences"][mid])[::-1]
    return ang, prof, peaks[mid][order] - bins


def _node_start(profile, n: int):
    """A closed start that puts the model's folds on the target's own: the `n/2` most
    prominent peaks of the target's radius profile (`_profile_peaks`) are the outward folds'
    centres, the lowest points between them the inward folds'; the crossings lie half-way
    between. Uneven drapes (nodes bunched on one side) then start where they are, not from
    regular folds.

    **Returns:** `(phase, z)`, the model's turn and the `n - 1` log-widths of
    `_free_spacing`, or `None` when the profile has fewer than `n/2` peaks."""
    ang, prof, ranked = profile
    bins, m = prof.size, n // 2
    if ranked.size < m:
        return None
    tiled = np.concatenate([prof, prof, prof])
    peaks = np.sort(ranked[:m])
    step = 2 * math.pi / bins
    centres = []
    for i, pk in enumerate(peaks):
        nxt = peaks[(i + 1) % m] + (bins if i == m - 1 else 0)
        trough = pk + int(np.argmin(tiled[bins + pk: bins + nxt + 1]))
        centres += [ang[pk], ang[pk] + (trough - pk) * step]
    centres = np.unwrap(np.asarray(centres))
    ends = np.concatenate([centres, centres[:1] + 2 * math.pi])
    cross = 0.5 * (ends[:-1] + ends[1:])          # crossing i after fold centre i
    phase = cross[-1] - 2 * math.pi               # the crossing before fold 1 (a peak)
    widths = np.maximum(np.diff(np.concatenate([[phase], cross])), 1e-3)  # folds 1..n
    return float(phase), np.clip(np.log(widths[:-1] / widths[-1]), -3, 3)


def _fabric_ratio(target, fabric) -> float:
    """The start's fabric length over the chord (open) or base circumference (closed): the
    given one, else the target's own length (at least 1.02)."""
    res = np.asarray(target.resampled)
    if isinstance(target, ClosedTarget):
        base = 2 * math.pi * float(target.radius0)
        length = float(np.sum(np.linalg.norm(res - np.roll(res, -1, 0), axis=1)))
    else:
        base = float(target.chord)
        length = float(np.sum(np.linalg.norm(np.diff(res, axis=0), axis=1)))
    return max(1.02, (float(fabric) if fabric is not None else length) / base)


def _size_class(points, base: int = 256):
    """Pad a point set to the next power of two (at least `base`) by repeating points
    cyclically, so that targets of similar size share compiled code."""
    m = max(base, 1 << (int(points.shape[0]) - 1).bit_length())
    return jnp.asarray(np.asarray(points)[np.arange(m) % points.shape[0]])


def _shared(target, spec: _Spec, fabric, prior, penalty=0.0):
    """The data every problem of a target shares: the target's points, the given fabric
    length, the prior's weights (one for both, or `(shifts, turns)`; and, for a relaxed fold
    count, the criterion's price)."""
    dt = target.resampled.dtype
    a = {"fabric": jnp.asarray(fabric if fabric is not None else 0.0, dt),
         "prior": jnp.broadcast_to(jnp.asarray(prior, dt), (2,))}
    if spec.relaxed:
        a["penalty"] = jnp.asarray(penalty, dt)
    resampled = _resampled(target.resampled, spec.samples, spec.closed)
    if spec.loss == "chamfer" and spec.polyline:
        # The polyline the model's samples are matched to: the target's, resampled DENSE
        # times as densely as its points. Matched to the polyline of the `samples` points
        # alone, a model sample at a narrow fold's tip lay outside the polyline's chord there
        # (its sagitta, some 0.25 cm at the 1.2 cm spacing of a 16-fold skirt), and the fit
        # bent the folds to that cut corner: on a noisy closed target it fitted apex turns of
        # up to 1.2 rad (truth 0.1) and `h` 0.60 (truth 0.45).
        a["outline"] = _resampled(target.outline, DENSE * spec.samples, spec.closed)
    if spec.closed:
        a.update(radius0=target.radius0.astype(dt), points=resampled,
                 live=jnp.ones(resampled.shape[0], dt))
        return a
    a.update(chord=target.chord.astype(dt), resampled=resampled)
    if spec.loss == "chamfer":  # ordered points: evenly resampled (uneven sampling evened out)
        a["points"] = resampled if target.ordered else _size_class(np.asarray(target.points, dt))
        gaps = target.gaps if target.ordered else np.zeros((0, 2))
        a["live"] = jnp.asarray(_live(gaps, a["points"].shape[0], dt))
        if spec.polyline:
            a["outline_live"] = jnp.asarray(_live(gaps, a["outline"].shape[0], dt))
    return a


def _resampled(line, m: int, closed: bool):
    """A target's polyline `line` (already even by arc length) at `m` points."""
    if line.shape[0] == m:
        return line
    return jnp.asarray(resample_arclength(np.asarray(line), m, closed=closed, xp=np))


def _per(spec: _Spec, ns, signs, dtype, turns_on=1.0, basis: bool = True):
    """What differs between the problems of a batch (numpy, leading batch axis): the fold
    count with its sampling matrix (for a relaxed count: its range), fold 1's side and
    whether the apex turns are fitted (`turns_on`, 1) or held at zero (0). `basis=False`
    leaves the sampling matrices and their bands out (`_start_costs` takes one per block of
    problems)."""
    ns = np.asarray(ns)
    out = {"sign": np.asarray(signs, dtype),
           "turns_on": np.broadcast_to(np.asarray(turns_on, dtype), (len(ns),)).copy()}
    if spec.relaxed:
        out.update(n_lo=ns[:, 0].astype(dtype), n_hi=ns[:, 1].astype(dtype))
        return out
    out["folds"] = ns.astype(dtype)
    if basis:
        out.update(_sampling_args(ns, spec, dtype))
    return out


def _take(tree, i):
    return jax.tree_util.tree_map(lambda v: v[i], tree)


def _one(tree):
    """A single problem's tree as a batch of one."""
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v)[None], tree)


# ------------------------------------------------------------------------- solving

SOLVERS = {"lm": optx.LevenbergMarquardt, "dogleg": optx.Dogleg, "bfgs": optx.BFGS}


class _NormalState(eqx.Module):
    y: dict          # the accepted point (its structure unravels the steps)
    residual: jax.Array  # the residuals there (zero before the first point, as optimistix's)
    jtj: jax.Array   # JᵀJ there
    jtr: jax.Array   # Jᵀr there


def _cauchy_stop(rtol, atol, norm, y, y_diff, f, f_diff):
    """optimistix's Cauchy termination test of its Gauss–Newton solvers (not public there):
    both changes, scaled entry by entry by `atol + rtol·|value|`, of norm below 1."""
    scaled = lambda d, v: jax.tree_util.tree_map(  # noqa: E731
        lambda a, b: jnp.abs(a) / (atol + rtol * jnp.abs(b)), d, v)
    return (norm(scaled(y_diff, y)) < 1) & (norm(scaled(f_diff, f)) < 1)


class _NormalDampedNewton(optx.AbstractDescent):
    """optimistix's damped Newton (Levenberg–Marquardt) descent, `−(JᵀJ + λI)⁻¹Jᵀr` with
    `λ = 1/step_size`, solved from the normal equations formed *once per accepted point*.

    optimistix's own `DampedNewtonDescent` hands lineax a matrix-free damped operator, which
    (with `lx.Normal`) is materialised afresh at every step, accepted or not: a forward pass
    and a transposed pass per fit coordinate. Here `query` (called by the solver only when
    its trust-region search accepts a point) materialises `J` by forward mode (one pass per
    coordinate) and keeps `JᵀJ` and `Jᵀr`; `step` (called at every step size the search
    tries) only factors the small `(p, p)` system. The same step, to rounding: the search,
    the termination test and the iterates are optimistix's.

    The accepted point at which the solver stops needs no Jacobian: the step from it is never
    taken. `query` makes the solver's own termination test (`optx`'s Cauchy test on the
    change of the point and of the residuals since the last accepted point, with the
    solver's `rtol`, `atol` and `norm`), from the same numbers, and where it says stop it
    leaves `JᵀJ` and `Jᵀr` at zero: one Jacobian fewer a solve (of some 8-12), the same
    iterates and the same solution."""

    rtol: float = 0.0
    atol: float = 0.0
    norm: object = optx.max_norm

    def init(self, y, f_info_struct):
        flat = jax.flatten_util.ravel_pytree(y)[0]
        residual = jnp.zeros(f_info_struct.residual.shape, f_info_struct.residual.dtype)
        return _NormalState(y, residual, jnp.zeros((flat.size, flat.size), flat.dtype),
                            jnp.zeros_like(flat))

    def query(self, y, f_info, state):
        flat, unravel = jax.flatten_util.ravel_pytree(y)
        r = f_info.residual
        y_diff = jax.tree_util.tree_map(lambda a, b: a - b, y, state.y)
        stop = _cauchy_stop(self.rtol, self.atol, self.norm, y, y_diff, r, r - state.residual)

        def normal(_):
            eye = jnp.eye(flat.size, dtype=flat.dtype)
            J = jax.vmap(lambda e: f_info.jac.mv(unravel(e)), out_axes=1)(eye)
            return J.T @ J, J.T @ r

        def none(_):
            return jnp.zeros((flat.size, flat.size), flat.dtype), jnp.zeros_like(flat)

        jtj, jtr = jax.lax.cond(stop, none, normal, None)
        return _NormalState(y, r, jtj, jtr)

    def step(self, step_size, state):
        eps = jnp.finfo(state.jtj.dtype).eps
        lam = jnp.where(step_size > eps, 1 / jnp.where(step_size > eps, step_size, 1),
                        jnp.finfo(state.jtj.dtype).max)
        scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(state.jtj))), 1.0)
        # The damping of a rejected step can be huge (up to the float maximum): solve the
        # system scaled so that its factor stays finite.
        a = state.jtj / scale + (lam / scale) * jnp.eye(state.jtr.size, dtype=state.jtr.dtype)
        factor = jax.scipy.linalg.cho_factor(a)
        diff = jax.scipy.linalg.cho_solve(factor, state.jtr / scale)
        ok = jnp.all(jnp.isfinite(diff))
        unravel = jax.flatten_util.ravel_pytree(state.y)[1]
        return unravel(-jnp.where(ok, diff, 0.0)), optx.RESULTS.where(
            ok, optx.RESULTS.successful, optx.RESULTS.singular)


def _solver(name: str, rtol: float, atol: float):
    """The optimistix solver. Levenberg–Marquardt is `optx.LevenbergMarquardt` with its
    damped step taken by `_NormalDampedNewton` (the normal equations, formed once per
    accepted point: 3–4 times cheaper per step than materialising the damped operator at
    every step, the same iterates). Dogleg solves its Newton steps by the normal equations
    and Cholesky (`JᵀJ`, a few dozen parameters): on CPU far faster per step than the default
    QR of the materialised Jacobian."""
    if name == "bfgs":
        return optx.BFGS(rtol=rtol, atol=atol)
    solver = SOLVERS[name](rtol=rtol, atol=atol, linear_solver=lx.Normal(lx.Cholesky()))
    if name == "lm" and NORMAL_LM:
        solver = eqx.tree_at(lambda s: s.descent, solver,
                             _NormalDampedNewton(solver.rtol, solver.atol, solver.norm))
    if name == "lm" and LM_TRUST is not None:
        cutoff, grow = LM_TRUST
        solver = eqx.tree_at(lambda s: s.search, solver,
                             optx.ClassicalTrustRegion(high_cutoff=cutoff, high_constant=grow))
    return solver


NORMAL_LM = True   # False: optimistix's own damped step (for comparison)
# Levenberg–Marquardt's trust region: (ratio above which a step counts as good, factor by which
# the region then grows). optimistix's defaults are (0.99, 3.5) (Gould et al.); its region
# starts at 1, which is damping `λ = 1` against a `JᵀJ` whose weakest directions (the latents
# the data barely see) have curvature ~1e-3, so the first steps are short and the solver takes
# several more to lift the damping. Growing faster where the model predicts the reduction
# well, (0.75, 10) (the classic 3/4 test of Moré), cuts a fixed-n fit's steps by a fifth on
# 8-12 folds (the benchmark's 24 starts: 231 -> 195), to the same cost (1e-12 relative).
# None: optimistix's defaults.
LM_TRUST = (0.75, 10.0)


def _switches():
    """The module switches that change what the solver programs trace (`_traced.program`)."""
    return ACROSS, NORMAL_LM, LM_TRUST


def _solve_one(theta0, args, spec: _Spec, max_steps: int, rtol: float, atol: float):
    solver = _solver(spec.solver, rtol, atol)
    sol = optx.least_squares(lambda th, a: _residuals(th, a, spec), solver, theta0, args,
                             max_steps=max_steps, throw=False)
    if isinstance(solver, optx.AbstractGaussNewton):
        # The residuals at the accepted point, kept by the solver: evaluating them again
        # would put another copy of the model into the program.
        res = sol.state.f_info.residual
    else:
        res = _residuals(sol.value, args, spec)
    n_data = _data_count(args, spec)
    value = jax.tree_util.tree_map(
        lambda v: jnp.where(jnp.all(jnp.isfinite(res)), v, jnp.nan), sol.value)
    return (value, sol.result._value, sol.stats["num_steps"], jnp.sum(res[:n_data] ** 2),
            jnp.sum(res ** 2))


@_traced.program(flags=_switches)
def _solve_batch(thetas, per, shared, spec: _Spec, max_steps: int, rtol: float, atol: float):
    """Solve every problem of a batch in one program: `thetas` and `per` carry a leading
    batch axis, `shared` is the same for all. The problems are solved one after another
    (`lax.map`), not side by side (`vmap`): under `vmap` the solver's loop runs until its
    slowest problem stops and both sides of every branch are evaluated, and the program took
    a third longer to trace and compile (a fold search's class of 8 fold counts: 5.3 -> 3.3 s
    to compile, 42 -> 33 ms to solve)."""
    return jax.lax.map(
        lambda a: _solve_one(a[0], {**shared, **a[1]}, spec, max_steps, rtol, atol), (thetas, per))


@_traced.program(flags=_switches)
def _solve_single(theta, per, shared, spec: _Spec, max_steps: int, rtol: float, atol: float):
    """`_solve_batch` for a batch of one, without the loop over the batch."""
    out = _solve_one(_take(theta, 0), {**shared, **_take(per, 0)}, spec, max_steps, rtol, atol)
    return _one(out)


@_traced.program(flags=_switches)
def _costs(thetas, per, block, shared, spec: _Spec):
    """The cost (sum of squared residuals) of every problem of a batch at its start, the
    problems in blocks: `thetas` and `per` of shape `(U, S, ...)`, `block` (U, ...) what the
    S problems of a block share (the sampling matrix of their fold count)."""
    def one_block(ths, ps, b):
        return jax.vmap(lambda th, p: jnp.sum(_residuals(th, {**shared, **b, **p}, spec) ** 2))(
            ths, ps)

    return jax.vmap(one_block)(thetas, per, block)


def _costs_call(thetas, per, block, shared, spec: _Spec):
    """The `_costs` call (`(program, args, static)`) of `R = U·S` problems given flat
    (R, ...), `block` holding each run of S consecutive problems' shared fields (U, ...): a
    block's problems share one sampling matrix, and one matrix product for S starts is far
    cheaper than S products with copies of the matrix (the fold search of a 300-point hem
    0.22 -> 0.13 s; building the copies alone took 12 ms of it)."""
    units = jax.tree_util.tree_leaves(block)[0].shape[0] if block else 1
    rows = jax.tree_util.tree_leaves(per)[0].shape[0]
    fold = lambda v: np.asarray(v).reshape((units, rows // units) + np.shape(v)[1:])  # noqa: E731
    return _costs, (jax.tree_util.tree_map(fold, thetas), jax.tree_util.tree_map(fold, per),
                    block, shared), dict(spec=spec)


def _start_costs(thetas, per, block, shared, spec: _Spec):
    """`_costs` of the problems of `_costs_call`, flat (R,)."""
    prog, args, static = _costs_call(thetas, per, block, shared, spec)
    return np.asarray(prog(*args, **static)).reshape(-1)


def _data_count(args, spec: _Spec) -> int:
    if spec.loss == "arclength":
        return 2 * spec.samples
    return 2 * args["points"].shape[-2] + 2 * spec.samples


def _finite(cost):
    """Costs as numpy, with failed (non-finite) solves ranked last."""
    cost = np.asarray(cost)
    return np.where(np.isfinite(cost), cost, np.inf)


def _status(code: int, steps: int) -> str:
    """The solver's result as a short status."""
    if code == 0:
        return "converged"
    if code in (int(optx.RESULTS.max_steps_reached._value),
                int(optx.RESULTS.nonlinear_max_steps_reached._value)):
        return f"the solver stopped at its step limit ({steps} steps) before converging"
    first = optx.RESULTS._index_to_message[code].split(".")[0]
    return f"the solver failed after {steps} steps: {first[0].lower() + first[1:]}"


class _Solved(NamedTuple):
    """The best of a batch of solves."""

    theta: dict
    args: dict
    code: int
    steps: int
    rss: float
    cost: float
    index: int


def _solve_call(thetas, per, shared, spec: _Spec, max_steps: int, rtol=TOL[0], atol=TOL[1]):
    """The program call (`(program, args, static)`) that solves a batch of problems."""
    single = jax.tree_util.tree_leaves(per)[0].shape[0] == 1
    return ((_solve_single if single else _solve_batch), (thetas, per, shared),
            dict(spec=spec, max_steps=max_steps, rtol=rtol, atol=atol))


def _solve(thetas, per, shared, spec: _Spec, max_steps: int, rtol=TOL[0], atol=TOL[1],
           labels=None):
    """Solve a batch of problems at once. Without `labels`: the best solution; with `labels`
    (one per problem), the best of each label, as a dict."""
    prog, args, static = _solve_call(thetas, per, shared, spec, max_steps, rtol, atol)
    value, code, steps, rss, cost = prog(*args, **static)
    # To numpy once: picking each label's best from device arrays would dispatch an eager
    # slice per leaf (about 1.5 ms a solve, more than a tenth of a fit).
    value, code, steps, rss = jax.device_get((value, code, steps, rss))
    cost = _finite(cost)
    labels = np.zeros(len(cost), int) if labels is None else np.asarray(labels)
    out = {}
    for lab in dict.fromkeys(labels.tolist()):
        idx = np.flatnonzero(labels == lab)
        i = int(idx[np.argmin(cost[idx])])
        out[lab] = _Solved(_take(value, i), {**shared, **_take(per, i)}, int(code[i]),
                           int(steps[i]), float(rss[i]), float(cost[i]), i)
    return out


def _solve_until(thetas, per, shared, spec: _Spec, max_steps: int, rtol=TOL[0], atol=TOL[1],
                 *, labels, chunk: int = CHUNK, stationary: float = STATIONARY):
    """`_solve` in rounds of `chunk` steps (up to `max_steps` in all), each from the last
    round's solution of every label, until every label has converged: the solver met its
    tolerance, or a round lowered the cost by less than `stationary` (relative). Nearest-point
    residuals need this: where their matches switch from one segment to the next the cost is
    only piecewise smooth, and Levenberg–Marquardt can go on with small steps that its own
    tolerance never calls done (far less often since the residuals are taken across their
    segments, `_across`)."""
    labels = list(labels)
    out, steps = None, {lab: 0 for lab in labels}
    while True:
        new = _solve(thetas, per, shared, spec, chunk, rtol, atol, labels)
        done = {}
        for lab, s in new.items():
            steps[lab] += s.steps
            calm = out is not None and out[lab].cost - s.cost <= stationary * abs(out[lab].cost)
            done[lab] = s.code == 0 or bool(calm)
            new[lab] = s._replace(code=0 if done[lab] else s.code, steps=steps[lab])
        out = new
        if all(done.values()) or max(steps.values()) >= max_steps:
            return out
        thetas = _stack([out[lab].theta for lab in labels])


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


# The starting grid: each candidate's solves start from the best few of these (h, e1), both
# fold-1 sides for open curves, judged by the cost of regular folds (one batched evaluation).
_DEBUG = False
GRID = tuple((h, e1) for h in (0.3, 0.5, 0.7) for e1 in (0.08, 0.2, 0.4))


class _Grid(NamedTuple):
    """The grid starts of some fold counts (`_grid`), in one run per count."""

    thetas: dict
    per: dict      # without the sampling matrices and bands: `bases` has them, one per count
    bases: dict
    shared: dict
    counts: np.ndarray
    signs: np.ndarray
    spec: _Spec

    def costs_call(self):
        return _costs_call(self.thetas, self.per, self.bases, self.shared, self.spec)

    def starts(self, chosen):
        """`(thetas, per)` of the starts `chosen` (indices)."""
        dt = self.signs.dtype
        return (_take(self.thetas, chosen),
                _per(self.spec, self.counts[chosen], self.signs[chosen], dt))

    def first(self, keep: int):
        """The first `keep` starts of each count: the shapes of any `keep` best."""
        return np.concatenate([np.flatnonzero(self.counts == k)[:keep]
                               for k in dict.fromkeys(self.counts.tolist())])


def _grid(target, spec: _Spec, ns, fabric, prior, shared=None) -> _Grid:
    """The starts of the grid `GRID` (both fold-1 sides of an open curve) for each fold
    count in `ns`; `shared`: the target's `_shared` data, if already made for `spec` (it
    does not depend on the capacity)."""
    dt = np.dtype(target.resampled.dtype)
    signs = (1.0,) if spec.closed else (1.0, -1.0)
    rows = [(m, sg, h, e1) for m in ns for sg in signs for h, e1 in GRID]
    m, sg, h, e1 = (np.array(col) for col in zip(*rows))
    phase = np.zeros(len(rows))
    z = np.zeros((len(rows), spec.capacity - 1))
    if spec.closed:
        res = np.asarray(target.resampled)
        profile = _profile_peaks(res)
        for k in np.unique(m):
            start = _node_start(profile, int(k))
            if start is None:
                phase[m == k] = _node_phase(res, int(k))
            else:
                phase[m == k] = start[0]
                z[m == k, : int(k) - 1] = start[1]
    thetas = _thetas(spec, h, e1, _fabric_ratio(target, fabric), phase, dt)
    thetas["div"] = z.astype(dt)
    shared = _shared(target, spec, fabric, prior) if shared is None else shared
    # The rows come in one run per fold count: its grid shares the count's sampling matrix.
    bases = _sampling_args(ns, spec, dt)
    return _Grid(thetas, _per(spec, m, sg, dt, basis=False), bases, shared, m,
                 sg.astype(dt), spec)


def _best_starts(target, spec: _Spec, ns, fabric, prior, keep: int):
    """The `keep` best grid starts of each fold count in `ns`, all costed in one batch.
    **Returns:** `(thetas, per, shared, labels)` of the chosen starts."""
    grid = _grid(target, spec, ns, fabric, prior)
    thetas, per, labels = _chosen_starts(grid, keep)
    return thetas, per, grid.shared, labels


def _chosen_starts(grid: _Grid, keep: int):
    """The `keep` best starts of each fold count of `grid`, all costed in one batch.
    **Returns:** `(thetas, per, labels)` of the chosen starts."""
    cost = _finite(_start_costs(grid.thetas, grid.per, grid.bases, grid.shared, grid.spec))
    m = grid.counts
    chosen = np.concatenate([np.flatnonzero(m == k)[np.argsort(cost[m == k], kind="stable")[:keep]]
                             for k in dict.fromkeys(m.tolist())])
    return (*grid.starts(chosen), m[chosen])


# -------------------------------------------------------------------- fold count


def _free_params(n: int, spec: _Spec) -> int:
    extra = 4 if spec.closed or spec.ends_free else 0  # radius (span), phase, centre
    return 2 + int(spec.fabric_free) + extra + (n - 1) + spec.turns * n


def _criterion(rss, n_data_points: int, p: int) -> float:
    """BIC of a Gaussian residual model: `N·log(RSS/N) + p·log(N)`, `N` data points."""
    m = n_data_points
    return m * math.log(max(float(rss), 1e-300) / m) + p * math.log(m)


def _candidates(closed: bool, n_range) -> list[int]:
    lo, hi = int(n_range[0]), int(n_range[1])
    if closed:
        if not 4 <= lo <= hi:
            raise ParameterError(f"n_range = {tuple(n_range)} must satisfy 4 <= low <= high "
                                 "for a closed curve")
        ns = [m for m in range(lo, hi + 1) if m % 2 == 0]
        if not ns:
            raise ParameterError(f"n_range = {tuple(n_range)} holds no even fold count")
        return ns
    if not 1 <= lo <= hi:
        raise ParameterError(f"n_range = {tuple(n_range)} must satisfy 1 <= low <= high")
    return list(range(lo, hi + 1))


BLOCK = 8


def _capacity(n: int) -> int:
    """The fold capacity of a fit: `n` rounded up to a multiple of `BLOCK`, so that fits of
    nearby fold counts share compiled code (the padded folds have zero size, but each costs
    as much as a real one: closed curves had blocks of 16, which made an 18-fold drape test
    run at capacity 32, twice the work of 24; one block serves both now)."""
    return BLOCK * -(-int(n) // BLOCK)


def _stage_one(target, ns, *, fabric, loss, prior, samples, keep, solver, max_steps,
               enough=None, ends_free=False):
    """Fit fold counts `ns` with the apex turns held at zero: `h`, `e1`, the shifts (and a
    closed curve's size and place) settle the folds' shape before turns can absorb noise.
    The counts are solved together by capacity class (`_capacity`), one batched solve per
    class: a count padded to a larger capacity gives the same fit (the padded folds have
    zero size) at a cost that grows with the capacity (the search over n = 2..24 of a
    300-point hem: 0.45–0.50 s in one class of 24, 0.25–0.35 s in the classes 8, 16, 24).
    The classes are solved in ascending order; `enough(spec, shared, solved)`, where given,
    is asked after each class whether the counts solved so far settle the search, and the
    classes left are then not solved (nor compiled).
    **Returns:** `(spec, shared data, {n: best solve})`, `spec` that of the largest class
    solved (the classes differ in capacity alone), the solves of the counts solved."""
    closed = isinstance(target, ClosedTarget)
    caps = sorted({_capacity(m) for m in ns})
    ends_free = ends_free and not closed
    specs = [_Spec(capacity=cap, samples=samples,
                   loss="chamfer" if closed or ends_free else loss,
                   fabric_free=fabric is None, turns=0, closed=closed, solver=solver,
                   polyline=target.ordered or closed, ends_free=ends_free) for cap in caps]
    shared = _shared(target, specs[0], fabric, prior)   # the same for every capacity
    grids = {}

    def grid(i):   # class i's grid, made when first needed (a search may stop before it)
        if i not in grids:
            grids[i] = _grid(target, specs[i], [m for m in ns if _capacity(m) == caps[i]],
                             fabric, prior, shared)
        return grids[i]

    # Each class's two programs, compiled ahead where no other process is compiling them:
    # the solves first, as they take two to three times as long to compile as the costs, so
    # that workers side by side end their share at about the same time. A search that may
    # stop early compiles one class at a time, as it reaches it; where another process holds
    # one of that class's programs, the next class's are compiled meanwhile.
    def calls(classes):
        gs = [grid(i) for i in classes]
        return ([_solve_call(*g.starts(g.first(keep)), g.shared, g.spec, max_steps)
                 for g in gs] + [g.costs_call() for g in gs])

    batches = [list(range(len(caps)))] if enough is None else [[i] for i in range(len(caps))]
    solved = {}
    for k, batch in enumerate(batches):
        later = batches[k + 1] if k + 1 < len(batches) else []
        _traced.ahead(calls(batch), spare=lambda later=later: calls(later))
        for i in batch:
            thetas, per, labels = _chosen_starts(grid(i), keep)
            solved.update(_solve(thetas, per, shared, specs[i], max_steps, labels=labels))
        spec = specs[batch[-1]]
        if enough is not None and enough(spec, shared, solved):
            break
    return spec, shared, {m: solved[m] for m in ns if m in solved}


STAGE_ONE_SAMPLES = 64
# Steps of each stage-one solve (the fold search). No search solve converges within them; 20
# chose the same count as 30 on every synthetic target (24 of data_synthetic) and on the real
# drape tests as often (225/240 right against 224/240), in two thirds of the time.
STAGE_ONE_STEPS = 20
MIDDLE_STEPS = 60


# The early stop of a fold search (`decisive`): a count is decisive when its BIC is lower
# than every other fitted count's by at least this much, and both of its neighbours in the
# candidate list have been fitted. 20 is a Bayes factor of e^10. On 64 generated open hems
# (n = 9..24, low and high jitter, noise 0.05 and 0.3 cm) the best count among n = 2..8
# (or 2..16) where the true count lay beyond them beat the other counts there by at most 7.0
# (4.4 away from the range's top end, which the neighbour rule covers), and the true count,
# where fitted, beat every other by 18.8-484 (20.2 and more on n <= 16); a count that is
# not decisive only makes the search go on.
DECISIVE = 20.0


def fold_search(target, *, fabric=None, n_range=(2, 24), loss: str = "arclength",
                prior: float = 0.05, max_steps: int = STAGE_ONE_STEPS,
                samples: int = STAGE_ONE_SAMPLES, keep: int = 1,
                solver: str = "lm", decisive: float | None = None, whole: bool = True):
    """Choose the fold count by an information criterion over `n_range` (inclusive; even
    counts only for a closed target).

    Every candidate is fitted in one batched solve (`_stage_one`): the candidates share a
    padded capacity (the padded folds have zero size) and have a precomputed sampling matrix
    each; `h`, `e1` and the latent division shifts are fitted from the `keep` best starts of
    a grid. The criterion is BIC with the latent parameters counted, so many small jittered
    folds pay for what they add.

    `decisive`: `None` fits every candidate. A number `d` (`fit_hem` passes `DECISIVE`)
    fits the candidates by capacity class (counts up to 8, 9-16, 17-24), in ascending
    order, and stops after a class where the best count so far has both of its neighbours
    in the candidate list fitted (or is at the list's end) and a BIC lower than every other
    fitted count's by at least `d`. The table then holds the counts fitted. A search that
    does not stop is the full search; one that stops chooses what the full search would
    unless a count beyond the classes fitted would beat the decisive one.

    **Arguments:** `target`, a `HemTarget` or `ClosedTarget` (closed targets use nearest-point
    residuals); `whole` (open targets): `False` fits free ends (nearest-point residuals, as
    `fit_hem` does by default); the rest as in `fit_hem`.

    **Returns:** `(n, table, solution)`: the chosen count; for each candidate fitted its BIC
    and RSS; the chosen candidate's best solve (the start of the full fit)."""
    n, table, solved = _fold_search(target, fabric=fabric, n_range=n_range, loss=loss,
                                    prior=prior, max_steps=max_steps, samples=samples,
                                    keep=keep, solver=solver, decisive=decisive,
                                    ends_free=not whole)
    return n, table, solved[n]


def _bic_table(solved, spec: _Spec, shared) -> dict:
    """`{n: {"bic", "rss"}}` of the solves with a finite cost."""
    n_pts = _data_count(shared, spec) // 2
    return {m: {"bic": _criterion(s.rss, n_pts, _free_params(m, spec)), "rss": s.rss}
            for m, s in solved.items() if np.isfinite(s.cost)}


def _is_decisive(ns, table: dict, fitted, margin: float) -> bool:
    """Whether the best count of `table` settles a search over the candidates `ns` (see
    `fold_search`'s `decisive`), `fitted` the counts solved so far (finite or not)."""
    if not table:
        return False
    best = min(table, key=lambda m: table[m]["bic"])
    i = ns.index(best)
    if any(m not in fitted for m in ns[max(i - 1, 0): i + 2]):
        return False
    others = [v["bic"] for m, v in table.items() if m != best]
    return not others or min(others) - table[best]["bic"] >= margin


def _check_decisive(decisive):
    if decisive is not None and not (isinstance(decisive, (int, float))
                                     and math.isfinite(decisive) and decisive >= 0):
        raise ParameterError(f"decisive = {decisive!r}; give a BIC margin >= 0 or None")


def _fold_search(target, *, fabric, n_range, loss, prior, max_steps=STAGE_ONE_STEPS,
                 samples=STAGE_ONE_SAMPLES, keep=1, solver="lm", decisive=None,
                 ends_free=False):
    """`fold_search`, returning every fitted candidate's solve (`{n: _Solved}`) in place of
    the chosen one's."""
    _check_decisive(decisive)
    ns = _candidates(isinstance(target, ClosedTarget), n_range)
    def enough(spec, shared, solved):
        table = _bic_table(solved, spec, shared)
        if not _is_decisive(ns, table, solved, decisive):
            return False
        # Nearest-point criteria (free ends) are steeper: a wrong count among 2..8 can beat
        # its class by more than the margin (on a 12-fold hem, 7 by 41). There the search
        # also fits the class after the best count's, and stops only if it stays best.
        best = min(table, key=lambda m: table[m]["bic"])
        return not ends_free or _capacity(best) < spec.capacity

    enough = None if decisive is None else enough
    spec, shared, solved = _stage_one(target, ns, fabric=fabric, loss=loss, prior=prior,
                                      samples=samples, keep=keep, solver=solver,
                                      max_steps=max_steps, enough=enough,
                                      ends_free=ends_free)
    table = _bic_table(solved, spec, shared)
    if not table:
        raise FitError("the fold-count search failed for every candidate (non-finite residuals)")
    n = min(table, key=lambda m: table[m]["bic"])
    return n, table, solved


def relaxed_fold_search(target, *, fabric=None, n_range=(2, 24), loss: str = "arclength",
                        prior: float = 0.05, starts=(0.2, 0.5, 0.8), max_steps: int = 120,
                        samples: int = STAGE_ONE_SAMPLES, solver: str = "lm"):
    """The continuous relaxation of the fold count (open curves): `n` is a real number in
    `n_range`, fitted jointly with `h`, `e1` and the shifts (turns held at zero, as in
    `fold_search`). A fractional last fold grows continuously from nothing
    (`division_points`), and the spline's knots move with the count
    (`relaxed_clamped_knots`), so the residuals are continuous in `n`.

    The residual alone would favour ever more folds, so each fold is priced as BIC prices a
    parameter: `σ²·log N` in the sum of squares, with `σ²` the residual variance of a first,
    unpriced solve.

    **Arguments:** `target` (a `HemTarget`); `starts`, the starting counts as fractions of
    the range; the rest as in `fold_search`.

    **Returns:** a dict: `n` (the fitted real count), `rounded`, `unpriced` (the count of the
    unpriced solve), `rss`, `penalty` (the price per fold) and `steps`."""
    if isinstance(target, ClosedTarget):
        raise ParameterError("the relaxed fold count covers open curves; use fold_search")
    lo, hi = (float(v) for v in n_range)
    if not 1 <= lo < hi:
        raise ParameterError(f"n_range = {tuple(n_range)} must satisfy 1 <= low < high")
    spec = _Spec(capacity=_capacity(math.ceil(hi)), samples=samples, loss=loss,
                 fabric_free=fabric is None, turns=0, relaxed=True, solver=solver,
                 polyline=target.ordered)
    dt = np.dtype(target.resampled.dtype)
    rows = [(fr, sg, h, e1) for fr in starts for sg in (1.0, -1.0) for h, e1 in GRID]
    fr, sg, h, e1 = (np.array(col) for col in zip(*rows))
    thetas = _thetas(spec, h, e1, _fabric_ratio(target, fabric), np.zeros(len(rows)), dt)
    thetas["folds"] = np.log(fr / (1 - fr)).astype(dt)
    per = _per(spec, [(lo, hi)] * len(rows), sg, dt)
    shared = _shared(target, spec, fabric, prior)
    cost = _finite(_start_costs(thetas, per, {}, shared, spec))
    chosen = np.concatenate([np.flatnonzero(fr == v)[np.argsort(cost[fr == v])[:1]]
                             for v in starts])
    thetas, per = _take(thetas, chosen), _take(per, chosen)
    out = {"unpriced": _solve(thetas, per, shared, spec, max_steps)[0]}
    n_pts = _data_count(shared, spec) // 2
    price = out["unpriced"].rss / n_pts * math.log(n_pts)
    shared = _shared(target, spec, fabric, prior, penalty=price)
    out["priced"] = _solve(thetas, per, shared, spec, max_steps)[0]
    best = out["priced"]
    n_real = float(_folds(best.theta, best.args, spec))
    return {"n": n_real, "rounded": int(round(n_real)),
            "unpriced": float(_folds(out["unpriced"].theta, out["unpriced"].args, spec)),
            "rss": best.rss, "penalty": price, "steps": best.steps}


def loss_landscape(target, n: int, *, h, e1, fabric=None, loss: str = "arclength",
                   samples: int = STAGE_ONE_SAMPLES, sign: float | None = None):
    """The fit's cost (sum of squared residuals) over a grid of `h` and `e1` with regular
    folds (latents zero), at fold count `n` and the given fabric length (or the target's own
    length when `None`); one batched evaluation.

    **Returns:** `(cost, sign)`: `cost` of shape `(len(h), len(e1))`, and the side of fold 1
    used (the better one at the grid's best point unless `sign` is given)."""
    closed = isinstance(target, ClosedTarget)
    n = _check_n(n, closed)
    hs, es = (np.asarray(v, dtype=float).ravel() for v in (h, e1))
    if hs.size == 0 or es.size == 0 or not (np.all((hs > 0) & (hs < 1)) and
                                            np.all((es > 0) & (es < 1))):
        raise ParameterError("h and e1 must be non-empty grids inside (0, 1)")
    spec = _Spec(capacity=_capacity(n), samples=samples,
                 loss="chamfer" if closed else loss, fabric_free=fabric is None, turns=0,
                 closed=closed,
                 polyline=target.ordered or closed)
    dt = np.dtype(target.resampled.dtype)
    signs = [1.0] if closed or sign is not None else [1.0, -1.0]
    if sign is not None:
        signs = [float(sign)]
    H, E, S = np.meshgrid(hs, es, signs, indexing="ij")
    phase = _node_phase(np.asarray(target.resampled), n) if closed else 0.0
    thetas = _thetas(spec, H.ravel(), E.ravel(), _fabric_ratio(target, fabric),
                     np.full(H.size, phase), dt)
    if fabric is None:  # the target's own length, held: a landscape of h and e1 alone
        fabric = _fabric_ratio(target, None) * (2 * math.pi * float(target.radius0) if closed
                                                else float(target.chord))
        spec = spec._replace(fabric_free=False)
        thetas.pop("fabric")
    cost = _start_costs(thetas, _per(spec, np.full(H.size, n), S.ravel(), dt, basis=False),
                        _sampling_args([n], spec, dt),
                        _shared(target, spec, fabric, 0.0), spec).reshape(H.shape)
    best = int(np.unravel_index(np.nanargmin(cost), cost.shape)[2])
    return cost[..., best], signs[best]


# --------------------------------------------------------------------------- fits


class FitResult(eqx.Module):
    """The fit of one hem target (see `fit_hem`, `fit_closed`).

    `n`, `h`, `e1`, `k`, `f`, `chord` (open; a closed curve's base circumference),
    `fabric`, `radius` (closed; else NaN): the fitted model; `rms`: the distance from the
    target's points to the fitted curve (cm); `converged`, `steps`, `message`: the solver's
    status; `stderr`: Gauss–Newton standard errors (those of `k` and `f` with the noise
    bias of an amplitude added, see `_stderr`); `criterion`: the BIC of each candidate
    fold count the search fitted, when it was searched (an open hem's search stops once a
    count is decisive, see `fold_search`); `params`, `draws`: the fitted model as the generator
    takes it; `curve`: the fitted curve in the target's coordinates; `sign`: the side of
    fold 1 (open curves, `+1` or `-1` in the model frame); `turns_fitted`: whether the
    criterion kept the apex turns (else they are zero and `f` is 0: no turn stands above
    the noise).

    What a fit identifies: with the fabric length given, everything above. With it free,
    the fabric length, `e1` and `h` trade off against one another (notebook 04): along a
    line in `(fabric, e1, h)` the fitted curve hardly changes. What stays identified are
    `fold_height`, the level-1 apex height of a regular fold `(1 − e1)·½·sqrt(L² − l²)/n`
    (`L` the fabric, `l` the chord), and `second_level`, the level-2 apex ratio
    `(1 − e1)·h`; `unidentified` then names `fabric`, `e1` and `h`, whose values are one
    point of that line and whose standard errors are not to be trusted. `at_bound` names
    the parameters of `h`, `e1` that ended within 1e-3 of their range's ends (where the
    Gauss–Newton standard errors collapse to zero). `node_check` (closed fits with
    `count="nodes"`): for each fold count fitted in full, the drape-test node count of its
    fitted curve (`drape_metrics`). `outliers`: the indices (into the points given) of the
    points the fit treated as outliers and left out. `warnings`: why the row is not to be
    taken as a measurement of the cloth (`fitkoch._diagnose`), each `"code: text"`; empty
    when all is well."""

    n: int = eqx.field(static=True)
    h: float = eqx.field(static=True)
    e1: float = eqx.field(static=True)
    k: float = eqx.field(static=True)
    f: float = eqx.field(static=True)
    chord: float = eqx.field(static=True)
    fabric: float = eqx.field(static=True)
    radius: float = eqx.field(static=True)
    rms: float = eqx.field(static=True)
    converged: bool = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    message: str = eqx.field(static=True)
    stderr: dict = eqx.field(static=True)
    criterion: dict = eqx.field(static=True)
    params: KochParams
    draws: StandardDraws
    curve: jax.Array
    sign: float = eqx.field(static=True)
    turns_fitted: bool = eqx.field(static=True, default=True)
    fold_height: float = eqx.field(static=True, default=float("nan"))
    second_level: float = eqx.field(static=True, default=float("nan"))
    unidentified: tuple = eqx.field(static=True, default=())
    at_bound: tuple = eqx.field(static=True, default=())
    node_check: dict = eqx.field(static=True, default_factory=dict)
    outliers: tuple = eqx.field(static=True, default=())
    warnings: tuple = eqx.field(static=True, default=())


def _fit_fixed(target, n: int, fabric, *, loss: str, prior: float, max_steps: int,
               samples: int, polish: bool, seed: _Solved | None, solver: str,
               criterion: dict, settle=(CHUNK, STATIONARY),
               fitted_prior: bool = False, ends_free: bool = False) -> FitResult:
    """The staged fit at a given fold count (at capacity `FIT_CAPACITY` at least).

    1. `_stage_one`, the apex turns held at zero, from the best grid starts (unless the fold
       search already did it: `seed`);
    2. open curves fitted by arc length: the turns freed, a few steps by arc length;
    3. two fits, one after the other, with the final residuals (nearest-point when `polish`, and
       always for closed curves): the turns held at zero from stage 1, and the turns fitted
       from stage 2. BIC chooses between them, so turns are fitted where they stand above
       the noise; where they do not, they would only absorb noise and pull `h` away.
    4. with `fitted_prior`, the chosen solve again with the prior's scales set to the
       amplitudes it implies (`_refit_fitted_prior`)."""
    if seed is None:
        _, _, solved = _stage_one(target, [n], fabric=fabric, loss=loss, prior=prior,
                                  samples=STAGE_ONE_SAMPLES, keep=3, solver=solver,
                                  max_steps=STAGE_ONE_STEPS, ends_free=ends_free)
        seed = solved[n]
    closed = isinstance(target, ClosedTarget)
    ends_free = ends_free and not closed
    dt = np.dtype(target.resampled.dtype)
    spec = _Spec(capacity=max(_capacity(n), FIT_CAPACITY), samples=samples,
                 loss="chamfer" if closed or ends_free else loss,
                 fabric_free=fabric is None, turns=2**FREE_DEPTH - 1, closed=closed,
                 solver=solver, polyline=target.ordered or closed, ends_free=ends_free)
    sign = float(seed.args["sign"])
    held = free = _resize(seed.theta, spec)
    per = {on: _per(spec, [n], [sign], dt, turns_on=float(on)) for on in (0, 1)}
    middle = spec.loss == "arclength"
    final = spec._replace(loss="chamfer") if middle and polish else spec
    shared = _shared(target, final, fabric, prior)
    # The programs this fit calls, compiled ahead where no other process is compiling them:
    # the middle solve, the final solves (one program: `turns_on` is data), the Jacobians.
    calls = [_solve_call(_one(held), per[0], shared, final, settle[0]),
             (_jacobians, (held, {**shared, **_take(per[0], 0)}), dict(spec=final))]
    if middle:
        shared_middle = _shared(target, spec, fabric, prior)
        calls.insert(0, _solve_call(_one(free), per[1], shared_middle, spec, MIDDLE_STEPS))
    _traced.ahead(calls)
    if middle:
        turned = _solve(_one(free), per[1], shared_middle, spec, MIDDLE_STEPS)[0]
        if np.isfinite(turned.cost):
            free = turned.theta
    spec = final
    # One after the other, not side by side under vmap, so that each stops when it has
    # converged; both are the same compiled problem (`turns_on` is data).
    solved = {on: _solve_until(_one(theta), per[on], shared, spec, max_steps, labels=[0],
                               chunk=settle[0], stationary=settle[1])[0]
              for on, theta in ((0, held), (1, free))}
    n_pts = _data_count(shared, spec) // 2
    bic = {on: _criterion(s.rss, n_pts, _free_params(n, spec._replace(turns=3 * on)))
           for on, s in solved.items() if np.isfinite(s.cost)}
    if not bic:
        raise FitError("the fit failed (non-finite residuals)")
    on = min(bic, key=bic.get)
    best = solved[on]
    if fitted_prior:
        best = _refit_fitted_prior(target, best, per[on], shared, spec, max_steps, settle)
    return _result(target, best, spec, n, criterion)


# The smallest capacity of a fit at a given fold count (`_fit_fixed`; the fold search keeps
# `_capacity`): one compiled class then serves every count up to 16, where classes of 8 and
# 16 both had to be compiled for a set of hems with counts on both sides of 8. The command
# line on 100 hems of n = 4..14 (two workers, cold caches): 24.1-26.9 s -> 22.0-22.5 s;
# warm, the rows' fit times summed 14.3 s against 14.2 s (a padded fold costs little
# here), the same fits to 1e-12.
FIT_CAPACITY = 16

PRIOR_ROUNDS = 4        # EM rounds of a fitted prior, at most ...
PRIOR_SETTLED = 0.01    # ... until no weight changes by more than this fraction


def _refit_fitted_prior(target, s: _Solved, per, shared, spec: _Spec, max_steps: int,
                        settle) -> _Solved:
    """Empirical Bayes for the jitter: the prior whose scales are `k` and `f`. Each round
    sets the prior's weights from the amplitudes the solution implies (`_fitted_prior`, the
    M-step) and solves again from the solution (with that prior, the E-step's mode); the
    rounds stop when no weight moves by more than `PRIOR_SETTLED` (or after `PRIOR_ROUNDS`).
    The fixed weight of the earlier stages only starts it. A round whose solve fails keeps
    the last solution."""
    distinct = int(target.points.shape[0])
    steps, weights = s.steps, np.asarray(s.args["prior"], float)
    for _ in range(PRIOR_ROUNDS):
        new = np.asarray(_fitted_prior(s.theta, s.args, spec, s.rss, distinct), float)
        if np.all(np.abs(new - weights) <= PRIOR_SETTLED * weights):
            break
        weights = new
        shared = {**shared, "prior": jnp.asarray(weights, s.args["prior"].dtype)}
        out = _solve_until(_one(s.theta), per, shared, spec, max_steps, labels=[0],
                           chunk=settle[0], stationary=settle[1])[0]
        if not np.isfinite(out.cost):
            break
        steps += out.steps
        s = out
    return s._replace(steps=steps)


PRIOR_START = 0.05   # the fixed weight that starts a fitted prior


def _check_prior(prior) -> tuple[float, bool]:
    """`(weight, fitted)` of a `prior` argument: a weight >= 0, or `"fitted"`."""
    if isinstance(prior, str) and prior == "fitted":
        return PRIOR_START, True
    try:   # a weight, not its text
        weight = math.nan if isinstance(prior, str) else float(prior)
    except (TypeError, ValueError):
        weight = math.nan
    if not (math.isfinite(weight) and weight >= 0):
        raise ParameterError(f"prior = {prior!r}; give a weight >= 0 or 'fitted'")
    return weight, False


def _check_solver(solver: str):
    if solver not in SOLVERS:
        raise ParameterError(f"solver = {solver!r}; valid solvers: {', '.join(SOLVERS)}")


def _check_n(n, closed: bool) -> int:
    if closed:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4 or n % 2:
            raise ParameterError(f"n = {n!r} must be an even integer >= 4 for a closed curve")
    elif isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"n = {n!r} must be an integer >= 1")
    return int(n)


def fit_hem(points, *, n: int | None = None, fabric=None, n_range=(2, 24),
            loss: str = "arclength", prior: float | str = 0.05, max_steps: int = 200,
            samples: int = SAMPLES, ordered: bool | None = None, polish: bool = True,
            solver: str = "lm", settle=(CHUNK, STATIONARY),
            decisive: float | None = DECISIVE, whole: bool = False,
            robust: bool = True) -> FitResult:
    """Fit the free modified Koch curve to an open hem, or to a piece of one.

    **Arguments:**

    - `points`: `(N, 2)` target points (any position, rotation, spacing; either direction),
      or a `HemTarget`.
    - `n`: the fold count; `None` chooses it by `fold_search` over `n_range`.
    - `fabric`: the fabric length, if known (cm); `None` fits it.
    - `loss`: `"arclength"` (ordered points, arc-length residuals) or `"chamfer"`
      (nearest-point residuals both ways, for unordered points).
    - `prior`: weight of the Gaussian prior on the latent shifts and turns (a full-range shift
      costs as much as a residual of `prior` cm); or `"fitted"`: the prior's scales are the
      amplitudes `k` and `f` themselves, estimated with the fit (empirical Bayes, EM rounds
      after the fit with weight `PRIOR_START`; see `_refit_fitted_prior`).
    - `polish`: after arc-length residuals, refine with nearest-point residuals (robust to
      noise and uneven sampling).
    - `solver`: `"lm"` (optimistix Levenberg–Marquardt), `"dogleg"` or `"bfgs"`.
    - `settle`: `(steps, fraction)`: a nearest-point fit runs in rounds of `steps` and has
      converged when a round lowers its cost by less than `fraction` (default `(50, 1e-3)`).
    - `decisive`: the fold search's early stop (`fold_search`): it ends once a count's BIC
      is lower than every other fitted count's by this much (default `DECISIVE`, 20) with
      both its neighbours fitted; `None` fits every count of `n_range`. `criterion` holds
      the counts fitted.
    - `whole`: the target is the whole hem, its end points the hem's ends (held, as the
      chord's ends). By default (`False`) the target may be a piece of the hem, as a
      tracing that starts a little inside the ends or a cropped photo is: the whole hem's
      span, turn and place are fitted with it (nearest-point residuals throughout, only
      the part of the model between the target's ends matched back to it).
    - `robust`: leave out stray points (`prepare_target`) and, after the fit, the points
      that lie far off the fitted curve (`_residual_outliers`), and fit again without them;
      `outliers` names them. `False`: every point counts.

    Gaps in an ordered target (a stretch hidden) are found by `prepare_target` and carry
    no residual. **Returns:** a `FitResult`, with its `warnings` (`fitkoch._diagnose`)."""
    _check_decisive(decisive)
    if loss not in ("arclength", "chamfer"):
        raise ParameterError(f"loss = {loss!r}; valid losses: arclength, chamfer")
    _check_solver(solver)
    prior, fitted = _check_prior(prior)
    opts = dict(n=n, fabric=fabric, n_range=n_range, loss=loss, prior=prior, fitted=fitted,
                max_steps=max_steps, samples=samples, polish=polish, solver=solver,
                settle=settle, decisive=decisive, whole=bool(whole))
    if isinstance(points, HemTarget):
        return _fit_hem_target(points, **opts)
    raw = _checked_points(points, 4, "a hem target", ordered)[0]
    prepare = functools.partial(prepare_target, raw, ordered=ordered, samples=samples)
    target = prepare(drop=None if robust else False)
    result = _fit_hem_target(target, **opts)
    if robust:
        far = _residual_outliers(result, raw, target.dropped, closed=False)
        if far.size:
            target = prepare(drop=np.union1d(far, target.dropped))
            result = _fit_hem_target(target, **opts)
    return _finished(result, raw, target.dropped, closed=False)


def _fit_hem_target(target: HemTarget, *, n, fabric, n_range, loss, prior, fitted,
                    max_steps, samples, polish, solver, settle, decisive, whole) -> FitResult:
    """`fit_hem` on a prepared target."""
    if loss == "arclength" and not target.ordered:
        loss = "chamfer"
    if fabric is not None and not float(fabric) > float(target.chord):
        raise ParameterError(f"fabric = {float(fabric):g} must exceed the target's chord "
                             f"{float(target.chord):g}")
    criterion, seed = {}, None
    if n is None:
        n, table, seed = fold_search(target, fabric=fabric, n_range=n_range, loss=loss,
                                     prior=prior, solver=solver, decisive=decisive,
                                     whole=whole)
        criterion = {m: round(v["bic"], 3) for m, v in table.items()}
    n = _check_n(n, closed=False)
    return _fit_fixed(target, n, fabric, loss=loss, prior=prior, max_steps=max_steps,
                      samples=samples, polish=polish, seed=seed, solver=solver,
                      criterion=criterion, settle=settle, fitted_prior=fitted,
                      ends_free=not whole)


OUTLIER_SIGMAS = 5.0    # a point off the fitted curve by this many robust sigmas ...
OUTLIER_FLOOR = 0.01    # ... and by this fraction of the chord (open) or circumference


def _residual_outliers(result: FitResult, raw: np.ndarray, dropped, closed: bool):
    """The points (indices into `raw`, not among `dropped`) that lie far off the fitted
    curve: further than `OUTLIER_SIGMAS` robust standard deviations (`1.4826·median` of
    the distances) and `OUTLIER_FLOOR` of the curve's size. One round of a hard-redescending
    (Tukey-like: zero weight beyond the cut) reweighting; the floor keeps a misfit stretch
    of the curve, which is not an outlier but a warning (`misfit`), from being cut away."""
    keep = np.setdiff1d(np.arange(len(raw)), np.asarray(dropped, int))
    d = polyline_distance(raw[keep], np.asarray(result.curve), closed=closed)
    sigma = 1.4826 * float(np.median(d))
    size = 2 * math.pi * result.radius if closed else result.chord
    far = d > max(OUTLIER_SIGMAS * sigma, OUTLIER_FLOOR * size)
    return keep[far]


def _finished(result: FitResult, raw: np.ndarray, dropped, closed: bool) -> FitResult:
    """A fit's result with its outliers and warnings."""
    from ._diagnose import fit_warnings

    result = dataclasses.replace(result, outliers=tuple(int(i) for i in dropped))
    return dataclasses.replace(result, warnings=tuple(
        fit_warnings(result, raw, closed=closed, outliers=result.outliers)))


COUNT_RULES = ("bic", "nodes")
NODE_TRIES = 3   # full fits tried, in BIC order, by the node rule


def fit_closed(points, *, n: int | None = None, fabric=None, n_range=(4, 24),
               prior: float | str = 0.05, max_steps: int = 200, samples: int = SAMPLES,
               ordered: bool | None = None, solver: str = "lm",
               settle=(CHUNK, STATIONARY), count: str = "bic",
               robust: bool = True) -> FitResult:
    """Fit the closed free modified Koch curve (round a base circle) to a closed hem.

    The base circle's radius, the centre and the phase are fitted with `h`, `e1` (and the
    fabric length when not given) and the latent shifts and turns; residuals are nearest-point
    (chamfer) both ways, so neither the starting point nor the direction of the target
    matter. The fold count `n` (even; `n/2` outward nodes) is given, or chosen by
    `fold_search` over the even counts of `n_range`. `settle`, `prior`: as in `fit_hem`.

    `count` (when `n` is searched): `"bic"`, the search's BIC choice; or `"nodes"`, for drape
    tests, where a fold of the model is meant to be a node: the candidates are fitted in full
    in BIC order (up to `NODE_TRIES` of them) and the first whose fitted curve has `n/2`
    nodes by the drape-test rule (`drape_metrics`: a node rises above its troughs by a fifth
    of the largest rise) is taken; if none has, the BIC choice. BIC alone, on real drapes,
    often buys a narrow extra fold on a node's shoulder, which fits the outline better but is
    no node (`node_check` records each tried count's nodes). This rule is fitkoch's, not the
    paper's. `robust`: as in `fit_hem` (stray points and points far off the fit left out)."""
    _check_solver(solver)
    prior, fitted = _check_prior(prior)
    if count not in COUNT_RULES:
        raise ParameterError(f"count = {count!r}; valid rules: {', '.join(COUNT_RULES)}")
    opts = dict(n=n, fabric=fabric, n_range=n_range, prior=prior, fitted=fitted,
                max_steps=max_steps, samples=samples, solver=solver, settle=settle,
                count=count)
    if isinstance(points, ClosedTarget):
        return _fit_closed_target(points, **opts)
    raw = _checked_points(points, 8, "a closed hem target", ordered)[0]
    prepare = functools.partial(prepare_closed_target, raw, ordered=ordered, samples=samples)
    target = prepare(drop=None if robust else False)
    result = _fit_closed_target(target, **opts)
    if robust:
        far = _residual_outliers(result, raw, target.dropped, closed=True)
        if far.size:
            target = prepare(drop=np.union1d(far, target.dropped))
            result = _fit_closed_target(target, **opts)
    return _finished(result, raw, target.dropped, closed=True)


def _fit_closed_target(target: ClosedTarget, *, n, fabric, n_range, prior, fitted, max_steps,
                       samples, solver, settle, count) -> FitResult:
    """`fit_closed` on a prepared target."""
    if fabric is not None and not float(fabric) > 0:
        raise ParameterError(f"fabric = {float(fabric):g} must be > 0")
    fit_at = functools.partial(_fit_fixed, target, fabric=fabric, loss="chamfer", prior=prior,
                               max_steps=max_steps, samples=samples, polish=False,
                               solver=solver, settle=settle, fitted_prior=fitted)
    if n is not None:
        return fit_at(_check_n(n, closed=True), seed=None, criterion={})
    n, table, solved = _fold_search(target, fabric=fabric, n_range=n_range, loss="chamfer",
                                    prior=prior, solver=solver)
    criterion = {m: round(v["bic"], 3) for m, v in table.items()}
    if count == "bic":
        return fit_at(n, seed=solved[n], criterion=criterion)
    order = sorted(table, key=lambda m: table[m]["bic"])[:NODE_TRIES]
    return _first_with_its_nodes(
        order, lambda m: fit_at(m, seed=solved[m], criterion=criterion), _curve_nodes)


def _curve_nodes(result: FitResult) -> int:
    """The drape-test node count of a closed fit's curve."""
    from ._image import drape_metrics

    return drape_metrics(np.asarray(result.curve)[:-1]).nodes


def _first_with_its_nodes(order, fit, nodes_of) -> FitResult:
    """The node rule of `fit_closed`: fit the counts of `order` in turn, and return the first
    fit whose curve has `n/2` nodes (`nodes_of`), else the first fit; either with
    `node_check`, the node count of every fit made."""
    fits, check = [], {}
    for m in order:
        r = fit(m)
        fits.append(r)
        check[m] = nodes_of(r)
        if check[m] == m // 2:
            break
    else:
        r = fits[0]
    return dataclasses.replace(r, node_check=check)


def polyline_distance(points, curve, closed: bool = False) -> np.ndarray:
    """The distance from each of `points` `(N, 2)` to the polyline `curve` `(M, 2)` (to its
    nearest segment; `closed`: with the segment back to the start), numpy.

    Large problems look only at the segments that can be nearest: a segment closer to a
    point than the point's nearest vertex (distance `d`) has both its ends within `d + L`
    (`L` the longest segment), which a KD-tree of the vertices finds; the result is exact."""
    points, curve = np.asarray(points, dtype=float), np.asarray(curve, dtype=float)
    if closed:
        curve = np.vstack([curve, curve[:1]])
    a, ab = curve[:-1], curve[1:] - curve[:-1]
    if len(points) * len(a) <= 200_000:
        return _segment_distance(points[:, None], a[None], ab[None]).min(axis=1)
    import scipy.spatial

    tree = scipy.spatial.cKDTree(curve)
    nearest, _ = tree.query(points)
    reach = nearest + np.sqrt(np.max(np.sum(ab * ab, -1))) * (1 + 1e-9) + 1e-12
    near = tree.query_ball_point(points, reach)
    counts = np.fromiter((len(v) for v in near), int, len(near))
    vert = np.concatenate([np.asarray(v, int) for v in near])
    owner = np.repeat(np.arange(len(points)), counts)
    # the segments that end at each vertex found: before it and after it
    seg = np.concatenate([vert - 1, vert])
    owner = np.concatenate([owner, owner])
    ok = (seg >= 0) & (seg < len(a))
    seg, owner = seg[ok], owner[ok]
    d = _segment_distance(points[owner], a[seg], ab[seg])
    out = np.full(len(points), np.inf)
    np.minimum.at(out, owner, d)
    return out


def _segment_distance(p, a, ab):
    """The distance from points `p` to the segments `a`..`a + ab` (broadcast)."""
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _result(target, s: _Solved, spec: _Spec, n: int, criterion: dict) -> FitResult:
    """The `FitResult` of a solve."""
    index, weight = _sampling(n, spec._replace(samples=2 * spec.samples), s.args["fabric"].dtype)
    params, draws, curve_model, report = _final_curve(s.theta, s.args, spec, index, weight)
    params, draws = _exact(params, draws, n)
    report = dict(zip(REPORTED, np.asarray(report).tolist()))
    dist = polyline_distance(target.points, curve_model)
    return FitResult(
        n=n, h=report["h"], e1=report["e1"], k=report["k"], f=report["f"],
        chord=float(params.chord), fabric=report["fabric"],
        radius=report["radius"] if spec.closed else float("nan"),
        rms=float(np.sqrt(np.mean(dist**2))), converged=s.code == 0, steps=s.steps,
        message=_status(s.code, s.steps),
        stderr=_stderr(s.theta, s.args, spec, s.rss, distinct=int(target.points.shape[0])),
        criterion=criterion, params=params, draws=draws,
        curve=target.to_target_frame(curve_model), sign=float(s.args["sign"]),
        turns_fitted=bool(s.args["turns_on"] > 0),
        fold_height=report["fold_height"], second_level=report["second_level"],
        unidentified=("fabric", "e1", "h") if spec.fabric_free else (),
        at_bound=tuple(name for name in ("h", "e1")
                       if min(report[name], 1 - report[name]) < 1e-3))


def _jitter_values(params, draws, folds, spec: _Spec):
    """What the reported `k` and `f` are amplitudes of, with where each is active (broadcast
    to the values): `(shifts, shifts_active, turns, turns_active)`. The shifts are the
    active crossings' shifts from their regular places. A closed curve's regular ring may
    turn freely (the phase), so there the shifts of all `n` crossings (crossing 0's is zero)
    are taken about their mean. The turns are every apex turn of the active folds."""
    i = jnp.arange(spec.capacity, dtype=folds.dtype)
    shifts, active = params.k * draws.div, i[:-1] < folds - 1
    if spec.closed:
        w = active.astype(shifts.dtype)
        mean = jnp.sum(w * shifts) / (jnp.sum(w) + 1)
        shifts, active = jnp.append(shifts - mean, -mean), jnp.append(active, True)
    turns = params.f * draws.turn
    return shifts, active, turns, jnp.broadcast_to((i < folds)[:, None], turns.shape)


def _amplitude(values, active, xp=jnp):
    """`sqrt(3)·rms` of `values` where `active` (broadcast to them): the amplitude of a
    uniform draw with that spread, as the reported `k` and `f` are. Zero values give 0 and a
    zero (not NaN) derivative. `xp=numpy` for numpy arrays."""
    w = xp.broadcast_to(active, xp.shape(values)).astype(values.dtype)
    sq = 3 * xp.sum(w * values**2) / xp.maximum(xp.sum(w), 1)
    return xp.where(sq > 0, xp.sqrt(xp.where(sq > 0, sq, 1.0)), 0.0)


def _fold_height(params, folds):
    """The level-1 apex height of a regular fold, `(1 − e1)·½·sqrt(L² − l²)/n`, `n` the
    active fold count `folds` (of a padded model)."""
    return (1 - params.e1) * 0.5 * jnp.sqrt(jnp.maximum(
        params.fabric**2 - params.chord**2, 0.0)) / folds


@eqx.filter_jit
def _exact(params: KochParams, draws: StandardDraws, n: int):
    """The first `n` folds of a padded model: the exact model of `n` folds (built under
    `jit`, as the padded one was: a closed fit's spacing scale `k = l/n` and its free
    crossings lie outside the paper's jitter range that eager validation enforces)."""
    exact = KochParams(n=n, chord=params.chord, fabric=params.fabric, h=params.h, e1=params.e1,
                       k=params.k, f=params.f, closed=params.closed)
    return exact, StandardDraws(div=draws.div[: n - 1], turn=draws.turn[:n])


@eqx.filter_jit
def _final_curve(theta, args, spec: _Spec, index, weight):
    """The fitted curve, densely sampled by the sampling matrix `(index, weight)` of its
    fold count, and the reported quantities (`_reported`); fold counts of one capacity share
    this compiled code."""
    params, draws, folds = _unpack(theta, args, spec)
    ctrl, _ = free_control_points(params, draws, folds=folds)
    curve = _place(apply_samples(ctrl, index, weight), theta, spec)
    if spec.closed:
        curve = jnp.concatenate([curve, curve[:1]])
    else:
        curve = curve * jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    return params, draws, curve, _reported(params, draws, folds, spec)


REPORTED = ("h", "e1", "fabric", "k", "f", "radius", "fold_height", "second_level")


def _reported(params, draws, folds, spec: _Spec):
    """The reported quantities `REPORTED` of a padded model with `folds` active folds: `k` and
    `f` are the amplitudes of its active shifts and turns."""
    shifts, shifts_on, turns, turns_on = _jitter_values(params, draws, folds, spec)
    return jnp.stack([params.h, params.e1, params.fabric, _amplitude(shifts, shifts_on),
                      _amplitude(turns, turns_on), params.radius, _fold_height(params, folds),
                      (1 - params.e1) * params.h])


class FitError(RuntimeError):
    """A fit could not produce a result."""


@_traced.program(flags=_switches)
def _jacobians(theta, args, spec: _Spec):
    """At the solution, with respect to the flattened fit coordinates: the residuals `r` and
    their Jacobian `J`, the reported quantities (`REPORTED`) and their Jacobian `G`, and the
    Jacobians of the values whose amplitudes `k` and `f` are (`_jitter_values`) with the values
    and where they are active: `(r, J, reported, G, ((J_shifts, shifts, active),
    (J_turns, turns, active)))`."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def residuals(x):
        r = _residuals(unravel(x), args, spec)
        return r, r

    def report(x):
        params, draws, folds = _unpack(unravel(x), args, spec)
        out = _reported(params, draws, folds, spec)
        return out, out

    def jitter(x):   # the values, and (no derivative) the values and where they are active
        params, draws, folds = _unpack(unravel(x), args, spec)
        shifts, shifts_on, turns, turns_on = _jitter_values(params, draws, folds, spec)
        return (shifts, turns.ravel()), ((shifts, shifts_on), (turns.ravel(), turns_on.ravel()))

    J, r = jax.jacfwd(residuals, has_aux=True)(flat)
    G, reported = jax.jacfwd(report, has_aux=True)(flat)
    jac, values = jax.jacfwd(jitter, has_aux=True)(flat)
    return r, J, reported, G, tuple((j,) + v for j, v in zip(jac, values))


class _Covariance(NamedTuple):
    sigma2: float     # the noise variance of the data (cm²)
    cov: np.ndarray   # σ²·(JᵀJ)⁻¹ of the fit coordinates
    reported: dict    # the reported quantities (`REPORTED`) ...
    G: np.ndarray     # ... and their Jacobian
    values: tuple     # (spread, value, active) of the shifts and of the turns (numpy)


def _covariance(theta, args, spec: _Spec, rss: float, distinct: int | None) -> _Covariance:
    """The Gauss–Newton covariance at a solution (see `_stderr` for `σ²` and the rows that
    count as data), the reported quantities, and each jitter value's standard deviation."""
    r, J, reported, G, jitter = _jacobians(theta, args, spec=spec)
    r, J, G = (np.asarray(x) for x in (r, J, G))
    p = int(np.sum(np.any(J != 0, axis=0)))
    rows = _data_count(args, spec)
    if spec.loss == "chamfer":
        fwd = 2 * args["points"].shape[0]
        n = fwd // 2 if distinct is None else min(distinct, fwd // 2)
        share = n / (fwd // 2)
        sigma2 = float(np.sum(r[:fwd] ** 2)) / (fwd // 2) * n / max(n - p, 1)
        info = share * J[:fwd].T @ J[:fwd] + J[rows:].T @ J[rows:]
    else:
        sigma2 = rss / max(rows - p, 1)
        info = J.T @ J
    cov = sigma2 * np.linalg.pinv(info, rcond=1e-12)
    values = tuple(
        (np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", np.asarray(jac), cov, np.asarray(jac)),
                            0.0)), np.asarray(v), np.asarray(on)) for jac, v, on in jitter)
    return _Covariance(sigma2, cov, dict(zip(REPORTED, np.asarray(reported).tolist())), G,
                       values)


def _fitted_prior(theta, args, spec: _Spec, rss: float, distinct: int | None):
    """The prior weights `(w_shift, w_turn)` whose scales are the jitter amplitudes, each
    estimated from the fitted values with their variances, as the M-step of an EM for a
    Gaussian prior would: `a² = 3·mean(v̂² + var v̂)` (a uniform draw of amplitude `a` has
    variance `a²/3`). A value `v = s·tanh(z)` (`s`: the cap `K_CAP·chord/n` of an open
    curve's shift, `F_CAP` of a turn) with prior standard deviation `a/√3`, against data of
    noise `σ`, is the residual `σ·√3·s/a · tanh(z)`. A closed curve's shift latents are the
    folds' log-widths (`_free_spacing`), and a width's change is the difference of two
    neighbouring crossings' shifts: to first order `z ≈ Δv/s` with `s = chord/n`, of
    standard deviation `√2·(a/√3)/s`, so its weight is `1/√2` of that. **Returns:**
    `(w_shift, w_turn)`; an amplitude is floored at 1e-3 of its unit `s`."""
    c = _covariance(theta, args, spec, rss, distinct)
    # The shifts' unit as `_unpack` makes it (not through its `KochParams`, whose check
    # holds it against the padded capacity's fold width).
    shift_cap = float(_shift_scale(_chord(theta, args, spec), _folds(theta, args, spec), spec))
    sigma = math.sqrt(max(c.sigma2, 0.0))
    weights = []
    for (spread, v, on), cap in zip(c.values, (shift_cap, F_CAP)):
        w = np.broadcast_to(on, v.shape).astype(v.dtype)
        a = math.sqrt(3 * float(np.sum(w * (v**2 + spread**2))) / max(float(np.sum(w)), 1.0))
        weights.append(sigma * math.sqrt(3) * cap / max(a, 1e-3 * cap))
    if spec.closed:
        weights[0] /= math.sqrt(2)
    return tuple(weights)


def _stderr(theta, args, spec: _Spec, rss: float, distinct: int | None = None) -> dict:
    """Gauss–Newton standard errors of h, e1, fabric (if fitted), k, f and radius (closed)
    at the solution (the padded folds' latents have zero columns; the pseudo-inverse leaves
    them out): `σ²·(JᵀJ)⁻¹`, the prior's rows in `J`, carried to the reported quantities.

    Arc-length residuals: every data row counts, and `σ² = RSS/(rows − p)`. Nearest-point
    residuals: only the target's points are data. The rows from the model's samples back to
    the target measure the same noise again (they keep the model from running where the
    target is not), and each residual across its segment is one number, not two; counted as
    independent observations they made the standard errors two to four times too small on
    the synthetic set. So the forward rows alone give `σ² = RSS_fwd/(N − p)` and the
    information, `N` the target's `distinct` points (an unordered target padded with
    repeats counts each point once).

    `k` and `f` are root mean squares of fitted values `v` (`_jitter_values`), and noise in
    a value adds to its square on average (`E[v̂²] = v² + var v̂`): the amplitudes are biased
    upwards by the noise, by a second-order amount that the first-order error above leaves
    out. Their standard errors therefore add, in quadrature, the bias that the values'
    variances (from the same covariance) imply: `a − sqrt(max(a² − 3·mean(var v̂), 0))`,
    `a` the reported amplitude. (Over 12 noise draws of 0.1 cm on one hem, the first-order
    error of `f` alone was a third of its actual error about the truth.) The amplitude
    itself is reported as fitted: the linearised bias accounts for only part of the actual
    one there (0.07 of 0.19 rad), and subtracting it made `k` worse on a closed hem of
    notebook 04's subset."""
    c = _covariance(theta, args, spec, rss, distinct)
    var = np.einsum("ij,jk,ik->i", c.G, c.cov, c.G)
    out = {name: float(np.sqrt(max(v, 0.0))) for name, v in zip(REPORTED, var)}
    for name, (spread, _, active) in zip(("k", "f"), c.values):
        noise = float(_amplitude(spread, active, xp=np))   # the amplitude of noise
        a = c.reported[name]
        bias = a - math.sqrt(max(a * a - noise * noise, 0.0))
        out[name] = math.hypot(out[name], bias)
    if not spec.fabric_free:
        out.pop("fabric")
    if not spec.closed:
        out.pop("radius")
    return out
