"""Uneven excess (`StandardDraws.gather`): the generator shares the excess fabric out as
documented, checks what it is given, and a closed fit measures how unevenly a drape shares
it (`excess_cv`), near 0 on the paper's even model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk

jax.config.update("jax_enable_x64", True)

N, RADIUS, FABRIC = 12, 10.0, 2 * np.pi * 10.0 * 1.35


def _params(k=None):
    return fk.KochParams.round_circle(N, RADIUS, FABRIC, 0.5, 0.2,
                                      k=2 * np.pi * RADIUS / N * 0.2 if k is None else k)


def _excess(params, draws):
    a, b = fk.division_points(params, draws.div, gather=draws.gather)
    return np.diff(np.asarray(b)) - np.diff(np.asarray(a))


def _uneven(seed=0, spread=0.6):
    """Gather shifts (units of k) that give fold i the excess mean·(1 + spread·u_i), Σu = 0."""
    p = _params()
    mean = (FABRIC - float(p.chord)) / N
    u = np.random.default_rng(seed).uniform(-1, 1, N)
    u -= u.mean()
    share = mean * (1 + spread * u)
    gather = (np.cumsum(share)[:-1] - mean * np.arange(1, N)) / float(p.k)
    return gather, share


def test_gather_shares_the_excess_out_and_none_is_the_paper_model():
    p = _params()
    plain = fk.StandardDraws.zeros(N)
    even = _excess(p, plain)
    np.testing.assert_allclose(even, (FABRIC - float(p.chord)) / N, rtol=1e-12)
    gather, share = _uneven()
    draws = fk.StandardDraws(div=plain.div, turn=plain.turn, gather=jnp.asarray(gather))
    np.testing.assert_allclose(_excess(p, draws), share, rtol=1e-10)
    zero = fk.StandardDraws(div=plain.div, turn=plain.turn, gather=jnp.zeros(N - 1))
    a = fk.buckling_curve(p, draws=plain).points
    b = fk.buckling_curve(p, draws=zero).points
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)
    c = fk.buckling_curve(p, draws=draws).points
    assert np.max(np.abs(np.asarray(c) - np.asarray(a))) > 0.1   # the folds changed depth


@pytest.mark.parametrize("gather, message", [
    (np.zeros(N), "shape"),
    (np.full(N - 1, np.nan), "finite"),
    (np.concatenate([[40.0], np.zeros(N - 2)]), "less fabric than its base"),
])
def test_bad_gather_is_refused_with_its_reason(gather, message):
    plain = fk.StandardDraws.zeros(N)
    draws = fk.StandardDraws(div=plain.div, turn=plain.turn, gather=jnp.asarray(gather))
    with pytest.raises(fk.ParameterError, match=message):
        fk.buckling_curve(_params(), draws=draws)


def test_a_closed_fit_measures_uneven_excess_and_finds_even_excess_even():
    plain = fk.StandardDraws.zeros(N)
    gather, share = _uneven(seed=1)
    truth_cv = float(np.std(share) / np.mean(share))
    rng = np.random.default_rng(2)
    cvs = []
    for g in (None, jnp.asarray(gather)):
        draws = fk.StandardDraws(div=plain.div, turn=plain.turn, gather=g)
        pts = np.asarray(fk.buckling_curve(_params(), draws=draws, points=600).points)
        pts = pts + rng.normal(0, 0.02, pts.shape)
        r = fk.fit_closed(pts, n=N, fabric=FABRIC)
        assert r.converged and r.rms < 0.05, r.message
        cvs.append(r.excess_cv)
    even, uneven = cvs
    assert even < 0.1, even
    assert abs(uneven - truth_cv) < 0.25 * truth_cv, (uneven, truth_cv)


def test_excess_cv_gradient_matches_finite_differences():
    from fitkoch._fit.coords import _Spec, _unpack
    from fitkoch._fit.report import _excess_cv

    spec = _Spec(capacity=N, samples=100, loss="chamfer", fabric_free=False, turns=3,
                 closed=True)
    rng = np.random.default_rng(3)
    args = {"fabric": jnp.asarray(FABRIC), "radius0": jnp.asarray(RADIUS),
            "folds": jnp.asarray(float(N)), "turns_on": jnp.asarray(1.0)}
    theta = {"h": jnp.asarray(0.1), "e1": jnp.asarray(-1.0), "radius": jnp.asarray(0.0),
             "phase": jnp.asarray(0.0), "centre": jnp.zeros(2),
             "div": jnp.asarray(rng.normal(0, 0.2, N - 1)),
             "turn": jnp.zeros((N, 3)), "gather": jnp.asarray(rng.normal(0, 0.3, N - 1))}

    @jax.jit   # under jit, as in the fits (eager validation keeps k below chord/(2n))
    def cv(z):
        params, draws, folds = _unpack({**theta, "gather": z}, args, spec)
        return _excess_cv(params, draws, folds, spec)

    z = theta["gather"]
    g = np.asarray(jax.grad(cv)(z))
    eps = 1e-6
    fd = np.array([(cv(z.at[i].add(eps)) - cv(z.at[i].add(-eps))) / (2 * eps)
                   for i in range(N - 1)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
