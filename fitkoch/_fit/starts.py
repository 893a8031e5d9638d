"""Starting points: the grid of `(h, e1)` starts (both fold-1 sides of an open curve) for
each fold count, costed in one batch, the best kept (`_chosen_starts`); a closed curve's
folds start on the target's own nodes (`_node_start`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .batch import _costs_call, _finite, _start_costs
from .coords import _Spec, _thetas
from .problems import _per, _shared, _take
from .sampling import _sampling_args
from .targets import ClosedTarget

# The starting grid: each candidate's solves start from the best few of these (h, e1), both
# fold-1 sides for open curves, judged by the cost of regular folds (one batched evaluation).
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
        """The `_costs` call of every start of the grid."""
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
    chosen = np.concatenate([
        np.flatnonzero(m == k)[np.argsort(cost[m == k], kind="stable")[:keep]]
        for k in dict.fromkeys(m.tolist())])
    return (*grid.starts(chosen), m[chosen])


MAX_RATIO = 100.0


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
    # at most MAX_RATIO: a target far longer than its chord (no hem) still gets a finite
    # start (the fabric's coordinate is log(expm1(ratio - 1)))
    return min(MAX_RATIO, max(1.02, (float(fabric) if fabric is not None else length) / base))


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
    from .._image import peak_prominences, radius_profile

    ang, prof, _ = radius_profile(resampled * np.array([1.0, -1.0]), centre=np.zeros(2))
    bins = prof.size
    peaks, prominences, _, _ = peak_prominences(np.concatenate([prof, prof, prof]))
    mid = (peaks >= bins) & (peaks < 2 * bins)
    order = np.argsort(prominences[mid])[::-1]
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
