"""The numpy baselines of the benchmarks agree with fitkoch: benchmarks/baseline.py with the
free hem generator, given the same standard draws (float64, open curves), and
benchmarks/baseline_fit.py (the scipy fit at a given fold count) with the generator and with
a known truth."""

import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk

if not jax.config.jax_enable_x64:  # tests/conftest.py normally turns x64 on
    jax.config.update("jax_enable_x64", True)

from _cases import N_FOLDS, POINTS, free_control_points, generate  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from baseline import (  # noqa: E402
    baseline_control, baseline_folds, baseline_hem, baseline_hems, baseline_interference)
from baseline_fit import (  # noqa: E402
    F_CAP, K_CAP, FitProblem, baseline_fit, baseline_multistart, nearest_rms)

# Same fold count and sample count as the rest of the suite (one compile); one other n.
CASES = [
    dict(n=N_FOLDS, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3),  # the benchmark
    dict(n=N_FOLDS, chord=80.0, fabric=200.0, h=0.7, e1=0.0, k=4.5, f=0.8),
    dict(n=N_FOLDS, chord=300.0, fabric=310.0, h=0.2, e1=0.6, k=0.0, f=0.0),
    dict(n=3, chord=30.0, fabric=45.0, h=0.3, e1=0.5, k=4.0, f=0.2),
]


def _draws(rng, n):
    return rng.uniform(-1, 1, n - 1), rng.uniform(-1, 1, (n, 3))


def _std(div, turn):
    return fk.StandardDraws(div=jnp.asarray(div), turn=jnp.asarray(turn))


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"n{c['n']}-L{c['fabric']:g}")
def test_baseline_matches_fitkoch(case):
    rng = np.random.default_rng(int(case["fabric"]))
    p = fk.KochParams(**case)
    for _ in range(4):
        div, turn = _draws(rng, case["n"])
        out = generate(p, draws=_std(div, turn))
        assert out.points.dtype == jnp.float64
        base = baseline_hem(**case, div=div, turn=turn, points=POINTS)
        assert base.shape == (POINTS, 2)
        np.testing.assert_allclose(np.asarray(out.points), base, rtol=0, atol=1e-10)
        ctrl, _ = baseline_control(**case, div=div, turn=turn)
        np.testing.assert_allclose(np.asarray(out.control), ctrl, rtol=0, atol=1e-10)


def test_baseline_interference_matches_fitkoch():
    case = dict(n=N_FOLDS, chord=100.0, fabric=400.0, h=0.9, e1=0.0, k=5.5, f=1.2)  # collide
    p = fk.KochParams(**case)
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(60):
        div, turn = _draws(rng, case["n"])
        want = np.asarray(fk.fold_interference(free_control_points(p, _std(div, turn))[1], False))
        _, hull = baseline_control(**case, div=div, turn=turn)
        np.testing.assert_array_equal(baseline_interference(hull), want)
        hits += int(want.sum())
    assert 0 < hits < 60 * case["n"]   # both outcomes were exercised


def test_baseline_redraws_overlapping_folds():
    case = dict(n=N_FOLDS, chord=100.0, fabric=220.0, h=0.8, e1=0.0, k=5.0, f=0.8)
    folds = list(baseline_folds(30, np.random.default_rng(3), **case))
    assert sum(tries for _, _, tries in folds) > 0          # redraws happened
    for _, hull, _ in folds:
        assert not baseline_interference(hull).any()
    for hem in baseline_hems(3, np.random.default_rng(3), points=50, **case):
        assert hem.shape == (50, 2)
        np.testing.assert_allclose(hem[0], [0, 0], atol=1e-12)
        np.testing.assert_allclose(hem[-1], [case["chord"], 0], atol=1e-12)


# ----------------------------------------------------------------- the scipy fit baseline

FIT_TRUTH = dict(n=6, chord=100.0, fabric=150.0, h=0.6, e1=0.2)   # regular folds, no jitter
FIT_SAMPLES = 128


@pytest.fixture(scope="module")
def regular_hem():
    """A noise-free regular hem from fitkoch, aligned as generated: ends (0, 0), (chord, 0)."""
    pts = np.asarray(fk.buckling_curve(fk.KochParams(**FIT_TRUTH), points=300).points)
    np.testing.assert_allclose(pts[0], [0, 0], atol=1e-12)
    np.testing.assert_allclose(pts[-1], [FIT_TRUTH["chord"], 0], atol=1e-12)
    return pts


def _problem(target, sign=1.0):
    t = FIT_TRUTH
    return FitProblem(target, t["n"], t["chord"], t["fabric"], sign, samples=FIT_SAMPLES)


def test_baseline_fit_residuals_match_fitkoch_generator(regular_hem):
    t, m = FIT_TRUTH, FIT_SAMPLES
    prob = _problem(regular_hem)
    assert prob.size == 2 + (t["n"] - 1) + 3 * t["n"]
    # At the truth with zero latents: the model is fitkoch's regular hem, by arc length (the
    # dense samples differ: 4·S here, 8·S in fitkoch), and the residuals are its distance to
    # the target's resampling (no prior).
    x = prob.x0(t["h"], t["e1"])
    want = np.asarray(fk.buckling_curve(fk.KochParams(**t), points=m, arclength=True).points)
    np.testing.assert_allclose(prob.model(x), want, rtol=0, atol=1e-2)
    res = prob.residuals(x)
    assert res.shape == (2 * m + (t["n"] - 1) + 3 * t["n"],)
    np.testing.assert_allclose(res[:2 * m], (prob.model(x) - prob.target).ravel(), atol=0)
    assert np.all(res[2 * m:] == 0)
    assert prob.data_rms(x) < 1e-2
    # With latents: shifts k·tanh(z), k = 0.45·chord/n, and turns 1.2·tanh(w), as fitkoch's
    # generator given those standard draws; the prior residuals are 0.05·tanh.
    rng = np.random.default_rng(5)
    x = x + np.concatenate([[0.3, -0.2], 0.3 * rng.normal(size=prob.size - 2)])
    h, e1, div, turn = prob.unpack(x)
    p = fk.KochParams(**dict(t, h=h, e1=e1), k=K_CAP * t["chord"] / t["n"], f=F_CAP)
    want = fk.buckling_curve(p, draws=_std(div, turn), points=m, arclength=True).points
    np.testing.assert_allclose(prob.model(x), np.asarray(want), rtol=0, atol=1e-2)
    np.testing.assert_allclose(prob.residuals(x)[2 * m:],
                               0.05 * np.concatenate([div, turn.ravel()]), rtol=1e-12)
    np.testing.assert_allclose(prob.pack(h, e1, div, turn), x, rtol=1e-9, atol=1e-12)
    # sign = -1 flips the target's y.
    np.testing.assert_allclose(_problem(regular_hem, -1.0).target, prob.target * [1, -1])


def test_baseline_fit_recovers_h_and_e1(regular_hem):
    t = FIT_TRUTH
    one = baseline_fit(regular_hem, t["n"], t["chord"], t["fabric"], 1.0, start=(0.35, 0.15),
                       samples=FIT_SAMPLES)
    best, fits = baseline_multistart(regular_hem, t["n"], t["chord"], t["fabric"], 1.0,
                                     starts=((0.35, 0.15), (0.65, 0.15)), samples=FIT_SAMPLES)
    assert len(fits) == 2 and best.cost == min(f.cost for f in fits)
    assert fits[0].cost == pytest.approx(one.cost, rel=1e-9)   # one problem, same solve
    assert best.seconds >= sum(f.seconds for f in fits) - 1e-9
    assert one.calls > one.problem.size   # a finite-difference Jacobian: one call a column
    for r in (one, best):
        assert r.success, r.message
        assert abs(r.h - t["h"]) <= 0.02 and abs(r.e1 - t["e1"]) <= 0.02
        assert r.rms < 0.05 and r.data_rms < 0.05
        assert r.rms == pytest.approx(nearest_rms(regular_hem, r.problem.curve(r.x)))
        assert r.div.shape == (t["n"] - 1,) and r.turn.shape == (t["n"], 3)
        assert r.cost == pytest.approx(r.problem.cost(r.x), rel=1e-9)


def test_nearest_rms_is_the_point_to_segment_distance():
    curve = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    pts = np.array([[0.5, 0.5], [-1.0, 0.0], [2.0, 0.0]])
    d = np.array([0.5, 1.0, np.sqrt(0.5)])
    assert nearest_rms(pts, curve) == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-12)


def test_benchmark_fit_table_shows_every_target(monkeypatch):
    """`benchmarks/run.py`'s report of the fit section (what it prints without `--json`)
    renders a row per target with its speedup, both rms values and the cost difference."""
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # run.py sets a default
    import run

    row = dict(file="open_n08.csv", n=8, starts=8, compile_seconds=2.5, fit_seconds=0.006,
               baseline_fit_seconds=0.066, speedup=11.0, fit_rms=0.0201, baseline_rms=0.0202,
               cost_rel_diff=1.1e-5)
    fit = dict(fit_seconds=0.006, compile_seconds=2.5, baseline_fit_seconds=0.066,
               speedup=11.0, fit_seconds_batched=0.005, speedup_batched=13.2,
               rms_rel_diff_max=0.005, baseline_method="lm", targets=[row])
    lines = run._fit_table(run._fit_results(fit))
    line = next(x for x in lines if x.startswith("open_n08.csv"))
    assert line.split() == ["open_n08.csv", "8", "2.50", "0.006", "0.066", "11", "0.0201",
                            "0.0202", "1.10e-05"]
    assert any("8 starts" in x for x in lines)
    # Pinned to one CPU, with the unpinned figures beside (the default run).
    fit.update(cpus=[0], all_cpus=dict(fit_seconds=0.008, baseline_fit_seconds=0.07,
                                       speedup=8.75, speedup_batched=12.0, cpus=[0, 1]))
    lines = run._fit_table(run._fit_results(fit))
    assert any("on CPUs [0]" in x for x in lines)
    assert any(x.startswith("unpinned (CPUs [0, 1])") and "speedup 8.75" in x for x in lines)
    # The fold search, in full and as fit_hem runs it.
    fit.update(fold_search_seconds=0.12, fold_search_first_call_seconds=20.5,
               fold_search_range=[2, 24], fold_search_file="open_n08.csv", fold_search_n=8,
               fold_search_truth_n=8, fold_search_decisive_seconds=0.05,
               fold_search_decisive_n=8, fold_search_decisive_counts=list(range(2, 17)))
    lines = run._fit_table(run._fit_results(fit))
    assert any(x.startswith("fold search n = 2..24") and "0.120 s" in x for x in lines)
    assert any("n = 2..16 fitted): 0.050 s, n = 8" in x for x in lines)
