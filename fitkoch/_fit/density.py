"""The posterior's density and its mode (`posterior` samples it).

The density, in the coordinates `x` that the fit moves (the padded folds' latents are left
at the solution: the data do not see them), with the noise `σ` a parameter:

    log p(x, σ) = −N·log σ − Σ wᵢ·r_data,i(x)² / (2σ²) − Σ r_prior(x)² / (2σ̂²) − log σ
                  + log |det ∂(natural)/∂x|

`r_data` are the data rows of the fit's own objective: all arc-length rows (`wᵢ = 1`); of the
nearest-point residuals, both ways, the target's points to the model and the model's samples
back to the target, each way weighted to half of the `N` independent numbers (`N` the
distinct points, a nearest-point residual one number across its segment): the two ways
measure the same noise twice, so together they count once. With the forward rows alone (the
density before 2026-12-23, as `report._covariance` counts the information) the model was free
to run where the target is not: over 8 noise draws of each of two calibration hems the
posterior's medians of `h` and `e1` scattered by 1.18-1.27 times the posterior's own
standard deviation, and were no closer to the truth than the fit (on one draw −0.038 in `h`
against the fit's −0.024); with both ways, by 0.92-1.20 times, centred on the fit. `r_prior` is
the latents' prior of the fit (for `prior="fitted"` its scales are the fitted amplitudes `k`
and `f`: an empirical-Bayes prior), held at the fit's noise `σ̂`, and `1/σ` Jeffreys' prior.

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
not cross (108 divergences on a jitter-free hem).

Turns that the fit's criterion held at zero (`free_turns`) are sampled all the same: the
criterion says that they do not stand above the noise, not that they are 0, and a posterior
that held them conditioned `h`, `e1` and `k` on turns of exactly 0 and could only bound `f`
by a second run (with the turns free under the fixed prior, nearly uniform up to their cap:
`U` about 1 rad on most jittered hems). They are standard normal coordinates `η`, the turns
`≈ τ·η` (non-centred), at a fixed scale `τ`: the `TAU_QUANTILE` (90 %) quantile of `τ`'s
marginal posterior, its prior uniform up to the turns' cap and its evidence from the model
linearised at the density's mode with the turns free (`_scaled`, `_turn_scale`), the other
coordinates integrated out. So the draws of `h`, `e1` and `k` carry turns as large as the
data allow, and `f`'s 90 % quantile is an upper limit that the data set. A sampled `τ`
(non-centred, uniform prior) mixed badly (split R-hat 1.4-1.5, 4 effective draws of `f` and
`σ` in 300 on a 12-fold skirt): the turns' norm and their scale trade along a curved ridge
that one metric does not follow; with `τ` fixed, R-hat 1.02-1.06 and no divergences.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .coords import F_CAP
from .report import _covariance, _jacobians
from .problems import _point_rows
from .residuals import FIXED_PRIOR, _data_count, _residuals

# How each fit coordinate maps to a bounded quantity, for the prior's Jacobian (`_kinds`).
_FLAT, _UNIT, _DRAW, _RATIO = 0, 1, 2, 3
SCALES = 2   # the prior's log-scales in the chain (shifts, turns), sampled where fitted
# Held turns sampled (`free_turns`): their scale `τ` (radians, the turns' standard deviation)
# has a prior uniform on (0, TURN_SCALE), an amplitude `√3·τ` up to the turns' cap.
TURN_SCALE = F_CAP / 3**0.5


class _Setup(NamedTuple):
    active: np.ndarray      # which of the flat coordinates are sampled (a mask)
    share: np.ndarray       # the weight of each data row
    data_rows: np.ndarray   # the rows of the residuals that are data (indices)
    prior_rows: np.ndarray  # the prior's rows
    count: int              # N, the independent numbers of the data
    sigma2: float           # σ̂², the fit's noise variance
    metric: np.ndarray      # the inverse mass matrix (x, u, log σ)
    kinds: np.ndarray       # per flat coordinate: `_FLAT`, `_UNIT`, `_DRAW` or `_RATIO`
    scales: np.ndarray      # (shifts, turns): whether the prior's scale is sampled (`u`)
    counts: np.ndarray      # (shifts, turns): the active latents under each scale
    free_mask: np.ndarray   # which flat coordinates are held turns sampled (`η`, `_theta`)
    tau: float              # their scale `τ` (radians, `_turn_scale`)

    def arrays(self) -> dict:
        """The fields as the compiled chains take them (arrays)."""
        return {name: jnp.asarray(v) for name, v in self._asdict().items()}


def _setup(theta, args, spec, result, natural: bool = True, hierarchical=True,
           free_turns: bool = False, covariance=None) -> _Setup:
    """The sampled coordinates, the likelihood's rows and weights, and the Laplace metric;
    `hierarchical` (one or two bools, shifts and turns): which of a fitted prior's scales
    may be sampled; `free_turns`: turns that the criterion held are sampled, standard
    normal at a scale `τ` (`args` from `_marginal_args`; module docstring), here the broad
    `TURN_SCALE / 2` that `_scaled` starts from and replaces. `covariance`: the solution's
    `_covariance`, where the caller has it already."""
    distinct = int(result.points_count)
    c = covariance if covariance is not None else _covariance(theta, args, spec, result.rss,
                                                              distinct)
    J = c.J
    active = np.any(J != 0, axis=0)
    rows = _data_count(args, spec)
    if spec.loss == "chamfer":
        fwd = 2 * int(args["points"].shape[0])
        held = _point_rows(args)   # the rows of the target's data (a sparse one's padded)
        n = min(distinct, held)
        data_rows = np.arange(rows)   # both ways, each half of the `n` numbers (a sparse
        # target's rows back come weighted already: their squares by `held / (fwd // 2)`)
        share = np.where(data_rows < fwd, 0.5 * n / held,
                         0.5 * n / spec.samples * (fwd // 2) / held)
        count = n
    else:
        data_rows, share, count = np.arange(rows), np.ones(rows), rows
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
    free_mask = active & (group == 2) & bool(free_turns)
    if np.any(free_mask):   # standard normal coordinates, no `tanh` Jacobian (`_theta`)
        kinds = np.where(free_mask, _FLAT, kinds)
        scales = scales & np.array([True, False])
    return _Setup(active, share, data_rows, prior_rows, count, sigma2, metric,
                  np.where(active, kinds, _FLAT).astype(np.int32), scales, counts,
                  free_mask, TURN_SCALE / 2)


TAU_GRID = 400   # points of the held turns' scale's marginal (`_turn_scale`)
TAU_QUANTILE = 0.9


def _scaled(setup: _Setup, x0, theta, args, spec) -> _Setup:
    """`setup` (with held turns sampled) at their scale `τ` (`_turn_scale`), linearised at
    the density's mode with the turns free at the broad scale `setup.tau`, found by Newton's
    steps from `x0` (the held solution)."""
    x, _, _ = _laplace(x0, theta, args, setup.arrays(), spec=spec, steps=RESTART_STEPS)
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    free = _theta(x, flat, unravel, setup.arrays())
    r, J = (np.asarray(v) for v in _jacobians(free, args, spec=spec)[:2])
    tau = _turn_scale(J, r, setup, np.asarray(jax.flatten_util.ravel_pytree(free)[0]))
    return setup._replace(tau=tau)


def _turn_scale(J, r, setup: _Setup, point) -> float:
    """The held turns' scale `τ`: the `TAU_QUANTILE` quantile of its marginal posterior,
    uniform on (0, TURN_SCALE), its evidence from the model linearised at `point` (turns
    `~ N(0, τ²)`, the other coordinates integrated out):
    `Σ −½ log(1 + τ'²λ) − ½ ŵ²λ/(1 + τ'²λ)`, `λ` the eigenvalues of the turns' precision
    given the rest, `ŵ` the turns' least-squares values along their eigenvectors, `τ' =
    τ/F_CAP`. The noise is the residuals' over the `count` numbers less the effective
    parameters of the rest (the trace of its hat matrix). Linearised at the held solution
    (turns 0) instead, `τ` came out well below the truth where the shifts had taken up the
    turns' effect (calibration hem 8: `f` ≤ 0.14 against a true 0.39, turns that the fit
    finds at half the noise; from the free mode, ≤ 0.45)."""
    on = np.flatnonzero(setup.active)
    rows, share = setup.data_rows, setup.share
    Jd, Jp = J[rows][:, on], J[setup.prior_rows][:, on]
    t = setup.free_mask[on]
    rest = ~t
    data_info = (Jd.T * share) @ Jd
    prec = data_info + Jp.T @ Jp
    c_inv = np.linalg.pinv(prec[np.ix_(rest, rest)], rcond=1e-12)
    dof = float(np.trace(data_info[np.ix_(rest, rest)] @ c_inv))
    sigma2 = max(float(np.sum(share * r[rows] ** 2)) / max(setup.count - dof, 1.0), 1e-12)
    grad = -(Jd.T @ (share * r[rows]) + Jp.T @ r[setup.prior_rows])
    b = prec[np.ix_(t, rest)]
    schur = (prec[np.ix_(t, t)] - b @ c_inv @ b.T) / sigma2
    g = (grad[t] - b @ c_inv @ grad[rest]) / sigma2
    lam, vec = np.linalg.eigh(0.5 * (schur + schur.T))
    lam = np.maximum(lam, 0.0)
    w_hat = vec.T @ (point[on][t] + np.linalg.pinv(schur, rcond=1e-12) @ g)
    taus = TURN_SCALE * (np.arange(TAU_GRID) + 0.5) / TAU_GRID
    s2 = (taus / F_CAP)[:, None] ** 2
    log_ev = np.sum(-0.5 * np.log1p(s2 * lam) - 0.5 * w_hat**2 * lam / (1 + s2 * lam), axis=1)
    w = np.exp(log_ev - log_ev.max())
    cdf = np.cumsum(w) / np.sum(w)
    return float(taus[min(np.searchsorted(cdf, TAU_QUANTILE), TAU_GRID - 1)])


def _kinds(theta, spec) -> np.ndarray:
    """Per flat coordinate, the quantity it maps to (`coords._unpack`): `_UNIT` for `h` and
    `e1` (a sigmoid), `_DRAW` for a `tanh`-bounded standard draw (an open curve's shifts, the
    turns; a closed curve's log-widths and log-shares are not bounded), `_RATIO` for a free
    fabric (`chord·(1 + softplus)`), `_FLAT` for the rest (place, phase, size)."""
    code = {"h": _UNIT, "e1": _UNIT, "turn": _DRAW, "fabric": _RATIO}
    if not spec.closed:
        code["div"] = _DRAW
    return _flat_codes(theta, code)


def _flat(theta) -> np.ndarray:
    """The coordinates of `theta` flat, in `ravel_pytree`'s order (the Jacobians' columns),
    in numpy: `ravel_pytree` of a numpy pytree dispatches a JAX program (about 2 ms a call,
    and 0.15 s to compile it for each new layout in each process)."""
    return np.concatenate([np.ravel(np.asarray(v)) for v in jax.tree_util.tree_leaves(theta)])


def _flat_codes(theta, code: dict) -> np.ndarray:
    """Per flat coordinate of `theta` (in `ravel_pytree`'s order), the code of its entry's
    name (`code[name]`, 0 for names not given)."""
    return _flat({name: np.full(np.shape(v), code.get(name, 0), np.int32)
                  for name, v in theta.items()})


def _log_jacobian(x, kinds):
    """`log |det ∂(natural)/∂x|` of the coordinates `x` by their `kinds` (`_kinds`): a
    sigmoid's `σ(x)·σ(−x)`, `tanh`'s `1 − tanh²(x)`, softplus's `σ(x)`."""
    log_sig = jax.nn.log_sigmoid
    sech2 = 2 * (jnp.log(2.0) - jnp.abs(x) - jnp.log1p(jnp.exp(-2 * jnp.abs(x))))
    return jnp.sum(jnp.select([kinds == _UNIT, kinds == _DRAW, kinds == _RATIO],
                              [log_sig(x) + log_sig(-x), sech2, log_sig(x)], 0.0))


def _marginal_args(args):
    """The problem whose held turns are sampled (`free_turns`): the turns seen by the model,
    and no prior residuals on them (their prior is the standard normal of `η`, `_theta`)."""
    return {**args, "turns_on": jnp.ones_like(args["turns_on"]),
            "prior": args["prior"].at[1].set(0.0)}


def _theta(x, flat, unravel, setup: dict):
    """The fit coordinates of a point `x` of the chain: the active ones from `x`, the rest at
    the solution `flat`; held turns that are sampled (`free_mask`) are `η·τ/F_CAP`, so that
    a turn `F_CAP·tanh(τ·η/F_CAP)` is `≈ τ·η`, `η` standard normal."""
    coords = jnp.where(setup["free_mask"], x[:-SCALES - 1] * setup["tau"] / F_CAP,
                       x[:-SCALES - 1])
    return unravel(jnp.where(setup["active"], coords, flat))


def _log_density(x, flat, unravel, args, spec, setup: dict):
    """`log p(x, u, σ)` (module docstring) of the sampled coordinates, the prior's log-scales
    `u` (`SCALES` of them) and `log σ` (last)."""
    coords, u, log_sigma = x[:-SCALES - 1], x[-SCALES - 1:-1], x[-1]
    theta = _theta(x, flat, unravel, setup)
    u_on = jnp.where(setup["scales"], u, 0.0)
    # a scale `a·exp(u)` divides the prior's weights by `exp(u)`
    r = _residuals(theta, {**args, "prior": args["prior"] * jnp.exp(-u_on)}, spec)
    data = jnp.sum(setup["share"] * r[setup["data_rows"]] ** 2)
    prior = jnp.sum(r[setup["prior_rows"]] ** 2)
    nuisance = (jnp.sum(jnp.where(setup["active"], 0.0, coords - flat) ** 2)
                + jnp.sum(jnp.where(setup["scales"], 0.0, u) ** 2))
    # each latent's Gaussian normaliser `−log(scale)`, and the scale uniform: `(1 − m)·u`;
    # held turns that are sampled: standard normal `η`
    hyper = (jnp.sum(jnp.where(setup["scales"], (1 - setup["counts"]) * u, 0.0))
             - jnp.sum(jnp.where(setup["free_mask"], coords, 0.0) ** 2) / 2)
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
