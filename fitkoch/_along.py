"""The target's points seen from a fitted curve: their positions along it and signed
distances (`residuals_along`, by each point's nearest segment), the tests of whether such
residuals are white (`lag1_autocorrelation`, `runs_z`), and the target's own noise
(`noise_estimate`, from its points alone). The warnings of `fitkoch._diagnose` are made
from these. numpy (and scipy's KD-tree) only: nothing here is traced.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["Residuals", "residuals_along", "lag1_autocorrelation", "runs_z", "noise_estimate",
           "polyline_corners"]


class Residuals(NamedTuple):
    """The target's points seen from the fitted curve (`residuals_along`).

    - `position`: `(N,)` each point's position along the curve: the arc length of its
      nearest point on the curve from the curve's start (the curve's units).
    - `residual`: `(N,)` its signed distance to the curve: positive on the left of the
      curve's direction, negative on the right.
    - `order`: `(N,)` the indices that sort the points along the curve."""

    position: np.ndarray
    residual: np.ndarray
    order: np.ndarray


def _require_fields(result, fields, where: str) -> None:
    """A `TypeError` where `result` is not a fit's result (an array given in its place)."""
    missing = [name for name in fields if not hasattr(result, name)]
    if missing:
        raise TypeError(f"{where} needs a FitResult (or an object with its fields); got "
                        f"{type(result).__name__}, which has no {', '.join(missing)}")


def _nearest_segments(points: np.ndarray, curve: np.ndarray):
    """The nearest segment of the polyline `curve` `(M, 2)` to each of `points` `(N, 2)`.
    **Returns:** `(index, t, distance)`: the segment, the fraction along it of the nearest
    point, the distance; among segments equally near, the first.

    Exact, without trying every pair: a point's nearest segment is no further than its
    nearest vertex (at `d0`), and no point of a segment of length `L` is nearer than its
    nearer end less `L/2`; so an end of the nearest segment lies within `d0 + L_max/2` of
    the point. The segments at the vertices within that distance (a KD-tree's ball query)
    are the candidates (on a fitted drape outline, 826 points against 1025 vertices: a
    few dozen pairs a point instead of a thousand)."""
    from scipy.spatial import cKDTree

    points, curve = np.asarray(points, float), np.asarray(curve, float)
    if len(points) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    a, ab = curve[:-1], curve[1:] - curve[:-1]
    ab2 = np.maximum(np.sum(ab * ab, -1), 1e-300)
    tree = cKDTree(curve)
    d0 = tree.query(points)[0]
    reach = d0 + 0.5 * math.sqrt(float(np.max(ab2))) + 1e-9 * (1.0 + d0)
    near = tree.query_ball_point(points, reach)
    owner = np.repeat(np.arange(len(points)), [len(v) for v in near])
    vertex = np.concatenate([np.asarray(v, int) for v in near])
    seg = np.concatenate([vertex - 1, vertex])     # the segments on either side
    owner = np.concatenate([owner, owner])
    ok = (seg >= 0) & (seg < len(a))
    seg, owner = seg[ok], owner[ok]
    p = points[owner]
    t = np.clip(np.sum((p - a[seg]) * ab[seg], -1) / ab2[seg], 0.0, 1.0)
    d2 = np.sum((p - (a[seg] + t[:, None] * ab[seg])) ** 2, -1)
    order = np.lexsort((seg, d2, owner))           # by point, then distance, then segment
    first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
    return seg[first], t[first], np.sqrt(d2[first])


def _closed_curve(curve: np.ndarray, closed: bool | None) -> np.ndarray:
    """The curve as a polyline: a closed one with its first point repeated at the end
    (`closed=None`: closed when it already ends where it starts)."""
    joined = np.allclose(curve[0], curve[-1])
    if closed and not joined:
        curve = np.vstack([curve, curve[:1]])
    elif closed is False and joined and len(curve) > 2:
        curve = curve[:-1]
    return curve


def residuals_along(result, points, *, closed: bool | None = None) -> Residuals:
    """The signed distance of each target point to the fitted curve, and its position
    along it.

    **Arguments:**

    - `result`: a `FitResult` (or any object with a `curve`: the fitted curve `(M, 2)`, a
      dense polyline in the points' frame; a closed one's first point repeated at its end).
    - `points`: `(N, 2)` the target's points, in the frame of `result.curve`.
    - `closed`: whether the curve is closed; `None`: when its ends coincide.

    **Returns:** a `Residuals` (`position`, `residual`, `order`). The sign is the side of
    the nearest segment (positive on its left)."""
    from ._params import points_array

    _require_fields(result, ("curve",), "residuals_along")
    curve = _closed_curve(np.asarray(result.curve, dtype=float).reshape(-1, 2), closed)
    position, residual, _ = _project(points_array(points, "residuals_along"), curve)
    return Residuals(position, residual, np.argsort(position, kind="stable"))


def _project(points: np.ndarray, curve: np.ndarray):
    """The points on the polyline `curve`: `(position, residual, segment)` of each (see
    `residuals_along`)."""
    if len(curve) < 2:
        raise ValueError(f"the fitted curve has {len(curve)} point(s); it needs 2 or more")
    j, t, dist = _nearest_segments(points, curve)
    ab = curve[1:] - curve[:-1]
    rel = points - curve[j]
    cross = ab[j, 0] * rel[:, 1] - ab[j, 1] * rel[:, 0]
    start = np.concatenate([[0.0], np.cumsum(np.linalg.norm(ab, axis=1))])
    position = start[j] + t * np.linalg.norm(ab[j], axis=1)
    return position, np.where(cross < 0, -dist, dist), j


def lag1_autocorrelation(values) -> float:
    """The lag-1 autocorrelation of `values` (in their order), about their mean: near 0 for
    white noise, near 1 for a smooth misfit. NaN for fewer than 3 values or constant ones."""
    x = np.asarray(values, dtype=float).ravel()
    if len(x) < 3:
        return float("nan")
    x = x - x.mean()
    ss = float(np.sum(x * x))
    return float(np.sum(x[:-1] * x[1:]) / ss) if ss > 0 else float("nan")


def runs_z(values) -> float:
    """The Wald–Wolfowitz runs test of the signs of `values` (in their order; zeros left
    out): `(R − μ)/σ` for `R` runs of one sign, `μ = 2·n₊·n₋/N + 1`,
    `σ² = (μ − 1)(μ − 2)/(N − 1)`. Near 0 for white noise; strongly negative (too few
    runs) when the residuals keep their sign along stretches of the curve. NaN when there
    are no values of one sign."""
    s = np.sign(np.asarray(values, dtype=float).ravel())
    s = s[s != 0]
    pos, neg = int(np.sum(s > 0)), int(np.sum(s < 0))
    total = pos + neg
    if pos == 0 or neg == 0 or total < 3:
        return float("nan")
    runs = 1 + int(np.sum(s[1:] != s[:-1]))
    mu = 2.0 * pos * neg / total + 1
    var = (mu - 1) * (mu - 2) / (total - 1)
    return float((runs - mu) / math.sqrt(var)) if var > 0 else float("nan")


def _mad_scale(x: np.ndarray) -> float:
    """The MAD-based scale of `x` (the standard deviation of normal values)."""
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def polyline_corners(points) -> np.ndarray:
    """The indices of an ordered curve's corners: its two ends and every point that does not
    lie on the line through its neighbours (to 1e-9 of the curve's extent). The points
    dropped are those a polyline densified by linear interpolation added; a curve with
    noise or curvature keeps them all."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return np.arange(len(p))
    chord = p[2:] - p[:-2]
    d2 = p[:-2] - 2 * p[1:-1] + p[2:]
    cross = np.abs(chord[:, 0] * d2[:, 1] - chord[:, 1] * d2[:, 0])
    length = np.linalg.norm(chord, axis=1)
    tol = 1e-9 * max(float(np.ptp(p, axis=0).max()), 1e-300)
    bent = (length > 0) & (cross > tol * length)
    return np.concatenate([[0], np.flatnonzero(bent) + 1, [len(p) - 1]])


def noise_estimate(points, tangents=None, residuals=None) -> float:
    """The noise of a target estimated from its own points, ordered along the curve: the
    scale of the component across the curve of the second differences
    `p[i-1] − 2·p[i] + p[i+1]` (MAD-based), over `sqrt(6)`. White noise `σ` on each
    coordinate gives `σ` (a second difference's noise has variance `6σ²`); a smooth
    curve's own curvature adds `κ·Δs²/2`, small for dense points, and unevenly spaced
    points add nothing across the curve. Where most triples lie exactly on a line (a
    polyline densified by linear interpolation), the estimate is its corners'.

    **Arguments:**

    - `points`: `(N, 2)` the points in their order along the curve.
    - `tangents`: `(N, 2)` optional directions of the curve at the points (the fitted
      curve's, free of the noise); default the chord `p[i+1] − p[i-1]` about each point.
    - `residuals`: `(N,)` optional signed distances of the points from a fitted curve
      (`residuals_along`, in the same order). The estimate is then the smaller of the
      points' and the residuals' own (the same MAD of second differences, of the
      residuals): the residuals carry the noise without the curve's curvature, which the
      points' second differences carry as `κ·Δs²/2`. That term is the noise estimate of
      sparse points: a noise-free hem traced with 4 points a fold read 4.2 cm of "noise"
      (its residuals 0.29), and `no_folds` said it showed no folds. The smaller of the
      two, not the residuals' alone: a fit that zigzags through a noisy straight line adds
      its own curvature to the residuals, and the points' estimate is then the right one.

    **Returns:** the noise estimate (the points' units); NaN for fewer than 3 points."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return float("nan")
    # A polyline densified by linear interpolation (a drawing program's export, a
    # digitiser's): most of its triples lie exactly on a line, so the MAD is zero and
    # every fit would look like a misfit. It carries no more than its corners: estimate
    # the noise there.
    corners = polyline_corners(p)
    if 2 * len(corners) < len(p) and len(corners) >= 3:
        return noise_estimate(p[corners], None if tangents is None
                              else np.asarray(tangents, float)[corners],
                              None if residuals is None
                              else np.asarray(residuals, float).ravel()[corners])
    d2 = p[:-2] - 2 * p[1:-1] + p[2:]
    tan = p[2:] - p[:-2] if tangents is None else np.asarray(tangents, float)[1:-1]
    norm = np.linalg.norm(tan, axis=1)
    ok = norm > 0
    if not np.any(ok):
        return float("nan")
    across = (tan[ok, 0] * d2[ok, 1] - tan[ok, 1] * d2[ok, 0]) / norm[ok]
    estimate = _mad_scale(across) / math.sqrt(6)
    if residuals is not None:
        r = np.asarray(residuals, dtype=float).ravel()
        if r.shape != (len(p),):
            raise ValueError(f"residuals has shape {r.shape}; it needs one value a point "
                             f"({len(p)},)")
        estimate = min(estimate, _mad_scale(r[:-2] - 2 * r[1:-1] + r[2:]) / math.sqrt(6))
    return estimate

