"""Diagnostics of a finished fit: is a row a measurement of the cloth, or a fit gone wrong?

A fit that went wrong can still look confident (a hem whose ends were cut by a few points
gets `h` at its bound, apex turns of 1.6 rad, `converged: true`). `fit_warnings` looks at a
finished fit (a `FitResult`, or any object with its fields) and the points it was fitted to,
and says in plain words what is wrong, each warning `"code: sentence with the numbers"`.
numpy only: nothing here is traced.

The codes and their thresholds (module constants, never reassigned):

- `not_converged`: the solver did not converge (`result.message` says why).
- `at_bound`: `h` or `e1` ended within 1e-3 of 0 or 1 (`result.at_bound`): the data pushed
  the parameter to the end of its range, where no cloth is, and its standard error collapses.
  Not for a parameter the fit names `unidentified` (the fabric length free): there the
  value is one point of a line along which the fitted curve hardly changes, and that line
  often runs into `e1 = 0` on correct fits (6 of the 14 open synthetic hems), which says
  nothing the row's `unidentified` does not.
- `latents_at_cap`: the latent draws crowd their caps. The fit's standard draws of the apex
  turns (`tanh` of their coordinates, in [-1, 1]; zero when the turns were not fitted) and,
  for open curves, of the division shifts (shift / cap, in [-1, 1]) should look like
  uniform draws, of which 5 % lie beyond `CAP_LEVEL` = 0.95 in absolute value. A group
  (turns, shifts) with more than `CAP_SHARE` = 25 % of its values beyond it is pinned at
  its caps: the latents absorb a misfit. A closed curve's shift draws are unbounded
  log-width spacings and are not looked at.
- `large_turns`: the apex-turn amplitude `f` exceeds `MAX_TURN` = 1.0 rad (some 57°, not
  what cloth folds do: the jitter is absorbing a misfit), or, open curves, the shift
  amplitude `k` exceeds `MAX_SHIFT` = 0.5 of the fold width `chord / n`: the paper's limit
  `k < chord / (2n)`. (Not lower: `k` is the amplitude `sqrt(3)·rms` of the fold's actual
  shifts, which scatters about the jitter the cloth was made with; the synthetic hems of
  the largest jitter, `0.3·chord/n`, have actual amplitudes up to `0.38·chord/n`, and
  correct fits report them.)
- `outliers`: some points were treated as outliers and left out of the fit.
- `misfit`: the residuals are not noise. Both must hold: the rms of the inlier points'
  residuals exceeds `MISFIT_RATIO` = 1.5 times the noise estimated from the target itself
  (`noise_estimate`) plus a floor of `MISFIT_FLOOR` = 5e-4 of the curve's length scale
  (the chord of an open curve, the base circumference `2π·radius` of a closed one: a
  noise-free target still leaves the model's own small misfit), and the residuals are
  correlated along the curve (lag-1 autocorrelation above `MAX_AUTOCORRELATION` = 0.5, or
  the runs test of their signs below `MIN_RUNS_Z` = -3: too few sign changes for white
  noise, at some 0.1 % false alarms).
- `no_folds`: the fitted folds' height (`fold_height`, the level-1 apex height of a regular
  fold) is below `FOLD_SIGMAS` = 3 times the target's own noise or `FOLD_FLOOR` = 1e-3 of
  its length (the chord; a closed hem's base circumference): the target shows no folds
  that stand above its noise, and the fold count and the shape parameters measure nothing
  (a straight line was fitted with 19 folds, `e1` at 1, and no warning). The real drape
  tests' folds stand at 6e-3 of their circumference and more.
- `scatter`: the inlier points' residual rms exceeds `MAX_SCATTER` = 1/8 of a fold's width
  (`chord / n`; a closed hem's `2π·radius / n`): a fold's two sides, half a fold apart,
  stand within 4 rms of each other, so the points cannot show which side of a fold they
  lie on, and the fold count and shape follow the scatter of the points, not the cloth. A
  cloud of points (N(0, 5 cm) about a 100 cm line) got 21 folds 4.8 cm wide at an rms of
  1.5 cm (0.31 of a fold), and no other warning: the nearest-point residuals of a zigzag
  through a cloud stay small. Correct fits stay far below: at most 0.065 on the synthetic
  hems and defects sets (noise up to 0.3 cm), at most 0.074 on the 240 real drape tests.
- `sparse`: fewer than `MIN_POINTS_PER_FOLD` = 6 inlier points a fitted fold (a hem
  traced by hand with a few clicks a fold): too few to draw a fold's shape, so `h`,
  `e1`, `k` and `f` follow where the points happen to lie on each fold as much as the
  cloth. The defects set thinned evenly to 4 and 5 points a fold got 11 and 6 of its 40
  hems wrong without another warning (`h` off by up to 0.2, `k` several times its
  limit); at 6 points a fold 2, at 8 one (the residuals' rms of noise-free jittered
  hems 0.054-0.074 cm where 0.05 is asked; docs/benchmarks.md).
- `units`: the hem spans less than `MIN_LENGTH` = 5 (its chord; a closed hem its base
  circumference), in the units it came in: no cloth hem is that small in cm, the units
  the fits take (the prior's weight, 0.05, and the floors above are lengths). A hem in
  metres fitted as if in cm got apex turns of 0.05 rad where the same hem in cm got 0.26.
- `looks_closed` (open fits): the points, ordered along a curve (`prepare_target`'s
  spacing rule), end within `CLOSED_GAP` = 1/5 of their extent (the diagonal of their
  bounding box) of where they began: they close on themselves, an outline round a closed
  hem, which an open fit (a hem from one end to the other) cannot follow. A closed test
  outline fitted as an open hem got 5 folds for its 12, `h` at its bound and apex turns
  of 1.5 rad, warned only `misfit` and `scatter`, which do not say why. An open hem's ends
  are its chord apart, about its extent; unordered points are not looked at (their first
  and last points are any two).
- `looks_open` (closed fits): the other way round, ordered points that end more than
  `OPEN_GAP` = 0.92 of their extent from where they began run from one end to the other
  like an open hem's. An open test hem fitted as closed got a fold amplitude `k` of 105 cm
  and only `misfit`. The ends alone cannot tell an open hem from what is left of a closed
  outline with half of it or more missing (a half circle's ends lie 0.89 of its extent
  apart, a 144° arc's 0.94); open hems' ends lie 0.95 of it and more (every open hem of
  `data_synthetic/`), a closed outline's with up to a quarter missing at most 0.5.
- `nodes` (closed fits): the fit's `n/2` outward folds are not the outline's own
  drape-test nodes (`drape_metrics` of the points): the fold count is not the one the
  outline shows. An outline of 80 points clicked round a real drape test of 7 nodes got 18
  folds by the criterion, and no warning. On the 240 real drape tests it flags the 4
  photos whose fit has other nodes than their outline (the node rule found no count that
  kept them); no closed hem of `data_synthetic/`, whose own nodes are all `n/2`.
- `gaps` (closed fits): a gap in the outline (`ClosedTarget.gaps`, no residual taken
  across it) wider than `GAP_FOLDS` = 1 fold (`2π / n` of the turn round its centre). A
  closed fit spaces its folds freely round the loop, so what lies in the gap is the
  model's guess: synthetic outlines of 14 folds with a fifth of them missing got 12 folds
  and no warning. An open
  hem's folds are held by its ends and the folds beside the gap (open gaps of 5-15 % of
  the defects set are fitted right, and need no warning), but not across a gap wider than
  `GAP_FOLDS_OPEN` = 3 fold widths (`chord / n`): two traced hems side by side had been
  joined into one of 20 folds (for 8 and 8), with no word of the gap.
- The silhouettes' own warnings, `blur`, `shadow` and `drape_scale`, are in
  `fitkoch._photo_warnings`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# The residuals along the curve and their statistics (`fitkoch._along`).
from ._along import (_closed_curve, _project, _require_fields, lag1_autocorrelation,
                     noise_estimate, runs_z)

__all__ = ["fit_warnings"]

CAP_LEVEL = 0.95          # a standard draw this close to its cap (absolute value) ...
CAP_SHARE = 0.25          # ... in more than this share of a group: latents_at_cap
MAX_TURN = 1.0            # large_turns: f above this (radians)
MAX_SHIFT = 0.5           # large_turns: open curves' k above this times chord / n
MISFIT_RATIO = 1.5        # misfit: rms above this times the noise estimate ...
MISFIT_FLOOR = 5e-4       # ... plus this times the length scale (chord, 2π·radius) ...
MAX_AUTOCORRELATION = 0.5  # ... and a lag-1 autocorrelation above this ...
MIN_RUNS_Z = -3.0         # ... or a runs-test z below this
FOLD_SIGMAS = 3.0         # no_folds: a fold height below this many times the noise ...
FOLD_FLOOR = 1e-3         # ... or this fraction of the length scale
MAX_SCATTER = 0.125       # scatter: residual rms above this share of a fold's width
MIN_LENGTH = 5.0          # units: a hem whose chord (closed: circumference) is below this
MIN_POINTS_PER_FOLD = 6   # sparse: fewer inlier points than this a fitted fold
GAP_FOLDS = 1.0           # gaps: a closed outline's gap wider than this many folds
GAP_FOLDS_OPEN = 3.0      # gaps: an open hem's gap wider than this many fold widths
CLOSED_GAP = 0.2          # looks_closed: ordered points ending this share of their extent away
OPEN_GAP = 0.92           # looks_open: ... or more than this share (closed fits)


# ----------------------------------------------------------------------- warnings


def _inliers(count: int, outliers) -> np.ndarray:
    """A mask of the points not among `outliers` (indices into the points)."""
    keep = np.ones(count, bool)
    idx = np.asarray(tuple(outliers), dtype=int)
    keep[idx[(idx >= -count) & (idx < count)]] = False
    return keep


def _length_scale(result, closed: bool) -> float:
    """The curve's length scale: the chord of an open curve, `2π·radius` of a closed one."""
    return 2 * math.pi * float(result.radius) if closed else float(result.chord)


def _cap_share(values) -> tuple[float, int]:
    """The share of `values` beyond `CAP_LEVEL` in absolute value, and their count."""
    v = np.abs(np.asarray(values, dtype=float).ravel())
    return (float(np.mean(v > CAP_LEVEL)) if v.size else 0.0), int(v.size)


def _warn_converged(result) -> list:
    if result.converged:
        return []
    return [f"not_converged: the solver did not converge ({result.message})."]


def _warn_at_bound(result) -> list:
    free = set(getattr(result, "unidentified", ()))
    names = tuple(name for name in result.at_bound if name not in free)
    if not names:
        return []
    values = ", ".join(f"{name} = {float(getattr(result, name)):.4f}" for name in names)
    return [f"at_bound: {values} ended at the end of the range [0, 1] (within 1e-3), where "
            f"no cloth is and the standard errors collapse."]


def _warn_caps(result, closed: bool) -> list:
    groups = []
    if result.turns_fitted:
        groups.append(("apex turns", result.draws.turn))
    if not closed:
        groups.append(("division shifts", result.draws.div))
    crowded = []
    for what, values in groups:
        share, count = _cap_share(values)
        if share > CAP_SHARE:
            crowded.append(f"{share:.0%} of the {count} fitted {what}")
    if not crowded:
        return []
    # One warning of both groups: a row's codes each once (the summary joins them).
    return [f"latents_at_cap: {' and '.join(crowded)} lie within {1 - CAP_LEVEL:.2f} of "
            f"their caps (uniform draws: 5 %); the jitter is absorbing a misfit."]


def _warn_no_folds(result, stats, closed: bool) -> list:
    height = float(getattr(result, "fold_height", math.nan))
    if not math.isfinite(height) or stats is None:
        return []
    noise = stats.noise if math.isfinite(stats.noise) else 0.0
    limit = max(FOLD_SIGMAS * noise, FOLD_FLOOR * _length_scale(result, closed))
    if height >= limit:
        return []
    return [f"no_folds: the fitted folds' height {height:.3g} is below {limit:.3g} "
            f"({FOLD_SIGMAS:g} × the target's own noise {noise:.3g}, or {FOLD_FLOOR:g} of its "
            f"length): the target shows no folds above its noise, and the fold count and "
            f"the shape parameters measure nothing."]


def _warn_scatter(result, stats, closed: bool) -> list:
    n = int(result.n)
    if stats is None or n < 1 or not math.isfinite(stats.rms):
        return []
    width = _length_scale(result, closed) / n
    if not stats.rms > MAX_SCATTER * width:
        return []
    return [f"scatter: the points lie {stats.rms:.3g} (rms) off the curve, {stats.rms / width:.2f} "
            f"of a fold's width {width:.3g} (more than {MAX_SCATTER:g}): a fold's two sides "
            f"stand within 4 rms of each other, so the points do not show the folds, and the "
            f"fold count and shape follow their scatter, not the cloth."]


def _warn_sparse(result, points: np.ndarray, outliers) -> list:
    """`sparse`: the inlier points a fold, a point clicked twice counted once, as the fit
    counts it (`problems._clicked_again`)."""
    from ._fit.problems import _clicked_again

    n = int(result.n)
    inliers = len(points) - len(tuple(outliers)) - int(np.sum(_clicked_again(points)))
    if n < 1 or not inliers < MIN_POINTS_PER_FOLD * n:
        return []
    return [f"sparse: {inliers} points for {n} folds ({inliers / n:.1f} a fold, fewer than "
            f"{MIN_POINTS_PER_FOLD}): too few to draw a fold's shape, so h, e1, k and f "
            f"follow where the points lie on each fold as much as the cloth; trace "
            f"{MIN_POINTS_PER_FOLD} points a fold or more."]


def _warn_units(result, closed: bool) -> list:
    length = _length_scale(result, closed)
    if not length < MIN_LENGTH:
        return []
    what = "base circumference" if closed else "chord"
    return [f"units: the hem spans {length:.3g} (its {what}), smaller than any cloth's hem "
            f"in cm, the units the fits take (the prior's weight and the warnings' floors "
            f"are lengths): give the hem in cm (or --scale, cm per unit)."]


def _warn_shape(points: np.ndarray, closed: bool, ordered: bool | None) -> list:
    """`looks_closed` (an open fit) or `looks_open` (a closed one), from where the ordered
    points end (`ordered` None: decided by the fits' spacing rule)."""
    if len(points) < 4:
        return []
    extent = float(np.linalg.norm(np.ptp(points, axis=0)))
    gap = float(np.linalg.norm(points[-1] - points[0]))
    wrong = gap > OPEN_GAP * extent if closed else gap < CLOSED_GAP * extent
    if not wrong:
        return []
    if ordered is None:
        from ._fit.targets import _looks_ordered   # the fits' own rule (scipy's KD-tree)

        ordered = _looks_ordered(points)
    if not ordered:
        return []
    where = f"the points end {gap:.3g} from where they begin, {gap / extent:.3g} of their extent"
    if closed:
        return [f"looks_open: {where} {extent:.3g}: they run from one end to the other like "
                f"an open hem's, which this closed fit (round a base circle) cannot follow; "
                f"an open hem is fitted as open (without --closed, fitkoch.fit_hem)."]
    return [f"looks_closed: {where} {extent:.3g}: they close on themselves, an outline round "
            f"a closed hem, which this open fit cannot follow; fit it as closed (--closed, "
            f"fitkoch.fit_closed)."]


def _warn_large(result, closed: bool) -> list:
    found = []
    if float(result.f) > MAX_TURN:
        found.append(f"the apex turns' amplitude f = {float(result.f):.3f} rad "
                     f"({math.degrees(float(result.f)):.0f}°) exceeds {MAX_TURN:g} rad, more "
                     f"than cloth folds turn")
    if not closed:
        width = float(result.chord) / int(result.n)
        if float(result.k) > MAX_SHIFT * width:
            found.append(f"the shifts' amplitude k = {float(result.k):.3g} exceeds "
                         f"{MAX_SHIFT:g} of the fold width chord/n = {width:.3g} "
                         f"({MAX_SHIFT * width:.3g})")
    if not found:
        return []
    return [f"large_turns: {'; '.join(found)}: the jitter is absorbing a misfit."]


def _warn_outliers(count: int, outliers) -> list:
    k = len(tuple(outliers))
    if k == 0:
        return []
    return [f"outliers: {k} points ({100 * k / max(count, 1):.1f} %) were treated as outliers "
            f"and left out."]


class _Stats(NamedTuple):
    rms: float      # of the residuals
    noise: float    # the target's own (`noise_estimate`)
    rho: float      # lag-1 autocorrelation of the residuals along the curve
    z: float        # runs test of their signs


def _residual_stats(result, points: np.ndarray, closed: bool) -> _Stats:
    """The statistics of the residuals of `points` (in curve order) that `misfit` tests."""
    curve = _closed_curve(np.asarray(result.curve, dtype=float).reshape(-1, 2), closed)
    position, residual, segment = _project(points, curve)
    order = np.argsort(position, kind="stable")
    r = residual[order]
    tangents = (curve[1:] - curve[:-1])[segment[order]]
    return _Stats(float(np.sqrt(np.mean(r**2))), noise_estimate(points[order], tangents, r),
                  lag1_autocorrelation(r), runs_z(r))


def _inlier_stats(result, points: np.ndarray, closed: bool, outliers) -> _Stats | None:
    """`_residual_stats` of the inlier points (`None` with fewer than 5): what `misfit` and
    `no_folds` and `scatter` tests, computed once."""
    keep = _inliers(len(points), outliers)
    return _residual_stats(result, points[keep], closed) if keep.sum() >= 5 else None


def _warn_misfit(result, s: _Stats | None, closed: bool) -> list:
    if s is None:
        return []
    noise = s.noise if math.isfinite(s.noise) else 0.0
    limit = MISFIT_RATIO * noise + MISFIT_FLOOR * _length_scale(result, closed)
    if s.rms > limit and (s.rho > MAX_AUTOCORRELATION or s.z < MIN_RUNS_Z):
        return [f"misfit: the residuals' rms {s.rms:.3g} exceeds {MISFIT_RATIO:g} × the "
                f"target's own noise {noise:.3g} plus a floor ({limit:.3g}), and they are "
                f"correlated along the curve (lag-1 autocorrelation {s.rho:.2f}, runs test "
                f"z = {s.z:.1f}): the curve does not follow the target."]
    return []


def fit_warnings(result, points, *, closed: bool | None = None, outliers=None,
                 ordered: bool | None = None, gaps=None) -> tuple[str, ...]:
    """Why a fit is not to be taken as a measurement of the cloth.

    **Arguments:**

    - `result`: a `FitResult`, or any object with its fields `n`, `k`, `f`, `chord`,
      `radius`, `converged`, `message`, `at_bound`, `turns_fitted`, `draws` (`div`,
      `turn`) and `curve` (in the frame of `points`); `unidentified` and the values of
      the names in `at_bound` where those are given.
    - `points`: `(N, 2)` the points fitted, in the input frame (the curve's).
    - `closed`: whether the fit is of a closed curve; `None` (the default): as the result
      says (a closed fit has a finite `radius`).
    - `outliers`: indices into `points` of the points the fit left out; they are left out
      of the residual statistics too. `None` (the default): the result's own `outliers`
      where it has them (a `FitResult` does), else none (`()` had been the default, and a
      fit's own points gave a list without its `outliers` warning).
    - `ordered`: whether `points` run in order along the curve, as the fit took them
      (`looks_closed`, `looks_open` look only at ordered points); `None`: decided from
      their spacing, as the fits decide it.
    - `gaps`: the shares of the turn round the centre (0..1) that a closed target's gaps
      hide (`ClosedTarget.gap_shares`), or the lengths of an open target's gaps over the
      fit's chord (`HemTarget.gap_lengths / chord`), for `gaps`; `None`: none.

    **Returns:** a tuple of warnings, each `"code: sentence"` (codes: see the module's
    documentation), in the order `not_converged`, `at_bound`, `latents_at_cap`,
    `large_turns`, `outliers`, `misfit`, `no_folds`, `scatter`, `sparse`, `units`,
    `looks_closed` or `looks_open`, `nodes`, `gaps`; `()` when all is well."""
    _require_fields(result, WARNING_FIELDS, "fit_warnings")
    from ._params import points_array

    points = points_array(points, "fit_warnings")
    if outliers is None:
        outliers = getattr(result, "outliers", ())
    closed = bool(np.isfinite(float(result.radius))) if closed is None else bool(closed)
    outliers = _checked_outliers(outliers, len(points))
    stats = _inlier_stats(result, points, closed, outliers)
    return tuple(_warn_converged(result) + _warn_at_bound(result) + _warn_caps(result, closed)
                 + _warn_large(result, closed) + _warn_outliers(len(points), outliers)
                 + _warn_misfit(result, stats, closed) + _warn_no_folds(result, stats, closed)
                 + _warn_scatter(result, stats, closed)
                 + _warn_sparse(result, points, outliers) + _warn_units(result, closed)
                 + _warn_shape(points, closed, ordered)
                 + _warn_nodes(result, points, closed, ordered)
                 + _warn_gaps(result, gaps, closed))


def _warn_nodes(result, points: np.ndarray, closed: bool, ordered: bool | None) -> list:
    """`nodes` (a closed fit): its `n/2` outward folds against the outline's own drape-test
    nodes (`drape_metrics` of the points, in order round the outline; `ordered` None:
    decided by the fits' spacing rule)."""
    if not closed:
        return []
    from ._image import _nodes_of

    if ordered is None:
        from ._fit.targets import _looks_ordered

        ordered = _looks_ordered(points)
    own = _nodes_of(points, ordered=ordered)
    if own is None or 2 * own == int(result.n):   # (None: too few points to count them)
        return []
    return [f"nodes: the fit has {int(result.n) // 2} outward folds (n = {result.n}) where the "
            f"outline shows {own} drape-test nodes: the fold count is not the one the outline "
            f"shows (folds too faint or too crowded to count, or points too few for them); a "
            f"silhouette's fit tries the outline's own count first (--count nodes for a point "
            f"file)."]


def _warn_gaps(result, gaps, closed: bool) -> list:
    """`gaps`: a closed outline's gap wider than a fold, an open hem's wider than
    `GAP_FOLDS_OPEN` fold widths (`gaps`: the shares of the turn round the centre that a
    closed outline's gaps hide, or an open hem's gap lengths over the fit's chord)."""
    if gaps is None or len(gaps) == 0:
        return []
    share = np.asarray(gaps, float).reshape(-1)
    widest = float(share.max()) * int(result.n)
    if not closed:
        if widest <= GAP_FOLDS_OPEN:
            return []
        return [f"gaps: the hem misses a stretch {widest:.2g} fold widths long ({share.size} "
                f"gap{'s' if share.size > 1 else ''} over {float(share.sum()):.0%} of the "
                f"chord): the folds there are not seen, so the fold count and the jitter are "
                f"partly the model's guess (two hems side by side are read as one)."]
    if widest <= GAP_FOLDS:
        return []
    return [f"gaps: the outline misses {float(share.sum()):.0%} of the turn round its centre "
            f"({share.size} gap{'s' if share.size > 1 else ''}, the widest {widest:.2g} fold "
            f"widths): the folds there are not seen, and a closed fit spaces its folds "
            f"freely, so the fold count and the jitter are partly the model's guess, not the "
            f"cloth's."]


# The fields of a `FitResult` that `fit_warnings` reads.
WARNING_FIELDS = ("n", "k", "f", "chord", "radius", "converged", "message", "at_bound",
                  "turns_fitted", "draws", "curve")


def _checked_outliers(outliers, count: int) -> tuple:
    """`outliers` as distinct indices into `count` points, or a `ParameterError` naming
    one that is not (it was counted among the outliers, and its point never existed)."""
    from ._params import checked_indices

    return tuple(sorted({int(i) for i in checked_indices(outliers, count, "outliers",
                                                          "outlier index")}))
