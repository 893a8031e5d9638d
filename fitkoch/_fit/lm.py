"""The solvers: optimistix Levenberg–Marquardt with its damped step taken from normal
equations formed once per accepted point (`_NormalDampedNewton`), its trust region as
`FitOptions.lm_trust` says; Dogleg and BFGS for comparison (`_solver`).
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


class _NormalState(eqx.Module):
    """`_NormalDampedNewton`'s state: the normal equations at the last accepted point."""

    y: dict          # the accepted point (its structure unravels the steps)
    residual: jax.Array  # the residuals there (zero before the first point, as optimistix's)
    jtj: jax.Array   # JᵀJ there
    jtr: jax.Array   # Jᵀr there


def _cauchy_stop(rtol, atol, norm, y, y_diff, f, f_diff):
    """optimistix's Cauchy termination test of its Gauss–Newton solvers (not public there):
    both changes, scaled entry by entry by `atol + rtol·|value|`, of norm below 1."""
    scaled = lambda d, v: jax.tree_util.tree_map(  # noqa: E731
        lambda a, b: jnp.abs(a) / (atol + rtol * jnp.abs(b)), d, v)
    return (norm(scaled(y_diff, y)) < 1) & (norm(scaled(f_diff, f)) < 1)


class _NormalDampedNewton(optx.AbstractDescent):
    """optimistix's damped Newton (Levenberg–Marquardt) descent, `−(JᵀJ + λI)⁻¹Jᵀr` with
    `λ = 1/step_size`, solved from the normal equations formed *once per accepted point*.

    optimistix's own `DampedNewtonDescent` hands lineax a matrix-free damped operator, which
    (with `lx.Normal`) is materialised afresh at every step, accepted or not: a forward pass
    and a transposed pass per fit coordinate. Here `query` (called by the solver only when
    its trust-region search accepts a point) materialises `J` by forward mode (one pass per
    coordinate) and keeps `JᵀJ` and `Jᵀr`; `step` (called at every step size the search
    tries) only factors the small `(p, p)` system. The same step, to rounding: the search,
    the termination test and the iterates are optimistix's.

    The accepted point at which the solver stops needs no Jacobian: the step from it is never
    taken. `query` makes the solver's own termination test (`optx`'s Cauchy test on the
    change of the point and of the residuals since the last accepted point, with the
    solver's `rtol`, `atol` and `norm`), from the same numbers, and where it says stop it
    leaves `JᵀJ` and `Jᵀr` at zero: one Jacobian fewer a solve, the same iterates and the
    same solution."""

    rtol: float = 0.0
    atol: float = 0.0
    norm: object = optx.max_norm
    # Where the residuals that each depend on one coordinate begin (the prior's, after the
    # data's), or None: their part of `JᵀJ` is its diagonal, `Σ J²` by column, and the
    # dense product covers the data's rows alone (a capacity-32 photo's 828 rows: 512).
    diagonal_from: int | None = eqx.field(default=None, static=True)
    # The Jacobian at a point, built from the residuals' structure (`y -> J`, a
    # `jax.tree_util.Partial` holding the problem's data: `residuals._jacobian`), or None:
    # `J` one forward pass of the linearised residuals per coordinate.
    jacobian: object = None

    def init(self, y, f_info_struct):
        flat = jax.flatten_util.ravel_pytree(y)[0]
        residual = jnp.zeros(f_info_struct.residual.shape, f_info_struct.residual.dtype)
        return _NormalState(y, residual, jnp.zeros((flat.size, flat.size), flat.dtype),
                            jnp.zeros_like(flat))

    def query(self, y, f_info, state):
        flat, unravel = jax.flatten_util.ravel_pytree(y)
        r = f_info.residual
        y_diff = jax.tree_util.tree_map(lambda a, b: a - b, y, state.y)
        stop = _cauchy_stop(self.rtol, self.atol, self.norm, y, y_diff, r, r - state.residual)

        def normal(_):
            if self.jacobian is not None:
                J = self.jacobian(y)
            else:
                eye = jnp.eye(flat.size, dtype=flat.dtype)
                J = jax.vmap(lambda e: f_info.jac.mv(unravel(e)), out_axes=1)(eye)
            if self.diagonal_from is None:
                return J.T @ J, J.T @ r
            data = J[: self.diagonal_from]
            return data.T @ data + jnp.diag(jnp.sum(J[self.diagonal_from:] ** 2, 0)), J.T @ r

        def none(_):
            return jnp.zeros((flat.size, flat.size), flat.dtype), jnp.zeros_like(flat)

        jtj, jtr = jax.lax.cond(stop, none, normal, None)
        return _NormalState(y, r, jtj, jtr)

    def step(self, step_size, state):
        eps = jnp.finfo(state.jtj.dtype).eps
        lam = jnp.where(step_size > eps, 1 / jnp.where(step_size > eps, step_size, 1),
                        jnp.finfo(state.jtj.dtype).max)
        scale = jnp.maximum(jnp.max(jnp.abs(jnp.diag(state.jtj))), 1.0)
        # The damping of a rejected step can be huge (up to the float maximum): solve the
        # system scaled so that its factor stays finite.
        a = state.jtj / scale + (lam / scale) * jnp.eye(state.jtr.size, dtype=state.jtr.dtype)
        factor = jax.scipy.linalg.cho_factor(a)
        diff = jax.scipy.linalg.cho_solve(factor, state.jtr / scale)
        ok = jnp.all(jnp.isfinite(diff))
        unravel = jax.flatten_util.ravel_pytree(state.y)[1]
        return unravel(-jnp.where(ok, diff, 0.0)), optx.RESULTS.where(
            ok, optx.RESULTS.successful, optx.RESULTS.singular)


def _solver(name: str, options: FitOptions, diagonal_from: int | None = None,
            jacobian=None):
    """The optimistix solver `name` (`SOLVERS`) with the tolerances `options.tol`.
    Levenberg–Marquardt is `optx.LevenbergMarquardt` with its damped step taken by
    `_NormalDampedNewton` (unless `options.normal_lm` is off; `diagonal_from` and
    `jacobian` as there) and its trust region grown as `options.lm_trust` says. Dogleg
    solves its Newton steps by the normal equations and Cholesky (`JᵀJ`, a few dozen
    parameters): on CPU far faster per step than the default QR of the materialised
    Jacobian."""
    rtol, atol = options.tol
    if name == "bfgs":
        return optx.BFGS(rtol=rtol, atol=atol)
    solver = SOLVERS[name](rtol=rtol, atol=atol, linear_solver=lx.Normal(lx.Cholesky()))
    if name == "lm" and options.normal_lm:
        solver = eqx.tree_at(lambda s: s.descent, solver,
                             _NormalDampedNewton(solver.rtol, solver.atol, solver.norm,
                                                 diagonal_from, jacobian))
    if name == "lm" and options.lm_trust is not None:
        cutoff, grow = options.lm_trust
        solver = eqx.tree_at(lambda s: s.search, solver,
                             optx.ClassicalTrustRegion(high_cutoff=cutoff, high_constant=grow))
    return solver
