"""The modified Koch buckling curve: division points, levels, stopping rule, interference,
and the curve generator under jit / vmap / grad."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPoint

import fitkoch as fk
from _cases import (N_FOLDS, POINTS, closed_params, fold_polylines, free_control_points, generate,
                    open_params, overlap_params)

D_MAX = 5  # max_depth of every constrained curve below (one compile)


def hand_division(p, div):
    """Eqs. 7, 10, 11 written out: a_i = i·l/n + k·ξ_i, b_i = i·L/n + k·ξ_i, ξ_0 = ξ_n = 0."""
    n, l, L, k = p.n, float(p.chord), float(p.fabric), float(p.k)
    shift = np.concatenate([[0.0], k * np.asarray(div, float), [0.0]])
    i = np.arange(n + 1)
    return i * l / n + shift, i * L / n + shift


def on_circle(x, y, radius):
    """The flat frame (x along the base circle, y radial offset) placed round the circle."""
    ang = np.asarray(x) / radius
    return np.stack([(radius + y) * np.cos(ang), (radius + y) * np.sin(ang)], -1)


def fold_lengths(pts):
    pts = np.asarray(pts)
    return np.linalg.norm(np.diff(pts, axis=-2), axis=-1).sum(-1)


def draws_of(key, n=N_FOLDS, depth=2):
    return fk.draw_standard(key=key, n=n, depth=depth)


# ------------------------------------------------------------------ division points


division_points = jax.jit(fk.division_points)


def test_draw_standard():
    for depth in (1, 2, 3):
        d = fk.draw_standard(key=jax.random.key(depth), n=N_FOLDS, depth=depth)
        assert d.div.shape == (N_FOLDS - 1,) and d.turn.shape == (N_FOLDS, 2**depth - 1)
        assert d.depth == depth and d.div.dtype == jnp.float64
        xi = np.concatenate([np.ravel(d.div), np.ravel(d.turn)])
        assert np.all(np.abs(xi) <= 1) and np.ptp(xi) > 1   # spread over [-1, 1]
    d32 = fk.draw_standard(key=jax.random.key(0), n=3, dtype=jnp.float32)
    assert d32.turn.dtype == jnp.float32


@pytest.mark.parametrize("n, chord, fabric, kfrac", [
    (1, 50.0, 60.0, 0.0), (3, 80.0, 81.0, 0.99), (N_FOLDS, 100.0, 150.0, 0.5),
    (N_FOLDS, 100.0, 400.0, 0.99), (N_FOLDS, 37.0, 37.5, 0.9)])
def test_division_points_and_excess(n, chord, fabric, kfrac, rng):
    p = fk.KochParams(n=n, chord=chord, fabric=fabric, h=0.5, e1=0.2, k=kfrac * chord / (2 * n))
    for div in [rng.uniform(-1, 1, n - 1) for _ in range(3)] + [np.full(n - 1, 1.0),
                                                                 np.full(n - 1, -1.0)]:
        a, b = (np.asarray(x) for x in division_points(p, jnp.asarray(div)))
        ea, eb = hand_division(p, div)
        np.testing.assert_allclose(a, ea, rtol=0, atol=1e-12 * chord)
        np.testing.assert_allclose(b, eb, rtol=0, atol=1e-12 * fabric)
        assert a[0] == 0 and b[0] == 0
        np.testing.assert_allclose([a[-1], b[-1]], [chord, fabric], rtol=1e-14)
        assert np.all(np.diff(a) > 0)
        # Every fold keeps the same excess of fabric over its base.
        np.testing.assert_allclose(np.diff(b) - np.diff(a), (fabric - chord) / n,
                                   rtol=1e-11, atol=1e-11 * fabric)
        if kfrac > 0 and n > 2:
            assert np.ptp(np.diff(a)) > 0  # the jitter did move the division points


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_open_curve_passes_division_points(seed):
    p = open_params()
    curve = fk.buckling_curve(p, key=jax.random.key(seed), points=POINTS)
    a, _ = hand_division(p, curve.draws.div)
    ctrl = np.asarray(curve.control)
    assert ctrl.shape == (4 * p.n + 1, 2)
    np.testing.assert_allclose(ctrl[::4, 0], a, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ctrl[::4, 1], 0.0)
    # The clamped spline starts and ends at the ends of the line.
    pts = np.asarray(curve.points)
    assert pts.shape == (POINTS, 2)
    np.testing.assert_allclose(pts[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pts[-1], [float(p.chord), 0.0], atol=1e-12)
    # It alternates sides between the crossings: the curve's y changes sign about n - 1 times
    # (once near each interior crossing).
    y = pts[1:-1, 1]
    changes = np.count_nonzero(np.diff(np.sign(y[np.abs(y) > 1e-9])))
    assert changes == p.n - 1


@pytest.mark.parametrize("seed", [0, 1])
def test_free_closed_curve_passes_division_points(seed):
    p = closed_params()
    curve = fk.buckling_curve(p, key=jax.random.key(seed), points=POINTS)
    a, _ = hand_division(p, curve.draws.div)
    ctrl = np.asarray(curve.control)
    assert ctrl.shape == (4 * p.n, 2)
    expect = on_circle(a[:-1], np.zeros(p.n), float(p.radius))
    np.testing.assert_allclose(ctrl[::4], expect, rtol=0, atol=1e-12)
    r = np.linalg.norm(np.asarray(curve.points), axis=-1)
    assert np.all(r > 0)
    # min_radius: the innermost control point's distance from the centre
    np.testing.assert_allclose(float(curve.min_radius), np.linalg.norm(ctrl, axis=-1).min(),
                               rtol=1e-12)
    assert bool(np.all(np.asarray(curve.reached)))
    # the sampled loop goes round the origin once, counter-clockwise
    ang = np.unwrap(np.arctan2(*np.asarray(curve.points)[:, ::-1].T))
    assert np.all(np.diff(ang) > 0)
    np.testing.assert_allclose(ang[-1] - ang[0] + (ang[1] - ang[0]), 2 * math.pi, rtol=0.05)


def test_constrained_polyline_passes_division_points():
    p = open_params(f=0.3)
    draws = draws_of(jax.random.key(3), depth=D_MAX)
    curve = fk.buckling_curve(p, draws=draws, mode="constrained", max_depth=D_MAX,
                              points=POINTS)
    a, _ = hand_division(p, draws.div)
    ctrl = np.asarray(curve.control)
    assert ctrl.shape == (p.n * 2**D_MAX + 1, 2)
    np.testing.assert_allclose(ctrl[::2**D_MAX, 0], a, atol=1e-12)
    np.testing.assert_allclose(ctrl[::2**D_MAX, 1], 0.0, atol=1e-12)
    pts = np.asarray(curve.points)
    np.testing.assert_allclose(pts[[0, -1]], [[0.0, 0.0], [float(p.chord), 0.0]], atol=1e-12)
    # samples are evenly spaced by arc length along the polyline
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=-1)
    total = fold_lengths(ctrl)
    assert np.all(seg <= total / (POINTS - 1) * (1 + 1e-9))


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sides_alternate(closed, seed):
    p = closed_params(f=0.5) if closed else open_params(f=0.5)
    draws = draws_of(jax.random.key(seed))
    flat, _ = fold_polylines(p, draws, depth=2)    # level 2 keeps the level-1 apex (index 2)
    sign = np.where(np.arange(p.n) % 2 == 0, 1.0, -1.0)
    assert np.all(np.asarray(flat)[:, 1:4, 1] * sign[:, None] > 0)  # the three vertices
    _, hulls = free_control_points(p, draws)
    if closed:  # outward folds lie outside the base circle, inward ones inside
        r = np.linalg.norm(np.asarray(hulls)[:, 1:4], axis=-1)
        assert np.all((r - float(p.radius)) * sign[:, None] > 0)


# ------------------------------------------------------------------ level 1


@pytest.mark.parametrize("n, chord, fabric, kfrac", [
    (3, 100.0, 103.0, 0.9), (N_FOLDS, 100.0, 150.0, 0.5), (N_FOLDS, 60.0, 240.0, 0.99),
    (N_FOLDS, 250.0, 251.0, 0.3)])
def test_level_one_gives_fabric_length(n, chord, fabric, kfrac):
    """With e1 = 0 and f = 0 the level-1 triangle's legs are L_i/2: its length is L_i."""
    p = fk.KochParams(n=n, chord=chord, fabric=fabric, h=0.5, e1=0.0, k=kfrac * chord / (2 * n))
    draws = draws_of(jax.random.key(n), n=n, depth=1)
    pts, gates = fold_polylines(p, draws, depth=1)
    assert pts.shape == (n, 3, 2) and gates.shape == (n, 1)
    _, b = hand_division(p, draws.div)
    np.testing.assert_allclose(fold_lengths(pts), np.diff(b), rtol=0, atol=1e-12 * fabric)


@pytest.mark.parametrize("e1", [0.0, 0.3])
def test_level_one_turn(e1):
    """f > 0 turns each apex about its base's midpoint by f·ξ; its distance stays (1-e1)·v0."""
    f = 0.8
    p0 = open_params(e1=e1, f=0.0)
    pf = open_params(e1=e1, f=f)
    draws = draws_of(jax.random.key(7), depth=1)
    a, b = hand_division(p0, draws.div)
    s, L = np.diff(a), np.diff(b)
    v0 = 0.5 * np.sqrt(L**2 - s**2)
    mid = np.stack([0.5 * (a[:-1] + a[1:]), np.zeros(p0.n)], -1)
    for p, turn in ((p0, 0.0), (pf, f)):
        apex = np.asarray(fold_polylines(p, draws, depth=1)[0])[:, 1]
        d = apex - mid
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1), (1 - e1) * v0, rtol=1e-12)
        sign = np.where(np.arange(p.n) % 2 == 0, 1.0, -1.0)
        normal = np.stack([np.zeros(p.n), sign], -1)
        angle = np.arctan2(normal[:, 0] * d[:, 1] - normal[:, 1] * d[:, 0],
                           (normal * d).sum(-1))
        np.testing.assert_allclose(angle, turn * np.asarray(draws.turn)[:, 0], atol=1e-12)
    # crossings do not move
    np.testing.assert_allclose(np.asarray(fold_polylines(pf, draws, depth=1)[0])[:, [0, 2], 0],
                               np.stack([a[:-1], a[1:]], -1), atol=1e-12)


# ------------------------------------------------------------------ constrained folds


def closed_form_lengths(s, L, e1, h, depth):
    """Length of a constrained fold with f = 0 after levels 1..depth (every level applied):
    L1 = sqrt(s² + (1-e1)²(L² - s²)), then × sqrt(1 + ((1-e1)·h^(j-1))²) per level j."""
    out = [np.sqrt(s**2 + (1 - e1) ** 2 * (L**2 - s**2))]
    for j in range(2, depth + 1):
        out.append(out[-1] * np.sqrt(1 + ((1 - e1) * h ** (j - 1)) ** 2))
    return np.stack(out, -1)  # (..., depth)


@jax.jit
def all_depths(p, draws):
    """Constrained polylines after 1..D_MAX levels, and the gates of the last (one compile)."""
    out = [fk.fold_polylines(p, draws, j, constrained=True) for j in range(1, D_MAX + 1)]
    return [pts for pts, _ in out], out[-1][1]


DIV = np.array([0.9, -0.7, 0.2, -1.0, 1.0, 0.5, -0.3])


@pytest.mark.parametrize("fabric, e1, h, k, case", [
    (140.0, 0.2, 0.5, 5.0, "reaches"),
    (140.0, 0.15, 0.5, 5.0, "reaches"),
    (130.0, 0.25, 0.7, 5.0, "reaches"),
    (150.0, 0.45, 0.5, 5.0, "max_depth"),
    (200.0, 0.3, 0.3, 0.0, "max_depth"),
    (140.0, 0.0, 0.5, 5.0, "level_one"),       # e1 = 0: level 1 is already long enough
])
def test_constrained_stopping_rule(fabric, e1, h, k, case):
    p = fk.KochParams(n=N_FOLDS, chord=100.0, fabric=fabric, h=h, e1=e1, k=k, f=0.0)
    draws = fk.StandardDraws(div=jnp.asarray(DIV),
                             turn=jnp.zeros((N_FOLDS, 2**D_MAX - 1)))
    a, b = hand_division(p, DIV)
    s, L = np.diff(a), np.diff(b)
    lengths = closed_form_lengths(s, L, e1, h, D_MAX)               # (n, D)
    rel = lengths / L[:, None] - 1
    # the case is not decided by rounding
    assert not np.any((rel > -1e-9) & (rel < -1e-12))
    reached = rel >= -1e-12
    expect = np.where(reached.any(-1), reached.argmax(-1) + 1, D_MAX)
    if case == "reaches":
        assert np.any(expect < D_MAX) and len(set(expect)) > 1   # per-fold depths differ
    elif case == "max_depth":
        assert np.all(expect == D_MAX)
    else:
        assert np.all(expect == 1)

    curve = fk.buckling_curve(p, draws=draws, mode="constrained", max_depth=D_MAX,
                              points=POINTS)
    np.testing.assert_array_equal(np.asarray(curve.depth), expect)
    # `reached`: the fold got to its fabric length (false where max_depth stopped it short)
    np.testing.assert_array_equal(np.asarray(curve.reached), reached.any(-1))
    assert np.isinf(float(curve.min_radius))                     # open curve

    # Levels after the stop leave the polyline as it was (they only insert midpoints).
    levels, gates = all_depths(p, draws)
    polys = {j: np.asarray(pts) for j, pts in enumerate(levels, start=1)}
    for j, pts in polys.items():
        stop = np.minimum(j, expect)
        want = lengths[np.arange(p.n), stop - 1]
        np.testing.assert_allclose(fold_lengths(pts), want, rtol=1e-12)
    final = polys[D_MAX]
    for i, d in enumerate(expect):
        np.testing.assert_allclose(final[i, :: 2 ** (D_MAX - d)], polys[d][i], atol=1e-12)
        # points in between lie on the depth-d segments (collinear)
        seg = final[i][:-1].reshape(2**d, 2 ** (D_MAX - d), 2) if d < D_MAX else None
        if seg is not None:
            start, end = polys[d][i][:-1], polys[d][i][1:]
            t = seg - start[:, None]
            e = (end - start)[:, None]
            cross = t[..., 0] * e[..., 1] - t[..., 1] * e[..., 0]
            np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    # The curve's polyline is the folds' polylines joined.
    joined = np.concatenate([final[:, :-1].reshape(-1, 2), final[-1:, -1]])
    np.testing.assert_allclose(np.asarray(curve.control), joined, atol=1e-12)
    # and its gates are 1 up to the stop, then 0
    np.testing.assert_array_equal(np.asarray(gates),
                                  (np.arange(1, D_MAX + 1)[None] <= expect[:, None]) * 1.0)


# ------------------------------------------------------------------ free folds


@pytest.mark.parametrize("closed", [False, True])
def test_free_fold_counts(closed):
    p = closed_params() if closed else open_params()
    draws = draws_of(jax.random.key(4))
    pts, gates = fold_polylines(p, draws, depth=2)
    assert pts.shape == (p.n, 5, 2)
    np.testing.assert_array_equal(np.asarray(gates), 1.0)
    ctrl, hulls = free_control_points(p, draws)
    assert ctrl.shape == ((4 * p.n, 2) if closed else (4 * p.n + 1, 2))
    assert hulls.shape == (p.n, 5, 2)
    pts = np.asarray(pts)
    # each fold: two crossings on the line, three vertices off it
    np.testing.assert_allclose(pts[:, [0, 4], 1], 0.0, atol=1e-12)
    assert np.all(np.abs(pts[:, 1:4, 1]) > 1e-6)
    np.testing.assert_allclose(pts[1:, 0], pts[:-1, 4], atol=1e-12)  # folds join
    joined = np.concatenate([pts[:, :-1].reshape(-1, 2), pts[-1:, -1]])
    if closed:
        r = float(p.radius)
        np.testing.assert_allclose(np.asarray(ctrl), on_circle(*joined[:-1].T, r), atol=1e-12)
        np.testing.assert_allclose(np.asarray(hulls), on_circle(pts[..., 0], pts[..., 1], r),
                                   atol=1e-12)
    else:
        np.testing.assert_allclose(np.asarray(ctrl), joined, atol=1e-12)
        np.testing.assert_allclose(np.asarray(hulls), pts, atol=1e-12)
    curve = fk.buckling_curve(p, draws=None, key=jax.random.key(4), points=POINTS)
    assert curve.control.shape == ctrl.shape
    np.testing.assert_array_equal(np.asarray(curve.depth), 2)


# ------------------------------------------------------------------ interference


def same_side_pairs(n, closed):
    """Index pairs (i, i + 2) of same-side folds (mod n round a closed curve)."""
    if closed:
        return np.arange(n), (np.arange(n) + 2) % n
    return np.arange(n - 2), np.arange(2, n)


def shapely_hulls(hulls):
    """Convex hulls of each fold's five points, with shapely; hulls (..., n, 5, 2)."""
    hulls = np.asarray(hulls)
    mp = shapely.multipoints(hulls.reshape(-1, hulls.shape[-2], 2))
    return shapely.convex_hull(mp).reshape(hulls.shape[:-2])


def shapely_classes(hulls, closed):
    """Same-side pairs classified by shapely: +1 overlap (intersection area > 1e-9), 0 apart
    (distance > 1e-9), -1 too close to call (touching). Shape (..., pairs)."""
    polys = shapely_hulls(hulls)
    i, j = same_side_pairs(polys.shape[-1], closed)
    pa, pb = polys[..., i], polys[..., j]
    area = shapely.area(shapely.intersection(pa, pb))
    dist = shapely.distance(pa, pb)
    return np.where(area > 1e-9, 1, np.where(dist > 1e-9, 0, -1)), (i, j)


def any_intersect(hulls, closed):
    """Do any same-side hulls of one curve intersect (touching included)?"""
    hulls = np.asarray(hulls)
    n = len(hulls)
    polys = [MultiPoint([tuple(q) for q in h]).convex_hull for h in hulls]
    i, j = same_side_pairs(n, closed)
    return any(polys[a].intersects(polys[b]) for a, b in zip(i, j))


@jax.jit
def _first_draws(params, keys):
    def one(key):
        d = fk.draw_standard(key=key, n=params.n)
        hulls = fk.free_control_points(params, d)[1]
        return d, hulls, fk.fold_interference(hulls, params.closed)

    return jax.vmap(one)(keys)


def first_draws(params, count):
    """The first draws of keys 0..count-1 (what `generate_curve` tries first), their hulls,
    and the library's interference flags."""
    keys = jax.vmap(jax.random.key)(jnp.arange(count))
    d, hulls, bad = _first_draws(params, keys)
    return keys, d, np.asarray(hulls), np.asarray(bad)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("fabric_ratio, f", [(2.0, 1.2), (2.5, 1.4)])
def test_fold_interference_matches_shapely(closed, fabric_ratio, f):
    p = overlap_params(closed, fabric_ratio=fabric_ratio, f=f)
    _, _, hulls, bad = first_draws(p, 300)
    cls, (i, j) = shapely_classes(hulls, closed)                  # (draws, pairs)
    overlap = np.zeros(bad.shape, bool)
    unsure = np.zeros(bad.shape, bool)
    for col, (a, b) in enumerate(zip(i, j)):
        for fold in (a, b):
            overlap[:, fold] |= cls[:, col] == 1
            unsure[:, fold] |= cls[:, col] == -1
    np.testing.assert_array_equal(bad[~unsure], overlap[~unsure])
    counts = {c: int(np.sum(cls == c)) for c in (1, 0, -1)}
    assert counts[1] >= 20 and counts[0] >= 20        # both kinds were tested
    assert counts[-1] <= 0.01 * cls.size


fold_interference = jax.jit(fk.fold_interference, static_argnums=1)


def test_fold_interference_is_not_a_bounding_box_test():
    """Two thin slanted folds whose boxes overlap but whose hulls do not, then do."""
    far = np.array([[100.0, 0.0]] * 5)
    a = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 9.0], [10.0, 9.0], [9.0, 9.0]])
    for shift, overlap in ((np.array([3.0, -1.0]), False), (np.array([-0.2, 0.3]), True)):
        b = a + shift
        hulls = jnp.asarray(np.stack([a, far, b]))
        got = np.asarray(fold_interference(hulls, False))
        assert MultiPoint(a).convex_hull.intersects(MultiPoint(b).convex_hull) == overlap
        np.testing.assert_array_equal(got, [overlap, False, overlap])
    # fewer than three folds (open) or four (closed): no same-side neighbours
    assert not np.any(np.asarray(fold_interference(jnp.asarray(np.stack([a, a])), False)))


@pytest.mark.parametrize("closed", [False, True])
def test_regeneration_removes_overlaps(closed):
    p = overlap_params(closed)
    keys, d0, hulls, _ = first_draws(p, 300)
    overlapping = [i for i, h in enumerate(hulls) if any_intersect(h, closed)]
    clean = [i for i, h in enumerate(hulls) if not any_intersect(h, closed)]
    assert len(overlapping) >= 3 and clean
    for i in overlapping[:3]:
        curve = fk.buckling_curve(p, key=keys[i], points=POINTS)
        assert bool(curve.ok) and int(curve.tries) >= 1
        _, new_hulls = free_control_points(p, curve.draws)
        assert not any_intersect(np.asarray(new_hulls), closed)
        # the redraw kept the draws in range
        assert np.all(np.abs(np.asarray(curve.draws.turn)) <= 1)
    # a first draw without overlaps is used as it is
    curve = fk.buckling_curve(p, key=keys[clean[0]], points=POINTS)
    assert int(curve.tries) == 0
    np.testing.assert_array_equal(np.asarray(curve.draws.turn), np.asarray(d0.turn[clean[0]]))
    np.testing.assert_array_equal(np.asarray(curve.draws.div), np.asarray(d0.div[clean[0]]))

    with pytest.raises(fk.InterferenceError, match="overlap"):
        fk.buckling_curve(p, key=keys[overlapping[0]], points=POINTS, max_tries=0)
    # generate_curve does not raise; it reports
    out = generate(p, key=keys[overlapping[0]], points=POINTS, max_tries=0)
    assert not bool(out.ok) and int(out.tries) == 0


def test_regular_folds_that_overlap_are_not_blamed_on_the_jitter():
    """Without jitter there is nothing to redraw: folds ten times the chord's fabric overlap
    as they are, and the message says what does help (lower h, raise e1 or the fabric
    lower), not "lower the jitter (k = 0 cm, f = 0 rad)". Both remedies it names work."""
    p = dict(n=8, chord=100.0, fabric=1000.0, h=0.5, e1=0.2)
    with pytest.raises(fk.InterferenceError,
                       match=r"^same-side folds overlap with no jitter \(fabric 1000 cm\): "
                             r"lower h or raise e1"):
        fk.buckling_curve(fk.KochParams(**p), key=jax.random.key(0))
    for fixed in (dict(h=0.1), dict(e1=0.9), dict(fabric=600.0)):
        curve = fk.buckling_curve(fk.KochParams(**{**p, **fixed}), key=jax.random.key(0))
        assert bool(curve.ok)


# ------------------------------------------------------------------ checks of buckling_curve


@pytest.mark.parametrize("kw, name", [
    (dict(mode="fre"), "mode"),
    (dict(mode="constrained", max_depth=0), "max_depth"),
    (dict(mode="constrained", max_depth=17), "max_depth"),
    (dict(points=1), "points"),
    (dict(points=0), "points"),
    (dict(points=2.5), "points"),
    (dict(points=True), "points"),
    (dict(points=4 * N_FOLDS - 1), "points"),
    (dict(mode="constrained", tau=float("nan")), "tau"),
    (dict(mode="constrained", tau=-1.0), "tau"),
    (dict(mode="constrained", tau="0.1"), "tau"),
    (dict(tau=0.1), "tau"),
])
def test_buckling_curve_bad_options(kw, name, key):
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.buckling_curve(open_params(), key=key, **kw)


def test_too_few_samples_for_the_folds_are_refused_not_aliased(key):
    """2000 folds in 1000 samples drew a flat curve as long as its chord (the folds aliased
    away, exit 0 from `generate curve`); at 4 samples a fold the curve is drawn: its
    length beyond the chord is most of a densely sampled curve's."""
    p = open_params()
    with pytest.raises(fk.ParameterError, match=f"at least 4 a fold \\({4 * p.n}\\)"):
        fk.buckling_curve(p, key=key, points=4 * p.n - 1)

    def excess(points):
        pts = np.asarray(fk.buckling_curve(p, key=key, points=points).points)
        return np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) - float(p.chord)

    assert excess(4 * p.n) > 0.5 * excess(100 * p.n) > 0


def _draws(div_shape=(N_FOLDS - 1,), turn_shape=(N_FOLDS, 3), value=0.5):
    return fk.StandardDraws(div=jnp.full(div_shape, value), turn=jnp.full(turn_shape, value))


@pytest.mark.parametrize("draws, name", [
    (_draws(div_shape=(N_FOLDS,)), "draws.div"),
    (_draws(turn_shape=(N_FOLDS, 7)), "draws.turn"),
    (_draws(turn_shape=(N_FOLDS - 1, 3)), "draws.turn"),
    (_draws(value=1.5), "draws.div"),
    (_draws(value=-1.01), "draws.div"),
    (fk.StandardDraws(div=jnp.zeros(N_FOLDS - 1), turn=jnp.full((N_FOLDS, 3), jnp.nan)),
     "draws.turn"),
])
def test_buckling_curve_bad_draws(draws, name):
    with pytest.raises(fk.ParameterError, match=rf"^{name}"):
        fk.buckling_curve(open_params(), draws=draws, points=POINTS)


@pytest.mark.parametrize("kw", [dict(k=1.0, f=0.0), dict(k=0.0, f=0.2)])
def test_jitter_needs_key(kw):
    with pytest.raises(fk.ParameterError, match=r"\bk\b.*\bf\b.*key"):
        fk.buckling_curve(open_params(**kw))


# ------------------------------------------------------------------ jit, vmap, dtypes


def test_vmap_over_keys_matches_loop():
    p = overlap_params(fabric_ratio=2.5, f=1.4)   # overlaps are common: some keys loop
    keys = jax.vmap(jax.random.key)(jnp.arange(12))
    batched = jax.vmap(lambda k: generate(p, key=k, points=POINTS))(keys)
    tries = []
    for i in range(12):
        one = generate(p, key=keys[i], points=POINTS)
        np.testing.assert_allclose(np.asarray(batched.points[i]), np.asarray(one.points),
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(batched.draws.turn[i]), np.asarray(one.draws.turn))
        assert int(batched.tries[i]) == int(one.tries)
        tries.append(int(one.tries))
    assert max(tries) > 0 and min(tries) == 0


def test_vmap_over_params_matches_loop():
    fabric = np.array([120.0, 150.0, 210.0])
    h = np.array([0.3, 0.5, 0.8])
    k = np.array([0.0, 1.5, 6.0])
    f = np.array([0.0, 0.2, 0.6])
    batch = open_params(chord=np.full(3, 100.0), fabric=fabric, h=h, e1=np.full(3, 0.2), k=k, f=f)
    assert batch.fabric.shape == (3,)
    draws = draws_of(jax.random.key(11))
    out = jax.vmap(lambda q: generate(q, draws=draws, points=POINTS).points)(batch)
    assert out.shape == (3, POINTS, 2)
    for i in range(3):
        one = open_params(fabric=fabric[i], h=h[i], k=k[i], f=f[i])
        want = generate(one, draws=draws, points=POINTS).points
        np.testing.assert_allclose(np.asarray(out[i]), np.asarray(want), rtol=0, atol=1e-12)
    assert not np.allclose(out[0], out[1])


def test_float32_params_give_float32_curves():
    f32 = dict(chord=np.float32(100.0), fabric=np.float32(150.0), h=np.float32(0.5),
               e1=np.float32(0.2), k=np.float32(2.5), f=np.float32(0.35))
    p32 = fk.KochParams(n=N_FOLDS, **f32)
    assert p32.dtype == jnp.float32 and p32.chord.dtype == jnp.float32
    curve = fk.buckling_curve(p32, key=jax.random.key(0), points=POINTS)
    for leaf in (curve.points, curve.control, curve.draws.div, curve.draws.turn):
        assert leaf.dtype == jnp.float32
    # the same draws in float64 give the same curve to float32 precision
    d64 = fk.StandardDraws(div=curve.draws.div.astype(jnp.float64),
                           turn=curve.draws.turn.astype(jnp.float64))
    ref = generate(open_params(), draws=d64, points=POINTS)
    np.testing.assert_allclose(np.asarray(curve.points), np.asarray(ref.points),
                               rtol=0, atol=2e-4)


# ------------------------------------------------------------------ gradients


def _central(fn, x, eps):
    return (fn(x + eps) - fn(x - eps)) / (2 * eps)


def test_gradients_match_finite_differences(rng):
    p = open_params(fabric=160.0, h=0.6, e1=0.15, k=3.0, f=0.4)
    draws = draws_of(jax.random.key(5))
    weights = jnp.asarray(rng.normal(size=(POINTS, 2)))

    def loss(params, d):
        pts = generate(params, draws=d, points=POINTS).points
        return jnp.sum(weights * pts) + 0.01 * jnp.sum(pts**2)

    gp, gd = jax.grad(loss, argnums=(0, 1))(p, draws)
    base = float(loss(p, draws))
    for name in ("chord", "fabric", "h", "e1", "k", "f"):
        g = float(getattr(gp, name))
        x0 = float(getattr(p, name))
        eps = 1e-5 * max(abs(x0), 1e-2)

        def at(x, name=name):
            return float(loss(eqx.tree_at(lambda q: getattr(q, name), p, jnp.asarray(x, jnp.float64)),
                              draws))

        fd = _central(at, x0, eps)
        assert np.isfinite(g)
        assert abs(g - fd) <= 1e-5 * abs(fd) + 1e-8 * abs(base), (name, g, fd)
    for field in ("div", "turn"):
        g = np.asarray(getattr(gd, field))
        assert np.all(np.isfinite(g))
        x0 = np.asarray(getattr(draws, field))
        for idx in [(0,) * x0.ndim, tuple(s // 2 for s in x0.shape),
                    tuple(s - 1 for s in x0.shape)]:
            def at(x, idx=idx, field=field):
                arr = x0.copy()
                arr[idx] = x
                return float(loss(p, eqx.tree_at(lambda d: getattr(d, field), draws,
                                                 jnp.asarray(arr))))

            fd = _central(at, x0[idx], 1e-6)
            assert abs(g[idx] - fd) <= 1e-5 * abs(fd) + 1e-8 * abs(base), (field, idx, g[idx], fd)


# ------------------------------------------------------------------ seeds


@pytest.mark.parametrize("closed", [False, True])
def test_same_seed_same_curve(closed):
    p = closed_params() if closed else open_params()
    a = fk.buckling_curve(p, key=jax.random.key(42), points=POINTS)
    b = fk.buckling_curve(p, key=jax.random.key(42), points=POINTS)
    c = fk.buckling_curve(p, key=jax.random.key(43), points=POINTS)
    for x, y in ((a.points, b.points), (a.control, b.control), (a.draws.turn, b.draws.turn)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(np.asarray(a.points), np.asarray(c.points))
    assert not np.allclose(np.asarray(a.draws.div), np.asarray(c.draws.div))
