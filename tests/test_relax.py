"""The relaxed generator: the exact one with its discrete steps smoothed (issue: fitting).

Two relaxations share the exact code path: the constrained mode's stopping rule as sigmoid
gates of temperature `tau`, and a real fold count `folds` within a padded capacity of folds.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _spline

PARAMS = dict(chord=100.0, fabric=150.0, h=0.6, e1=0.1, k=2.0, f=0.2)


def _constrained(p, key, tau):
    return fk.generate_curve(p, key=key, mode="constrained", points=300, max_depth=6, tau=tau)


@pytest.mark.parametrize("n", [3, 6])
def test_hard_limit_reproduces_exact(n):
    p = fk.KochParams(n=n, **PARAMS)
    key = jax.random.key(3)
    exact = _constrained(p, key, None)
    relaxed = _constrained(p, key, jnp.asarray(1e-7))
    assert float(jnp.max(jnp.abs(relaxed.points - exact.points))) < 1e-9
    assert np.array_equal(np.asarray(relaxed.depth), np.asarray(exact.depth))


def test_relaxed_converges_as_tau_falls():
    p = fk.KochParams(n=6, **PARAMS)
    key = jax.random.key(4)
    exact = _constrained(p, key, None)
    errors = [float(jnp.max(jnp.abs(_constrained(p, key, jnp.asarray(tau)).points - exact.points)))
              for tau in (0.3, 0.1, 0.03, 0.01)]
    assert errors[0] > 1e-3  # the relaxation does change the curve at a high temperature
    assert all(b < a for a, b in zip(errors, errors[1:])), errors


@jax.jit
def _padded_curve(p, draws, folds):
    """A free hem of `folds` (real) folds inside the capacity `p.n`, through the shared code."""
    ctrl, _ = fk.free_control_points(p, draws, folds=folds)
    knots = _spline.relaxed_clamped_knots(ctrl.shape[0], 4 * folds + 1)
    return fk.bspline_eval(ctrl, knots, jnp.linspace(0.0, 1.0, 200))


def test_padded_integer_fold_count_is_the_exact_curve():
    cap, n = 12, 7
    big = fk.KochParams(n=cap, **PARAMS)
    draws = fk.draw_standard(key=jax.random.key(5), n=cap)
    small = fk.KochParams(n=n, **PARAMS)
    own = fk.StandardDraws(div=draws.div[: n - 1], turn=draws.turn[:n])
    exact = fk.generate_curve(small, draws=own, points=200).points
    padded = _padded_curve(big, draws, jnp.asarray(float(n)))
    assert float(jnp.max(jnp.abs(padded - exact))) < 1e-9


def test_fold_count_relaxation_is_continuous():
    big = fk.KochParams(n=10, **PARAMS)
    draws = fk.draw_standard(key=jax.random.key(6), n=10)
    at = _padded_curve(big, draws, jnp.asarray(6.0))
    gaps = [float(jnp.max(jnp.abs(_padded_curve(big, draws, jnp.asarray(6.0 + eps)) - at)))
            for eps in (1e-2, 1e-3, 1e-4)]
    assert all(b < a for a, b in zip(gaps, gaps[1:])) and gaps[-1] < 1e-2, gaps


@jax.jit
def _scalar(theta, draws, folds, tau):
    h, e1, chord, fabric, k, f = theta
    p = fk.KochParams(n=8, chord=chord, fabric=fabric, h=h, e1=e1, k=k, f=f)
    free = _padded_curve(p, draws, folds)
    cons = fk.generate_curve(p, draws=fk.StandardDraws(div=draws.div, turn=draws.turn),
                             mode="constrained", max_depth=2, points=200, tau=tau).points
    w = jnp.linspace(0.5, 1.5, free.size).reshape(free.shape)
    return jnp.sum(w * free) + jnp.sum(w * jnp.sin(cons / 10.0))


@pytest.mark.parametrize("folds", [8.0, 6.5])
def test_gradients_finite_and_match_central_differences(folds):
    theta = jnp.array([0.55, 0.15, 100.0, 140.0, 2.0, 0.25])
    draws = fk.draw_standard(key=jax.random.key(7), n=8)
    folds = jnp.asarray(folds)
    tau = jnp.asarray(0.05)
    g_theta, g_div, g_turn = jax.grad(
        lambda t, dv, tn: _scalar(t, fk.StandardDraws(div=dv, turn=tn), folds, tau),
        argnums=(0, 1, 2))(theta, draws.div, draws.turn)
    for g in (g_theta, g_div, g_turn):
        assert bool(jnp.all(jnp.isfinite(g)))

    def fd(fun, x, i, eps):
        e = jnp.zeros_like(x).at[i].set(eps)
        return (fun(x + e) - fun(x - e)) / (2 * eps)

    f_theta = lambda t: _scalar(t, draws, folds, tau)  # noqa: E731
    for i in range(theta.size):
        eps = 1e-5 * max(1.0, abs(float(theta[i])))
        num = fd(f_theta, theta, i, eps)
        assert abs(float(g_theta[i]) - float(num)) <= 1e-5 * max(1.0, abs(float(num))), i
    f_div = lambda dv: _scalar(theta, fk.StandardDraws(div=dv, turn=draws.turn), folds, tau)  # noqa: E731
    for i in range(draws.div.size):
        num = fd(f_div, draws.div, i, 1e-6)
        assert abs(float(g_div[i]) - float(num)) <= 1e-5 * max(1.0, abs(float(num))), i


def test_gradients_finite_at_zero_size_folds_and_gates():
    """Padded folds have zero length and the gates sit on their switching point there."""
    draws = fk.draw_standard(key=jax.random.key(8), n=8, depth=4)

    def loss(theta, folds):
        h, e1 = theta
        p = fk.KochParams(n=8, chord=100.0, fabric=140.0, h=h, e1=e1, k=1.0, f=0.1)
        pts, _ = fk.fold_polylines(p, draws, 4, constrained=True, tau=0.1, folds=folds)
        return jnp.sum(pts**2)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    for folds in (3.0, 4.0, 5.5):
        g = grad(jnp.array([0.5, 0.0]), jnp.asarray(folds))
        assert all(bool(jnp.all(jnp.isfinite(x))) for x in g)


@pytest.mark.parametrize("folds", [4.3, 6.5, 7.75])
def test_moving_knot_basis_derivative(folds):
    # The fit's moving-knot basis carries its own derivative rule (one matrix for the fold
    # count, not every Jacobian column through Cox–de Boor): it must equal plain autodiff of
    # the same function and central finite differences.
    from fitkoch._fit import sampling

    m = jnp.asarray(folds)
    ruled = jax.jacfwd(lambda x: sampling._moving_knot_basis(x, 8, 120))(m)
    plain = jax.jacfwd(lambda x: sampling._knot_basis(x, 8, 120))(m)
    eps = 1e-6
    fd = (sampling._knot_basis(m + eps, 8, 120) - sampling._knot_basis(m - eps, 8, 120)) / (2 * eps)
    assert float(jnp.max(jnp.abs(ruled))) > 0.1
    assert float(jnp.max(jnp.abs(ruled - plain))) < 1e-12
    # The last row (u = 1) is left out: there the padded spline's end switches between
    # control points that coincide (the padded folds have zero size), so its raw derivative
    # means nothing for a curve.
    ruled, fd = ruled[:-1], fd[:-1]
    assert float(jnp.max(jnp.abs(ruled - fd))) < 1e-5 * float(jnp.max(jnp.abs(fd)))
    # Under vmap over tangents (the solver's Jacobian), each column is scaled by its tangent.
    cols = jax.vmap(lambda t: jax.jvp(lambda x: sampling._moving_knot_basis(x, 8, 120), (m,),
                                      (t,))[1])(jnp.asarray([0.0, 1.0, -2.5]))
    assert float(jnp.max(jnp.abs(cols[0]))) == 0.0
    assert float(jnp.max(jnp.abs(cols[2] + 2.5 * cols[1]))) < 1e-12
