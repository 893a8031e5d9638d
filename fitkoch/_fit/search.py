"""The fold count: candidates fitted with the apex turns held at zero (`_stage_one`, by
capacity class), chosen by BIC (`fold_search`), with an early stop once a count is
decisive; the count as a fitted real number (`relaxed_fold_search`); the cost over a grid
of `h` and `e1` (`loss_landscape`).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _traced
from .._params import ParameterError, _integral
from .batch import FitError, _finite, _require_x64, _solve, _solve_call, _start_costs
from .coords import _Spec, _folds, _free_params, _thetas
from .options import FitOptions, _checked
from .problems import _per, _point_rows, _shared, _take
from .residuals import _data_count
from .sampling import _sampling_args
from .starts import GRID, _chosen_starts, _fabric_ratio, _grid, _node_phase
from .targets import ClosedTarget, HemTarget

__all__ = ["fold_search", "relaxed_fold_search", "loss_landscape"]

BLOCK = 8               # capacities are multiples of this many folds (`_capacity`)
STAGE_ONE_SAMPLES = 64  # arc-length samples of a target in the fold search
# Steps of each stage-one solve (the fold search). No search solve converges within them;
# more chose the same counts (docs/design.md).
STAGE_ONE_STEPS = 20
# The early stop of a fold search (`decisive`): a count is decisive when its BIC is lower
# than every other fitted count's by at least this much, and both of its neighbours in the
# candidate list have been fitted. 20 is a Bayes factor of e^10; why it suffices:
# docs/design.md. A count that is not decisive only makes the search go on.
DECISIVE = 20.0


def _capacity(n: int) -> int:
    """The fold capacity of a fit: `n` rounded up to a multiple of `BLOCK`, so that fits of
    nearby fold counts share compiled code (the padded folds have zero size, but each costs
    as much as a real one, so the blocks are small: docs/design.md)."""
    return BLOCK * -(-int(n) // BLOCK)


def _criterion(rss, n_data_points: int, p: int) -> float:
    """BIC of a Gaussian residual model: `N·log(RSS/N) + p·log(N)`, `N` data points."""
    m = n_data_points
    return m * math.log(max(float(rss), 1e-300) / m) + p * math.log(m)


def _counted(shared, spec: _Spec, distinct: int) -> float:
    """The data count `N` of the criteria (BIC: the fold count, the turns held or fitted;
    `posterior`'s test of the shifts). A nearest-point fit has as many forward rows as the
    target's points resampled evenly along its polyline, and as many model samples back
    to it, and a target of as many `distinct` points as rows or more counts them all. A
    target of fewer counts its points, not its rows: a sparse target's own points padded
    to the rows (`problems._sparse_points`: a point clicked twice once; its rows back
    weighted by `sqrt(points / rows)`, and counted so), an unordered one padded with
    repeats (its rows back count in full). Counted as rows, 80 points were 256 data, and
    the criterion fitted apex turns of 0.55 ± 0.22 rad to a jitter-free hem traced with 8
    points a fold. Arc-length fits count every row."""
    n_pts = _data_count(shared, spec) // 2
    if spec.loss != "chamfer":
        return n_pts
    rows = int(shared["points"].shape[-2])
    held = _point_rows(shared)
    points = min(distinct, held)
    if points >= rows:
        return n_pts
    return points + (n_pts - rows) * held / rows


def _candidates(closed: bool, n_range) -> list[int]:
    """The fold counts of `n_range` (inclusive; even ones for a closed curve), checked."""
    if isinstance(n_range, (str, bytes)) or not hasattr(n_range, "__len__") or len(
            n_range) != 2:
        # `n_range=8` had been "TypeError: 'int' object is not iterable"
        raise ParameterError(f"n_range = {n_range!r} must be a pair (low, high) of fold "
                             "counts; give n for one count")
    if any(isinstance(v, bool) or not (isinstance(v, (int, np.integer)) or
                                       (isinstance(v, float) and v.is_integer()))
           for v in n_range):
        # (2.5, 10) had been read as (2, 10)
        raise ParameterError(f"n_range = {tuple(n_range)} must be two whole numbers")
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


def _check_n(n, closed: bool) -> int:
    """A given fold count, checked (an even one >= 4 for a closed curve); a 0-d integer
    array is a count (`jnp.array(8)`, which `KochParams` takes, had been refused)."""
    if _integral(n):
        n = int(n)
    if closed:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4 or n % 2:
            raise ParameterError(f"n = {n!r} must be an even integer >= 4 for a closed curve")
    elif isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"n = {n!r} must be an integer >= 1")
    return int(n)


def _stage_one(target, ns, *, fabric, loss, prior, samples, keep, solver, max_steps,
               enough=None, ends_free=False, also=None, together: int = 1,
               options: FitOptions):
    """Fit fold counts `ns` with the apex turns held at zero: `h`, `e1`, the shifts (and a
    closed curve's size and place) settle the folds' shape before turns can absorb noise.
    The counts are solved together by capacity class (`_capacity`), one batched solve per
    class: a count padded to a larger capacity gives the same fit (the padded folds have
    zero size) at a cost that grows with the capacity. The classes are solved in ascending
    order; `enough(spec, shared, solved)`, where given, is asked after each class whether
    the counts solved so far settle the search, and the classes left are then not solved
    (nor compiled); `together`: how many classes are solved before it is first asked (a
    search that cannot stop sooner): their counts are solved as one class, the largest of
    them. Without `enough` every count is solved in one class, the largest.
    `also(grid)`, where given, returns more program calls to compile with the first class's
    (from its `_Grid`): the programs of the fit that will follow, traced and compiled while
    the search's compile. Every solve runs with `options`.
    **Returns:** `(spec, shared data, {n: best solve})`, `spec` that of the largest class
    solved (the classes differ in capacity alone), the solves of the counts solved."""
    closed = isinstance(target, ClosedTarget)
    caps = sorted({_capacity(m) for m in ns})
    if enough is None:
        together = len(caps)
    if together > 1:
        # Classes solved anyway (every class without `enough`, the first `together` with
        # it): their counts in one class, the largest of them. The same fits (padded folds
        # have zero size), one pair of programs to trace and compile instead of one per
        # class (a drape test's five counts span two; a free-ended hem's first classes
        # are 2-8 and 9-16), for the smaller counts solved at the larger capacity.
        caps = caps[min(together, len(caps)) - 1:]
    member = lambda m: min(c for c in caps if c >= m)   # noqa: E731  (m's class)
    ends_free = ends_free and not closed
    specs = [_Spec(capacity=cap, samples=samples,
                   loss="chamfer" if closed or ends_free else loss,
                   fabric_free=fabric is None, turns=0, closed=closed, solver=solver,
                   polyline=target.ordered or closed, ends_free=ends_free, options=options)
             for cap in caps]
    shared = _shared(target, specs[0], fabric, prior)   # the same for every capacity
    grids = {}

    def grid(i):   # class i's grid, made when first needed (a search may stop before it)
        if i not in grids:
            grids[i] = _grid(target, specs[i], [m for m in ns if member(m) == caps[i]],
                             fabric, prior, shared)
        return grids[i]

    # Each class's two programs, compiled ahead where no other process is compiling them:
    # the solves first, as they take two to three times as long to compile as the costs, so
    # that workers side by side end their share at about the same time. A search that may
    # stop early compiles one class at a time, as it reaches it; where another process holds
    # one of that class's programs, the next class's are compiled meanwhile.
    def calls(i):
        if i >= len(caps):
            return []
        g = grid(i)
        return [_solve_call(*g.starts(g.first(keep)), g.shared, g.spec, max_steps),
                g.costs_call()]

    solved = {}
    for i, spec in enumerate(specs):
        extra = also(grid(i)) if also is not None and i == 0 else []
        _traced.ahead(calls(i) + extra, spare=lambda i=i: calls(i + 1))
        thetas, per, labels = _chosen_starts(grid(i), keep)
        solved.update(_solve(thetas, per, shared, spec, max_steps, labels=labels))
        if enough is not None and enough(spec, shared, solved):
            break
    return spec, shared, {m: solved[m] for m in ns if m in solved}


def fold_search(target, *, fabric=None, n_range=(2, 24), loss: str = "arclength",
                prior: float = 0.05, max_steps: int = STAGE_ONE_STEPS,
                samples: int = STAGE_ONE_SAMPLES, keep: int = 1,
                solver: str = "lm", decisive: float | None = None, whole: bool = True,
                options: FitOptions | None = None):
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
    `fit_hem` does by default); `options`, a `FitOptions` (default: its defaults); the
    rest as in `fit_hem`.

    **Returns:** `(n, table, solution)`: the chosen count; for each candidate fitted its BIC
    and RSS; the chosen candidate's best solve (the start of the full fit)."""
    _require_x64("fold_search")
    if not isinstance(target, (HemTarget, ClosedTarget)):
        raise ParameterError(f"fold_search needs a prepared target, not {type(target).__name__}:"
                             " prepare_target(points) for an open hem, "
                             "prepare_closed_target(points) for a closed one")
    n, table, solved = _fold_search(target, fabric=fabric, n_range=n_range, loss=loss,
                                    prior=prior, max_steps=max_steps, samples=samples,
                                    keep=keep, solver=solver, decisive=decisive,
                                    ends_free=not whole, options=_checked(options))
    return n, table, solved[n]


def _bic_table(solved, spec: _Spec, shared, distinct: int) -> dict:
    """`{n: {"bic", "rss"}}` of the solves with a finite cost (`distinct`: the target's
    points, `_counted`)."""
    n_pts = _counted(shared, spec, distinct)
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
    """`decisive` is a BIC margin >= 0 or None."""
    if decisive is not None and not (isinstance(decisive, (int, float))
                                     and math.isfinite(decisive) and decisive >= 0):
        raise ParameterError(f"decisive = {decisive!r}; give a BIC margin >= 0 or None")


def _fold_search(target, *, fabric, n_range, loss, prior, max_steps=STAGE_ONE_STEPS,
                 samples=STAGE_ONE_SAMPLES, keep=1, solver="lm", decisive=None,
                 ends_free=False, also=None, options: FitOptions):
    """`fold_search`, returning every fitted candidate's solve (`{n: _Solved}`) in place of
    the chosen one's; `also(ns, grid)`: as `_stage_one`'s `also`, with the candidates."""
    _check_decisive(decisive)
    ns = _candidates(isinstance(target, ClosedTarget), n_range)

    def enough(spec, shared, solved):
        table = _bic_table(solved, spec, shared, int(target.points.shape[0]))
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
                                      ends_free=ends_free, options=options,
                                      also=None if also is None else
                                      lambda grid: also(ns, grid),
                                      # free ends: the class after the best count's is
                                      # fitted too, so never fewer than two classes
                                      together=2 if ends_free and decisive is not None else 1)
    table = _bic_table(solved, spec, shared, int(target.points.shape[0]))
    if not table:
        raise FitError("the fold-count search failed for every candidate (non-finite residuals)")
    n = min(table, key=lambda m: table[m]["bic"])
    return n, table, solved


def relaxed_fold_search(target, *, fabric=None, n_range=(2, 24), loss: str = "arclength",
                        prior: float = 0.05, starts=(0.2, 0.5, 0.8), max_steps: int = 120,
                        samples: int = STAGE_ONE_SAMPLES, solver: str = "lm",
                        options: FitOptions | None = None):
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
    _require_x64("relaxed_fold_search")
    if isinstance(target, ClosedTarget):
        raise ParameterError("the relaxed fold count covers open curves; use fold_search")
    lo, hi = (float(v) for v in n_range)
    if not 1 <= lo < hi:
        raise ParameterError(f"n_range = {tuple(n_range)} must satisfy 1 <= low < high")
    spec = _Spec(capacity=_capacity(math.ceil(hi)), samples=samples, loss=loss,
                 fabric_free=fabric is None, turns=0, relaxed=True, solver=solver,
                 polyline=target.ordered, options=_checked(options))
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
                   samples: int = STAGE_ONE_SAMPLES, sign: float | None = None,
                   options: FitOptions | None = None):
    """The fit's cost (sum of squared residuals) over a grid of `h` and `e1` with regular
    folds (latents zero), at fold count `n` and the given fabric length (or the target's own
    length when `None`); one batched evaluation (with the residuals of `options`).

    **Returns:** `(cost, sign)`: `cost` of shape `(len(h), len(e1))`, and the side of fold 1
    used (the better one at the grid's best point unless `sign` is given)."""
    _require_x64("loss_landscape")
    closed = isinstance(target, ClosedTarget)
    n = _check_n(n, closed)
    hs, es = (np.asarray(v, dtype=float).ravel() for v in (h, e1))
    if hs.size == 0 or es.size == 0 or not (np.all((hs > 0) & (hs < 1)) and
                                            np.all((es > 0) & (es < 1))):
        raise ParameterError("h and e1 must be non-empty grids inside (0, 1): the fit "
                             "works in their logits, which 0 and 1 have not (take 1e-6 "
                             "for e1 = 0)")
    spec = _Spec(capacity=_capacity(n), samples=samples,
                 loss="chamfer" if closed else loss, fabric_free=fabric is None, turns=0,
                 closed=closed, polyline=target.ordered or closed, options=_checked(options))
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
