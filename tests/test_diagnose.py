"""Diagnostics of a finished fit (`fitkoch._diagnose`, `fitkoch._along`): residuals along
the fitted curve (against shapely), the runs test and autocorrelation, the target's own
noise, and each warning of `fit_warnings` on stub results; one real fit of a clean and of
a cut hem."""

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _along

shapely = pytest.importorskip("shapely")

DATA = Path(__file__).resolve().parent.parent / "data_synthetic"


@dataclasses.dataclass
class Draws:
    div: np.ndarray
    turn: np.ndarray


@dataclasses.dataclass
class Stub:
    """The fields of a `FitResult` that `fit_warnings` reads."""

    curve: np.ndarray
    n: int = 8
    h: float = 0.5
    e1: float = 0.2
    k: float = 1.0
    f: float = 0.2
    chord: float = 100.0
    fabric: float = 150.0
    radius: float = float("nan")
    rms: float = 0.05
    converged: bool = True
    message: str = "converged in 40 steps"
    draws: Draws = None
    turns_fitted: bool = True
    at_bound: tuple = ()
    unidentified: tuple = ()
    outliers: tuple = ()
    warnings: tuple = ()
    fold_height: float = float("nan")


def wave(count=2000, amplitude=8.0):
    """A smooth open test curve over a chord of 100."""
    x = np.linspace(0, 100, count)
    return np.c_[x, amplitude * np.sin(x / 100 * 8 * np.pi)]


def clean(rng, sigma=0.05, **fields):
    """A stub of a good fit: the curve, points on it with white noise, uniform small draws."""
    curve = wave()
    points = wave(400) + rng.normal(0, sigma, (400, 2))
    draws = Draws(div=rng.uniform(-0.3, 0.3, 7), turn=rng.uniform(-0.2, 0.2, (8, 3)))
    return Stub(curve=curve, draws=draws, **fields), points


def codes(warnings):
    return [w.split(":", 1)[0] for w in warnings]


# ------------------------------------------------------------------------ residuals


@pytest.mark.parametrize("closed", [False, True])
def test_residuals_along_match_shapely(closed, rng):
    vertices = np.cumsum(rng.normal(0, 1, (30, 2)), axis=0)
    if closed:
        vertices = np.vstack([vertices, vertices[:1]])
    points = vertices.mean(0) + rng.normal(0, 3, (300, 2))
    seen = fk.residuals_along(Stub(curve=vertices), points, closed=None)
    line = shapely.LineString(vertices)
    dist = np.array([line.distance(shapely.Point(p)) for p in points])
    along = np.array([line.project(shapely.Point(p)) for p in points])
    np.testing.assert_allclose(np.abs(seen.residual), dist, atol=1e-9)
    if closed:  # the start is also the end: positions 0 and the length are one place
        gap = np.abs(seen.position - along)
        gap = np.minimum(gap, abs(line.length - gap))
        np.testing.assert_allclose(gap, 0, atol=1e-7)
    else:
        np.testing.assert_allclose(seen.position, along, atol=1e-7)
    assert np.all(np.diff(seen.position[seen.order]) >= 0)


def test_residual_signs_and_positions_on_a_line():
    line = Stub(curve=np.array([[0.0, 0.0], [4.0, 0.0], [10.0, 0.0]]))
    seen = fk.residuals_along(line, np.array([[5.0, 1.0], [2.0, -2.0], [-1.0, 0.5]]))
    np.testing.assert_allclose(seen.residual, [1.0, -2.0, np.hypot(1, 0.5)])
    np.testing.assert_allclose(seen.position, [5.0, 2.0, 0.0])
    assert list(seen.order) == [2, 1, 0]


def _every_pair(points, curve):
    """The oracle: every point against every segment."""
    a, ab = curve[:-1], curve[1:] - curve[:-1]
    t = np.clip(np.sum((points[:, None] - a) * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    d2 = np.sum((points[:, None] - (a + t[..., None] * ab)) ** 2, -1)
    j = np.argmin(d2, axis=1)
    rows = np.arange(len(j))
    return j, t[rows, j], np.sqrt(d2[rows, j])


@pytest.mark.parametrize("case", ["wave", "uneven", "closed", "zigzag", "far"])
def test_the_nearest_segment_search_is_every_pair_s(rng, case):
    """The pruned search (a KD-tree's ball query) finds what trying every pair finds:
    the same segment (the first of equally near ones), fraction and distance."""
    curve, points = wave(500), rng.uniform(0, 100, (1000, 2))
    if case == "uneven":     # segments of very different lengths
        keep = np.sort(rng.choice(len(curve), 120, replace=False))
        curve = curve[np.r_[0, keep, len(curve) - 1]]
    elif case == "closed":   # first vertex repeated: ties at the join
        curve = np.vstack([curve, curve[:1]])
        points = np.vstack([points, curve[:1], curve[:1] + [0.0, 3.0]])
    elif case == "zigzag":   # a curve folded back on itself, points on its vertices
        curve = np.column_stack([np.tile([0.0, 10.0], 30), np.arange(60.0)])
        points = np.vstack([points[:200] * [0.1, 0.6], curve[::3]])
    elif case == "far":      # points far from a small curve
        points = points * 1e3
    got, want = _along._nearest_segments(points, curve), _every_pair(points, curve)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------- statistics


def test_runs_and_autocorrelation_tell_white_from_smooth(rng):
    white = rng.normal(size=600)
    smooth = np.sin(np.linspace(0, 12 * np.pi, 600)) + 0.1 * white
    assert abs(_along.lag1_autocorrelation(white)) < 0.15
    assert abs(_along.runs_z(white)) < 3
    assert _along.lag1_autocorrelation(smooth) > 0.9
    assert _along.runs_z(smooth) < -10
    alternating = np.tile([1.0, -1.0], 50)   # too many runs: positive z
    assert _along.runs_z(alternating) > 5
    assert np.isnan(_along.runs_z(np.ones(10)))


@pytest.mark.parametrize("sigma", [0.05, 0.2])
@pytest.mark.parametrize("uneven", [False, True])
def test_noise_estimate_of_a_smooth_curve_with_white_noise(sigma, uneven, rng):
    s = np.sort(rng.uniform(0, 100, 1500)) if uneven else np.linspace(0, 100, 1500)
    truth = np.c_[s, 5 * np.sin(s / 8)]
    points = truth + rng.normal(0, sigma, truth.shape)
    assert _along.noise_estimate(points) == pytest.approx(sigma, rel=0.25)
    tangents = np.c_[np.ones_like(s), 5 / 8 * np.cos(s / 8)]
    assert _along.noise_estimate(points, tangents) == pytest.approx(sigma, rel=0.25)


def test_noise_estimate_of_sparse_points_takes_the_residuals_too(rng):
    """A noise-free sine of 5 cm traced with 6 points a fold (12 a period): the points'
    second differences carry the curve's curvature, half a cm of "noise"; the residuals
    from the curve itself carry none. The smaller of the two is taken, so that a zigzag
    fitted through a noisy line (its residuals carry the zigzag's curvature) keeps the
    points' own estimate."""
    s = np.linspace(0, 100, 49)                      # 4 periods
    points = np.c_[s, 5 * np.sin(s / 100 * 8 * np.pi + 0.3)]
    assert _along.noise_estimate(points) > 0.4
    assert _along.noise_estimate(points, residuals=np.zeros(len(s))) == 0.0
    line = np.c_[np.linspace(0, 100, 400), rng.normal(0, 0.1, 400)]
    zigzag = 0.5 * np.sin(line[:, 0] * 2 * np.pi / 5)
    assert _along.noise_estimate(line, residuals=line[:, 1] - zigzag) == pytest.approx(
        _along.noise_estimate(line))
    assert _along.noise_estimate(line) == pytest.approx(0.1, rel=0.25)
    with pytest.raises(ValueError, match="one value a point"):
        _along.noise_estimate(line, residuals=np.zeros(3))


# ------------------------------------------------------------------------- warnings


def test_a_good_fit_has_no_warnings(rng):
    stub, points = clean(rng)
    assert fk.fit_warnings(stub, points, closed=False) == ()


def test_not_converged_carries_the_message(rng):
    stub, points = clean(rng, converged=False, message="the step limit (200) was reached")
    (w,) = fk.fit_warnings(stub, points, closed=False)
    assert w.startswith("not_converged: ") and "step limit (200)" in w


def test_at_bound_names_the_parameter(rng):
    stub, points = clean(rng, h=0.99995, at_bound=("h",))
    (w,) = fk.fit_warnings(stub, points, closed=False)
    assert w.startswith("at_bound: ") and "h = 1.0000" in w


def test_at_bound_leaves_out_the_unidentified(rng):
    """With the fabric free, `e1` and `h` are one point of a line; its end is no warning."""
    stub, points = clean(rng, e1=0.0, at_bound=("e1",), unidentified=("fabric", "e1", "h"))
    assert fk.fit_warnings(stub, points, closed=False) == ()


def test_latents_at_cap(rng):
    stub, points = clean(rng)
    stub.draws.turn[:3] = 0.99                      # 9 of 24 turns (38 %) at their caps
    (w,) = fk.fit_warnings(stub, points, closed=False)
    assert w.startswith("latents_at_cap: ") and "apex turns" in w and "38%" in w
    stub, points = clean(rng)
    stub.draws.div[:3] = -0.97                      # 3 of 7 shifts (43 %)
    assert codes(fk.fit_warnings(stub, points, closed=False)) == ["latents_at_cap"]
    # closed curves: the shifts' draws are unbounded spacings, not looked at
    closed = Stub(curve=np.vstack([stub.curve, stub.curve[:1]]), draws=stub.draws,
                  radius=100 / (2 * np.pi))
    assert "latents_at_cap" not in codes(fk.fit_warnings(closed, points, closed=True))
    # turns not fitted: their (zero) draws are not looked at either
    stub.draws.div[:3] = 0.0
    stub.draws.turn[:] = 1.0
    stub.turns_fitted = False
    assert fk.fit_warnings(stub, points, closed=False) == ()


def test_large_turns_and_shifts(rng):
    stub, points = clean(rng, f=1.65)
    (w,) = fk.fit_warnings(stub, points, closed=False)
    assert w.startswith("large_turns: ") and "f = 1.650 rad" in w
    stub, points = clean(rng, k=0.51 * 100 / 8)
    assert codes(fk.fit_warnings(stub, points, closed=False)) == ["large_turns"]
    stub, points = clean(rng, k=0.49 * 100 / 8)
    assert fk.fit_warnings(stub, points, closed=False) == ()


def test_each_code_once_a_row(rng):
    """Turns and shifts both at their caps, both too large: one `latents_at_cap` and one
    `large_turns` naming both (each had been a warning of its own, and the summary's
    codes read "latents_at_cap;latents_at_cap")."""
    stub, points = clean(rng, f=1.65, k=0.6 * 100 / 8)
    stub.draws.turn[:3] = 0.99
    stub.draws.div[:3] = -0.97
    got = fk.fit_warnings(stub, points)                 # closed: the result says (open)
    assert codes(got) == ["latents_at_cap", "large_turns"]
    assert "38% of the 24 fitted apex turns and 43% of the 7 fitted division shifts" in got[0]
    assert "f = 1.650 rad" in got[1] and "k = 7.5 exceeds 0.5 of the fold width" in got[1]
    assert got == fk.fit_warnings(stub, points, closed=False)


def test_points_as_the_fits_take_them_or_a_clear_error(rng):
    """`fit_warnings`, `residuals_along`, `polyline_distance` and `plot_fit` check the
    points as the fits do: they had reshaped any array to (-1, 2), and the points as
    columns gave 1000 made-up residuals and false warnings."""
    stub, points = clean(rng)
    for call in (lambda p: fk.fit_warnings(stub, p), lambda p: fk.residuals_along(stub, p),
                 lambda p: fk.polyline_distance(p, stub.curve),
                 lambda p: fk.plot_fit(stub, p)):
        with pytest.raises(fk.ParameterError, match=r"the points as columns: give points\.T"):
            call(points.T)
        with pytest.raises(fk.ParameterError, match=r"a third column \(z\?\)"):
            call(np.c_[points, points[:, 0]])
        with pytest.raises(fk.ParameterError, match="not finite"):
            call(np.vstack([points, [np.nan, 0.0]]))
    with pytest.raises(fk.ParameterError, match="curve needs at least 2 points"):
        fk.polyline_distance(points, stub.curve[:1])


def test_folds_below_the_noise_are_no_folds(rng):
    """`no_folds`: a fitted fold height below 3 × the target's noise (0.05 here: 0.15) or
    1e-3 of the chord (0.1) says the target shows no folds; a fold height of the curve's
    own kind (a few cm) says nothing; without a fold height (NaN) nothing is said."""
    stub, points = clean(rng)
    assert fk.fit_warnings(dataclasses.replace(stub, fold_height=3.0), points,
                           closed=False) == ()
    for height in (0.0, 0.01, 0.12):
        (w,) = fk.fit_warnings(dataclasses.replace(stub, fold_height=height), points,
                               closed=False)
        assert w.startswith("no_folds: ") and "0.15" in w, w
    noisy = wave(400) + rng.normal(0, 1.0, (400, 2))       # noise 1: the limit is 3
    (w,) = codes(fk.fit_warnings(dataclasses.replace(stub, fold_height=2.0), noisy,
                                 closed=False))
    assert w == "no_folds"


def test_fewer_than_six_points_a_fold_warn_sparse(rng):
    """`sparse`: fewer than 6 inlier points a fitted fold (8 folds: 48); the outliers
    left out do not count."""
    stub, points = clean(rng)
    assert fk.fit_warnings(stub, points[:48], closed=False) == ()
    (w,) = fk.fit_warnings(stub, points[:47], closed=False)
    assert w.startswith("sparse: 47 points for 8 folds (5.9 a fold, fewer than 6)"), w
    assert codes(fk.fit_warnings(stub, points[:50], closed=False, outliers=(1, 2, 3))) == [
        "outliers", "sparse"]
    assert fk.fit_warnings(dataclasses.replace(stub, n=4), points[:30], closed=False) == ()
    # a point clicked twice counts once, as the fit counts it: 48 points, 6 of them twice
    twice = np.repeat(points[:48], [2 if i % 9 == 0 else 1 for i in range(48)], axis=0)
    (w,) = fk.fit_warnings(stub, twice[:52], closed=False)
    assert w.startswith("sparse: 46 points for 8 folds"), w   # 52 rows, 46 points
    assert fk.fit_warnings(stub, twice, closed=False) == ()


def test_points_scattered_across_a_fold_warn_scatter(rng):
    """`scatter`: the inliers' rms above 1/8 of a fold's width (chord / n = 12.5 here: 1.56;
    a closed hem's 2π·radius / n) says the points cannot show the folds. Noise 2 about the
    curve (rms about 2) warns, noise 1 does not; the outliers are left out of the rms; a
    closed hem's width is its base circumference's share."""
    stub, _ = clean(rng)
    noisy = wave(400) + rng.normal(0, 2.0, (400, 2))
    (w,) = fk.fit_warnings(stub, noisy, closed=False)
    assert w.startswith("scatter: ") and "of a fold's width 12.5 (more than 0.125)" in w, w
    calm = wave(400) + rng.normal(0, 1.0, (400, 2))
    assert fk.fit_warnings(stub, calm, closed=False) == ()
    spoiled = calm.copy()
    spoiled[::20] += 40.0                                  # 20 points far off the curve
    assert "scatter" in codes(fk.fit_warnings(stub, spoiled, closed=False))
    assert "scatter" not in codes(fk.fit_warnings(stub, spoiled, closed=False,
                                                  outliers=range(0, 400, 20)))
    ring = dataclasses.replace(stub, radius=100 / (2 * np.pi))   # the same width, closed
    assert "scatter" in codes(fk.fit_warnings(ring, noisy, closed=True))
    assert "scatter" not in codes(fk.fit_warnings(dataclasses.replace(ring, n=4), noisy,
                                                  closed=True))


@pytest.mark.slow
def test_a_cloud_of_points_gets_folds_and_a_warning():
    """A cloud, not a hem (N(0, 5) about a 100 cm line): the nearest-point fit threads a
    zigzag of some 20 folds through it at an rms of about 1.5 cm, and no warning but
    `scatter` says that these folds are the scatter's (a closed hem's width: the stub test
    above)."""
    rng = np.random.default_rng(0)
    cloud = np.c_[np.linspace(0, 100, 400), rng.normal(0, 5.0, 400)]
    result = fk.fit_hem(cloud)
    assert result.n >= 10 and "scatter" in codes(result.warnings), (result.n, result.warnings)


def test_a_hem_too_small_for_cm_gets_a_units_warning(rng):
    """The clean fit's hem shrunk a hundredfold (a hem in metres, given where cm are
    taken): `units`, and only that; a closed hem by its base circumference."""
    stub, points = clean(rng)
    small = dataclasses.replace(stub, curve=stub.curve / 100, chord=1.0, k=stub.k / 100)
    (w,) = fk.fit_warnings(small, points / 100, closed=False)
    assert w.startswith("units: the hem spans 1 (its chord)")
    ring = dataclasses.replace(stub, radius=0.5)
    assert "units" in codes(fk.fit_warnings(ring, points, closed=True))
    assert "units" not in codes(fk.fit_warnings(dataclasses.replace(ring, radius=1.0),
                                                 points, closed=True))


def test_a_closed_outline_fitted_as_an_open_hem_warns_looks_closed(rng):
    """Points that run round a closed outline and end where they began, fitted as an open
    hem: `looks_closed`, naming `--closed`. Not for the same points fitted as closed, nor
    shuffled (unordered points' first and last are any two), nor for an open hem, nor for
    an outline with a fifth of it missing (its ends far apart)."""
    stub, _ = clean(rng)
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ring = np.c_[np.cos(t), np.sin(t)] * (20 + np.cos(12 * t))[:, None]
    ring = ring + rng.normal(0, 0.05, ring.shape)
    warned = [w for w in fk.fit_warnings(stub, ring, closed=False) if "looks_closed" in w]
    assert len(warned) == 1 and "--closed" in warned[0]
    assert "looks_closed" not in codes(fk.fit_warnings(stub, ring, closed=True))
    # as the fit took them: points it took as unordered are not looked at
    assert "looks_closed" not in codes(fk.fit_warnings(stub, ring, closed=False,
                                                       ordered=False))
    assert "looks_closed" not in codes(fk.fit_warnings(stub, rng.permutation(ring),
                                                       closed=False))
    assert "looks_closed" not in codes(fk.fit_warnings(stub, ring[:320], closed=False))
    assert "looks_closed" not in codes(fk.fit_warnings(*clean(rng), closed=False))


def test_an_open_hem_fitted_as_closed_warns_looks_open(rng):
    """The other way round: an open hem's points fitted as a closed hem warn `looks_open`,
    naming `fit_hem`; shuffled they do not, nor does a closed outline with half of it
    missing (its ends 0.89 of its extent apart) or a third, nor a whole one."""
    stub, points = clean(rng)
    ring_fit = dataclasses.replace(stub, radius=20.0)
    warned = [w for w in fk.fit_warnings(ring_fit, points, closed=True) if "looks_open" in w]
    assert len(warned) == 1 and "fitkoch.fit_hem" in warned[0]
    assert "looks_open" not in codes(fk.fit_warnings(ring_fit, rng.permutation(points),
                                                     closed=True))
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ring = np.c_[np.cos(t), np.sin(t)] * (20 + np.cos(12 * t))[:, None]
    for part in (ring, ring[:200], ring[:260]):
        assert "looks_open" not in codes(fk.fit_warnings(ring_fit, part, closed=True))


def test_a_closed_fit_with_other_nodes_than_its_outline_warns_nodes(rng):
    """A closed fit whose `n/2` outward folds are not the outline's own drape-test nodes
    warns `nodes`, naming both counts (80 points clicked round a real drape test of 7
    nodes got 18 folds, and no warning); the fit of the outline's own count does not, nor
    does an open fit."""
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    ring = np.c_[np.cos(t), np.sin(t)] * (20 + 1.5 * np.cos(6 * t))[:, None]
    ring = ring + rng.normal(0, 0.05, ring.shape)
    stub = Stub(curve=np.vstack([ring, ring[:1]]), n=12, radius=20.0, chord=2 * np.pi * 20,
                draws=Draws(div=rng.uniform(-0.3, 0.3, 11), turn=rng.uniform(-0.2, 0.2, (12, 3))))
    assert "nodes" not in codes(fk.fit_warnings(stub, ring, closed=True))
    more = dataclasses.replace(stub, n=18)
    warned = [w for w in fk.fit_warnings(more, ring, closed=True) if w.startswith("nodes")]
    assert len(warned) == 1 and "9 outward folds (n = 18)" in warned[0]
    assert "shows 6 drape-test nodes" in warned[0]
    assert "nodes" not in codes(fk.fit_warnings(more, ring, closed=False))
    # the same outline's points shuffled (a scanner's): counted round the outline, as the
    # fit orders them; taken in the order given, every unordered outline warned `nodes`
    shuffled = ring[rng.permutation(len(ring))]
    for ordered in (False, None):
        assert "nodes" not in codes(fk.fit_warnings(stub, shuffled, closed=True,
                                                    ordered=ordered))
    assert "nodes" in codes(fk.fit_warnings(more, shuffled, closed=True, ordered=False))


def test_outliers_are_counted_and_left_out_of_the_residuals(rng):
    stub, points = clean(rng)
    points[100:140, 1] += 3.0                       # a stretch of 40 points off the curve
    assert codes(fk.fit_warnings(stub, points, closed=False)) == ["misfit"]
    (w,) = fk.fit_warnings(stub, points, closed=False, outliers=tuple(range(100, 140)))
    assert w == "outliers: 40 points (10.0 %) were treated as outliers and left out."
    # by default, the result's own outliers (a FitResult's; `()` had been the default)
    own = dataclasses.replace(stub, outliers=tuple(range(100, 140)))
    assert fk.fit_warnings(own, points, closed=False) == (w,)
    assert codes(fk.fit_warnings(own, points, closed=False, outliers=())) == ["misfit"]
    # an index given twice is one outlier; one that is not a point's is refused (it was
    # counted: 3 "outliers" of 400 points where two existed)
    (w,) = fk.fit_warnings(stub, points, closed=False,
                           outliers=[*range(100, 140), 100, 139])
    assert w.startswith("outliers: 40 points (10.0 %)")
    for bad, says in ((400, "outlier index 400 is not one of the 400 points (0 to 399)"),
                      (-1, "outlier index -1 is not one of the 400 points"),
                      (2.5, "outliers must be indices of the points (integers)")):
        with pytest.raises(fk.ParameterError, match=re.escape(says)):
            fk.fit_warnings(stub, points, closed=False, outliers=(3, bad))


def test_misfit_needs_both_a_large_rms_and_correlated_residuals(rng):
    stub, points = clean(rng)
    bent = points + np.c_[np.zeros(len(points)), 0.4 * np.sin(points[:, 0] / 7)]
    (w,) = fk.fit_warnings(stub, bent, closed=False)
    assert w.startswith("misfit: ") and "autocorrelation" in w and "runs test" in w
    # white noise of any size is noise, not a misfit
    stub, noisy = clean(rng, sigma=1.0)
    assert fk.fit_warnings(stub, noisy, closed=False) == ()
    # a correlated misfit below the floor (5e-4 of the chord: 0.05) is not reported
    exact = wave(400) + np.c_[np.zeros(400), 0.02 * np.sin(np.linspace(0, 20, 400))]
    assert fk.fit_warnings(stub, exact, closed=False) == ()


def test_warnings_come_in_their_order(rng):
    stub, points = clean(rng, converged=False, at_bound=("e1",), e1=1e-4, f=1.3)
    stub.draws.turn[:] = 0.99
    got = codes(fk.fit_warnings(stub, points + 0.5 * np.sin(points[:, :1] / 5), closed=False,
                                outliers=(0,)))
    assert got == ["not_converged", "at_bound", "latents_at_cap", "large_turns", "outliers",
                   "misfit"]


# ------------------------------------------------------------------------- real fit


@pytest.mark.slow
def test_a_clean_hem_fits_without_warnings_and_a_cut_one_warns():
    """The synthetic hem fitted with its fabric length: no warnings. The same hem with 3 % of
    its points cut from each end, fitted with its ends held as the hem's (`whole=True`),
    goes wrong (h at its bound, large turns): it warns. (Its ends free, the default, the
    cut hem fits right: tests/test_robust.py.)"""
    name = "open_n08_low_noise010_even.csv"
    fabric = next(f["fabric"] for f in json.loads((DATA / "manifest.json").read_text())["files"]
                  if f["file"] == name)
    points = fk.read_curve(DATA / "hems" / name)
    good = fk.fit_hem(points, fabric=fabric)
    assert fk.fit_warnings(good, points, closed=False) == ()
    cut = points[len(points) * 3 // 100: -(len(points) * 3 // 100)]
    bad = fk.fit_hem(cut, fabric=fabric, whole=True)
    assert abs(bad.h - 0.472) > 0.05 or bad.f > 0.5
    assert fk.fit_warnings(bad, cut, closed=False) != () and bad.warnings


def test_drape_warnings_flag_a_coefficient_outside_0_1():
    """`drape_scale`: a circle of 12 cm radius at its own scale, the hem of a 25.5 cm
    specimen (0.94 of its circumference), has a drape coefficient in [0, 1] (no warning);
    read at a tenth of the scale it lies inside the disc (below 0), at twice it covers more
    than the flat specimen (above 1); without a scale, nothing."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = 120 * np.c_[np.cos(t), np.sin(t)]             # pixels, 0.1 cm each: 12 cm
    for scale, words in ((0.1, None), (0.01, "below the disc's"),
                         (0.2, "above the flat specimen's"), (None, None)):
        m = fk.drape_metrics(circle, scale=scale, specimen_diameter=25.5)
        out = fk.drape_warnings(m, specimen_diameter=25.5)
        if words is None:
            assert out == ()
        else:
            assert len(out) == 1 and out[0].startswith("drape_scale: ") and words in out[0]
            assert not 0 <= m.drape_coefficient <= 1


def test_drape_warnings_flag_an_outline_of_another_length_than_its_hem():
    """`drape_scale` by the outline's length: a hem seen from above is shorter than the
    specimen's circumference, but not by more than 15 % (real drape tests: 3-10 %). A scale
    10 % off, a 36 cm specimen given for a 30 cm one, moved a drape coefficient by 0.2
    without a warning (its area alone stays inside the disc's and the specimen's)."""
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    r = 12 + 0.8 * np.cos(14 * t)                          # 14 nodes, 12 cm round
    outline = np.c_[r * np.cos(t), r * np.sin(t)]
    length = float(fk.drape_metrics(outline, scale=1.0).perimeter)
    assert 88 < length < 91                                # 0.93-0.97 of π·30
    for scale, diameter, words in ((1.0, 30.0, None), (1.1, 30.0, "1.0"),
                                   (0.88, 30.0, "0.8"), (1.0, 36.0, "0.7")):
        m = fk.drape_metrics(outline, scale=scale, specimen_diameter=diameter)
        assert 0 <= m.drape_coefficient <= 1
        out = fk.drape_warnings(m, specimen_diameter=diameter)
        if words is None:
            assert out == ()
            continue
        (w,) = out
        ratio = length * scale / (np.pi * diameter)
        assert w.startswith(f"drape_scale: the outline is {length * scale:.3g} cm long, "
                            f"{ratio:.3f} of the specimen's circumference")
        assert ("longer than the hem itself" in w) == (ratio > 1), w
        assert "not square above the drape" in w
    # a sparse outline's polygon is shorter than its curve: not measured (a point file's)
    m = fk.drape_metrics(outline, scale=0.88)
    assert fk.drape_warnings(m, points=400) == () and fk.drape_warnings(m, points=420)
