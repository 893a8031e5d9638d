"""The posterior of a fit: NUTS draws (BlackJAX) of the fit coordinates and the noise scale
at the chosen fold count, on the same model and likelihood as the least-squares fit, and the
fold count's probabilities from the search's criterion.

The density, in the coordinates `x` that the fit moves (the padded folds' latents and, where
the criterion held the turns, the turns are left at the solution: the data do not see them),
with the noise `σ` a parameter:

    log p(x, σ) = −N·log σ − share·Σ r_data(x)² / (2σ²) − Σ r_prior(x)² / (2σ̂²) − log σ
                  + log |det ∂(natural)/∂x|

`r_data` are the rows the Gauss–Newton covariance counts as data (all arc-length rows; of the
nearest-point residuals, the target's points to the model, `share` = distinct points over
rows, as in `report._covariance`: the rows from the model back to the target measure the same
noise again), `N` as many independent numbers (a nearest-point residual is one number across
its segment), `r_prior` the latents' prior of the fit (for `prior="fitted"` its scales are the
fitted amplitudes `k` and `f`: an empirical-Bayes prior), held at the fit's noise `σ̂`, and
`1/σ` Jeffreys' prior.

The last term makes the prior a density of the model's own quantities rather than of the
fit's unbounded coordinates (`prior="natural"`, the default): `h` and `e1` uniform on (0, 1),
the bounded standard draws (an open curve's shifts, every turn) uniform on [−1, 1] as the paper draws them,
times the fit's Gaussian, and the fabric's ratio to the chord uniform above 1. Without it a
flat density in `tanh`'s coordinate is `1/(1 − ξ²)` in the draw `ξ`, which piles the mass of a
turn that the data see weakly against its cap and leaves only the fit's weak leash on the
coordinate to hold it: the chains met a funnel there (split R-hat up to 2.1 and some 200
divergences on real drapes with `prior="coordinates"`, the density before this term,
docs/benchmarks.md). So the least-squares solution is a good
start, not exactly this density's mode.

The draws start from the least-squares solution; the mass matrix is the Gauss–Newton covariance
(the Laplace approximation), so that NUTS sees a nearly round density and takes few steps
(some 8 leapfrogs a draw); the warm-up tunes only the step size (dual averaging): a dense
matrix estimated afresh from a few hundred warm-up draws was worse than Laplace's (R-hat
1.1-1.5 against 1.00-1.02 on the same hem).

A fitted prior (`prior="fitted"` in the fit: its scales are the amplitudes `k` and `f`, set
by empirical Bayes) has its scales sampled too (`hierarchical`): a log-scale `u` per kind of
latent (shifts, turns) divides the prior's weights by `exp(u)`, each of the `m` latents
under it adds its Gaussian normaliser `−u`, and the scale is uniform, `+u`. With the scale
held at the fit's, an amplitude's interval was the spread of the draws' rms about that one
scale and left out how uncertain the scale itself is. A scale is sampled only where the
data measure its amplitude (the shifts pass the criterion, the turns are fitted): an
amplitude they only bound would shrink towards 0 with its latents, a funnel that NUTS does
not cross (108 divergences on a jitter-free hem), and it is an upper limit anyway.

`spread` > 0 starts every chain but the first from its own local mode (a draw of the
Laplace approximation `spread` times as wide, refined by Newton's steps, with that mode's
own metric); `Posterior.modes` has each start's log-density and Laplace log-evidence. On a
real drape (18 folds) the displaced starts reached modes far below the first in density
(by 500 to 26,000 in log p), so it is not the default: a real drape's chains from one
mode drift apart by themselves (`benchmarks/posterior_redrape.py`).

Jitter that the data do not see is bounded, not measured (`Posterior.upper_limits`): where
the fit's criterion held the turns, or would not keep the shifts, the amplitude's interval is
`[0, U]` (the 90 % quantile of its draws with the jitter free), since an amplitude
`sqrt(3)·rms` is positive in every draw and a central interval could never hold a jitter of
0, and the held model's `f = 0` would claim more than the data say.

BlackJAX rather than NumPyro: the density is a plain function of an array (the model is
fitkoch's own residual function, not a probabilistic program), and BlackJAX takes exactly
that, with no model language in between.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .coords import _unpack
from .residuals import FIXED_PRIOR, _data_count, _residuals
from .report import CLOSED_ONLY, REPORTED, _covariance, _reported

__all__ = ["Posterior", "posterior", "fold_probabilities"]

RHAT_LIMIT = 1.05   # a quantity whose split R-hat exceeds this has not mixed ...
ESS_LIMIT = 100     # ... nor one with fewer effective draws than this
LEVEL = 0.9         # the central interval reported
# NUTS trees of at most 2**7 leapfrog steps: with the Laplace metric a draw takes some 8, and
# the cap keeps the adaptation's first, too long steps from costing a thousand each.
MAX_DOUBLINGS = 7
TARGET_ACCEPTANCE = 0.8   # the warm-up tunes the step size to this mean acceptance ...
INITIAL_STEP = 0.3        # ... from this step (in units of the Laplace metric)
# How each fit coordinate maps to a bounded quantity, for the prior's Jacobian (`_kinds`).
_FLAT, _UNIT, _DRAW, _RATIO = 0, 1, 2, 3
SCALES = 2   # the prior's log-scales in the chain (shifts, turns), sampled where fitted


class Posterior(NamedTuple):
    """Posterior draws of a fit and their summary (`posterior`).

    - `draws`: each reported quantity (`h`, `e1`, `fabric`, `k`, `f`, `radius`,
      `fold_height`, `second_level`, `excess_cv` (closed), and `sigma`, the noise scale),
      `(chains, draws)`.
    - `summary`: per quantity `{"median", "lo", "hi"}`, the central `LEVEL` (90 %) interval.
    - `rhat`, `ess`: split R-hat and effective sample size per quantity.
    - `n_probabilities`: the fold count's probabilities from the search's BIC
      (`fold_probabilities`; `{n: 1.0}` when `n` was given).
    - `divergences`: divergent transitions; `seconds`: the sampling's time (compilation
      included); `warnings`: `"code: text"` where the draws are not to be trusted
      (`rhat`, `ess`, `divergences`).
    - `modes`: per chain, its start's `log_density` and Laplace `log_evidence` (the chains
      share one start unless `spread` > 0).
    - `identified`: the quantities that the data determine (the fabric length free: the fold
      height and `(1 − e1)·h`, not `h`, `e1` and the fabric, which trade along a ridge).
    - `upper_limits`: the amplitudes that the data bound rather than measure, `{name: U}`:
      `f` where the fit's criterion held the turns at zero (they do not stand above the
      noise; `U` is the `LEVEL` quantile of `f` with the turns free, and `f`'s draws are the
      held model's zeros), `k` where the shifts would not pass that criterion
      (`_shifts_detected`; `U` from its own draws). Their summary is `[0, U]`: an amplitude
      is positive in every draw, so a central interval could never hold a jitter of 0."""

    draws: dict
    summary: dict
    rhat: dict
    ess: dict
    n_probabilities: dict
    divergences: int
    seconds: float
    warnings: tuple
    identified: tuple
    upper_limits: dict
    modes: tuple = ()


def fold_probabilities(criterion: dict) -> dict:
    """The fold count's probabilities from BIC values `{n: bic}`: `exp(−BIC/2)` normalised
    (BIC approximates `−2 log` of each count's evidence)."""
    if not criterion:
        return {}
    best = min(criterion.values())
    w = {int(m): math.exp(-(b - best) / 2) for m, b in criterion.items()}
    total = sum(w.values())
    return {m: v / total for m, v in sorted(w.items())}


def posterior(result, *, draws: int = 1000, chains: int = 4, warmup: int = 200,
              seed: int = 0, prior: str = "natural", spread: float = 0.0,
              hierarchical: bool = True) -> Posterior:
    """Sample the posterior of a fit (`fit_hem` or `fit_closed`'s result) at its fold count.

    **Arguments:** `result`, a `FitResult`; `draws` in all, over `chains` chains (started from
    the least-squares solution, each with its own `warmup` adaptation steps); `seed`;
    `prior`: `"natural"`, the prior a density of the model's quantities (`h`, `e1` and the
    bounded draws uniform, module docstring), or `"coordinates"`, flat in the fit's
    coordinates (the density before 2026-12-23, kept for comparison); `spread`: 0, every
    chain from the density's mode, or > 0, chains but the first from displaced starts;
    `hierarchical`: a fitted prior's scales sampled where the data measure the amplitudes
    (module docstring), or held at the fit's (`False`, the density before 2026-12-23).

    **Returns:** a `Posterior`."""
    from .._params import ParameterError

    if result.solution is None:
        raise ParameterError("this result carries no solution to sample from (a fit's own "
                             "FitResult is needed)")
    for name, v, least in (("draws", draws, 1), ("chains", chains, 1), ("warmup", warmup, 10)):
        if isinstance(v, bool) or not isinstance(v, int) or v < least:
            raise ParameterError(f"{name} = {v!r} must be an integer >= {least}")
    if prior not in ("natural", "coordinates"):
        raise ParameterError(f"prior = {prior!r} must be 'natural' or 'coordinates'")
    t0 = time.perf_counter()
    theta, args, spec = result.solution
    args = jax.tree_util.tree_map(jnp.asarray, args)   # the solve's data, as the programs see it
    keys = jax.random.split(jax.random.key(seed), chains)
    shifts_seen = _shifts_detected(theta, args, spec, result)
    # A fitted prior's scale is sampled where the data measure its amplitude (an amplitude
    # they only bound keeps the fit's scale: sampled, it would shrink towards 0 with its
    # latents, a funnel that NUTS cannot cross).
    sampled = bool(hierarchical) & np.array([shifts_seen, float(args["turns_on"]) != 0])
    run = dict(natural=prior == "natural", keys=keys, warmup=warmup, draws=-(-draws // chains),
               spread=float(spread), seed=seed, hierarchical=sampled)
    values, divergent, modes = _sampled(theta, args, spec, result, **run)
    names = REPORTED + ("sigma",)
    stacked = {name: values[:, :, i] for i, name in enumerate(names)}
    limits = {}
    if float(args["turns_on"]) == 0:
        # The criterion held the turns: they do not stand above the noise, which says that
        # `f` is small, not that it is 0. Its interval is an upper limit, from the same
        # posterior with the turns free under the fixed prior (a fitted prior's weight for
        # held turns would pin them at zero again; the same compiled chains: `turns_on` and
        # the weights are data).
        free_args = {**args, "turns_on": jnp.ones_like(args["turns_on"]),
                     "prior": args["prior"].at[1].set(FIXED_PRIOR)}
        free, more, _ = _sampled(theta, free_args, spec, result, **run)
        limits["f"] = float(np.quantile(free[:, :, names.index("f")], LEVEL))
        divergent += more
    if not shifts_seen:
        # The same for the shifts, which the fit always frees: where the criterion would
        # not keep them (Wald's approximation of the BIC difference), `k` is bounded.
        limits["k"] = float(np.quantile(stacked["k"], LEVEL))
    return _summarised(stacked, result, divergent, time.perf_counter() - t0, spec, limits,
                       modes)


def _shifts_detected(theta, args, spec, result) -> bool:
    """Whether the fitted shifts (an open curve's, or a closed one's log-widths) stand above
    the noise: the BIC would keep them against shifts held at zero. By Wald's approximation
    of the BIC difference, `ẑᵀ Σ⁻¹ ẑ > m·log N`, with `ẑ` the `m` active shift coordinates
    at the solution, `Σ` their Gauss–Newton covariance and `N` the data points of the
    fold-count criterion (`search._criterion`)."""
    c = _covariance(theta, args, spec, result.rss, int(result.points_count))
    flat, _ = jax.flatten_util.ravel_pytree(theta)
    is_shift = _flat_codes(theta, {"div": 1}) == 1
    on = is_shift & (np.abs(np.diag(c.cov)) > 0)
    m = int(np.sum(on))
    if m == 0:
        return False
    z = np.asarray(flat)[on]
    wald = float(z @ np.linalg.pinv(c.cov[np.ix_(on, on)], rcond=1e-12) @ z)
    return wald > m * math.log(max(_data_count(args, spec) // 2, 2))


def _sampled(theta, args, spec, result, *, natural: bool, keys, warmup: int, draws: int,
             spread: float = 0.0, seed: int = 0, hierarchical=True):
    """The chains' draws of the reported quantities and `σ`, `(chains, draws, ·)`, their
    divergent transitions, and each chain's start `{"log_density", "log_evidence"}` at its
    local mode, for the problem `args`: from the density's mode, with its Laplace metric;
    with `spread` > 0 every chain but the first from its own local mode (`_starts`)."""
    flat, _ = jax.flatten_util.ravel_pytree(theta)
    setup = _setup(theta, args, spec, result, natural=natural, hierarchical=hierarchical)
    x0 = jnp.concatenate([flat, jnp.zeros(SCALES), jnp.log(jnp.sqrt(setup.sigma2))[None]])
    arrays = setup.arrays()
    x0, metric, value = _laplace(x0, theta, args, arrays, spec=spec)
    modes = [(x0, metric, value)]
    rng = np.random.default_rng(seed)
    for _ in range(1, len(keys)):
        if spread > 0:
            modes.append(_displaced(x0, metric, spread, rng, theta, args, arrays, spec))
        else:
            modes.append(modes[0])
    starts = jnp.stack([m[0] for m in modes])
    metrics = jnp.stack([jnp.asarray(m[1]) for m in modes])
    values, divergent = _chains(keys, starts, metrics, theta, args, arrays, spec=spec,
                                warmup=warmup, draws=draws)
    info = [dict(log_density=float(v), log_evidence=float(v) + 0.5 * _logdet(m))
            for _, m, v in modes]
    return np.asarray(values), int(np.sum(np.asarray(divergent))), info


def _logdet(cov) -> float:
    """`log det` of a covariance (the Laplace evidence's volume term, twice)."""
    sign, logdet = np.linalg.slogdet(np.asarray(cov))
    return float(logdet) if sign > 0 else float("nan")


def _displaced(x0, metric, spread, rng, theta, args, arrays, spec):
    """A start away from the mode `x0`: a draw of its Laplace approximation (`metric`, the
    covariance) scaled by `spread`, `log σ` left at the mode's, refined by Newton's steps to
    the local mode there, with that mode's own Laplace metric: `(x, metric, log p)`."""
    w, v = np.linalg.eigh(0.5 * (np.asarray(metric) + np.asarray(metric).T))
    z = (v * np.sqrt(np.maximum(w, 0.0))) @ rng.standard_normal(w.size)
    z[-SCALES - 1:] = 0.0
    return _laplace(x0 + spread * jnp.asarray(z), theta, args, arrays, spec=spec,
                    steps=RESTART_STEPS)


class _Setup(NamedTuple):
    active: np.ndarray      # which of the flat coordinates are sampled (a mask)
    share: float            # the weight of each data row
    data_rows: np.ndarray   # the rows of the residuals that are data (indices)
    prior_rows: np.ndarray  # the prior's rows
    count: int              # N, the independent numbers of the data
    sigma2: float           # σ̂², the fit's noise variance
    metric: np.ndarray      # the inverse mass matrix (x, u, log σ)
    kinds: np.ndarray       # per flat coordinate: `_FLAT`, `_UNIT`, `_DRAW` or `_RATIO`
    scales: np.ndarray      # (shifts, turns): whether the prior's scale is sampled (`u`)
    counts: np.ndarray      # (shifts, turns): the active latents under each scale

    def arrays(self) -> dict:
        """The fields as the compiled chains take them (arrays)."""
        return {name: jnp.asarray(v) for name, v in self._asdict().items()}


def _setup(theta, args, spec, result, natural: bool = True, hierarchical=True) -> _Setup:
    """The sampled coordinates, the likelihood's rows and weights, and the Laplace metric;
    `hierarchical` (one or two bools, shifts and turns): which of a fitted prior's scales
    may be sampled."""
    distinct = int(result.points_count)
    c = _covariance(theta, args, spec, result.rss, distinct)
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    J = np.asarray(jax.jacfwd(lambda x: _residuals(unravel(x), args, spec))(flat))
    active = np.any(J != 0, axis=0)
    rows = _data_count(args, spec)
    if spec.loss == "chamfer":
        fwd = 2 * int(args["points"].shape[0])
        n = min(distinct, fwd // 2)
        data_rows, share, count = np.arange(fwd), n / (fwd // 2), n
    else:
        data_rows, share, count = np.arange(rows), 1.0, rows
    prior_rows = np.arange(rows, J.shape[0])
    sigma2 = max(float(c.sigma2), 1e-12)
    # The chain moves every coordinate, so that the compiled chains serve every fold count
    # of a capacity; those the data do not see are held at the solution in the model
    # (`_log_density`) and are standard normal nuisances of the chain, of unit variance here.
    on = np.flatnonzero(active)
    sub = 0.5 * (c.cov[np.ix_(on, on)] + c.cov[np.ix_(on, on)].T)
    w, v = np.linalg.eigh(sub)   # a direction seen by nothing gets a floor
    sub = (v * np.maximum(w, 1e-10 * max(w.max(), 1e-30))) @ v.T
    metric = np.eye(active.size + SCALES + 1)
    metric[np.ix_(on, on)] = sub
    metric[-1, -1] = 1.0 / (2 * max(count, 1))            # the variance of log σ
    kinds = _kinds(theta, spec) if natural else np.zeros(active.size, np.int32)
    group = _flat_codes(theta, {"div": 1, "gather": 1, "turn": 2})
    counts = np.array([np.sum(active & (group == j)) for j in (1, 2)], np.float64)
    # A prior's scale is sampled where the fit fitted it (empirical Bayes: its weight is no
    # longer the fixed one) and the data see its latents (held turns: no).
    weights = np.asarray(args["prior"], np.float64)
    fitted = np.abs(weights - FIXED_PRIOR) > 1e-9 * FIXED_PRIOR
    seen = np.array([True, float(args["turns_on"]) != 0])
    scales = np.broadcast_to(np.asarray(hierarchical, bool), (SCALES,)) & fitted & seen
    scales = scales & (counts > 2)   # (a uniform scale over m latents: proper for m > 2)
    return _Setup(active, share, data_rows, prior_rows, count, sigma2, metric,
                  np.where(active, kinds, _FLAT).astype(np.int32), scales, counts)


def _kinds(theta, spec) -> np.ndarray:
    """Per flat coordinate, the quantity it maps to (`coords._unpack`): `_UNIT` for `h` and
    `e1` (a sigmoid), `_DRAW` for a `tanh`-bounded standard draw (an open curve's shifts, the
    turns; a closed curve's log-widths and log-shares are not bounded), `_RATIO` for a free
    fabric (`chord·(1 + softplus)`), `_FLAT` for the rest (place, phase, size)."""
    code = {"h": _UNIT, "e1": _UNIT, "turn": _DRAW, "fabric": _RATIO}
    if not spec.closed:
        code["div"] = _DRAW
    return _flat_codes(theta, code)


def _flat_codes(theta, code: dict) -> np.ndarray:
    """Per flat coordinate of `theta` (in `ravel_pytree`'s order), the code of its entry's
    name (`code[name]`, 0 for names not given)."""
    labels = {name: np.full(np.shape(v), code.get(name, 0), np.float64)
              for name, v in theta.items()}
    return np.asarray(jax.flatten_util.ravel_pytree(labels)[0]).astype(np.int32)


def _log_jacobian(x, kinds):
    """`log |det ∂(natural)/∂x|` of the coordinates `x` by their `kinds` (`_kinds`): a
    sigmoid's `σ(x)·σ(−x)`, `tanh`'s `1 − tanh²(x)`, softplus's `σ(x)`."""
    log_sig = jax.nn.log_sigmoid
    sech2 = 2 * (jnp.log(2.0) - jnp.abs(x) - jnp.log1p(jnp.exp(-2 * jnp.abs(x))))
    return jnp.sum(jnp.select([kinds == _UNIT, kinds == _DRAW, kinds == _RATIO],
                              [log_sig(x) + log_sig(-x), sech2, log_sig(x)], 0.0))


def _log_density(x, flat, unravel, args, spec, setup: dict):
    """`log p(x, u, σ)` (module docstring) of the sampled coordinates, the prior's log-scales
    `u` (`SCALES` of them) and `log σ` (last)."""
    coords, u, log_sigma = x[:-SCALES - 1], x[-SCALES - 1:-1], x[-1]
    theta = unravel(jnp.where(setup["active"], coords, flat))
    u_on = jnp.where(setup["scales"], u, 0.0)
    # a scale `a·exp(u)` divides the prior's weights by `exp(u)`
    r = _residuals(theta, {**args, "prior": args["prior"] * jnp.exp(-u_on)}, spec)
    data = jnp.sum(r[setup["data_rows"]] ** 2) * setup["share"]
    prior = jnp.sum(r[setup["prior_rows"]] ** 2)
    nuisance = (jnp.sum(jnp.where(setup["active"], 0.0, coords - flat) ** 2)
                + jnp.sum(jnp.where(setup["scales"], 0.0, u) ** 2))
    # each latent's Gaussian normaliser `−log(scale)`, and the scale uniform: `(1 − m)·u`
    hyper = jnp.sum(jnp.where(setup["scales"], (1 - setup["counts"]) * u, 0.0))
    return (-(setup["count"] + 1) * log_sigma - data * jnp.exp(-2 * log_sigma) / 2
            - prior / (2 * setup["sigma2"]) - nuisance / 2 + hyper
            + _log_jacobian(coords, setup["kinds"]))


NEWTON_STEPS = 8   # damped Newton steps from the least-squares solution to the density's mode
RESTART_STEPS = 30  # ... and from a displaced start (`spread`) to the local mode there


def _laplace(x0, theta, args, setup: dict, *, spec, steps: int = NEWTON_STEPS):
    """The density's mode, found by damped Newton steps from `x0` (the least-squares
    solution with `σ̂`), and the Laplace metric there: `(−∇²log p)⁻¹`, its eigenvalues
    floored where the density is not concave. The Gauss–Newton covariance alone is not
    enough: the prior's Jacobian curves the density along directions the data see weakly
    (where that covariance is wide), and the nearest-point residuals' second derivatives
    are left out of it; with it the chains' step size collapsed to a hundredth of the
    metric's scale and did not mix."""
    x = x0
    value, grad, hess = _derivatives(x, theta, args, setup, spec=spec)
    for _ in range(steps):
        neg = _floored(-np.asarray(hess))
        step = np.linalg.solve(neg, np.asarray(grad))
        for damping in (1.0, 0.5, 0.25, 0.125):
            trial = x + damping * jnp.asarray(step)
            v, g, h = _derivatives(trial, theta, args, setup, spec=spec)
            if np.isfinite(float(v)) and float(v) >= float(value):
                break
        else:
            break
        gain = float(v) - float(value)
        x, value, grad, hess = trial, v, g, h
        if gain < 1e-6:
            break
    return x, np.linalg.inv(_floored(-np.asarray(hess))), float(value)


def _floored(a: np.ndarray) -> np.ndarray:
    """A symmetric matrix made positive definite: each eigenvalue by its absolute value (a
    direction where the density is convex gets the curvature's size, as saddle-free Newton
    steps take it), floored at 1e-12 of the largest. (A floor relative to the largest alone
    would flatten the many directions whose curvature is orders of magnitude below that of
    the place or size, which the data pin down.)"""
    w, v = np.linalg.eigh(0.5 * (a + a.T))
    w = np.maximum(np.abs(w), 1e-12 * np.abs(w).max())
    return (v * w) @ v.T


@functools.partial(jax.jit, static_argnames=("spec",))
def _derivatives(x, theta, args, setup: dict, *, spec):
    """`log p`, its gradient and its Hessian at `x` (`_log_density`)."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def logdensity(y):
        return _log_density(y, flat, unravel, args, spec, setup)

    return logdensity(x), jax.grad(logdensity)(x), jax.hessian(logdensity)(x)


@functools.partial(jax.jit, static_argnames=("spec", "warmup", "draws"))
def _chains(keys, starts, metrics, theta, args, setup: dict, *, spec, warmup: int,
            draws: int):
    """The chains, one per key (one after another), each from its start (`starts[i]`, a
    local mode of the density) with its inverse mass matrix (`metrics[i]`, that mode's
    Laplace covariance): `warmup` steps that tune the step size by dual averaging with the
    metric held, then `draws` NUTS draws.
    **Returns:** the reported quantities of each draw, `(chains, draws, len(REPORTED) + 1)`
    (`REPORTED` and `sigma`), and each chain's divergent transitions."""
    import blackjax
    from blackjax.adaptation.step_size import dual_averaging_adaptation

    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def logdensity(x):
        return _log_density(x, flat, unravel, args, spec, setup)

    def quantities(x):
        params, draws_, folds = _unpack(
            unravel(jnp.where(setup["active"], x[:-SCALES - 1], flat)), args, spec)
        return jnp.concatenate([_reported(params, draws_, folds, spec), jnp.exp(x[-1:])])

    def kernel(step_size, metric):
        return blackjax.nuts(logdensity, step_size=step_size, inverse_mass_matrix=metric,
                             max_num_doublings=MAX_DOUBLINGS).step

    da_init, da_update, da_final = dual_averaging_adaptation(target=TARGET_ACCEPTANCE)

    def chain(job):
        key, x0, metric = job
        warm_key, run_key = jax.random.split(key)

        def warm(carry, k):   # the step size by dual averaging; the metric stays Laplace's
            state, da = carry
            state, info = kernel(jnp.exp(da.log_step_size), metric)(k, state)
            return (state, da_update(da, info.acceptance_rate)), None

        start = blackjax.nuts.init(x0, logdensity)
        (state, da), _ = jax.lax.scan(warm, (start, da_init(INITIAL_STEP)),
                                      jax.random.split(warm_key, warmup))
        step = kernel(da_final(da), metric)

        def one(state, k):
            state, info = step(k, state)
            return state, (quantities(state.position), info.is_divergent)

        _, (values, divergent) = jax.lax.scan(one, state, jax.random.split(run_key, draws))
        return values, jnp.sum(divergent)

    # one after another: NUTS under vmap runs in lockstep
    return jax.lax.map(chain, (keys, starts, metrics))


def _summarised(stacked: dict, result, divergent: int, seconds: float, spec,
                limits: dict, modes=()) -> Posterior:
    """Medians, intervals and diagnostics of the draws `{name: (chains, draws)}`."""
    import blackjax

    keep = [name for name in stacked
            if not (name == "fabric" and not spec.fabric_free)
            and not (name in CLOSED_ONLY and not spec.closed)]
    stacked = {name: stacked[name] for name in keep}
    lo, hi = (1 - LEVEL) / 2, (1 + LEVEL) / 2
    summary = {name: {"median": float(np.median(v)), "lo": float(np.quantile(v, lo)),
                      "hi": float(np.quantile(v, hi))} for name, v in stacked.items()}
    for name, limit in limits.items():   # not detected: an upper limit (`upper_limits`)
        summary[name] = {"median": summary[name]["median"], "lo": 0.0, "hi": limit}
    chains = next(iter(stacked.values())).shape[0]
    rhat, ess = {}, {}
    for name, v in stacked.items():
        if np.ptp(v) == 0:   # a quantity held (e.g. f with the turns held): nothing to mix
            rhat[name], ess[name] = 1.0, float(v.size)
            continue
        with jax.numpy_dtype_promotion("standard"):   # blackjax mixes int and float
            rhat[name] = float(blackjax.rhat(jnp.asarray(v))) if chains > 1 else float("nan")
            ess[name] = float(blackjax.ess(jnp.asarray(v)))
    warnings = []
    bad = [n for n, r in rhat.items() if r > RHAT_LIMIT]
    if bad:
        warnings.append(f"rhat: the chains have not mixed for {', '.join(bad)} (split R-hat "
                        f"up to {max(rhat[n] for n in bad):.3f} > {RHAT_LIMIT}); draw more")
    few = [n for n, e in ess.items() if e < ESS_LIMIT]
    if few:
        warnings.append(f"ess: fewer than {ESS_LIMIT} effective draws for {', '.join(few)} "
                        f"(down to {min(ess[n] for n in few):.0f}); draw more")
    if divergent:
        warnings.append(f"divergences: {divergent} divergent transitions; the intervals may "
                        "miss part of the posterior")
    identified = (("fold_height", "second_level", "k", "f")
                  + (("excess_cv",) if spec.closed else ()) if spec.fabric_free
                  else tuple(name for name in summary if name != "sigma"))
    n_prob = fold_probabilities(result.criterion) or {result.n: 1.0}
    return Posterior(draws=stacked, summary=summary, rhat=rhat, ess=ess,
                     n_probabilities=n_prob, divergences=divergent, seconds=seconds,
                     warnings=tuple(warnings), identified=identified, upper_limits=limits,
                     modes=tuple(modes))
