"""Levenberg–Marquardt (`lm._NormalLevenbergMarquardt`): the iterates of optimistix's own,
no Jacobian where it stops, and the fits' faster-growing trust region."""

import dataclasses

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import fitkoch as fk
from fitkoch import _fit
from fitkoch._fit import lm
from fitkoch._fit.coords import _Spec
from fitkoch._fit.problems import _take
from fitkoch._fit.residuals import _residuals
from fitkoch._fit.starts import _best_starts

from _cases import HEM_TRUTH as TRUTH, low_jitter_hem


@pytest.fixture(scope="module")
def target():
    return low_jitter_hem()


def test_normal_levenberg_marquardt_follows_optimistix(target):
    """`_NormalLevenbergMarquardt` (the residuals alone at each point tried, the normal
    equations once per accepted point, the predicted reduction from them) takes the steps
    of `optx.LevenbergMarquardt` to rounding: the same steps accepted and rejected (the
    trust region shrinks, then grows again) and the same iterates, under optimistix's
    trust region and under the fits' own (`FitOptions().lm_trust`)."""
    t = _fit.prepare_target(target)
    spec = _Spec(capacity=8, samples=64, loss="arclength", fabric_free=True, turns=0)
    thetas, per, shared, _ = _best_starts(t, spec, [7], None, 0.05, 1)
    theta, args = _take(thetas, 0), {**shared, **_take(per, 0)}

    def solve(options, normal, steps):
        solver = lm._solver("lm", dataclasses.replace(options, normal_lm=normal))

        @jax.jit
        def run(th):
            sol = optx.least_squares(lambda y, a: _residuals(y, a, spec), solver, th, args,
                                     max_steps=steps, throw=False)
            return sol.value, sol.stats["num_steps"], sol.state.num_accepted_steps

        value, n, accepted = run(theta)
        return jax.flatten_util.ravel_pytree(value)[0], int(n), int(accepted)

    for options in (fk.FitOptions(lm_trust=None, tol=(1e-8, 1e-8)), fk.FitOptions()):
        for steps in (3, 40):
            y_ours, n_ours, acc_ours = solve(options, True, steps)
            y_optx, n_optx, acc_optx = solve(options, False, steps)
            assert (n_ours, acc_ours) == (n_optx, acc_optx)
            np.testing.assert_allclose(y_ours, y_optx, rtol=1e-7, atol=1e-9)
        assert not np.allclose(y_ours, jax.flatten_util.ravel_pytree(theta)[0])
        if options.lm_trust is None:
            assert acc_ours < n_ours   # some steps were rejected: the damping changed


def test_normal_levenberg_marquardt_skips_the_jacobian_where_it_stops(target):
    """At the accepted point where the solver's termination test stops it, no normal
    equations are formed (they would serve a step never taken): at the end `JᵀJ` is zero,
    where it is not when the solve stops at its step limit instead."""
    t = _fit.prepare_target(target)
    spec = _Spec(capacity=TRUTH["n"], samples=64, loss="arclength", fabric_free=False,
                 turns=3)
    thetas, per, shared, _ = _best_starts(t, spec, [TRUTH["n"]], TRUTH["fabric"], 0.05, 1)
    theta, args = _take(thetas, 0), {**shared, **_take(per, 0)}
    solver = lm._solver("lm", fk.FitOptions())

    def solve(steps):
        @jax.jit
        def run(th):
            sol = optx.least_squares(lambda y, a: _residuals(y, a, spec), solver, th, args,
                                     max_steps=steps, throw=False)
            return sol.stats["num_steps"], sol.result._value, sol.state.jtj

        return [np.asarray(x) for x in run(theta)]

    n_done, code_done, jtj_done = solve(256)
    assert code_done == 0 and n_done > 3 and not np.any(jtj_done)
    _, code_cut, jtj_cut = solve(int(n_done) - 2)   # stopped short: no termination
    assert code_cut != 0 and np.any(jtj_cut)


def test_faster_growing_trust_region_takes_fewer_steps_to_the_same_cost():
    """The library's Levenberg–Marquardt grows its trust region by `LM_TRUST` (tenfold after
    a step whose reduction ratio is at least 0.75). On a noise-free hem, from the best grid
    starts of the fixed-n problem with every latent free, it takes fewer steps in all than
    optimistix's default region (0.99, 3.5), and reaches the same cost from each start.
    (On noisy hems this problem's step counts go either way; the README has the figures.)"""
    assert fk.FitOptions().lm_trust == (0.75, 10.0)
    fast = lm._solver("lm", fk.FitOptions())
    assert (fast.high_cutoff, fast.high_constant) == fk.FitOptions().lm_trust
    pts = np.asarray(fk.buckling_curve(fk.KochParams(**TRUTH), key=jax.random.key(3),
                                       points=300).points)
    t = _fit.prepare_target(pts)
    spec = _Spec(capacity=TRUTH["n"], samples=128, loss="arclength", fabric_free=False,
                 turns=3)
    thetas, per, shared, _ = _best_starts(t, spec, [TRUTH["n"]], TRUTH["fabric"], 0.05, 4)

    def solve(solver):
        @jax.jit
        def run(th, a):
            sol = optx.least_squares(lambda y, b: _residuals(y, b, spec), solver, th, a,
                                     max_steps=256, throw=False)
            cost = jnp.sum(sol.state.residual ** 2)
            return sol.stats["num_steps"], sol.result._value, cost

        out = [run(_take(thetas, i), {**shared, **_take(per, i)})
               for i in range(len(per["sign"]))]
        return [np.array([float(o[j]) for o in out]) for j in range(3)]

    default = lm._solver("lm", fk.FitOptions(lm_trust=None))
    steps_fast, code_fast, cost_fast = solve(fast)
    steps_default, code_default, cost_default = solve(default)
    assert not np.any(code_fast) and not np.any(code_default)
    assert steps_fast.sum() < steps_default.sum()
    np.testing.assert_allclose(cost_fast, cost_default, rtol=1e-8)
