"""Cubic B-splines against scipy, the Bézier loft against de Casteljau, arc-length resampling."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

import fitkoch as fk

DENSE_LIMIT = 2**20  # bspline_curve builds a dense matrix up to 4·n_ctrl·points entries


U_COUNT = 320  # parameters per evaluation (one compile per spline size)


def random_ctrl(rng, n, d=2):
    return rng.normal(size=(n, d)) * 10.0


def knots_of(n_ctrl, closed):
    return fk.periodic_knots(n_ctrl) if closed else fk.clamped_knots(n_ctrl)


@functools.partial(jax.jit, static_argnums=(0, 1))
def spline_eval(n_ctrl, closed, coef, u):
    """`fk.bspline_eval` on the knots of `n_ctrl` control points (jitted: the knots are static)."""
    return fk.bspline_eval(coef, knots_of(n_ctrl, closed), u)


# ------------------------------------------------------------------ knots and basis


@pytest.mark.parametrize("n_ctrl", [4, 5, 9, 33])
def test_clamped_knots(n_ctrl):
    t = fk.clamped_knots(n_ctrl)
    assert t.shape == (n_ctrl + 4,)
    np.testing.assert_array_equal(t[:4], 0.0)
    np.testing.assert_array_equal(t[-4:], 1.0)
    np.testing.assert_allclose(np.diff(t[3:-3]), 1.0 / (n_ctrl - 3), rtol=1e-12)


def test_clamped_knots_need_four_points():
    with pytest.raises(ValueError, match="at least 4"):
        fk.clamped_knots(3)


@pytest.mark.parametrize("n_ctrl", [4, 8, 32])
def test_periodic_knots_and_coefficients(n_ctrl, rng):
    t = fk.periodic_knots(n_ctrl)
    np.testing.assert_array_equal(t, np.arange(n_ctrl + 7))
    ctrl = random_ctrl(rng, n_ctrl)
    c = fk.periodic_coefficients(ctrl)
    assert isinstance(c, np.ndarray) and c.shape == (n_ctrl + 3, 2)
    np.testing.assert_array_equal(c[n_ctrl:], ctrl[:3])
    cj = fk.periodic_coefficients(jnp.asarray(ctrl))
    assert isinstance(cj, jax.Array)
    np.testing.assert_array_equal(np.asarray(cj), c)


def _params(rng, knots, closed):
    """U_COUNT parameters over the whole domain: every knot, both ends, and random ones."""
    lo, hi = knots[3], knots[-4]
    fixed = np.concatenate([np.unique(knots[3:-3]), [lo, hi]])
    return np.sort(np.concatenate([fixed, rng.uniform(lo, hi, U_COUNT - len(fixed))]))


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("n_ctrl", [4, 7, 33])
def test_basis_matches_scipy_design_matrix(closed, n_ctrl, rng):
    knots = fk.periodic_knots(n_ctrl) if closed else fk.clamped_knots(n_ctrl)
    u = _params(rng, knots, closed)
    basis = fk.bspline_basis(u, knots)
    want = BSpline.design_matrix(u, knots, 3).toarray()
    assert basis.shape == want.shape
    np.testing.assert_allclose(basis, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(basis.sum(1), 1.0, atol=1e-13)    # partition of unity
    assert np.all(basis >= -1e-15)
    if n_ctrl == 7:  # the JAX form agrees with the numpy form
        bj = jax.jit(lambda v: fk.bspline_basis(v, knots, xp=jnp))(jnp.asarray(u))
        np.testing.assert_allclose(np.asarray(bj), basis, rtol=0, atol=1e-14)


@pytest.mark.parametrize("n_ctrl, d", [(4, 2), (5, 2), (9, 1), (9, 2), (9, 3), (33, 2)])
def test_clamped_spline_matches_scipy(n_ctrl, d, rng):
    knots = fk.clamped_knots(n_ctrl)
    coef = random_ctrl(rng, n_ctrl, d)
    u = _params(rng, knots, False)
    got = np.asarray(spline_eval(n_ctrl, False, jnp.asarray(coef), jnp.asarray(u)))
    np.testing.assert_allclose(got, BSpline(knots, coef, 3)(u), rtol=0, atol=1e-10)
    # clamped: it starts and ends at the first and last control points
    np.testing.assert_allclose(got[[0, -1]], coef[[0, -1]], atol=1e-12)


@pytest.mark.parametrize("n_ctrl", [4, 8, 32])
def test_periodic_spline_matches_scipy(n_ctrl, rng):
    knots = fk.periodic_knots(n_ctrl)
    ctrl = random_ctrl(rng, n_ctrl)
    coef = fk.periodic_coefficients(ctrl)
    u = _params(rng, knots, True)
    got = np.asarray(spline_eval(n_ctrl, True, jnp.asarray(coef), jnp.asarray(u)))
    np.testing.assert_allclose(got, BSpline(knots, coef, 3)(u), rtol=0, atol=1e-10)
    # the uniform cubic B-spline at a knot: (c[i-1] + 4 c[i] + c[i+1]) / 6
    at_knots = got[np.searchsorted(u, np.arange(3.0, n_ctrl + 3.0))]
    idx = np.arange(n_ctrl)
    want = (ctrl[idx] + 4 * ctrl[(idx + 1) % n_ctrl] + ctrl[(idx + 2) % n_ctrl]) / 6
    np.testing.assert_allclose(at_knots, want, atol=1e-12)


@functools.partial(jax.jit, static_argnums=0)
def seam_derivatives(n_ctrl, coef, u):
    """The periodic spline and its first three derivatives at `u` (nested forward mode)."""
    def curve(v):
        return fk.bspline_eval(coef, fk.periodic_knots(n_ctrl), v)

    out = [curve]
    for _ in range(3):
        out.append(lambda v, g=out[-1]: jax.jvp(g, (v,), (jnp.ones_like(v),))[1])
    return jnp.stack([fn(u) for fn in out])           # (4, len(u), 2)


@pytest.mark.parametrize("n_ctrl", [4, 8, 32])
def test_periodic_spline_closes_with_c2_continuity(n_ctrl, rng):
    coef = jnp.asarray(fk.periodic_coefficients(random_ctrl(rng, n_ctrl)))
    delta = 1e-7
    d = np.asarray(seam_derivatives(n_ctrl, coef, jnp.asarray([3.0 + delta, n_ctrl + 3.0 - delta])))
    start, end = d[:, 0], d[:, 1]
    scale = float(jnp.max(jnp.abs(coef)))
    # value, first and second derivative agree across the seam
    np.testing.assert_allclose(start[:3], end[:3], rtol=0, atol=1e-5 * scale)
    # the third derivative jumps there (C2, not C3): the check above can tell the difference
    assert np.abs(start[3] - end[3]).max() > 1e-3 * scale


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("n_ctrl, points", [(33, 200), (33, 8000), (32, 1000), (32, 8200), (5, 17)])
def test_bspline_curve_matches_scipy(closed, n_ctrl, points, rng):
    """Both paths (a dense matrix, or the 4-point gather beyond 2**20 entries) sample the
    spline at the parameters `sample_matrix` documents."""
    ctrl = random_ctrl(rng, n_ctrl)
    if closed:
        knots = fk.periodic_knots(n_ctrl)
        coef = fk.periodic_coefficients(ctrl)
        u = 3 + n_ctrl * np.arange(points) / points
    else:
        knots = fk.clamped_knots(n_ctrl)
        coef = ctrl
        u = np.linspace(0.0, 1.0, points)
    dense = 4 * n_ctrl * points <= DENSE_LIMIT
    assert dense == (points < 8000)      # the cases cover both paths
    got = np.asarray(fk.bspline_curve(jnp.asarray(ctrl), points, closed))
    assert got.shape == (points, 2) and got.dtype == np.float64
    np.testing.assert_allclose(got, BSpline(knots, coef, 3)(u), rtol=0, atol=1e-10)
    index, weight = fk._spline.sample_matrix(n_ctrl, points, closed)
    np.testing.assert_allclose(weight.sum(1), 1.0, atol=1e-13)
    assert index.min() >= 0 and index.max() < n_ctrl


def test_bspline_curve_three_dimensions(rng):
    ctrl = random_ctrl(rng, 9, 3)
    got = np.asarray(fk.bspline_curve(jnp.asarray(ctrl), 50, False))
    want = BSpline(fk.clamped_knots(9), ctrl, 3)(np.linspace(0, 1, 50))
    np.testing.assert_allclose(got, want, atol=1e-10)


# ------------------------------------------------------------------ Bernstein / Bézier


def de_casteljau(ctrl, t):
    """The Bézier point at t of control points ctrl (m+1, ...), by repeated lerps."""
    pts = [np.asarray(c, float) for c in ctrl]
    while len(pts) > 1:
        pts = [(1 - t) * a + t * b for a, b in zip(pts[:-1], pts[1:])]
    return pts[0]


@pytest.mark.parametrize("m", [0, 1, 2, 3, 5, 8])
def test_bernstein(m, rng):
    t = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 50)])
    b = np.asarray(fk.bernstein(m, jnp.asarray(t)))
    assert b.shape == (len(t), m + 1)
    np.testing.assert_allclose(b.sum(1), 1.0, atol=1e-14)
    assert np.all(b >= 0)
    want = np.stack([math.comb(m, i) * t**i * (1 - t) ** (m - i) for i in range(m + 1)], -1)
    np.testing.assert_allclose(b, want, atol=1e-14)
    np.testing.assert_array_equal(b[0], np.eye(m + 1)[0])
    np.testing.assert_array_equal(b[1], np.eye(m + 1)[-1])


@pytest.mark.parametrize("m, d", [(1, 2), (2, 3), (4, 3), (8, 3)])
def test_bezier_blend_matches_de_casteljau(m, d, rng):
    curves = rng.normal(size=(m + 1, 7, d)) * 5
    t = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 9)])
    surf = np.asarray(fk.bezier_blend(jnp.asarray(curves), jnp.asarray(t)))
    assert surf.shape == (len(t), 7, d)
    for row, tt in zip(surf, t):
        np.testing.assert_allclose(row, de_casteljau(curves, tt), rtol=0, atol=1e-12)
    # through the first and the last curve
    np.testing.assert_allclose(surf[0], curves[0], atol=1e-14)
    np.testing.assert_allclose(surf[1], curves[-1], atol=1e-14)


# ------------------------------------------------------------------ arc length


def test_polyline_length():
    square = jnp.asarray([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    assert float(fk.polyline_length(square)) == pytest.approx(5.0, rel=1e-15)
    assert float(fk.polyline_length(square, closed=True)) == pytest.approx(6.0, rel=1e-15)
    # repeated points are fine (and differentiable)
    rep = jnp.asarray([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0]])
    assert float(fk.polyline_length(rep)) == pytest.approx(5.0)
    g = jax.jit(jax.grad(fk.polyline_length))(rep)
    assert np.all(np.isfinite(np.asarray(g)))


def test_resample_arclength_open(rng):
    """Along a straight line with uneven vertices the resampled points are evenly spaced."""
    x = np.sort(np.concatenate([[0.0, 10.0], rng.uniform(0, 10, 20)]))
    line = jnp.asarray(np.stack([x, 2 * x + 1], -1))
    out = np.asarray(fk.resample_arclength(line, 11))
    np.testing.assert_allclose(out[:, 0], np.linspace(0, 10, 11), atol=1e-12)
    np.testing.assert_allclose(out[:, 1], 2 * out[:, 0] + 1, atol=1e-12)


def test_resample_arclength_closed():
    square = jnp.asarray([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    out = np.asarray(fk.resample_arclength(square, 8, closed=True))
    want = [[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1], [0.5, 1], [0, 1], [0, 0.5]]
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_resample_arclength_matches_np_interp(rng):
    """Against numpy's interpolation of each coordinate over the cumulative length, with a
    zero-length segment in the polyline."""
    pts = np.cumsum(rng.normal(size=(40, 2)), axis=0)
    pts[7] = pts[6]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    t = np.linspace(0.0, s[-1], 25)
    want = np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], -1)
    np.testing.assert_allclose(np.asarray(fk.resample_arclength(jnp.asarray(pts), 25)), want,
                               atol=1e-12)
    in_numpy = fk.resample_arclength(pts, 25, xp=np)   # the same code on numpy (targets)
    assert isinstance(in_numpy, np.ndarray)
    np.testing.assert_allclose(in_numpy, want, atol=1e-12)


def _spline_case(rng, samples=300, n_ctrl=17):
    """A sampling matrix of a clamped spline and control points along a wavy open curve."""
    u = np.linspace(0.0, 1.0, samples)
    basis = np.asarray(fk.bspline_basis(u, fk.clamped_knots(n_ctrl), xp=np))
    x = np.linspace(0.0, 50.0, n_ctrl)
    ctrl = np.stack([x + rng.normal(size=n_ctrl), 5 * np.sin(x / 4) + rng.normal(size=n_ctrl)], 1)
    return jnp.asarray(basis), jnp.asarray(ctrl)


def test_resample_spline_is_resample_arclength_with_its_derivatives(rng):
    """`resample_spline(ctrl, basis, m)` is `resample_arclength(basis @ ctrl, m)`: the same
    values, and its written-out derivative agrees with automatic differentiation of the plain
    composition (forward and reverse mode, with respect to the control points and the basis)
    and with central differences."""
    basis, ctrl = _spline_case(rng)
    plain = lambda c, b: fk.resample_arclength(b @ c, 64)  # noqa: E731
    fast = lambda c, b: fk.resample_spline(c, b, 64)  # noqa: E731
    np.testing.assert_array_equal(np.asarray(fast(ctrl, basis)), np.asarray(plain(ctrl, basis)))
    for argnum in (0, 1):
        want = np.asarray(jax.jacfwd(plain, argnums=argnum)(ctrl, basis))
        np.testing.assert_allclose(np.asarray(jax.jacfwd(fast, argnums=argnum)(ctrl, basis)),
                                   want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    weights = jnp.asarray(rng.normal(size=(64, 2)))
    loss = lambda f: lambda c: jnp.sum(weights * jnp.sin(f(c, basis)))  # noqa: E731
    np.testing.assert_allclose(np.asarray(jax.grad(loss(fast))(ctrl)),
                               np.asarray(jax.grad(loss(plain))(ctrl)), rtol=1e-10, atol=1e-12)
    # Central differences of the forward-mode Jacobian, a few control-point coordinates.
    jac = np.asarray(jax.jacfwd(fast)(ctrl, basis))
    for i, c in ((0, 1), (5, 0), (9, 1), (16, 0)):
        eps = 1e-6
        up, down = ctrl.at[i, c].add(eps), ctrl.at[i, c].add(-eps)
        fd = (np.asarray(fast(up, basis)) - np.asarray(fast(down, basis))) / (2 * eps)
        np.testing.assert_allclose(jac[:, :, i, c], fd, rtol=1e-5, atol=1e-7)


def test_resample_spline_derivative_finite_at_repeated_points(rng):
    """Control points that coincide (zero-length segments of the sampled curve) leave the
    derivative finite and equal to the plain composition's."""
    _, ctrl = _spline_case(rng)
    ctrl = ctrl.at[6].set(ctrl[5]).at[7].set(ctrl[5])
    basis = jnp.eye(ctrl.shape[0])          # the polyline of the control points themselves
    jac = np.asarray(jax.jacfwd(fk.resample_spline)(ctrl, basis, 40))
    want = np.asarray(jax.jacfwd(lambda c: fk.resample_arclength(basis @ c, 40))(ctrl))
    assert np.isfinite(jac).all()
    np.testing.assert_allclose(jac, want, rtol=1e-10, atol=1e-12)


def _banded_cases(rng):
    """Sampling matrices of cubic B-splines that `spline_band` must read: clamped, clamped
    with zero columns of padding (a fit's capacity), the moving knots of a relaxed fold count
    (a near-integer count leaves a run of at most one row), and the polyline of the control
    points themselves (one non-zero a row)."""
    from fitkoch._fit.sampling import _knot_basis

    u = np.linspace(0.0, 1.0, 300)
    clamped = np.asarray(fk.bspline_basis(u, fk.clamped_knots(17), xp=np))
    padded = np.concatenate([clamped, np.zeros((300, 8))], 1)
    cases = {"clamped": clamped, "padded": padded, "eye": np.eye(25)}
    for folds in (3.3, 4.001):
        cases[f"relaxed {folds}"] = np.asarray(_knot_basis(jnp.asarray(folds), 6, 400))
    for name, basis in cases.items():
        x = np.linspace(0.0, 50.0, basis.shape[1])
        ctrl = np.stack([x + rng.normal(size=x.size),
                         5 * np.sin(x / 4) + rng.normal(size=x.size)], 1)
        ctrl[5] = ctrl[4]          # a zero-length stretch
        yield name, jnp.asarray(basis), jnp.asarray(ctrl)


def test_spline_band_reads_where_the_non_zeros_lie(rng):
    """Each row's non-zeros lie in the `DEGREE + 1` columns from its `first`, `first` never
    falls, and the rows of each run `first == k` are `lo[k] .. lo[k + 1] - 1`: checked on the
    numpy matrix, run by run. The numpy path (`xp=numpy`, what a fit computes once per fold
    count) gives the same band."""
    for name, basis, _ in _banded_cases(rng):
        band = fk.spline_band(basis)
        first, lo = np.asarray(band.first), np.asarray(band.lo)
        in_numpy = fk.spline_band(np.asarray(basis), xp=np)
        assert isinstance(in_numpy.first, np.ndarray), name
        np.testing.assert_array_equal(in_numpy.first, first)
        np.testing.assert_array_equal(in_numpy.lo, lo)
        b = np.asarray(basis)
        cols = np.arange(b.shape[1])[None, :]
        outside = (cols < first[:, None]) | (cols > first[:, None] + 3)
        assert not np.any(b[outside]), name
        assert np.all(np.diff(first) >= 0), name
        assert lo.shape == (b.shape[1] - 2,) and lo[-1] == b.shape[0], name
        for k in range(b.shape[1] - 3):
            np.testing.assert_array_equal(np.flatnonzero(first == k), np.arange(lo[k], lo[k + 1]))


def test_resample_spline_banded_derivatives_match_the_plain_composition(rng):
    """With its band (`spline_band`) `resample_spline` keeps its values and its derivatives:
    forward and reverse mode with respect to the control points, and with respect to the basis
    (a relaxed fold count moves it), against automatic differentiation of
    `resample_arclength(basis @ ctrl)`; and the band gives the general path's Jacobian."""
    for name, basis, ctrl in _banded_cases(rng):
        band = fk.spline_band(basis)
        plain = jax.jit(lambda c, b: fk.resample_arclength(b @ c, 48))
        banded = jax.jit(lambda c, b: fk.resample_spline(c, b, 48, band))
        np.testing.assert_array_equal(np.asarray(banded(ctrl, basis)),
                                      np.asarray(plain(ctrl, basis)))
        want = np.asarray(jax.jit(jax.jacfwd(plain))(ctrl, basis))
        got = np.asarray(jax.jit(jax.jacfwd(banded))(ctrl, basis))
        assert np.isfinite(got).all(), name
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max(),
                                   err_msg=name)
        # Both at once along one direction (the basis has thousands of entries).
        direction = (jnp.asarray(rng.normal(size=ctrl.shape)),
                     jnp.where(basis != 0, jnp.asarray(rng.normal(size=basis.shape)), 0.0))
        jvp = lambda f: jax.jit(lambda p, t: jax.jvp(f, p, t)[1])  # noqa: E731
        want = np.asarray(jvp(plain)((ctrl, basis), direction))
        np.testing.assert_allclose(np.asarray(jvp(banded)((ctrl, basis), direction)),
                                   want, rtol=1e-10, atol=1e-10 * np.abs(want).max(), err_msg=name)
        general = np.asarray(jax.jit(jax.jacfwd(lambda c: fk.resample_spline(c, basis, 48)))(ctrl))
        np.testing.assert_allclose(got, general,
                                   rtol=1e-10, atol=1e-12, err_msg=name)
        weights = jnp.asarray(rng.normal(size=(48, 2)))
        loss = lambda f: lambda c: jnp.sum(weights * jnp.sin(f(c, basis)))  # noqa: E731
        np.testing.assert_allclose(np.asarray(jax.jit(jax.grad(loss(banded)))(ctrl)),
                                   np.asarray(jax.jit(jax.grad(loss(plain)))(ctrl)), rtol=1e-10,
                                   atol=1e-12, err_msg=name)


def test_resample_spline_band_that_lies_gives_a_different_derivative(rng):
    """The band is trusted, not checked: a band shifted one column off gives another
    Jacobian (so the tests above would see a band read wrongly)."""
    _, basis, ctrl = next(_banded_cases(rng))
    band = fk.spline_band(basis)
    wrong = band._replace(first=jnp.maximum(band.first - 1, 0))
    right = np.asarray(jax.jacfwd(lambda c: fk.resample_spline(c, basis, 48, band))(ctrl))
    off = np.asarray(jax.jacfwd(lambda c: fk.resample_spline(c, basis, 48, wrong))(ctrl))
    assert np.abs(off - right).max() > 1e-3 * np.abs(right).max()
