"""The posterior's density and its mode (`posterior` samples it).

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

A fitted prior (`prior="fitted"` in the fit: its scales are the amplitudes `k` and `f`, set
by empirical Bayes) has its scales sampled too (`hierarchical`): a log-scale `u` per kind of
latent (shifts, turns) divides the prior's weights by `exp(u)`, each of the `m` latents
under it adds its Gaussian normaliser `−u`, and the scale is uniform, `+u`. With the scale
held at the fit's, an amplitude's interval was the spread of the draws' rms about that one
scale and left out how uncertain the scale itself is. A scale is sampled only where the
data measure its amplitude (the shifts pass the criterion, the turns are fitted): an
amplitude they only bound would shrink towards 0 with its latents, a funnel that NUTS does
not cross (108 divergences on a jitter-free hem), and it is an upper limit anyway.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .report import _covariance
from .residuals import FIXED_PRIOR, _data_count, _residuals

# How each fit coordinate maps to a bounded quantity, for the prior's Jacobian (`_kinds`).
_FLAT, _UNIT, _DRAW, _RATIO = 0, 1, 2, 3
SCALES = 2   # the prior's log-scales in the chain (shifts, turns), sampled where fitted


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
