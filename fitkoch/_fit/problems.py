"""A batch of problems as arrays: what every problem of a target shares (`_shared`: the
target's points, outline, live weights, the given fabric and the prior's weights) and what
differs between them (`_per`: the fold count with its sampling matrix, fold 1's side,
whether the apex turns are fitted); `args` of one problem is the two merged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._spline import resample_arclength
from .coords import _Spec
from .sampling import _sampling_args
from .targets import DENSE, _live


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
        # times as densely as its points, so that a narrow fold's tip is not cut off by the
        # chord between two of its points (docs/design.md).
        a["outline"] = _resampled(target.outline, DENSE * spec.samples, spec.closed)
    if spec.closed:
        a.update(radius0=target.radius0.astype(dt), points=resampled,
                 live=jnp.ones(resampled.shape[0], dt))
        gaps = np.asarray(getattr(target, "gaps", ()), float).reshape(-1, 2)
        if len(gaps):   # an ordered outline's gaps carry no residual, either way
            # (`_back_weights`); only then, so that an outline without gaps keeps the
            # programs, and the results to the bit, of the fits before gaps were kept
            a["live"] = jnp.asarray(_live(gaps, resampled.shape[0], dt, closed=True))
            if spec.polyline:
                a["outline_live"] = jnp.asarray(_live(gaps, a["outline"].shape[0], dt,
                                                      closed=True))
        if spec.loss == "chamfer" and target.ordered:
            a.update(_sparse_points(target, resampled.shape[0], dt))
        return a
    a.update(chord=target.chord.astype(dt), resampled=resampled)
    if spec.loss == "chamfer":  # ordered points: evenly resampled (uneven sampling evened out)
        a["points"] = resampled if target.ordered else _size_class(_sorted(target.points, dt))
        gaps = target.gaps if target.ordered else np.zeros((0, 2))
        a["live"] = jnp.asarray(_live(gaps, a["points"].shape[0], dt))
        if spec.polyline:
            a["outline_live"] = jnp.asarray(_live(gaps, a["outline"].shape[0], dt))
        if target.ordered:
            a.update(_sparse_points(target, a["points"].shape[0], dt))
    return a


DUPLICATE = 0.05   # a point this share of the median step from the one before it is a
                   # second click of the same place (`_sparse_points`)


def _sparse_points(target, rows: int, dtype) -> dict:
    """The forward rows of an ordered target with fewer points than `rows` (a hem traced by
    hand with a few points a fold): its own points, padded to `rows` with rows that carry
    no residual (`live` 0), so that the problem keeps its shapes and its compiled programs.
    Resampled evenly along the polyline, as a denser target is, the forward rows would put
    the polyline's straight chords between the points as data: at 6 points a fold they cut
    a fold's crest by more than the noise, and the fits followed them, with apex turns at
    the points' corners and `h` too low (docs/benchmarks.md). A point within `DUPLICATE`
    of the median step of the point before it (clicked twice) carries no residual either:
    counted twice, the criterion fitted apex turns of 0.56 rad to a jitter-free hem.
    `data_rows`, the rows that hold points, also weights the model's samples back to the
    target by `sqrt(data_rows / rows)`, so that the two ways count alike, and the
    criteria count it (`search._counted`). `{}` where the target has `rows` points or more
    (it keeps its programs and its results to the bit)."""
    m = int(target.points.shape[0])
    if m >= rows:
        return {}
    pts = np.asarray(target.points, dtype)
    live = np.concatenate([~_clicked_again(pts), np.zeros(rows - m, bool)]).astype(dtype)
    return {"points": np.concatenate([pts, np.repeat(pts[-1:], rows - m, axis=0)]),
            "live": jnp.asarray(live), "data_rows": jnp.asarray(float(live.sum()), dtype)}


def _clicked_again(points) -> np.ndarray:
    """Which of the ordered `points` repeat the one before them: within `DUPLICATE` of the
    median step (a place clicked twice). The first point never does."""
    p = np.asarray(points, dtype=float)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if not step.size:
        return np.zeros(len(p), bool)
    return np.concatenate([[False], step <= DUPLICATE * np.median(step)])


def _point_rows(args) -> float:
    """How many of a nearest-point problem's forward rows hold the target's data: all of
    them, or a sparse target's own points (`_sparse_points`)."""
    if "data_rows" in args:
        return float(args["data_rows"])
    return int(args["points"].shape[-2])


def _resampled(line, m: int, closed: bool):
    """A target's polyline `line` (already even by arc length) at `m` points."""
    if line.shape[0] == m:
        return line
    # numpy: a program's argument as it is (`jnp.asarray` compiled a transfer program)
    return resample_arclength(np.asarray(line), m, closed=closed, xp=np)


def _sorted(points, dtype) -> np.ndarray:
    """Unordered points in one order (by x, then y), so that the same points in any order
    are the same data to the bit (the sums of the residuals run in the points' order)."""
    p = np.asarray(points, dtype)
    return p[np.lexsort((p[:, 1], p[:, 0]))]


def _size_class(points, base: int = 256):
    """Pad a point set to the next power of two (at least `base`) by repeating points
    cyclically, so that targets of similar size share compiled code."""
    m = max(base, 1 << (int(points.shape[0]) - 1).bit_length())
    return np.asarray(points)[np.arange(m) % points.shape[0]]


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
    """Entry (or entries) `i` of a batch's tree."""
    return jax.tree_util.tree_map(lambda v: v[i], tree)


def _one(tree):
    """A single problem's tree as a batch of one (numpy arrays stay numpy: on the host, a
    JAX operation on them would compile a program of its own for each shape)."""
    return jax.tree_util.tree_map(lambda v: (v if hasattr(v, "shape") else jnp.asarray(v))[None],
                                  tree)


def _stack(trees):
    """Trees of single problems stacked into a batch (by numpy where they are numpy, as
    `_one`)."""
    def stack(*xs):
        host = all(isinstance(x, (np.ndarray, np.generic)) for x in xs)
        return np.stack(xs) if host else jnp.stack(xs)

    return jax.tree_util.tree_map(stack, *trees)
