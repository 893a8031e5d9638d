"""The posterior of a fit (`fk.posterior`): NUTS draws on the fit's own likelihood, fold-count
probabilities, diagnostics, the command line's `--posterior`, and coverage on known truth."""

import importlib.util
import math
from pathlib import Path

import jax
import numpy as np
import pytest
from scipy import stats

import fitkoch as fk
from fitkoch._fit.posterior import ESS_LIMIT

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def fitted():
    """A jittered 6-fold hem with 0.1 cm noise, fitted at its count with the fabric given."""
    p = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.5, f=0.15)
    curve = fk.buckling_curve(p, key=jax.random.key(11), points=300, arclength=True)
    pts = np.asarray(curve.points) + np.random.default_rng(2).normal(scale=0.1, size=(300, 2))
    return pts, fk.fit_hem(pts, n=6, fabric=150.0)


def test_fold_probabilities_follow_the_bic_differences():
    prob = fk.fold_probabilities({6: 100.0, 7: 100.0 + 2 * math.log(10), 8: 140.0})
    assert list(prob) == [6, 7, 8] and math.isclose(sum(prob.values()), 1.0)
    assert math.isclose(prob[6] / prob[7], 10.0)
    assert prob[8] < 1e-8
    assert fk.fold_probabilities({}) == {}


def test_chains_far_apart_are_not_told_to_draw_more():
    """Chains a little apart get "draw more"; chains that stay apart (split R-hat above
    `RHAT_APART`, as on real drape outlines, where more draws did not join them) get a
    warning that says the intervals pool what the chains visited."""
    from types import SimpleNamespace

    from fitkoch._fit.posterior import RHAT_APART, RHAT_LIMIT, _summarised

    rng = np.random.default_rng(0)
    result = SimpleNamespace(criterion={6: 0.0}, n=6)
    spec = SimpleNamespace(fabric_free=False, closed=False)
    texts = {}
    for apart in (0.25, 3.0):   # chain means this many draw deviations apart
        v = rng.normal(size=(4, 400)) + apart * np.arange(4)[:, None]
        post = _summarised({"h": v}, result, 0, 0.0, spec, {})
        assert post.rhat["h"] > RHAT_LIMIT
        texts[apart] = (post.rhat["h"], [w for w in post.warnings if w.startswith("rhat:")])
    (near, [w_near]), (far, [w_far]) = texts[0.25], texts[3.0]
    assert near <= RHAT_APART < far
    assert w_near.endswith("draw more")
    assert "draw more" not in w_far and "pool what the chains visited" in w_far


@pytest.mark.slow
def test_posterior_draws_diagnostics_and_intervals(fitted):
    _, r = fitted
    post = fk.posterior(r, draws=400, chains=2, warmup=150, seed=1)
    assert set(post.draws) == {"h", "e1", "k", "f", "fold_height", "second_level", "sigma"}
    assert all(v.shape == (2, 200) for v in post.draws.values())
    for name, s in post.summary.items():
        assert s["lo"] <= s["median"] <= s["hi"]
    # the least-squares solution lies inside the posterior's intervals
    for name in ("h", "e1", "fold_height", "second_level"):
        assert post.summary[name]["lo"] <= getattr(r, name) <= post.summary[name]["hi"]
    assert 0.07 < post.summary["sigma"]["median"] < 0.14          # the noise, 0.1 cm
    assert all(0.98 < v < 1.1 for v in post.rhat.values())
    # The effective draws of a chain this short depend on the last bits of the arithmetic:
    # on this hem `f`'s were 51 here and 15 with XLA's CPU target at SSE4.2 (and 17 at 600
    # draws with this seed), where the turns' amplitude and the turns it scales trade
    # off. What must hold on any CPU: a count in range, and the row saying so where it is
    # low (the warning names each quantity below `ESS_LIMIT`).
    assert all(0 < e < 4 * 400 for e in post.ess.values())
    low = [name for name, e in post.ess.items() if e < ESS_LIMIT]
    said = [w for w in post.warnings if w.startswith("ess:")]
    assert bool(low) == bool(said)
    if said:
        assert said[0].split(" for ")[1].split(" (down to")[0].split(", ") == low
    assert post.n_probabilities == {6: 1.0}                          # n was given
    assert post.identified == ("h", "e1", "k", "f", "fold_height", "second_level")
    again = fk.posterior(r, draws=400, chains=2, warmup=150, seed=1)
    assert np.array_equal(again.draws["h"], post.draws["h"])        # same seed, same draws


def test_posterior_arguments_are_checked(fitted):
    import dataclasses

    _, r = fitted
    with pytest.raises(fk.ParameterError, match="draws"):
        fk.posterior(r, draws=0)
    with pytest.raises(fk.ParameterError, match="no solution"):
        fk.posterior(dataclasses.replace(r, solution=None))
    with pytest.raises(fk.ParameterError, match="prior"):
        fk.posterior(r, prior="flat")
    with pytest.raises(fk.ParameterError, match="turns"):
        fk.posterior(r, turns="zero")
    for bad in (-1.0, float("nan"), "wide"):
        with pytest.raises(fk.ParameterError, match="spread = "):
            fk.posterior(r, spread=bad)
    with pytest.raises(fk.ParameterError, match="^seed must be an integer .*, not a"):
        fk.posterior(r, seed=jax.random.key(0))
    with pytest.raises(fk.ParameterError, match="no solution"):
        fk.posterior(np.zeros((4, 2)))          # not a fit's result
    # One draw a chain had ended in blackjax's internal TypeError, 10**12 draws had aborted
    # the process, seeds of -1 and 2**63 had raised numpy's and Python's errors, and
    # hierarchical="no" had been taken as True.
    with pytest.raises(fk.ParameterError, match=r"draws = 4 over 4 chains must be at least "
                                                r"10 a chain \(40\) and at most 1000000"):
        fk.posterior(r, draws=4)
    with pytest.raises(fk.ParameterError, match="at most 1000000 in all"):
        fk.posterior(r, draws=10**12)
    for seed in (-1, 2**63):
        with pytest.raises(fk.ParameterError, match=rf"^seed = {seed} must be from 0"):
            fk.posterior(r, seed=seed)
    with pytest.raises(fk.ParameterError, match="^hierarchical = 'no' must be True or False"):
        fk.posterior(r, hierarchical="no")


def test_one_chain_has_an_rhat_and_one_that_cannot_be_computed_is_warned():
    """One chain had been given an R-hat of NaN (blackjax's split R-hat takes one chain:
    a chain that drifts fails it), and an R-hat of NaN had passed as mixed (`NaN > 1.05` is
    false); it is now warned."""
    from types import SimpleNamespace

    from fitkoch._fit.posterior import RHAT_LIMIT, _summarised

    rng = np.random.default_rng(1)
    steady = rng.normal(size=(1, 400))
    drifting = steady + np.linspace(0.0, 3.0, 400)
    result = SimpleNamespace(criterion={}, n=6)
    spec = SimpleNamespace(fabric_free=False, closed=False)
    post = _summarised({"h": steady, "k": drifting}, result, 0, 0.0, spec, {})
    assert post.rhat["h"] < 1.02 and post.rhat["k"] > RHAT_LIMIT
    assert [w.split(" (")[0] for w in post.warnings if w.startswith("rhat")] == [
        "rhat: the chains have not mixed for k"]
    broken = steady.copy()
    broken[0, 7] = np.nan
    post = _summarised({"h": broken}, result, 0, 0.0, spec, {})
    (said,) = [w for w in post.warnings if w.startswith("rhat:")]
    assert "split R-hat could not be computed for h" in said


def test_a_posterior_under_the_fixed_prior_says_its_intervals_are_too_narrow(fitted,
                                                                             monkeypatch):
    """Under the fits' default fixed prior the 90 % intervals of `f` held the truth in 70 %
    of 40 synthetic hems (92 % with the fitted prior), and nothing had said so: such a
    posterior warns `prior`, one of a fitted-prior fit does not. (The chains stubbed: the
    warning depends on the fit's prior alone.)"""
    P = importlib.import_module("fitkoch._fit.posterior")

    pts, fixed = fitted

    def chains(theta, args, spec, result, *, keys, draws, **kw):
        values = np.random.default_rng(0).normal(1.0, 0.01, (len(keys), draws, 11))
        return values, 0, [dict(log_density=0.0, log_evidence=0.0)] * len(keys)

    monkeypatch.setattr(P, "_sampled", chains)
    codes = lambda post: [w.split(":")[0] for w in post.warnings]   # noqa: E731
    assert "prior" in codes(fk.posterior(fixed, draws=40))
    own = fk.fit_hem(pts, n=6, fabric=150.0, prior="fitted")
    assert "prior" not in codes(fk.posterior(own, draws=40))


def test_a_count_the_criterion_all_but_rules_out_is_warned():
    """A silhouette's node rule can choose a count that the BIC gives no weight (a real
    photo: n = 14 fitted and sampled, P(n = 14) = 0.000, n = 16: 1.000), and nothing had
    said that the intervals hold at that count alone; a count given is not warned."""
    from types import SimpleNamespace

    from fitkoch._fit.posterior import _summarised

    v = np.random.default_rng(2).normal(size=(2, 200))
    spec = SimpleNamespace(fabric_free=False, closed=True)
    chosen = SimpleNamespace(criterion={14: 10.0, 16: 0.0}, n=14)
    post = _summarised({"h": v}, chosen, 0, 0.0, spec, {})
    (said,) = [w for w in post.warnings if w.startswith("count:")]
    assert said.startswith("count: the criterion gives the fitted count n = 14 a probability "
                           "of 0.007 (n = 16: 0.993)")
    for ok in (SimpleNamespace(criterion={14: 0.0, 16: 10.0}, n=14),
               SimpleNamespace(criterion={}, n=14)):
        assert not [w for w in _summarised({"h": v}, ok, 0, 0.0, spec, {}).warnings
                    if w.startswith("count:")]
    text = repr(post)   # a few numbers, not the draws
    assert text.startswith("Posterior(2 chains x 200 draws, 90 %: h ") and len(text) < 300
    assert "warnings: count" in text


@pytest.mark.slow
def test_ninety_percent_intervals_cover_the_truth_on_a_dozen_hems():
    """The calibration benchmark's first 12 hems (open and closed, noise 0.05-0.3 cm,
    jittered and not, some with cut ends or stray points), fitted with the fitted prior:
    the 90 % intervals of `h`, `e1`, `k` and `f` (for the amplitudes, the hem's own, and
    `[0, U]` where the data only bound them) hold the truth on at least as many hems as a
    90 % interval misses with probability below 2 % (binomial). (`benchmarks/posterior.py`
    on 100 hems: h 91 %, e1 95 %, k 91 %, f 89 %.)"""
    spec = importlib.util.spec_from_file_location("posterior_bench",
                                                  ROOT / "benchmarks" / "posterior.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    hems = 12
    lowest = int(stats.binom.ppf(0.02, hems, 0.9))
    covered = {p: 0 for p in ("h", "e1", "k", "f")}
    for i in range(hems):
        pts, truth, closed, fabric, n = bench.make_hem(i)
        r = (fk.fit_closed if closed else fk.fit_hem)(pts, n=n, fabric=fabric, prior="fitted")
        post = fk.posterior(r, draws=400, chains=2, warmup=100, seed=i)
        for p in covered:
            covered[p] += post.summary[p]["lo"] <= truth[p] <= post.summary[p]["hi"]
    assert all(c >= lowest for c in covered.values()), (covered, lowest)


def test_the_natural_prior_is_uniform_in_the_model_s_quantities():
    """`prior="natural"` adds the log-Jacobian of the fit's coordinates to `h`, `e1` (a
    sigmoid), the bounded draws (`tanh`) and a free fabric's ratio (softplus): checked
    against the derivatives of those maps, taken numerically."""
    import importlib

    import jax.numpy as jnp

    D = importlib.import_module("fitkoch._fit.density")
    x = np.array([-3.0, 0.4, 2.5, -0.7, 0.0, 6.0])
    kinds = np.array([D._UNIT, D._UNIT, D._DRAW, D._DRAW, D._RATIO, D._FLAT])
    maps = {D._UNIT: lambda v: 1 / (1 + np.exp(-v)), D._DRAW: np.tanh,
            D._RATIO: lambda v: np.log1p(np.exp(v)), D._FLAT: lambda v: v}
    eps = 1e-6
    slopes = [(maps[k](v + eps) - maps[k](v - eps)) / (2 * eps) for v, k in zip(x, kinds)]
    expected = float(np.sum(np.log(slopes)))
    assert float(D._log_jacobian(jnp.asarray(x), jnp.asarray(kinds))) == pytest.approx(
        expected, rel=1e-7)


def test_the_chains_metric_is_the_density_s_own_curvature(fitted):
    """The chains start from the density's mode (damped Newton from the least-squares
    solution) with the inverse of its Hessian there as the metric: in that metric the
    density's curvature is the identity (eigenvalues 1, where the density is concave)."""
    import importlib

    import jax.flatten_util
    import jax.numpy as jnp

    D = importlib.import_module("fitkoch._fit.density")
    _, r = fitted
    theta, args, spec = r.solution
    args = jax.tree_util.tree_map(jnp.asarray, args)
    flat, _ = jax.flatten_util.ravel_pytree(theta)
    setup = D._setup(theta, args, spec, r)
    x0 = jnp.concatenate([flat, jnp.zeros(D.SCALES), jnp.log(jnp.sqrt(setup.sigma2))[None]])
    x, metric, _ = D._laplace(x0, theta, args, setup.arrays(), spec=spec)
    value, grad, hess = D._derivatives(x, theta, args, setup.arrays(), spec=spec)
    assert float(value) >= float(D._derivatives(x0, theta, args, setup.arrays(),
                                                 spec=spec)[0])
    chol = np.linalg.cholesky(metric)
    curv = np.linalg.eigvalsh(chol.T @ -np.asarray(hess) @ chol)
    np.testing.assert_allclose(curv, 1.0, atol=1e-6)
    assert float(np.sqrt(grad @ metric @ grad)) < 0.1   # at the mode, in the metric's units


@pytest.mark.slow
def test_a_jitter_free_hem_gets_upper_limits_of_its_amplitudes():
    """A jitter-free hem: the criterion holds the turns (they do not stand above the noise),
    and the posterior bounds `f` instead of claiming it is 0: the held turns are sampled, and
    `f`'s interval is `[0, U]`, `U` its draws' 90 % quantile, tighter than the bound that
    turns free under the fixed prior give (`turns="held"`, whose draws of `f` stay 0). Its
    fitted shifts do not pass the criterion either, so `k` is bounded too; a hem with large
    shifts gets its `k` measured."""
    p = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=0.0, f=0.0)
    curve = fk.buckling_curve(p, points=300, arclength=True)
    pts = np.asarray(curve.points) + np.random.default_rng(5).normal(scale=0.1, size=(300, 2))
    r = fk.fit_hem(pts, n=6, fabric=150.0)
    assert not r.turns_fitted and r.f == 0.0
    post = fk.posterior(r, draws=200, chains=2, warmup=50)
    limit = post.upper_limits["f"]
    assert 0.0 < limit < 0.2
    assert limit == pytest.approx(float(np.quantile(post.draws["f"], 0.9)))
    assert post.summary["f"]["lo"] == 0.0 < post.summary["f"]["median"] < limit
    assert np.all(post.draws["f"] > 0.0) and set(post.upper_limits) == {"f", "k"}
    assert post.summary["k"]["lo"] == 0.0 < post.summary["k"]["median"] < post.upper_limits["k"]
    held = fk.posterior(r, draws=200, chains=2, warmup=50, turns="held")
    assert np.all(held.draws["f"] == 0.0) and held.upper_limits["f"] > limit
    import importlib

    P = importlib.import_module("fitkoch._fit.posterior")
    assert not P._shifts_detected(*r.solution, r)
    jittered = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=3.0, f=0.0)
    curve = fk.buckling_curve(jittered, key=jax.random.key(4), points=300, arclength=True)
    pts = np.asarray(curve.points) + np.random.default_rng(6).normal(scale=0.1, size=(300, 2))
    r = fk.fit_hem(pts, n=6, fabric=150.0)
    assert P._shifts_detected(*r.solution, r)


@pytest.mark.slow
def test_held_turns_are_sampled_so_that_a_low_jitter_hem_s_intervals_hold_its_truth():
    """A hem with small turns (f = 0.12 rad) under 0.2 cm of noise: the criterion holds
    them, yet they are not 0. The posterior samples them (`turns="marginal"`, the default)
    at the scale the data allow: its draws of `f` are positive, `[0, U]` holds the hem's
    own amplitude, and the intervals of `h` and `e1` hold the truth; held at zero, `h`'s
    interval is no wider."""
    p = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=0.8, f=0.12)
    curve = fk.buckling_curve(p, key=jax.random.key(3), points=300, arclength=True)
    pts = np.asarray(curve.points) + np.random.default_rng(3).normal(scale=0.2, size=(300, 2))
    f_real = float(np.sqrt(3 * np.mean((np.asarray(curve.draws.turn) * p.f) ** 2)))
    r = fk.fit_hem(pts, n=6, fabric=150.0, prior="fitted")
    assert not r.turns_fitted and r.f == 0.0
    post = fk.posterior(r, draws=400, chains=2, warmup=100)
    assert not post.divergences and max(post.rhat.values()) < 1.1
    assert np.all(post.draws["f"] > 0.0)
    assert post.summary["f"]["lo"] == 0.0 < f_real <= post.upper_limits["f"] < 0.6
    for name, truth in (("h", p.h), ("e1", p.e1)):
        assert post.summary[name]["lo"] <= truth <= post.summary[name]["hi"], name
    held = fk.posterior(r, draws=400, chains=2, warmup=100, turns="held")
    width = {q: v.summary["h"]["hi"] - v.summary["h"]["lo"] for q, v in (("m", post), ("h", held))}
    assert width["h"] <= width["m"] * 1.05, width


def test_a_fitted_prior_s_scales_are_sampled_and_peak_at_the_fit_s(fitted):
    """With `prior="fitted"` the prior's scales (the amplitudes `k` and `f`, empirical Bayes
    in the fit) are sampled with the latents (`hierarchical`, the default): a log-scale `u`
    per kind of latent, each latent's Gaussian normaliser and a uniform prior on the scale.
    The fit's scales maximise the marginal likelihood; the density's joint mode in `u` lies
    near that (within 0.3) for the shifts, which the data see well (the weakly seen turns'
    joint mode lies lower: the latents shrink with their scale). A fixed prior's scale is
    not sampled."""
    import importlib

    import jax.flatten_util
    import jax.numpy as jnp

    D = importlib.import_module("fitkoch._fit.density")
    pts, fixed = fitted
    assert not np.any(D._setup(*fixed.solution, fixed).scales)
    r = fk.fit_hem(pts, n=6, fabric=150.0, prior="fitted")
    theta, args, spec = r.solution
    args = jax.tree_util.tree_map(jnp.asarray, args)
    setup = D._setup(theta, args, spec, r)
    assert setup.scales.tolist() == [True, bool(r.turns_fitted)]
    assert setup.counts[0] == 5                    # the shifts of 6 folds
    flat, _ = jax.flatten_util.ravel_pytree(theta)
    x0 = jnp.concatenate([flat, jnp.zeros(D.SCALES), jnp.log(jnp.sqrt(setup.sigma2))[None]])
    x, _, _ = D._laplace(x0, theta, args, setup.arrays(), spec=spec)
    u = np.asarray(x[-D.SCALES - 1:-1])
    assert abs(u[0]) < 0.3, u
    assert np.all(u[~setup.scales] == 0.0)
