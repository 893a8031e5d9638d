"""The staged fit at a given fold count (`_fit_fixed`): turns held at zero, turns freed,
the final residuals, BIC between the two; and the fitted prior (empirical Bayes rounds).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .. import _traced
from .._koch import FREE_DEPTH
from .batch import CHUNK, STATIONARY, FitError, _Solved, _solve, _solve_call, _solve_until
from .coords import F_CAP, _Spec, _chord, _folds, _free_params, _resize, _shift_scale
from .density import _flat, _flat_codes, _marginal_args, _setup, _turn_scale
from .options import FitOptions
from .problems import _one, _per, _shared, _take
from .report import FitResult, _covariance, _jacobians, _result
from .search import (STAGE_ONE_SAMPLES, STAGE_ONE_STEPS, _capacity, _counted, _criterion,
                     _stage_one)
from .targets import ClosedTarget

MIDDLE_STEPS = 60       # steps of the arc-length solve with the turns freed (stage 2)
# The smallest capacity of a fit at a given fold count (the fold search keeps `_capacity`):
# one compiled class then serves every count up to 16, where classes of 8 and 16 both had to
# be compiled for a set of hems with counts on both sides of 8 (docs/design.md).
FIT_CAPACITY = 16
PRIOR_ROUNDS = 4        # EM rounds of a fitted prior, at most ...
PRIOR_SETTLED = 0.01    # ... until no weight changes by more than this fraction
HELD_MARGIN = 4.0       # the held solve is skipped where holding the turns would cost this many
                        # times what the criterion allows (`_held_cannot_win`)


def _fit_fixed(target, n: int, fabric, *, loss: str, prior: float, max_steps: int,
               samples: int, polish: bool, seed: _Solved | None, solver: str,
               criterion: dict, settle=(CHUNK, STATIONARY),
               fitted_prior: bool = False, ends_free: bool = False,
               options: FitOptions) -> FitResult:
    """The staged fit at a given fold count (at capacity `FIT_CAPACITY` at least).

    1. `_stage_one`, the apex turns held at zero, from the best grid starts (unless the fold
       search already did it: `seed`);
    2. open curves fitted by arc length: the turns freed, a few steps by arc length;
    3. two fits, one after the other, with the final residuals (nearest-point when `polish`, and
       always for closed curves): the turns fitted from stage 2, and the turns held at zero
       from stage 1 (unless the first shows that the criterion could not choose it:
       `_held_cannot_win`). BIC chooses between them, so turns are fitted where they stand
       above the noise; where they do not, they would only absorb noise and pull `h` away.
    4. with `fitted_prior`, the chosen solve again with the prior's scales set to the
       amplitudes it implies (`_refit_fitted_prior`).

    Every solve runs with `options`."""
    if seed is None:
        _, _, solved = _stage_one(target, [n], fabric=fabric, loss=loss, prior=prior,
                                  samples=STAGE_ONE_SAMPLES, keep=3, solver=solver,
                                  max_steps=STAGE_ONE_STEPS, ends_free=ends_free,
                                  options=options)
        seed = solved[n]
    plan = _plan(target, n, fabric, seed.theta, float(seed.args["sign"]), loss=loss,
                 prior=prior, samples=samples, polish=polish, solver=solver, settle=settle,
                 ends_free=ends_free, options=options)
    spec, final, per, shared, shared_middle = (plan.spec, plan.final, plan.per, plan.shared,
                                               plan.shared_middle)
    held = free = plan.held
    middle = shared_middle is not None
    _traced.ahead(plan.calls)
    if middle:
        turned = _solve(_one(free), per[1], shared_middle, spec, MIDDLE_STEPS)[0]
        if np.isfinite(turned.cost):
            free = turned.theta
    spec = final
    distinct = int(target.points.shape[0])
    n_pts = _counted(shared, spec, distinct)

    def solve(on, theta):
        # One after the other, not side by side under vmap, so that each stops when it has
        # converged; both are the same compiled problem (`turns_on` is data).
        return _solve_until(_one(theta), per[on], shared, spec, max_steps, labels=[0],
                            chunk=settle[0], stationary=settle[1])[0]

    solved = {1: solve(1, free)}
    covariance = None
    if np.isfinite(solved[1].cost):
        covariance = _covariance(solved[1].theta, solved[1].args, spec, solved[1].rss, distinct)
    # The held solve is skipped where the criterion could not choose it (`_held_cannot_win`);
    # the two solves are independent (each from its own start), so nothing else changes.
    if covariance is None or not _held_cannot_win(covariance, solved[1], n, spec, n_pts):
        solved[0] = solve(0, held)
    bic = {on: _criterion(s.rss, n_pts, _free_params(n, spec._replace(turns=3 * on)))
           for on, s in solved.items() if np.isfinite(s.cost)}
    if not bic:
        raise FitError("the fit failed (non-finite residuals)")
    on = min(bic, key=bic.get)
    best = solved[on]
    if fitted_prior:
        best = _refit_fitted_prior(target, best, per[on], shared, spec, max_steps, settle)
    # where the criterion held the turns, the solve that fitted them bounds `f` (`f_upper`)
    f_upper = _turns_bound(solved[1], spec, distinct) if on == 0 else math.nan
    return _result(target, best, spec, n, criterion, f_upper=f_upper,
                   covariance=covariance if best is solved[1] else None)


def _held_cannot_win(c, free: _Solved, n: int, spec: _Spec, n_pts: float) -> bool:
    """Whether the criterion could not hold the turns at zero, so that the held solve need
    not be made. BIC holds them only where the held fit's data RSS stays below
    `T·RSS_free`, `T = exp(Δp·log N / N)` (`Δp` the turns' parameters, `N` the data
    points). Holding them costs about `W = t̂ᵀ S t̂` at least (the Wald statistic: `t̂` the
    fitted turns' coordinates, `S` the Schur complement of their block of `JᵀJ` at the
    turns-fitted solution, `c.J`, the other coordinates re-optimised; the turns' own prior
    rows, which holding them removes, left out). The held solve is skipped where
    `W / RSS_free > HELD_MARGIN·(T − 1)`. On the 252 final fits of the 240 real drape tests
    `W` was 0.14–2.5 times the actual rise of the RSS, and the held fits that the criterion
    chose stood at most 1.8 times `T − 1` by it: the margin skipped 97 of the held solves,
    none that the criterion would have chosen."""
    J = np.asarray(c.J)
    flat, turn = _flat(free.theta), _flat_codes(free.theta, {"turn": 1}) == 1
    live = np.any(J != 0, axis=0)
    t, o = turn & live, ~turn & live
    if not t.any() or not free.rss > 0:
        return False
    jt, jo = J[:, t], J[:, o]
    # the turns' block of the inverse of JᵀJ, inverted: jtᵀjt − jtᵀjo (joᵀjo)⁺ joᵀjt
    cross = jt.T @ jo
    schur = jt.T @ jt - cross @ np.linalg.pinv(jo.T @ jo, rcond=1e-12) @ cross.T
    x = flat[t]
    wald = float(x @ schur @ x)
    dp = _free_params(n, spec._replace(turns=3)) - _free_params(n, spec._replace(turns=0))
    threshold = math.exp(dp * math.log(n_pts) / n_pts)
    return wald / free.rss > HELD_MARGIN * (threshold - 1)


class _Plan(NamedTuple):
    """What a staged fit at a count solves (`_plan`): its specs, problems and the programs
    it calls."""

    spec: _Spec           # of the middle solve (the fit's capacity, all turns)
    final: _Spec          # of the final solves
    held: dict            # the start, carried to the fit's capacity
    per: dict             # {0: turns held, 1: turns fitted}
    shared: dict          # the final solves' shared data
    shared_middle: dict | None   # the middle solve's (None: no middle solve)
    calls: list           # the programs it calls, `(program, args, static)`, in order


def _plan(target, n: int, fabric, theta, sign: float, *, loss, prior, samples, polish,
          solver, settle, ends_free, options) -> _Plan:
    """The problems of `_fit_fixed` at count `n` from the stage-one coordinates `theta`
    and fold 1's side `sign`: only their shapes shape the programs (`calls`), so any start
    of the fold search's grid gives the programs of the fit that will follow it."""
    closed = isinstance(target, ClosedTarget)
    ends_free = ends_free and not closed
    dt = np.dtype(target.resampled.dtype)
    spec = _Spec(capacity=max(_capacity(n), FIT_CAPACITY), samples=samples,
                 loss="chamfer" if closed or ends_free else loss,
                 fabric_free=fabric is None, turns=2**FREE_DEPTH - 1, closed=closed,
                 solver=solver, polyline=target.ordered or closed, ends_free=ends_free,
                 options=options)
    held = _resize(theta, spec)
    per = {on: _per(spec, [n], [sign], dt, turns_on=float(on)) for on in (0, 1)}
    middle = spec.loss == "arclength"
    final = spec._replace(loss="chamfer") if middle and polish else spec
    shared = _shared(target, final, fabric, prior)
    # The programs this fit calls, compiled ahead where no other process is compiling them:
    # the middle solve, the final solves (one program: `turns_on` is data), the Jacobians.
    calls = [_solve_call(_one(held), per[0], shared, final, settle[0]),
             (_jacobians, (held, {**shared, **_take(per[0], 0)}), dict(spec=final))]
    shared_middle = None
    if middle:
        shared_middle = _shared(target, spec, fabric, prior)
        calls.insert(0, _solve_call(_one(held), per[1], shared_middle, spec, MIDDLE_STEPS))
    return _Plan(spec, final, held, per, shared, shared_middle, calls)


def _turns_bound(free: _Solved, spec: _Spec, distinct: int) -> float:
    """A 90 % upper limit of `f` where the criterion held the turns: `√3·τ`, `τ` the
    `TAU_QUANTILE` quantile of the turns' scale's marginal posterior (`density._turn_scale`,
    as `posterior` bounds held turns), linearised at `free`, the solve with the turns
    fitted, at most the cap `F_CAP`; NaN where that solve failed. (The turns-free fit's own
    `f` plus 1.28 of its standard error, tried first, ran to the cap on 41 of the 70 held
    fits of `benchmarks/posterior.py`'s 100 hems: its turns take up noise.)"""
    if not np.isfinite(free.cost):
        return math.nan
    args = _marginal_args(free.args)
    c = _covariance(free.theta, args, spec, free.rss, distinct)   # one Jacobian serves both
    setup = _setup(free.theta, args, spec, SimpleNamespace(points_count=distinct, rss=free.rss),
                   free_turns=True, covariance=c)
    tau = _turn_scale(c.J, c.r, setup, _flat(free.theta))
    return float(min(math.sqrt(3) * tau, F_CAP))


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
