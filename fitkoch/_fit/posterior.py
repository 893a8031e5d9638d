"""The posterior of a fit: NUTS draws (BlackJAX) of the fit coordinates and the noise scale
at the chosen fold count, on the same model and likelihood as the least-squares fit, and the
fold count's probabilities from the search's criterion.

The density (its prior, the sampled scales) and the start at its mode are in `density`.

The chains start at the density's mode (damped Newton steps from the least-squares
solution), with the inverse Hessian there as the mass matrix (the Laplace approximation), so
that NUTS sees a nearly round density and takes few steps; the warm-up tunes only the step
size (dual averaging): a dense matrix estimated afresh from a few hundred warm-up draws was
worse than Laplace's (R-hat 1.1-1.5 against 1.00-1.02 on the same hem).

`spread` > 0 starts every chain but the first from its own local mode (a draw of the
Laplace approximation `spread` times as wide, refined by Newton's steps, with that mode's
own metric); `Posterior.modes` has each start's log-density and Laplace log-evidence. On a
real drape (18 folds) the displaced starts reached modes far below the first in density
(by 500 to 26,000 in log p), so it is not the default: a real drape's chains from one
mode drift apart by themselves (`benchmarks/posterior_redrape.py`).

Jitter that the data do not see is bounded, not measured (`Posterior.upper_limits`): where
the fit's criterion held the turns, or would not keep the shifts, the amplitude's interval is
`[0, U]` (`U` the 90 % quantile of its draws), since an amplitude `sqrt(3)·rms` is positive in
every draw and a central interval could never hold a jitter of 0. Held turns are sampled
(`turns="marginal"`, `density`), at the largest scale the data allow, so that the other
quantities' draws are not conditioned on turns of exactly 0.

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

from .._defaults import POSTERIOR
from .batch import _require_x64
from .coords import _unpack
from .residuals import FIXED_PRIOR
from .search import _counted
from .density import (RESTART_STEPS, SCALES, _flat_codes, _laplace, _log_density,
                      _marginal_args, _scaled, _setup, _theta)
from .report import CLOSED_ONLY, REPORTED, _covariance, _reported

__all__ = ["Posterior", "posterior", "fold_probabilities"]

RHAT_LIMIT = 1.05   # a quantity whose split R-hat exceeds this has not mixed ...
ESS_LIMIT = 100     # ... nor one with fewer effective draws than this
# Chains whose split R-hat exceeds this stay apart in different latent configurations: on
# real drape outlines four times as many draws (4 x 1000) left it as high (2.3 -> 2.0 for `k`
# on one, docs/benchmarks.md), so the warning says that more draws may not help.
RHAT_APART = 1.2
LEVEL = 0.9         # the central interval reported
MIN_CHAIN_DRAWS = POSTERIOR["min_chain_draws"]   # the least draws a chain, and ...
MAX_DRAWS = POSTERIOR["max_draws"]               # ... the most in all (`_defaults`)
# The posterior of a fit under the fixed prior (the fits' default): its intervals of the
# amplitudes are narrower than the data allow (`benchmarks/posterior.py`, docs/benchmarks.md
# "eleventh session": the first 40 hems).
FIXED_PRIOR_WARNING = (
    "prior: the fit's latents had the fixed prior (weight 0.05), under which the 90 % "
    "intervals held the truth of f in 70 % of 40 synthetic hems (k 88 %, h and e1 90 %); "
    "fit with prior='fitted' (--prior fitted) for intervals that held it in 92 % (k 92 %)")
# A fitted count whose probability by the criterion is below this is warned `count` (the
# node rule of a silhouette can choose a count that BIC all but rules out).
COUNT_LIMIT = 0.05
# NUTS trees of at most 2**7 leapfrog steps: with the Laplace metric a draw takes some 8, and
# the cap keeps the adaptation's first, too long steps from costing a thousand each.
MAX_DOUBLINGS = 7
TARGET_ACCEPTANCE = 0.8   # the warm-up tunes the step size to this mean acceptance ...
INITIAL_STEP = 0.3        # ... from this step (in units of the Laplace metric)


class Posterior(NamedTuple):
    """Posterior draws of a fit and their summary (`posterior`).

    - `draws`: each reported quantity (`h`, `e1`, `fabric`, `k`, `f`, `radius`,
      `fold_height`, `second_level`, `excess_cv` (closed), and `sigma`, the noise scale),
      `(chains, draws)`.
    - `summary`: per quantity `{"median", "lo", "hi"}`, the central `LEVEL` (90 %) interval.
    - `rhat`, `ess`: rank-normalised split R-hat (Vehtari et al. 2021, `blackjax.rhat`;
      one chain has one too) and effective sample size per quantity.
    - `n_probabilities`: the fold count's probabilities from the search's BIC
      (`fold_probabilities`; `{n: 1.0}` when `n` was given).
    - `divergences`: divergent transitions; `seconds`: the sampling's time (compilation
      included); `warnings`: `"code: text"` where the draws are not to be trusted
      (`rhat`, `ess`, `divergences`; `count` where the criterion gives the fitted count
      less than `COUNT_LIMIT`; `prior` where the fit had the fixed prior, under which the
      amplitudes' intervals are too narrow: fit with `prior="fitted"`).
    - `modes`: per chain, its start's `log_density` and Laplace `log_evidence` (the chains
      share one start unless `spread` > 0).
    - `identified`: the quantities that the data determine (the fabric length free: the fold
      height, `(1 − e1)·h`, the amplitudes and a closed curve's radius and `excess_cv`, not
      `h`, `e1` and the fabric, which trade along a ridge).
    - `upper_limits`: the amplitudes that the data bound rather than measure, `{name: U}`:
      `f` where the fit's criterion held the turns at zero (they do not stand above the
      noise; `U` is the `LEVEL` quantile of its draws, the held turns sampled; with
      `turns="held"` `f`'s draws are the held model's zeros and `U` comes from a second run
      with the turns free under the fixed prior), `k` where the shifts would not pass that
      criterion (`_shifts_detected`; `U` from its own draws). Their summary is `[0, U]`: an
      amplitude is positive in every draw, so a central interval could never hold a jitter
      of 0."""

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

    def __repr__(self) -> str:
        """A few lines, not the draws (thousands of numbers): each quantity's median and
        interval (or upper limit), the fold count's probabilities, the warnings' codes."""
        shape = next(iter(self.draws.values())).shape if self.draws else (0, 0)
        parts = [f"{name} < {s['hi']:.4g}" if name in self.upper_limits else
                 f"{name} {s['median']:.4g} [{s['lo']:.4g}, {s['hi']:.4g}]"
                 for name, s in self.summary.items()]
        codes = ", ".join(w.split(":", 1)[0] for w in self.warnings) or "none"
        n_prob = {n: round(p, 3) for n, p in self.n_probabilities.items()}
        return (f"Posterior({shape[0]} chains x {shape[1]} draws, {100 * LEVEL:.0f} %: "
                f"{', '.join(parts)}; n_probabilities {n_prob}; warnings: {codes})")


def fold_probabilities(criterion: dict) -> dict:
    """The fold count's probabilities from BIC values `{n: bic}`: `exp(−BIC/2)` normalised
    (BIC approximates `−2 log` of each count's evidence)."""
    if not criterion:
        return {}
    best = min(criterion.values())
    w = {int(m): math.exp(-(b - best) / 2) for m, b in criterion.items()}
    total = sum(w.values())
    return {m: v / total for m, v in sorted(w.items())}


def posterior(result, *, draws: int = 1000, chains: int = POSTERIOR["chains"],
              warmup: int = 200, seed: int = 0, prior: str = "natural", spread: float = 0.0,
              hierarchical: bool = True, turns: str = "marginal") -> Posterior:
    """Sample the posterior of a fit (`fit_hem` or `fit_closed`'s result) at its fold count.

    **Arguments:** `result`, a `FitResult`; `draws` in all, at most `MAX_DRAWS` (rounded up
    to a multiple of `chains`: each chain draws `ceil(draws / chains)`, at least
    `MIN_CHAIN_DRAWS`), over `chains` chains (started from the density's mode, which damped
    Newton steps reach from the least-squares solution, each with its own `warmup`
    adaptation steps); `seed`, an integer from 0 to 2**63 - 1;
    `prior`: `"natural"`, the prior a density of the model's quantities (`h`, `e1` and the
    bounded draws uniform, module docstring), or `"coordinates"`, flat in the fit's
    coordinates (the density before 2026-12-23, kept for comparison); `spread`: 0, every
    chain from the density's mode, or > 0, chains but the first from displaced starts;
    `hierarchical`: a fitted prior's scales sampled where the data measure the amplitudes
    (module docstring), or held at the fit's (`False`, the density before 2026-12-23);
    `turns`: where the fit's criterion held the turns, `"marginal"`, the turns sampled at the
    scale the data allow (`density`), or `"held"`, held at zero (before 2026-12-23, kept for
    comparison).

    **Returns:** a `Posterior`."""
    _require_x64("posterior")
    from .._params import ParameterError

    if getattr(result, "solution", None) is None:
        raise ParameterError("this result carries no solution to sample from (a fit's own "
                             "FitResult is needed)")
    for name, v, least in (("draws", draws, 1), ("chains", chains, 1), ("warmup", warmup, 10)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise ParameterError(f"{name} = {v!r} must be an integer >= {least}")
    if -(-draws // chains) < MIN_CHAIN_DRAWS or draws > MAX_DRAWS:
        raise ParameterError(f"draws = {draws} over {chains} chains must be at least "
                             f"{MIN_CHAIN_DRAWS} a chain ({MIN_CHAIN_DRAWS * chains}) and at "
                             f"most {MAX_DRAWS} in all")
    if not isinstance(hierarchical, (bool, np.bool_)):
        raise ParameterError(f"hierarchical = {hierarchical!r} must be True or False")
    if prior not in ("natural", "coordinates"):
        raise ParameterError(f"prior = {prior!r} must be 'natural' or 'coordinates'")
    if turns not in ("marginal", "held"):
        raise ParameterError(f"turns = {turns!r} must be 'marginal' or 'held'")
    if isinstance(spread, bool) or not (isinstance(spread, (int, float)) and spread >= 0
                                        and math.isfinite(spread)):
        raise ParameterError(f"spread = {spread!r} must be a number >= 0")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ParameterError(f"seed must be an integer (a JAX key is made from it), not a "
                             f"{type(seed).__name__}")
    if not 0 <= seed < 2**63:
        raise ParameterError(f"seed = {seed} must be from 0 to 2**63 - 1")
    t0 = time.perf_counter()
    theta, args, spec = result.solution
    args = jax.tree_util.tree_map(jnp.asarray, args)   # the solve's data, as the programs see it
    keys = jax.random.split(jax.random.key(seed), chains)
    shifts_seen = _shifts_detected(theta, args, spec, result)
    # A fitted prior's scale is sampled where the data measure its amplitude (an amplitude
    # they only bound keeps the fit's scale: sampled, it would shrink towards 0 with its
    # latents, a funnel that NUTS cannot cross).
    held = float(args["turns_on"]) == 0
    sampled = bool(hierarchical) & np.array([shifts_seen, not held])
    run = dict(natural=prior == "natural", keys=keys, warmup=warmup, draws=-(-draws // chains),
               spread=float(spread), seed=seed, hierarchical=sampled)
    if held and turns == "marginal":   # the held turns sampled, at the scale they allow
        values, divergent, modes = _sampled(theta, _marginal_args(args), spec, result,
                                            free_turns=True, **run)
    else:
        values, divergent, modes = _sampled(theta, args, spec, result, **run)
    names = REPORTED + ("sigma",)
    stacked = {name: values[:, :, i] for i, name in enumerate(names)}
    limits = {}
    if held and turns == "marginal":
        limits["f"] = float(np.quantile(stacked["f"], LEVEL))
    elif held:
        # (`turns="held"`) The criterion held the turns: they do not stand above the noise,
        # which says that `f` is small, not that it is 0. Its interval is an upper limit,
        # from the same posterior with the turns free under the fixed prior (a fitted
        # prior's weight for held turns would pin them at zero again; the same compiled
        # chains: `turns_on` and the weights are data).
        free_args = {**args, "turns_on": jnp.ones_like(args["turns_on"]),
                     "prior": args["prior"].at[1].set(FIXED_PRIOR)}
        free, more, _ = _sampled(theta, free_args, spec, result, **run)
        limits["f"] = float(np.quantile(free[:, :, names.index("f")], LEVEL))
        divergent += more
    if not shifts_seen:
        # The same for the shifts, which the fit always frees: where the criterion would
        # not keep them (Wald's approximation of the BIC difference), `k` is bounded.
        limits["k"] = float(np.quantile(stacked["k"], LEVEL))
    weights = np.asarray(args["prior"], np.float64)
    fixed = bool(np.all(np.abs(weights - FIXED_PRIOR) <= 1e-9 * FIXED_PRIOR))
    return _summarised(stacked, result, divergent, time.perf_counter() - t0, spec, limits,
                       modes, extra=(FIXED_PRIOR_WARNING,) if fixed else ())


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
    return wald > m * math.log(max(_counted(args, spec, int(result.points_count)), 2))


def _sampled(theta, args, spec, result, *, natural: bool, keys, warmup: int, draws: int,
             spread: float = 0.0, seed: int = 0, hierarchical=True, free_turns=False):
    """The chains' draws of the reported quantities and `σ`, `(chains, draws, ·)`, their
    divergent transitions, and each chain's start `{"log_density", "log_evidence"}` at its
    local mode, for the problem `args`: from the density's mode, with its Laplace metric;
    with `spread` > 0 every chain but the first from its own local mode (`_starts`)."""
    flat, _ = jax.flatten_util.ravel_pytree(theta)
    setup = _setup(theta, args, spec, result, natural=natural, hierarchical=hierarchical,
                   free_turns=free_turns)
    x0 = jnp.concatenate([flat, jnp.zeros(SCALES), jnp.log(jnp.sqrt(setup.sigma2))[None]])
    if free_turns:
        setup = _scaled(setup, x0, theta, args, spec)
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
        params, draws_, folds = _unpack(_theta(x, flat, unravel, setup), args, spec)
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
                limits: dict, modes=(), extra=()) -> Posterior:
    """Medians, intervals and diagnostics of the draws `{name: (chains, draws)}`; `extra`:
    warnings of the caller's, first."""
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
    rhat, ess = {}, {}
    for name, v in stacked.items():
        if np.ptp(v) == 0:   # a quantity held (e.g. f with the turns held): nothing to mix
            rhat[name], ess[name] = 1.0, float(v.size)
            continue
        with jax.numpy_dtype_promotion("standard"):   # blackjax mixes int and float
            rhat[name] = float(blackjax.rhat(jnp.asarray(v)))   # one chain too: it is split
            ess[name] = float(blackjax.ess(jnp.asarray(v)))
    warnings, said = list(extra), []
    bad = [n for n, r in rhat.items() if r > RHAT_LIMIT]
    if bad:
        worst = max(rhat[n] for n in bad)
        advice = ("draw more" if worst <= RHAT_APART else
                  "the chains stay apart (in different configurations of the latents, or "
                  "along a ridge the data do not close), which more draws may not join: the "
                  "intervals pool what the chains visited, not the whole posterior")
        said.append(f"the chains have not mixed for {', '.join(bad)} (split R-hat up to "
                    f"{worst:.3f} > {RHAT_LIMIT}); {advice}")
    unknown = [n for n, r in rhat.items() if not math.isfinite(r)]
    if unknown:   # NaN > RHAT_LIMIT is false: it had passed as mixed
        said.append(f"split R-hat could not be computed for {', '.join(unknown)} (draws "
                    "that are not finite, or too few): their mixing is unknown")
    if said:
        warnings.append("rhat: " + "; ".join(said))
    few = [n for n, e in ess.items() if e < ESS_LIMIT]
    if few:
        warnings.append(f"ess: fewer than {ESS_LIMIT} effective draws for {', '.join(few)} "
                        f"(down to {min(ess[n] for n in few):.0f}); draw more")
    if divergent:
        warnings.append(f"divergences: {divergent} divergent transitions; the intervals may "
                        "miss part of the posterior")
    identified = (("fold_height", "second_level", "k", "f")
                  + (("radius", "excess_cv") if spec.closed else ()) if spec.fabric_free
                  else tuple(name for name in summary if name != "sigma"))
    n_prob = fold_probabilities(result.criterion) or {result.n: 1.0}
    own = n_prob.get(result.n, 0.0)
    if own < COUNT_LIMIT:   # the count was chosen by another rule (a silhouette's nodes)
        best = max(n_prob, key=n_prob.get)
        warnings.append(f"count: the criterion gives the fitted count n = {result.n} a "
                        f"probability of {own:.3f} (n = {best}: {n_prob[best]:.3f}); the count "
                        "was chosen by another rule, and the intervals hold at n = "
                        f"{result.n} alone")
    return Posterior(draws=stacked, summary=summary, rhat=rhat, ess=ess,
                     n_probabilities=n_prob, divergences=divergent, seconds=seconds,
                     warnings=tuple(warnings), identified=identified, upper_limits=limits,
                     modes=tuple(modes))
