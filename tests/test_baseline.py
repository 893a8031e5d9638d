"""The numpy baseline of the benchmarks (benchmarks/baseline.py) agrees with fitkoch's free
hem generator, given the same standard draws (float64, open curves)."""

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
