"""The solver's normal equations: the nearest-point matches coarse to fine, the prior's rows
of `JᵀJ` as a diagonal, and the Jacobian of a nearest-point problem from its structure
(`residuals._jacobian`), each against its plain form."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _fit
from fitkoch._fit import batch, coords, lm, problems, residuals
from fitkoch._fit.coords import _Spec
from fitkoch._fit.problems import _take
from fitkoch._fit.residuals import _residuals
from fitkoch._fit.starts import _best_starts

from _cases import HEM_TRUTH as TRUTH, low_jitter_hem


@pytest.fixture(scope="module")
def target():
    return low_jitter_hem()


@pytest.mark.parametrize("closed", [True, False])
def test_coarse_to_fine_match_finds_the_nearest_segment(closed):
    """`residuals._match` with `stride` (as both nearest-point matches use it, the curve
    `DENSE` times as dense as the points) finds the same segment and place as the plain
    search over every vertex, for points about a folded hem (another draw of the model)."""
    from fitkoch._fit.targets import DENSE

    if closed:
        p = fk.KochParams.round_circle(n=12, radius=15.0, fabric=1.5 * 2 * np.pi * 15.0,
                                       h=0.5, e1=0.2, k=1.5, f=0.3)
    else:
        p = fk.KochParams(**TRUTH)
    line = np.asarray(fk.buckling_curve(p, key=jax.random.key(1), points=256 * DENSE).points)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=256).points)
    pts = pts + np.random.default_rng(0).normal(scale=0.05, size=pts.shape)
    fine = [np.asarray(x) for x in residuals._match(jnp.asarray(pts), jnp.asarray(line), closed)]
    rough = [np.asarray(x) for x in residuals._match(jnp.asarray(pts), jnp.asarray(line), closed,
                                                      stride=DENSE)]
    np.testing.assert_array_equal(rough[0], fine[0])
    np.testing.assert_array_equal(rough[1], fine[1])
    np.testing.assert_allclose(rough[2], fine[2], rtol=0, atol=1e-15)


def _problem(target, kind, rng):
    """A fixed-count problem off its regular start: `(spec, theta, args)`. `kind`: nearest
    point, "closed", "ends_free", "held" (open, ends held), "unordered", "plain" (closed,
    point-to-point residuals); or "arclength" (open, by arc length)."""
    if kind in ("closed", "plain"):
        p = fk.KochParams.round_circle(n=8, radius=20.0, fabric=1.4 * 2 * np.pi * 20.0,
                                       h=0.5, e1=0.2, k=2.0, f=0.2)
        pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(5), points=300).points)
        t = _fit.prepare_closed_target(pts + rng.normal(scale=0.1, size=pts.shape))
        spec = _Spec(capacity=8, samples=64, loss="chamfer", fabric_free=False, turns=3,
                     closed=True, options=fk.FitOptions(across=kind == "closed"))
        n, fabric = 8, float(p.fabric)
    else:
        pts = np.asarray(target)
        if kind == "unordered":
            pts = pts[rng.permutation(len(pts))]
        t = _fit.prepare_target(pts, ordered=kind != "unordered")
        spec = _Spec(capacity=TRUTH["n"], samples=64, fabric_free=True, turns=3,
                     loss="arclength" if kind == "arclength" else "chamfer",
                     polyline=kind != "unordered", ends_free=kind == "ends_free")
        n, fabric = TRUTH["n"], TRUTH["fabric"]
    thetas, per, shared, _ = _best_starts(t, spec, [n], fabric, 0.05, 1)
    theta = jax.tree_util.tree_map(
        lambda v: jnp.asarray(np.asarray(v)[0] + rng.normal(scale=0.1, size=v.shape[1:])),
        thetas)
    return spec, theta, jax.tree_util.tree_map(jnp.asarray, {**shared, **_take(per, 0)})


def _forward_jacobian(spec, theta, args):
    """`jax.jacfwd` of every residual at `theta` (the reference)."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    return np.asarray(jax.jit(jax.jacfwd(lambda x: _residuals(unravel(x), args, spec)))(flat))


def _normal_matrices(spec, theta, args, splits):
    """The solver's `JᵀJ` and `Jᵀr` at `theta` (`_NormalLevenbergMarquardt.normal`, `J` by
    forward mode), for each `diagonal_from` of `splits`, in one program."""
    def run(th):
        fn = lambda y, a: (_residuals(y, a, spec), None)  # noqa: E731  (as optimistix's)
        r = fn(th, args)[0]
        return [lm._NormalLevenbergMarquardt(0.0, 0.0, diagonal_from=split).normal(
            fn, th, r, args) for split in splits]

    return [[np.asarray(x) for x in pair] for pair in jax.jit(run)(theta)]


@pytest.mark.parametrize("kind", ["arclength", "ends_free", "closed"])
def test_prior_rows_give_a_diagonal_normal_matrix(target, kind):
    """Every prior residual of a fixed-count problem depends on one coordinate, so
    the solver adds their part of `JᵀJ` as a diagonal (`diagonal_from`, the
    data's row count, as `batch._solve_one` passes): the same `JᵀJ` and `Jᵀr` as the dense
    product of every row, at a point off the regular start."""
    spec, theta, args = _problem(target, kind, np.random.default_rng(4))
    jac = _forward_jacobian(spec, theta, args)
    data = residuals._data_count(args, spec)
    assert data < jac.shape[0]
    assert np.all(np.count_nonzero(jac[data:], axis=1) <= 1)
    (dense_jtj, dense_jtr), (diag_jtj, diag_jtr), (wrong, _) = _normal_matrices(
        spec, theta, args, (None, data, data // 2))   # the last: data rows as a diagonal
    np.testing.assert_allclose(dense_jtj, jac.T @ jac, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(diag_jtj, dense_jtj, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(diag_jtr, dense_jtr)
    assert not np.allclose(wrong, dense_jtj)


def test_relaxed_count_prior_rows_depend_on_the_count_too(target):
    """With the fold count fitted, the prior's weights move with it: a prior row depends on
    its latent and the count, so `batch._solve_one` forms the whole dense product there."""
    t = _fit.prepare_target(target)
    spec = _Spec(capacity=TRUTH["n"] + 1, samples=64, loss="arclength", fabric_free=False,
                 turns=0, relaxed=True)
    theta = {k: jnp.asarray(v[0]) for k, v in coords._thetas(
        spec, np.array([0.5]), np.array([0.2]), 1.2, np.zeros(1), np.float64).items()}
    theta["div"] = jnp.full_like(theta["div"], 0.2)
    theta["folds"] = jnp.asarray(0.3)
    args = jax.tree_util.tree_map(jnp.asarray, {
        **problems._shared(t, spec, TRUTH["fabric"], 0.05),
        **_take(problems._per(spec, [(2.0, TRUTH["n"] + 0.5)], [1.0], np.float64), 0)})
    jac = _forward_jacobian(spec, theta, args)
    data = residuals._data_count(args, spec)
    assert np.any(np.count_nonzero(jac[data:], axis=1) > 1)


@pytest.mark.parametrize("kind", ["closed", "ends_free", "held", "unordered", "plain"])
def test_structured_jacobian_equals_forward_mode(target, kind):
    """`residuals._jacobian` (the control points' Jacobian through the matched rows, then
    placing and the across projection as 2×2 maps) is `jax.jacfwd` of the residuals, on
    every kind of fixed-count nearest-point problem."""
    spec, theta, args = _problem(target, kind, np.random.default_rng(6))
    ref = _forward_jacobian(spec, theta, args)
    ours = np.asarray(jax.jit(lambda a, t: residuals._jacobian(a, t, spec))(args, theta))
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())


def test_structured_jacobian_solves_as_forward_mode(target):
    """A fixed-count solve of a closed target with the structured Jacobian (the default)
    takes the same steps to the same solution as with one forward pass per coordinate
    (`FitOptions(structured_jacobian=False)`), to rounding."""
    spec, theta, args = _problem(target, "closed", np.random.default_rng(7))
    one = jax.tree_util.tree_map(lambda v: np.asarray(v)[None], theta)
    per = {k: np.asarray(v)[None] for k, v in args.items()
           if k in ("folds", "sign", "turns_on", "basis", "band_first", "band_lo")}
    shared = {k: v for k, v in args.items() if k not in per}
    out = {}
    for structured in (True, False):
        s = spec._replace(options=fk.FitOptions(structured_jacobian=structured))
        value, code, steps, rss, cost = batch._solve_single(one, per, shared, spec=s,
                                                            max_steps=200)
        out[structured] = (jax.flatten_util.ravel_pytree(value)[0], int(steps[0]),
                           float(cost[0]))
    assert out[True][1] == out[False][1] > 3
    assert out[True][2] == pytest.approx(out[False][2], rel=1e-9)
    np.testing.assert_allclose(out[True][0], out[False][0], rtol=1e-6, atol=1e-8)
