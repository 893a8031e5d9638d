"""Compiled solves: a batch of problems solved in one traced program (`_solve_batch`,
`_solve_single`), their costs at the start (`_costs`), the best solve of each label
(`_solve`), in rounds until settled (`_solve_until`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import _traced
from .coords import _Spec
from .problems import _one, _stack, _take
from .residuals import _data_count, _jacobian, _residuals

CHUNK = 50       # steps per round of a nearest-point fit ...
STATIONARY = 1e-3  # ... which has converged when a round lowers its cost by less than this


class FitError(RuntimeError):
    """A fit could not produce a result."""


def _require_x64(what: str = "a fit"):
    """Raise `FitError` unless JAX computes in 64-bit floats: the fits' solves, standard
    errors and posterior need them (in 32-bit floats the solves stall or turn non-finite).
    The generators work in either. Called by the fitting entry points before any work."""
    if not jax.config.jax_enable_x64:
        raise FitError(f"{what} needs 64-bit floats, and JAX has them off: call "
                       "jax.config.update('jax_enable_x64', True) at the start (before any "
                       "JAX array is made), or set JAX_ENABLE_X64=1; the command line does so "
                       "itself")


def _solve_one(theta0, args, spec: _Spec, max_steps: int):
    """Solve one problem from `theta0`: `(solution, result code, steps, data RSS, cost)`,
    the solution NaN where the residuals are not finite."""
    # Imported where a program is traced: a command whose programs are all cached loads
    # them without optimistix (and lineax) being imported at all.
    import optimistix as optx

    from .lm import _NormalLevenbergMarquardt, _solver

    # At a fixed fold count the prior's rows (after the data's) each depend on one
    # coordinate, so their part of `JᵀJ` is a diagonal (a fitted count moves their
    # weights), and a nearest-point problem's `J` is built from its structure.
    fixed = not spec.relaxed
    jacobian = None
    if fixed and spec.loss == "chamfer" and spec.options.structured_jacobian:
        jacobian = jax.tree_util.Partial(functools.partial(_jacobian, spec=spec), args)
    solver = _solver(spec.solver, spec.options, _data_count(args, spec) if fixed else None,
                     jacobian)
    sol = optx.least_squares(lambda th, a: _residuals(th, a, spec), solver, theta0, args,
                             max_steps=max_steps, throw=False)
    # The residuals at the accepted point, kept by the solver: evaluating them again would
    # put another copy of the model into the program.
    if isinstance(solver, _NormalLevenbergMarquardt):
        res = sol.state.residual
    elif isinstance(solver, optx.AbstractGaussNewton):
        res = sol.state.f_info.residual
    else:
        res = _residuals(sol.value, args, spec)
    n_data = _data_count(args, spec)
    value = jax.tree_util.tree_map(
        lambda v: jnp.where(jnp.all(jnp.isfinite(res)), v, jnp.nan), sol.value)
    return (value, sol.result._value, sol.stats["num_steps"], jnp.sum(res[:n_data] ** 2),
            jnp.sum(res ** 2))


@_traced.program()
def _solve_batch(thetas, per, shared, spec: _Spec, max_steps: int):
    """Solve every problem of a batch in one program: `thetas` and `per` carry a leading
    batch axis, `shared` is the same for all. The problems are solved one after another
    (`lax.map`), not side by side (`vmap`): under `vmap` the solver's loop runs until its
    slowest problem stops and both sides of every branch are evaluated, and the program
    takes longer to trace and compile (docs/design.md)."""
    return jax.lax.map(
        lambda a: _solve_one(a[0], {**shared, **a[1]}, spec, max_steps), (thetas, per))


@_traced.program()
def _solve_single(theta, per, shared, spec: _Spec, max_steps: int):
    """`_solve_batch` for a batch of one, without the loop over the batch."""
    out = _solve_one(_take(theta, 0), {**shared, **_take(per, 0)}, spec, max_steps)
    return _one(out)


@_traced.program()
def _costs(thetas, per, block, shared, spec: _Spec):
    """The cost (sum of squared residuals) of every problem of a batch at its start, the
    problems in blocks: `thetas` and `per` of shape `(U, S, ...)`, `block` (U, ...) what the
    S problems of a block share (the sampling matrix of their fold count)."""
    def one_block(ths, ps, b):
        return jax.vmap(lambda th, p: jnp.sum(_residuals(th, {**shared, **b, **p}, spec) ** 2))(
            ths, ps)

    return jax.vmap(one_block)(thetas, per, block)


def _costs_call(thetas, per, block, shared, spec: _Spec):
    """The `_costs` call (`(program, args, static)`) of `R = U·S` problems given flat
    (R, ...), `block` holding each run of S consecutive problems' shared fields (U, ...): a
    block's problems share one sampling matrix, and one matrix product for S starts is far
    cheaper than S products with copies of the matrix (and than building the copies)."""
    units = jax.tree_util.tree_leaves(block)[0].shape[0] if block else 1
    rows = jax.tree_util.tree_leaves(per)[0].shape[0]
    fold = lambda v: np.asarray(v).reshape((units, rows // units) + np.shape(v)[1:])  # noqa: E731
    return _costs, (jax.tree_util.tree_map(fold, thetas), jax.tree_util.tree_map(fold, per),
                    block, shared), dict(spec=spec)


def _start_costs(thetas, per, block, shared, spec: _Spec):
    """`_costs` of the problems of `_costs_call`, flat (R,)."""
    prog, args, static = _costs_call(thetas, per, block, shared, spec)
    return np.asarray(prog(*args, **static)).reshape(-1)


def _finite(cost):
    """Costs as numpy, with failed (non-finite) solves ranked last."""
    cost = np.asarray(cost)
    return np.where(np.isfinite(cost), cost, np.inf)


def _status(code: int, steps: int) -> str:
    """The solver's result as a short status."""
    if code == 0:
        return "converged"
    import optimistix as optx

    if code in (int(optx.RESULTS.max_steps_reached._value),
                int(optx.RESULTS.nonlinear_max_steps_reached._value)):
        return f"the solver stopped at its step limit ({steps} steps) before converging"
    first = optx.RESULTS._index_to_message[code].split(".")[0]
    return f"the solver failed after {steps} steps: {first[0].lower() + first[1:]}"


class _Solved(NamedTuple):
    """The best of a batch of solves."""

    theta: dict
    args: dict
    code: int
    steps: int
    rss: float
    cost: float
    index: int


def _solve_call(thetas, per, shared, spec: _Spec, max_steps: int):
    """The program call (`(program, args, static)`) that solves a batch of problems (with
    the tolerances and solver settings of `spec.options`)."""
    single = jax.tree_util.tree_leaves(per)[0].shape[0] == 1
    return ((_solve_single if single else _solve_batch), (thetas, per, shared),
            dict(spec=spec, max_steps=max_steps))


def _solve(thetas, per, shared, spec: _Spec, max_steps: int, labels=None):
    """Solve a batch of problems at once. Without `labels`: the best solution; with `labels`
    (one per problem), the best of each label, as a dict."""
    prog, args, static = _solve_call(thetas, per, shared, spec, max_steps)
    value, code, steps, rss, cost = prog(*args, **static)
    # To numpy once: picking each label's best from device arrays would dispatch an eager
    # slice per leaf, which costs more than the picking.
    value, code, steps, rss = jax.device_get((value, code, steps, rss))
    cost = _finite(cost)
    labels = np.zeros(len(cost), int) if labels is None else np.asarray(labels)
    out = {}
    for lab in dict.fromkeys(labels.tolist()):
        idx = np.flatnonzero(labels == lab)
        i = int(idx[np.argmin(cost[idx])])
        out[lab] = _Solved(_take(value, i), {**shared, **_take(per, i)}, int(code[i]),
                           int(steps[i]), float(rss[i]), float(cost[i]), i)
    return out


def _solve_until(thetas, per, shared, spec: _Spec, max_steps: int, *, labels,
                 chunk: int = CHUNK, stationary: float = STATIONARY):
    """`_solve` in rounds of `chunk` steps (up to `max_steps` in all), each from the last
    round's solution of every label, until every label has converged: the solver met its
    tolerance, or a round lowered the cost by less than `stationary` (relative). Nearest-point
    residuals need this: where their matches switch from one segment to the next the cost is
    only piecewise smooth, and Levenberg–Marquardt can go on with small steps that its own
    tolerance never calls done (far less often since the residuals are taken across their
    segments, `_across`)."""
    labels = list(labels)
    out, steps = None, {lab: 0 for lab in labels}
    while True:
        new = _solve(thetas, per, shared, spec, chunk, labels)
        done = {}
        for lab, s in new.items():
            steps[lab] += s.steps
            calm = out is not None and out[lab].cost - s.cost <= stationary * abs(out[lab].cost)
            done[lab] = s.code == 0 or bool(calm)
            new[lab] = s._replace(code=0 if done[lab] else s.code, steps=steps[lab])
        out = new
        if all(done.values()) or max(steps.values()) >= max_steps:
            return out
        thetas = _stack([out[lab].theta for lab in labels])
