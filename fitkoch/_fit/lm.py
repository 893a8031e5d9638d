"""The solvers: Levenberg–Marquardt as an optimistix solver of fitkoch's own
(`_NormalLevenbergMarquardt`: the residuals alone at each point tried, the normal
equations once per accepted point), optimistix's own for comparison, and Dogleg and BFGS
(`_solver`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import lineax as lx
import optimistix as optx

from .options import SOLVER_NAMES, FitOptions

# The solvers by name (`fit_hem(solver=...)`, `SOLVER_NAMES`), made by `_solver`.
SOLVERS = dict(zip(SOLVER_NAMES, (optx.LevenbergMarquardt, optx.Dogleg, optx.BFGS)))
# optimistix's trust region (`optx.ClassicalTrustRegion`, from Gould et al.): a step is
# accepted where its reduction ratio is at least `LOW_CUTOFF`, and a rejected step shrinks
# the region by `LOW_CONSTANT`. (The growth, `FitOptions.lm_trust`, is the fits' own.)
LOW_CUTOFF, LOW_CONSTANT = 0.01, 0.25
HIGH_DEFAULT = (0.99, 3.5)   # optimistix's growth: `FitOptions(lm_trust=None)`


def _cauchy_stop(rtol, atol, norm, y, y_diff, f, f_diff):
    """optimistix's Cauchy termination test of its Gauss–Newton solvers (not public there):
    both changes, scaled entry by entry by `atol + rtol·|value|`, of norm below 1."""
    scaled = lambda d, v: jax.tree_util.tree_map(  # noqa: E731
        lambda a, b: jnp.abs(a) / (atol + rtol * jnp.abs(b)), d, v)
    return (norm(scaled(y_diff, y)) < 1) & (norm(scaled(f_diff, f)) < 1)


def _normal_equations(J, r, diagonal_from: int | None):
    """`(JᵀJ, Jᵀr)`; with `diagonal_from`, the rows from there on (each depending on one
    coordinate) enter `JᵀJ` as its diagonal `Σ J²` by column, the dense product taken over
    the rows before them alone."""
    if diagonal_from is None:
        return J.T @ J, J.T @ r
    data = J[:diagonal_from]
    return data.T @ data + jnp.diag(jnp.sum(J[diagonal_from:] ** 2, 0)), J.T @ r


def _damped_step(step_size, jtj, jtr):
    """The damped Gauss–Newton step `−(JᵀJ + λI)⁻¹Jᵀr`, `λ = 1/step_size`, by Cholesky,
    and whether it is finite."""
    eps = jnp.finfo(jtj.dtype).eps
    lam = jnp.where(step_size > eps, 1 / jnp.where(step_size > eps, step_size, 1),
                    jnp.finfo(jtj.dtype).max)
    scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(jtj))), 1.0)
    # The damping of a rejected step can be huge (up to the float maximum): solve the
    # system scaled so that its factor stays finite.
    a = jtj / scale + (lam / scale) * jnp.eye(jtr.size, dtype=jtr.dtype)
    diff = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), jtr / scale)
    ok = jnp.all(jnp.isfinite(diff))
    return -jnp.where(ok, diff, 0.0), ok


class _LMState(eqx.Module):
    """`_NormalLevenbergMarquardt`'s state: the point to try next, and the accepted point's
    residuals and normal equations."""

    first_step: jax.Array
    y_eval: dict            # the point to try at the next step
    residual: jax.Array     # the residuals at the accepted point (zero before the first)
    jtj: jax.Array          # JᵀJ there (zero where the solver stops: no step is taken)
    jtr: jax.Array          # Jᵀr there
    step_size: jax.Array    # the trust region's size, `1/λ`
    terminate: jax.Array
    result: optx.RESULTS
    num_accepted_steps: jax.Array


class _NormalLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg–Marquardt with optimistix's trust region (`optx.ClassicalTrustRegion`'s
    rule, growth `high_cutoff`, `high_constant`) and Cauchy termination test, the same
    iterates as `optx.LevenbergMarquardt` to rounding (tested), computed otherwise:

    - at each point tried, the residuals alone. optimistix linearises the residuals at
      every point tried (`jax.linearize`) and pushes each step through the accepted
      point's linearisation to predict its reduction; here the prediction comes from the
      accepted point's normal equations, `Jᵀr·δ + ½ δᵀJᵀJδ`, the same number.
    - at each accepted point, `J` (by forward mode, or `jacobian`, built from the
      residuals' structure) and the normal equations `JᵀJ`, `Jᵀr`, once; each step size
      tried from there factors the small `(p, p)` system only (`_damped_step`).
    - where the termination test stops the solver at an accepted point, no `J`: its step
      would never be taken.

    A solver of its own rather than a descent (optimistix's `AbstractDescent`) inside
    optimistix's loop, because that loop linearises at every point tried whatever the
    descent needs: the traced program is smaller and is traced and compiled sooner (a
    command's first run, docs/design.md), and a step costs the same."""

    rtol: float
    atol: float
    norm: object = optx.max_norm
    high_cutoff: float = HIGH_DEFAULT[0]
    high_constant: float = HIGH_DEFAULT[1]
    # Where the residuals that each depend on one coordinate begin (the prior's, after the
    # data's), or None (`_normal_equations`).
    diagonal_from: int | None = eqx.field(default=None, static=True)
    # The Jacobian at a point, `y -> J` (a `jax.tree_util.Partial` holding the problem's
    # data: `residuals._jacobian`), or None: `jax.jacfwd` of the residuals.
    jacobian: object = None

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        flat = jax.flatten_util.ravel_pytree(y)[0]
        zeros = lambda s: jnp.zeros(s.shape, s.dtype)  # noqa: E731
        return _LMState(jnp.array(True), y, zeros(f_struct),
                        jnp.zeros((flat.size, flat.size), flat.dtype), jnp.zeros_like(flat),
                        jnp.array(1.0, flat.dtype), jnp.array(False),
                        optx.RESULTS.successful, jnp.array(0))

    def normal(self, fn, y, r, args):
        """The normal equations `(JᵀJ, Jᵀr)` at `y`, whose residuals are `r`."""
        if self.jacobian is not None:
            J = self.jacobian(y)
        else:
            flat, unravel = jax.flatten_util.ravel_pytree(y)
            J = jax.jacfwd(lambda x: fn(unravel(x), args)[0])(flat)
        return _normal_equations(J, r, self.diagonal_from)

    def step(self, fn, y, args, options, state, tags):
        r_eval, _ = fn(state.y_eval, args)
        flat, unravel = jax.flatten_util.ravel_pytree(y)
        d = jax.flatten_util.ravel_pytree(state.y_eval)[0] - flat
        # optimistix's trust-region rule, with the Gauss–Newton model's predicted change
        # of ½‖r‖² from the accepted point's normal equations.
        predicted = state.jtr @ d + 0.5 * d @ (state.jtj @ d)
        change = 0.5 * jnp.sum(r_eval ** 2) - 0.5 * jnp.sum(state.residual ** 2)
        first = state.first_step
        accept = (change <= LOW_CUTOFF * predicted) | first
        good = (change < self.high_cutoff * predicted) & (predicted < 0) & ~first
        step_size = state.step_size * jnp.where(
            accept, jnp.where(good, self.high_constant, 1.0), LOW_CONSTANT)

        def accepted(_):
            y_diff = jax.tree_util.tree_map(lambda a, b: a - b, state.y_eval, y)
            stop = _cauchy_stop(self.rtol, self.atol, self.norm, state.y_eval, y_diff,
                                r_eval, r_eval - state.residual)
            size = flat.size
            jtj, jtr = jax.lax.cond(
                stop, lambda: (jnp.zeros((size, size), flat.dtype), jnp.zeros_like(flat)),
                lambda: self.normal(fn, state.y_eval, r_eval, args))
            return state.y_eval, r_eval, jtj, jtr, stop

        def rejected(_):
            return y, state.residual, state.jtj, state.jtr, jnp.array(False)

        y, r, jtj, jtr, stop = jax.lax.cond(accept, accepted, rejected, None)
        diff, ok = _damped_step(step_size, jtj, jtr)
        y_eval = unravel(jax.flatten_util.ravel_pytree(y)[0] + diff)
        result = optx.RESULTS.where(ok, optx.RESULTS.successful, optx.RESULTS.singular)
        state = _LMState(jnp.array(False), y_eval, r, jtj, jtr, step_size, stop, result,
                         state.num_accepted_steps + accept.astype(int))
        return y, state, None

    def terminate(self, fn, y, args, options, state, tags):
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def _solver(name: str, options: FitOptions, diagonal_from: int | None = None,
            jacobian=None):
    """The solver `name` (`SOLVERS`) with the tolerances `options.tol`.
    Levenberg–Marquardt is `_NormalLevenbergMarquardt` (`diagonal_from` and `jacobian` as
    there; unless `options.normal_lm` is off: then `optx.LevenbergMarquardt`), its trust
    region grown as `options.lm_trust` says. Dogleg solves its Newton steps by the normal
    equations and Cholesky (`JᵀJ`, a few dozen parameters): on CPU far faster per step
    than the default QR of the materialised Jacobian."""
    rtol, atol = options.tol
    if name == "bfgs":
        return optx.BFGS(rtol=rtol, atol=atol)
    high = options.lm_trust if options.lm_trust is not None else HIGH_DEFAULT
    if name == "lm" and options.normal_lm:
        return _NormalLevenbergMarquardt(rtol, atol, high_cutoff=high[0],
                                         high_constant=high[1], diagonal_from=diagonal_from,
                                         jacobian=jacobian)
    solver = SOLVERS[name](rtol=rtol, atol=atol, linear_solver=lx.Normal(lx.Cholesky()))
    if name == "lm" and options.lm_trust is not None:
        solver = eqx.tree_at(lambda s: s.search, solver,
                             optx.ClassicalTrustRegion(high_cutoff=high[0],
                                                       high_constant=high[1]))
    return solver
