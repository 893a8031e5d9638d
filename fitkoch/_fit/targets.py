"""Targets: a hem's points checked, cleaned and put in the model's frame.

`prepare_target` (open hems: the chord's ends at `(0, 0)` and `(chord, 0)`) and
`prepare_closed_target` (closed hems: centred) resample the points evenly by arc length; the
points of ordered targets are cleaned first: stray points left out (`_strays`), gaps marked
(`_gaps`) so that no residual is taken across them (`_live`).
"""

from __future__ import annotations

import math
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._image import _angle_order
from .._io import is_file_name, read_curve
from .._params import ParameterError, checked_indices, points_array
from .._strokes import MAX_STROKES, shortest_joining
from .._spline import resample_arclength

__all__ = ["HemTarget", "ClosedTarget", "prepare_target", "prepare_closed_target"]

SAMPLES = 128    # arc-length samples of a target (and DENSE times as many of the model)
DENSE = 4        # model samples per target sample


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
    - `reversed`: whether the points given run towards −x and were taken reversed
      (`_backwards`): the model runs the other way.
    - `order`: every point given (by index) in its place along the hem, where a tracing's
      strokes were joined out of order and have been put in order (`_stroke_order`);
      `None` where the points run in the order given (or are unordered).
    """

    chord: jax.Array
    origin: jax.Array
    angle: jax.Array
    gaps: np.ndarray = eqx.field(static=False, default_factory=lambda: np.zeros((0, 2)))
    dropped: tuple = eqx.field(static=True, default=())
    reversed: bool = eqx.field(static=True, default=False)
    order: np.ndarray | None = None

    @property
    def gap_lengths(self) -> np.ndarray:
        """The length of each gap, from the last point before it to the first after it: its
        share of the polyline's arc length (a straight bridge) times that length."""
        length = float(_steps(np.asarray(self.resampled), closed=False).sum())
        return np.diff(np.asarray(self.gaps, float).reshape(-1, 2), axis=1)[:, 0] * length

    def to_target_frame(self, q):
        c, s = jnp.cos(self.angle), jnp.sin(self.angle)
        rot = jnp.array([[c, -s], [s, c]])
        return self.origin + q @ rot.T


class ClosedTarget(_Target):
    """A closed hem target, centred: `points` (N, 2) relative to `centre`, `resampled` (M, 2)
    evenly by arc length round the loop, `radius0` the mean distance from the centre;
    `dropped` and `order` as a `HemTarget`'s (`order` indexes the points given, strays and
    all, round the loop); `gaps`, an ordered outline's stretches that bridge a gap in its
    points (`_gaps`), as `(start, end)` fractions of the loop's arc length from its
    first point (`resampled`'s): no residual is taken there."""

    centre: jax.Array
    radius0: jax.Array
    dropped: tuple = eqx.field(static=True, default=())
    order: np.ndarray | None = None
    gaps: tuple = eqx.field(static=True, default=())

    def to_target_frame(self, q):
        return q + self.centre

    @property
    def gap_shares(self) -> np.ndarray:
        """The share of the turn round the centre (0..1) that each gap hides: the angle
        between the points at its two ends, over 2π."""
        res = np.asarray(self.resampled)
        ends = np.rint(np.asarray(self.gaps, float).reshape(-1, 2) * len(res)).astype(int)
        a, b = res[ends[:, 0] % len(res)], res[ends[:, 1] % len(res)]
        turn = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1))
        return np.abs(turn) / (2 * math.pi)


def _looks_ordered(p: np.ndarray) -> bool:
    """Consecutive points of an ordered curve are about as close as nearest neighbours."""
    import scipy.spatial

    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    sample = p[np.linspace(0, len(p) - 1, min(len(p), 400)).astype(int)]
    # the nearest other point of each sampled one, repeats of a point not counted (a KD-tree
    # of the distinct points: memory flat in the points' count, where a 400 x N distance
    # matrix took 1.9 GB for 100 000 points)
    distinct = np.unique(p, axis=0)
    if len(distinct) < 2:
        return True
    d, _ = scipy.spatial.cKDTree(distinct).query(sample, k=2)
    return float(np.median(step)) <= 3.0 * float(np.median(d[:, 1]))


def _checked_points(points, minimum: int, what: str, ordered):
    """A target's points as float64 `(N, 2)`, checked (shape, count, finite), and whether
    they are ordered (decided from their spacing when `ordered` is None)."""
    if is_file_name(points):   # a point file's name, as the image fits take an image's
        points = read_curve(os.fsdecode(points))
    p = points_array(points, what, minimum)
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


def _steps(p: np.ndarray, closed: bool) -> np.ndarray:
    """The lengths of the steps between consecutive points `p` (closed: and the step back
    from the last point to the first)."""
    ring = np.concatenate([p, p[:1]]) if closed else p
    return np.linalg.norm(np.diff(ring, axis=0), axis=1)


def _gaps(line: np.ndarray, closed: bool = False) -> np.ndarray:
    """The gaps of an ordered polyline (part of the hem hidden, or cut from an image):
    steps much longer than the steps about them and than the curve's median step
    (`_jumps`), so that sampling whose spacing varies smoothly is no gap. Closed: round the
    loop, the step back from its last point to its first included. **Returns:** `(G, 2)`,
    each gap's start and end as fractions of the polyline's arc length (closed: the loop's,
    from its first point)."""
    step = _steps(line, closed)
    if step.size < 3:
        return np.zeros((0, 2))
    cum = np.concatenate([[0.0], np.cumsum(step)]) / max(float(step.sum()), 1e-300)
    i = np.flatnonzero(_jumps(step, closed))
    return np.stack([cum[i], cum[i + 1]], axis=1) if i.size else np.zeros((0, 2))


def _jumps(step: np.ndarray, closed: bool = False) -> np.ndarray:
    """Which of the steps `step` between consecutive points are jumps: much longer than the
    steps about them (`GAP_STEPS`, `GAP_WINDOW`; round the loop where `closed`) and than
    the median step (`GAP_GLOBAL`)."""
    pad = np.pad(step, GAP_WINDOW, mode="wrap" if closed else "edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * GAP_WINDOW + 1)
    return (step > GAP_STEPS * np.median(win, axis=1)) & (step > GAP_GLOBAL * np.median(step))


STROKE_SHARE = 0.05   # a stroke: a run of points between jumps, at least this share of them
REORDER = 0.5         # strokes (at most `MAX_STROKES`) are put in order where that halves
                      # the jumps between them


def _stroke_order(p: np.ndarray, closed: bool) -> np.ndarray:
    """The order of ordered points `p` traced in strokes that were joined out of order (a
    hem traced from its left end to the middle, then from its right end back to the
    middle; or the second half first): the strokes are the runs between jumps (`_jumps`),
    and they are put in the order, and each in the direction, that makes the jumps between
    them shortest (exactly, over every order: at most `MAX_STROKES`), where that halves
    their total length at least. A tracing in order, gaps and all, is its own shortest
    joining and keeps its order. A run shorter than `STROKE_SHARE` of the points between
    two jumps (a stray point) is no stroke: it stays inside the stroke it lies in. Closed
    points join round the loop.
    **Returns:** the indices of `p` in their new order (`arange` where nothing changes)."""
    keep = np.arange(len(p))
    step = _steps(p, closed)
    if step.size < 3:
        return keep
    cut = np.flatnonzero(_jumps(step, closed))  # a jump after point i
    if closed:
        if cut.size < 2:
            return keep
        start = (cut[-1] + 1) % len(p)           # begin with a stroke, end with a jump
        keep = np.roll(keep, -start)
        cut = np.sort((cut - start) % len(p))[:-1]
    # a run too short to be a stroke (a stray point, a speck) is part of the stroke it
    # lies in: the jumps on both its sides are no stroke's ends
    bounds = np.concatenate([[0], cut + 1, [len(p)]])
    short = np.diff(bounds) < max(4, STROKE_SHARE * len(p))
    inner = bounds[1:-1][~(short[:-1] | short[1:])]
    bounds = np.concatenate([[0], inner, [len(p)]])
    runs = [keep[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    if not 2 <= len(runs) <= MAX_STROKES:
        return np.arange(len(p))
    ends = np.array([[p[r[0]], p[r[-1]]] for r in runs])     # (k, 2 ends, 2)

    def gap(a, b):   # from stroke a's last point (direction oa) to b's first (ob)
        (i, oa), (j, ob) = a, b
        return float(np.linalg.norm(ends[i, 1 - oa] - ends[j, ob]))

    given = sum(gap((i, 0), (i + 1, 0)) for i in range(len(runs) - 1)) + (
        gap((len(runs) - 1, 0), (0, 0)) if closed else 0.0)
    best = shortest_joining(len(runs), gap, closed)
    if best is None or not best[0] < REORDER * given:
        return np.arange(len(p))
    return np.concatenate([runs[i][::-1] if o else runs[i] for i, o in best[1]])


def _live(gaps, m: int, dtype=float, closed: bool = False) -> np.ndarray:
    """Weights of `m` points spread evenly by arc length along a polyline with `gaps`
    (fractions): 0 for a point strictly inside a gap, else 1. Closed: the points round the
    loop from its first, the end not repeated (`resample_arclength(closed=True)`'s)."""
    t = np.arange(m) / m if closed else np.linspace(0.0, 1.0, m)
    gaps = np.asarray(gaps, float).reshape(-1, 2)
    inside = np.any((t[:, None] > gaps[None, :, 0] + 1e-9)
                    & (t[:, None] < gaps[None, :, 1] - 1e-9), axis=1)
    return (~inside).astype(dtype)


# A dense target is thinned to this many points (evenly by index, both ends kept) before the
# fit, which resamples it to `SAMPLES` (128) points anyway; far denser targets cost memory
# and time for nothing (docs/design.md): `fit_hem` with 100 000 points took 119 s and 21 GB.
MAX_POINTS = 2000


def thinned(points, most: int = MAX_POINTS):
    """`points` thinned to `most` evenly by index (order, ends and gaps kept), and the indices
    kept (`None`: none dropped)."""
    points = np.asarray(points)
    if len(points) <= most:
        return points, None
    kept = np.unique(np.linspace(0, len(points) - 1, most).round().astype(int))
    return points[kept], kept


def dense_thinned(points):
    """A dense target thinned before the fit (`thinned`), to its corners first where it is a
    polyline densified by linear interpolation (a drawing program's export): those are all
    it holds, and an even thinning of the dense points kept few of them (the fit looked like
    a misfit against a noise estimate of nearly zero). **Returns:** `(points, kept)`, `kept`
    the indices of the points kept (`None`: all)."""
    from .._along import polyline_corners

    points = np.asarray(points)
    if len(points) > MAX_POINTS:
        corners = polyline_corners(points)
        if 2 * len(corners) < len(points) and len(corners) >= 8:
            out, kept = thinned(points[corners])
            return out, np.asarray(corners if kept is None else corners[kept])
    return thinned(points)


MIN_CHORD = 1e-3   # an open target's ends at least this share of its length apart


def _backwards(d) -> bool:
    """Whether an open target running along `d` (its end less its start) runs backwards:
    towards −x (or, straight along y, towards −y). A tracing and the same tracing reversed
    then make the same target, and the same fit: the solver's path depends on the points'
    order (measured: a jittered hem, f 0.3, fitted forwards kept its turns at rms 0.204 cm,
    backwards it dropped them at 0.237)."""
    return bool(d[0] < 0 or (d[0] == 0 and d[1] < 0))


def prepare_target(points, *, ordered: bool | None = None, samples: int = SAMPLES,
                   drop=None) -> HemTarget:
    """Align an open hem target: chord from its end points, the first end at the origin, the
    other on the +x axis. The first end is the one towards −x: an ordered target running
    towards −x is taken reversed (`_backwards`), so that a tracing and the same tracing
    reversed give the same target and the same fit (`points` keep the order given).

    Ordered points are cleaned first: stray points (`_strays`) are left out, and gaps
    (`_gaps`) are marked so that no residual is taken across them.

    **Arguments:** `points` `(N, 2)`; `ordered` (default: decide from the spacing) — ordered
    points run along the curve, in either direction; unordered ones take as ends the two
    extremes along their principal axis; `samples`, the arc-length resampling size; `drop`,
    indices of points to leave out as well (a robust fit's outliers), or `False`: keep every
    point (no stray search).
    """
    p, ordered = _checked_points(points, 4, "a hem target", ordered)
    drop = _checked_drop(drop, len(p))
    # strokes joined out of order put in order (`_stroke_order`), and either direction of
    # a tracing: the same target (`_backwards`), its strays found in that order; `perm`
    # holds each point's index in the points given, so `dropped` stays indices into them
    perm = _stroke_order(p, closed=False) if ordered else np.arange(len(p))
    joined = perm if np.any(perm != np.arange(len(p))) else None
    flip = ordered and _backwards(p[perm[-1]] - p[perm[0]])
    if flip:
        perm = perm[::-1]
    p = p[perm]
    if drop is not None and drop is not False:
        drop = np.argsort(perm)[np.asarray(drop, int)]
    gone = _dropped(p, ordered, False, drop)
    p = np.delete(p, gone, axis=0)
    dropped, perm = np.sort(perm[gone]), np.delete(perm, gone)
    if ordered:
        a, b = p[0], p[-1]
    else:
        centred = p - p.mean(0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        axis = -axis if _backwards(axis) else axis   # (the SVD's sign is arbitrary)
        t = centred @ axis
        a, b = p[np.argmin(t)], p[np.argmax(t)]
    chord = float(np.linalg.norm(b - a))
    length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if ordered else chord
    if not chord > MIN_CHORD * length:
        raise ParameterError(
            f"the hem target's end points {'coincide' if chord == 0 else 'nearly coincide'} "
            f"(chord {chord:.3g} for a curve {length:.3g} long): an open hem needs its ends "
            "apart; fit a closed curve as closed (fit_closed, fitkoch fit --closed), and "
            "give a tracing that runs there and back (two passes joined) one pass")
    angle = math.atan2(b[1] - a[1], b[0] - a[0])
    c, s = math.cos(angle), math.sin(angle)
    local = (p - a) @ np.array([[c, -s], [s, c]])
    line = local if ordered else local[np.argsort(local[:, 0])]
    res = resample_arclength(line, samples, xp=np)
    # `points` in the order given (the residuals take the resampled line)
    return HemTarget(points=jnp.asarray(local[np.argsort(perm)]),
                     resampled=jnp.asarray(res),
                     outline=jnp.asarray(resample_arclength(line, DENSE * samples, xp=np)),
                     chord=jnp.asarray(chord), origin=jnp.asarray(a), angle=jnp.asarray(angle),
                     ordered=bool(ordered), gaps=_gaps(line) if ordered else np.zeros((0, 2)),
                     dropped=tuple(int(i) for i in dropped), reversed=bool(flip), order=joined)


def _turns_round(loop) -> int:
    """How many times the closed polyline `loop` (about the origin) goes round the origin:
    its winding number, from the angles of its points, the closing step included."""
    a = np.unwrap(np.arctan2(loop[:, 1], loop[:, 0]))
    last = (a[0] - a[-1] + np.pi) % (2 * np.pi) - np.pi   # the step from the last point back
    return int(round((a[-1] - a[0] + last) / (2 * np.pi)))


def prepare_closed_target(points, *, ordered: bool | None = None,
                          samples: int = SAMPLES, drop=None) -> ClosedTarget:
    """Centre a closed hem target (the centroid of its outline) and resample it by arc length
    round the loop, counter-clockwise from its rightmost point (`_canonical_loop`: neither
    the starting point nor the direction of the points changes the fit); unordered points
    are put in order of their angle about the centre.
    Stray points of ordered ones (`_strays`) and the points `drop` are left out (`dropped`);
    `drop=False` keeps every point."""
    p, ordered = _checked_points(points, 8, "a closed hem target", ordered)
    dropped = _dropped(p, ordered, True, _checked_drop(drop, len(p)))
    # strokes joined out of order put in order round the loop (`_stroke_order`, on all the
    # points given, so that `order` indexes them); the strays then left out of it
    joined = _stroke_order(p, closed=True) if ordered else np.arange(len(p))
    joined = joined if np.any(joined != np.arange(len(p))) else None
    kept = np.setdiff1d(np.arange(len(p)), dropped)
    loop = p[kept] if joined is None else p[joined[np.isin(joined, kept)]]
    p = np.delete(p, dropped, axis=0)
    if not ordered:
        loop = p[_angle_order(p)]
    loop = _canonical_loop(loop)
    x, y = loop[:, 0], loop[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if not abs(area) > 0:
        raise ParameterError("the closed hem target encloses no area")
    centre = np.array([((x + np.roll(x, -1)) * cross).sum(),
                       ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)
    local = loop - centre
    turns = _turns_round(local)
    if abs(turns) >= 2:   # had been fitted without a word (rms six times a single one's)
        raise ParameterError(f"the closed hem target goes round its centre {abs(turns)} "
                             "times, where one outline goes round once: two outlines in one "
                             "file, or one traced twice?")
    res = resample_arclength(local, samples, closed=True, xp=np)
    gaps = _gaps(local, closed=True) if ordered else np.zeros((0, 2))
    live = _live(gaps, len(res), bool, closed=True)
    return ClosedTarget(points=jnp.asarray(p - centre), resampled=jnp.asarray(res),
                        outline=jnp.asarray(resample_arclength(local, DENSE * samples,
                                                               closed=True, xp=np)),
                        centre=jnp.asarray(centre),
                        radius0=jnp.asarray(float(np.mean(np.linalg.norm(res[live],
                                                                         axis=1)))),
                        gaps=tuple((float(a), float(b)) for a, b in gaps),
                        ordered=bool(ordered), dropped=tuple(int(i) for i in dropped),
                        order=joined)


def _canonical_loop(loop: np.ndarray) -> np.ndarray:
    """A closed outline counter-clockwise (by the sign of its shoelace area), starting at its
    rightmost point (the lowest of those): the same loop from any starting point and in
    either direction, so the same fit (the resampling, and with it the solver's path,
    follows the points' order: measured, a ring fitted from three orders of its points
    gave k 1.02, 0.74 and 0.65 cm, each within the others' standard errors)."""
    x, y = loop[:, 0], loop[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        loop = loop[::-1]
    start = int(np.lexsort((loop[:, 1], -loop[:, 0]))[0])
    return np.roll(loop, -start, axis=0)


def _checked_drop(drop, count: int):
    """`drop` (None, False, or indices of points to leave out) checked against the `count`
    points: an index that is no point's (a negative one included) is a `ParameterError`."""
    if drop is None or drop is False:
        return drop
    return checked_indices(drop, count, "drop", "drop index")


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
