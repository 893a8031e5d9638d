"""Fitting hem curves (issue: fitting; in progress): recovery on synthetic open hems."""

import dataclasses
import re

import jax
import jax.flatten_util
import jax.numpy as jnp
import optimistix as optx
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _fit
from fitkoch._fit import (batch, coords, problems, report, residuals, sampling, search,
                          starts)
from fitkoch._fit.coords import _Spec
from fitkoch._fit import fits
from fitkoch._fit.fits import _first_with_its_nodes
from fitkoch._fit.problems import _take
from fitkoch._fit.residuals import _residuals
from fitkoch._fit.starts import _best_starts

from _cases import HEM_TRUTH as TRUTH, low_jitter_hem

# (the command line's fits of this hem: tests/test_cli.py)


@pytest.fixture(scope="module")
def target():
    return low_jitter_hem()


def test_alignment_recovers_the_chord(target):
    t = _fit.prepare_target(target)
    assert t.ordered
    assert abs(float(t.chord) - TRUTH["chord"]) < 0.5
    back = np.asarray(t.to_target_frame(t.points))
    assert np.allclose(back, target, atol=1e-9)


def test_fixed_fold_count_recovers_h_and_e1(target):
    r = _fit.fit_hem(target, n=8, fabric=150.0)
    # Nearest-point fits with free apex turns can creep on past the step limit; the result
    # then says so (known limitation, see README), and is still the accurate one.
    assert r.converged == (r.message == "converged")
    assert r.converged or "step limit" in r.message
    assert abs(r.h - TRUTH["h"]) <= 0.05 and abs(r.e1 - TRUTH["e1"]) <= 0.05
    assert r.rms <= 1.5 * 0.1 + 0.05
    assert all(np.isfinite(v) and v > 0 for v in r.stderr.values())
    # The fitted curve is returned in the target's own coordinates.
    d = fk.polyline_distance(target, np.asarray(r.curve))
    assert float(np.sqrt(np.mean(d**2))) == pytest.approx(r.rms, rel=1e-6)


def test_held_turns_have_no_standard_error_and_an_upper_limit():
    """Where the criterion holds the turns at zero, `f = 0` is the model chosen: its standard
    error is NaN (it was 0: `f` read as measured to be exactly 0) and `f_upper` bounds it.
    A jitter-free hem under 0.05 cm of noise: a tight bound (measured 0.026 rad). A hem
    whose turns are kept has a standard error of `f` and no bound."""
    q = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=0.0, f=0.0)
    clean = np.asarray(fk.buckling_curve(q, key=jax.random.key(0)).points)
    r = fk.fit_hem(clean + np.random.default_rng(1).normal(0, 0.05, clean.shape), fabric=150.0)
    assert r.n == 8 and not r.turns_fitted and r.f == 0.0
    assert np.isnan(r.stderr["f"]) and np.isfinite(r.stderr["h"])
    assert 0 < r.f_upper < 0.1
    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(0)).points)
    kept = fk.fit_hem(pts + np.random.default_rng(0).normal(0, 0.2, pts.shape), n=8,
                      fabric=150.0)
    assert kept.turns_fitted and np.isnan(kept.f_upper) and kept.stderr["f"] > 0


def test_the_held_solve_is_skipped_only_where_the_criterion_could_not_choose_it(monkeypatch):
    """`staged._held_cannot_win`: a hem with large turns (f 0.6, noise 0.05) is fitted with
    one final solve, the held one skipped, and gives the same result as when both are made
    (`HELD_MARGIN` infinite: never skipped); a jitter-free hem, whose turns the criterion
    holds, still gets its held solve."""
    from fitkoch._fit import staged

    calls = []
    real = staged._solve_until

    def counted(thetas, per, *args, **kwargs):
        calls.append(float(np.asarray(per["turns_on"]).ravel()[0]))
        return real(thetas, per, *args, **kwargs)

    monkeypatch.setattr(staged, "_solve_until", counted)
    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.6)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(3)).points)
    pts = pts + np.random.default_rng(3).normal(0, 0.05, pts.shape)
    fast = fk.fit_hem(pts, n=8, fabric=150.0)
    assert fast.turns_fitted and calls.count(0.0) == 0, calls
    monkeypatch.setattr(staged, "HELD_MARGIN", float("inf"))
    calls.clear()
    both = fk.fit_hem(pts, n=8, fabric=150.0)
    assert calls.count(0.0) >= 1 and both.turns_fitted
    for name in ("h", "e1", "k", "f", "rms", "fold_height"):
        assert getattr(fast, name) == getattr(both, name), name
    assert fast.stderr == both.stderr
    monkeypatch.setattr(staged, "HELD_MARGIN", 4.0)
    calls.clear()
    q = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=0.0, f=0.0)
    clean = np.asarray(fk.buckling_curve(q, key=jax.random.key(0)).points)
    held = fk.fit_hem(clean + np.random.default_rng(1).normal(0, 0.05, clean.shape), n=8,
                      fabric=150.0)
    assert not held.turns_fitted and calls.count(0.0) >= 1


@pytest.mark.slow
def test_the_held_turns_bound_holds_the_realised_turns():
    """16 hems (f 0, 0.15, 0.3, 0.45; noise 0.1-0.3 cm; 300 points), fitted at their count:
    where the criterion held the turns, `f_upper` holds the turns' realised amplitude (a
    90 % limit; measured: on all 8 held here, median bound 0.19 rad; on the 70 held fits of
    `benchmarks/posterior.py`'s 100 hems, 89 % of the jittered ones, median 0.24), and stays
    below the cap. (The turns-free fit's `f + 1.28·stderr`, tried first, reached the cap on
    41 of those 70.)"""
    held = []
    for seed in range(16):
        rng = np.random.default_rng(100 + seed)
        f, noise = (0.0, 0.15, 0.3, 0.45)[seed % 4], (0.1, 0.2, 0.3)[seed % 3]
        p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=1.5, f=f)
        curve = fk.buckling_curve(p, key=jax.random.key(100 + seed), points=300)
        r = fk.fit_hem(np.asarray(curve.points) + rng.normal(0, noise, (300, 2)), n=8,
                       fabric=150.0)
        realised = float(np.sqrt(3 * np.mean((p.f * np.asarray(curve.draws.turn)) ** 2)))
        if not r.turns_fitted:
            held.append((realised, r.f_upper))
    assert len(held) >= 5
    assert all(0 < upper < coords.F_CAP for _, upper in held)
    assert np.mean([real <= upper for real, upper in held]) >= 0.75
    assert np.median([upper for _, upper in held]) < 0.5


def test_the_order_of_a_targets_points_does_not_change_its_fit():
    """A tracing and the same tracing reversed make the same target, and so the same fit
    (the solver's path follows the resampled line: before, a jittered hem fitted backwards
    dropped its turns, rms 0.237 cm against 0.204 forwards); the outliers are indices into
    the points as given. A closed outline from any starting point, in either direction: the
    same fit (before, a ring's `k` came out 1.02, 0.74 and 0.65 cm from three orders)."""
    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(0)).points)
    noisy = pts + np.random.default_rng(0).normal(0, 0.2, pts.shape)
    noisy[[5, 100]] += [0.0, 8.0]          # two stray points
    last = len(noisy) - 1
    fits = [fk.fit_hem(t, n=8, fabric=150.0) for t in (noisy, noisy[::-1])]
    for name in ("h", "e1", "k", "f", "rms"):
        assert getattr(fits[1], name) == pytest.approx(getattr(fits[0], name), abs=1e-9), name
    assert fits[0].turns_fitted == fits[1].turns_fitted
    # the fitted curve runs as the points given run
    assert np.allclose(np.asarray(fits[1].curve)[::-1], np.asarray(fits[0].curve), atol=1e-9)
    assert np.linalg.norm(np.asarray(fits[1].curve)[0] - noisy[-1]) < 1.0
    # unordered points: any order, the same fit
    shuffled = [fk.fit_hem(noisy[np.random.default_rng(s).permutation(len(noisy))], n=8,
                           fabric=150.0, ordered=False) for s in (1, 2)]
    for name in ("h", "e1", "k", "f", "rms"):
        assert getattr(shuffled[1], name) == pytest.approx(getattr(shuffled[0], name),
                                                           abs=1e-9), name
    assert set(fits[0].outliers) >= {5, 100}
    assert sorted(last - i for i in fits[1].outliers) == sorted(fits[0].outliers)
    q = fk.KochParams(n=12, chord=2 * np.pi * 20, fabric=2 * np.pi * 28, h=0.5, e1=0.2,
                      k=1.0, f=0.2, closed=True)
    ring = np.asarray(fk.buckling_curve(q, key=jax.random.key(1)).points)
    ring = ring + np.random.default_rng(1).normal(0, 0.1, ring.shape)
    orders = (ring, np.roll(ring, len(ring) // 3, 0), ring[::-1])
    rings = [fk.fit_closed(t, n=12, fabric=q.fabric) for t in orders]
    for r in rings[1:]:
        for name in ("h", "e1", "k", "f", "radius", "rms"):
            assert getattr(r, name) == pytest.approx(getattr(rings[0], name), abs=1e-9), name


def test_a_dense_target_is_thinned_and_its_outliers_are_indices_of_the_points_given():
    """`fit_hem` thins a target of more than `MAX_POINTS` points before the fit, as the
    command line does (100 000 points took 119 s and a peak of 21 GB; thinned, 14 s and
    0.7 GB): the fit sees 2000 points, and a stray point among those kept is an outlier
    by its index in the points given."""
    from fitkoch._fit.targets import MAX_POINTS

    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
    m = 20_000
    dense = np.array(fk.buckling_curve(p, key=jax.random.key(0), points=m).points)
    dense += np.random.default_rng(0).normal(0, 0.1, dense.shape)
    kept = np.unique(np.linspace(0, m - 1, MAX_POINTS).round().astype(int))
    dense[kept[777]] += [0.0, 8.0]
    r = fk.fit_hem(dense, fabric=150.0)
    assert r.points_count <= MAX_POINTS and r.n == 8
    assert r.outliers == (int(kept[777]),)


def test_fold_count_chosen_by_the_criterion(target):
    t = _fit.prepare_target(target)
    n, table, _ = _fit.fold_search(t, fabric=150.0, n_range=(5, 11))
    assert n == TRUTH["n"]
    assert table[8]["bic"] < min(v["bic"] for m, v in table.items() if m != 8)


def test_decisive_fold_search_stops_early_with_the_full_search_s_choice(target):
    """With `decisive`, the classes beyond the one that settles the count are not fitted;
    the count, and the chosen solve, are the full search's. A margin no count can meet
    fits them all, as the full search does."""
    t = _fit.prepare_target(target)
    n_full, full, s_full = _fit.fold_search(t, fabric=150.0, n_range=(2, 24))
    n_dec, dec, s_dec = _fit.fold_search(t, fabric=150.0, n_range=(2, 24),
                                         decisive=search.DECISIVE)
    assert n_full == n_dec == TRUTH["n"]
    assert sorted(full) == list(range(2, 25))
    assert sorted(dec) == list(range(2, 17))   # 8 needs 9, in the class 9..16; 17..24 left
    assert s_dec.cost == pytest.approx(s_full.cost, rel=1e-12)
    for m in dec:
        assert dec[m]["bic"] == pytest.approx(full[m]["bic"], rel=1e-9)
    _, every, _ = _fit.fold_search(t, fabric=150.0, n_range=(2, 24), decisive=1e9)
    assert sorted(every) == sorted(full)
    with pytest.raises(fk.ParameterError, match="decisive"):
        _fit.fold_search(t, fabric=150.0, decisive=-1.0)
    with pytest.raises(fk.ParameterError, match="decisive"):
        _fit.fit_hem(target, fabric=150.0, decisive=float("nan"))


def test_free_ended_search_solves_its_first_two_classes_as_one(target, monkeypatch):
    """A free-ended search never stops before its second class: counts 2..16 are solved in
    one batch at capacity 16 (one solve program and one costs program to compile, not two
    each), with the fits of the full search, whose one class has capacity 24."""
    t = _fit.prepare_target(target)
    calls, solve = [], search._solve

    def spy(thetas, per, shared, spec, max_steps, labels=None):
        calls.append((spec.capacity, sorted(set(np.asarray(labels).tolist()))))
        return solve(thetas, per, shared, spec, max_steps, labels)

    monkeypatch.setattr(search, "_solve", spy)
    n_dec, dec, _ = _fit.fold_search(t, fabric=150.0, n_range=(2, 24), whole=False,
                                     decisive=search.DECISIVE)
    assert calls == [(16, list(range(2, 17)))]   # 8 is decisive: 17..24 left unsolved
    calls.clear()
    n_full, full, _ = _fit.fold_search(t, fabric=150.0, n_range=(2, 24), whole=False)
    assert calls == [(24, list(range(2, 25)))]
    assert n_dec == n_full == TRUTH["n"]
    for m in dec:
        assert dec[m]["bic"] == pytest.approx(full[m]["bic"], rel=1e-8)


def test_a_count_is_decisive_with_its_margin_and_both_neighbours():
    ns = [2, 3, 4, 5, 6]
    table = {m: {"bic": b} for m, b in zip(ns, [50.0, 40.0, 0.0, 30.0, 35.0])}
    assert search._is_decisive(ns, table, set(ns), 20.0)
    assert not search._is_decisive(ns, table, set(ns), 31.0)       # 5 is only 30 worse
    part = {m: table[m] for m in (2, 3, 4)}
    assert not search._is_decisive(ns, part, {2, 3, 4}, 20.0)     # 5, its neighbour, unfitted
    # A neighbour that was fitted but failed (no finite cost) counts as fitted.
    assert search._is_decisive(ns, part, {2, 3, 4, 5}, 20.0)
    # The range's end has no neighbour beyond it; a lone count settles its range.
    assert search._is_decisive([4, 6], {4: {"bic": 0.0}, 6: {"bic": 25.0}}, {4, 6}, 20.0)
    assert search._is_decisive([4], {4: {"bic": 0.0}}, {4}, 20.0)
    assert not search._is_decisive(ns, {}, set(ns), 20.0)


def test_a_point_file_s_name_is_its_points(tmp_path):
    """The fits take a point file by name, as the image fits take an image's (a `str` had
    been read as the points: "could not convert string to float")."""
    pts = np.c_[np.linspace(0, 100, 50), 5 * np.sin(np.linspace(0, 20, 50))]
    path = fk.write_curve(tmp_path / "hem.csv", pts)
    want = _fit.prepare_target(pts)
    for name in (str(path), path):
        got = _fit.prepare_target(name)
        np.testing.assert_allclose(got.points, want.points, atol=1e-12)
    with pytest.raises(fk.CurveFileError, match="no such file"):
        _fit.prepare_target(str(tmp_path / "nowhere.csv"))


def test_options_that_cannot_be_are_refused_before_any_fit():
    """A fabric that is not finite (inf had been fitted: `fabric = inf`, h 1, e1 0), a fold
    range of fractions ((2.5, 10) had been read as (2, 10)), points for `fold_search`
    (an `AttributeError`), an image scale that is a string (a `TypeError`)."""
    pts = np.c_[np.linspace(0, 100, 200), 5 * np.sin(np.linspace(0, 30, 200))]
    with pytest.raises(fk.ParameterError, match=r"^fabric = inf must be finite"):
        fk.fit_hem(pts, fabric=np.inf, n=4)
    ring = 20 * np.c_[np.cos(np.linspace(0, 6.2, 100)), np.sin(np.linspace(0, 6.2, 100))]
    with pytest.raises(fk.ParameterError, match=r"^fabric = nan must be finite and > 0"):
        fk.fit_closed(ring, fabric=np.nan, n=8)
    with pytest.raises(fk.ParameterError, match=r"n_range = \(2.5, 10\) must be two whole"):
        fk.fit_hem(pts, n_range=(2.5, 10))
    # from a researcher's probe: each refused in one line naming it (they had been
    # float()'s TypeError, "'int' object is not iterable", or "150" taken as 150)
    for kw, says in ((dict(fabric="150", n=4), r"^fabric = '150' must be a number \(cm\)"),
                     (dict(fabric=[150.0], n=4), r"^fabric = \[150.0\] must be a number"),
                     (dict(fabric=np.array([150.0, 150.0]), n=4), r"^fabric = array"),
                     (dict(n_range=8), r"^n_range = 8 must be a pair \(low, high\)")):
        with pytest.raises(fk.ParameterError, match=says):
            fk.fit_hem(pts, **kw)
    with pytest.raises(fk.ParameterError, match=r"^fabric = True must be a number"):
        fk.fit_closed(ring, fabric=True, n=8)
    with pytest.raises(TypeError, match=r"^fit_hem cannot be traced \(jit, vmap, grad\)"):
        jax.jit(lambda fabric: fk.fit_hem(pts, n=4, fabric=fabric).h)(150.0)
    with pytest.raises(fk.ParameterError, match="fold_search needs a prepared target, not "
                                                "ndarray: prepare_target"):
        fk.fold_search(pts)
    grey = np.ones((50, 50))
    grey[10:40, 10:40] = 0.0
    for scale, word in (("0.137", "must be a number"), (-1.0, "must be finite and > 0")):
        with pytest.raises(fk.ParameterError, match=f"^scale = .* {word}"):
            fk.fit_image(grey, scale=scale)


def test_a_count_and_a_fabric_as_0d_arrays_are_a_count_and_a_fabric(target):
    """`n=jnp.array(8)`, which `KochParams` takes, had been refused by the fits."""
    r = fk.fit_hem(target, n=jnp.array(8), fabric=np.float32(150.0))
    assert r.n == 8 and r.fabric == 150.0


def test_an_image_s_fold_range_with_one_end_given():
    """The ends not given come from the image's own range; a high end below its low end
    takes the low end down to the least count (it had been refused as a range the user
    never gave, "n_range = (10, 8)")."""
    from fitkoch._fit.image import _range

    assert _range(None, (10, 14), 4) == (10, 14)
    assert _range((None, 12), (10, 14), 4) == (10, 12)
    assert _range((None, 8), (10, 14), 4) == (4, 8)
    assert _range((16, None), (10, 14), 4) == (16, 16)
    assert _range((2, None), (10, 14), 4) == (4, 14)


def test_bad_targets_raise():
    with pytest.raises(fk.ParameterError, match="at least 4 points"):
        _fit.prepare_target(np.zeros((3, 2)))
    # points as columns (x in one row, y in the other): the message says what to give
    with pytest.raises(fk.ParameterError, match=r"got shape \(2, 10\), the points as "
                                                r"columns: give points\.T"):
        _fit.prepare_target(np.zeros((2, 10)))
    with pytest.raises(fk.ParameterError, match="at least 4 points"):
        _fit.prepare_target(np.zeros((2, 3)))      # too few either way: the count is named
    with pytest.raises(fk.ParameterError, match="not finite"):
        _fit.prepare_target(np.array([[0, 0], [1, np.nan], [2, 0], [3, 0.0]]))
    with pytest.raises(fk.ParameterError, match=r"got shape \(10, 3\), a third column \(z\?\): "
                                                r"give points\[:, :2\]"):
        _fit.prepare_target(np.zeros((10, 3)))     # it had said "needs at least 4 points"
    with pytest.raises(fk.ParameterError, match="coincide"):
        _fit.prepare_target(np.array([[0, 0], [1, 1], [2, 0.5], [0, 0.0]]), ordered=True)
    # a figure-eight whose ends meet up to rounding (the OverflowError): refused
    t = np.linspace(0, 2 * np.pi, 300)
    eight = np.c_[30 * np.sin(2 * t), 20 * np.sin(t)]
    with pytest.raises(fk.ParameterError, match="nearly coincide .* fit a closed curve"):
        _fit.prepare_target(eight, ordered=True)
    with pytest.raises(fk.ParameterError, match="nearly coincide"):
        fk.fit_hem(eight)


def test_a_target_far_longer_than_its_chord_gets_a_finite_start():
    from fitkoch._fit import starts

    t = np.linspace(0, 40 * np.pi, 4000)            # a long coil with its ends 2 cm apart
    coil = np.c_[np.cos(t) * 10 + t / (20 * np.pi), np.sin(t) * 10]
    target = _fit.prepare_target(coil, ordered=True)
    assert float(target.chord) < 3
    assert starts._fabric_ratio(target, None) == starts.MAX_RATIO


def test_prior_argument_is_checked(target):
    for bad in ("strong", -1.0, float("nan"), None):
        with pytest.raises(fk.ParameterError, match="prior"):
            _fit.fit_hem(target, n=8, fabric=150.0, prior=bad)
    with pytest.raises(fk.ParameterError, match="prior"):
        _fit.fit_closed(target, n=8, prior="fited")


def test_step_and_sample_arguments_are_checked(target):
    """`max_steps`, `samples` and `settle` are refused in one line naming them, before any
    work: they used to end in an IndexError, or in a non-finite fit whose error said
    nothing of the argument."""
    bad = [(dict(settle=(25,)), "settle"), (dict(settle="x"), "settle"),
           (dict(settle=(0, 0.01)), "settle"), (dict(settle=(25, -1.0)), "settle"),
           (dict(settle=(25, float("nan"))), "settle"), (dict(settle=(2.5, 0.01)), "settle"),
           (dict(max_steps=0), "max_steps = 0"), (dict(max_steps=2.5), "max_steps = 2.5"),
           (dict(max_steps=True), "max_steps"),
           (dict(samples=3), "samples = 3; give a whole number >= 16")]
    for kwargs, words in bad:
        for fit in (_fit.fit_hem, _fit.fit_closed):
            with pytest.raises(fk.ParameterError, match=re.escape(words)):
                fit(target, n=8, fabric=150.0, **kwargs)
    assert fits._check_steps(np.int64(10), 16, [25, 1e-2]) == (10, 16, (25, 0.01))


def test_solver_status_messages():
    assert batch._status(0, 12) == "converged"
    stopped = batch._status(int(optx.RESULTS.max_steps_reached._value), 60)
    assert "step limit" in stopped and "60" in stopped
    failed = batch._status(int(optx.RESULTS.nonlinear_divergence._value), 7)
    assert failed.startswith("the solver failed after 7 steps") and "\n" not in failed


def test_a_second_fit_of_the_same_size_class_does_not_retrace(target, monkeypatch):
    _fit.fit_hem(target, n=8, fabric=150.0)
    traced = []
    real = _residuals

    def counting(*args, **kwargs):  # runs only while JAX traces a function that calls it
        traced.append(1)
        return real(*args, **kwargs)

    for module in (batch, report):   # the traced programs' modules
        monkeypatch.setattr(module, "_residuals", counting)
    other = target[::-1] * 0.98 + np.array([5.0, 2.0])  # other points, same size class
    r = _fit.fit_hem(other, n=7, fabric=150.0)  # n = 7 shares n = 8's capacity class
    assert traced == [] and np.isfinite(r.rms)


def test_relaxed_fold_count_lands_near_the_integer_choice(target):
    t = _fit.prepare_target(target)
    out = _fit.relaxed_fold_search(t, fabric=150.0, n_range=(5, 11))
    assert 5 <= out["n"] <= 11 and abs(out["n"] - TRUTH["n"]) <= 1.0
    assert out["penalty"] > 0


def test_node_rule_takes_the_first_count_whose_folds_are_all_nodes():
    import dataclasses

    @dataclasses.dataclass
    class Fit:
        n: int
        node_check: dict = dataclasses.field(default_factory=dict)

    made = []

    def fit(m):
        made.append(m)
        return Fit(m)

    # BIC prefers 18 folds (9 nodes), but that fit's curve shows 8 nodes; 16 folds show 8.
    nodes = {18: 8, 16: 8, 20: 9}
    r = _first_with_its_nodes([18, 16, 20], fit, lambda f: nodes[f.n])
    assert r.n == 16 and made == [18, 16] and r.node_check == {18: 8, 16: 8}
    # The BIC choice that passes is taken at once.
    made.clear()
    r = _first_with_its_nodes([16, 18], fit, lambda f: nodes[f.n])
    assert r.n == 16 and made == [16] and r.node_check == {16: 8}
    # None passes: the first tried, or the fallback (the BIC choice), with every tried
    # count recorded.
    r = _first_with_its_nodes([18, 20], fit, lambda f: {18: 7, 20: 8}[f.n])
    assert r.n == 18 and r.node_check == {18: 7, 20: 8}
    r = _first_with_its_nodes([18, 20], fit, lambda f: {18: 7, 20: 8}[f.n], fallback=20)
    assert r.n == 20 and r.node_check == {18: 7, 20: 8}


def test_node_rule_tries_the_target_s_own_count_first(monkeypatch):
    """`fit_closed(count="nodes")` fits first the count of the target's own drape-test
    nodes, then the others in BIC order; a count that passes at once is the only fit made."""
    from fitkoch._fit import fits

    p = fk.KochParams.round_circle(n=12, radius=20.0, fabric=1.4 * 2 * np.pi * 20.0, h=0.5,
                                   e1=0.2, k=0.0, f=0.0)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(3), points=400).points)
    tried = []
    fit_fixed = fits._fit_fixed

    def spy(target, n, *a, **k):
        tried.append(n)
        return fit_fixed(target, n, *a, **k)

    monkeypatch.setattr(fits, "_fit_fixed", spy)
    target = _fit.prepare_closed_target(pts)
    own = fits._own_count(target)
    assert own == 2 * fk.drape_metrics(pts).nodes
    r = _fit.fit_closed(target, n_range=(own - 4, own + 4), count="nodes", max_steps=60)
    assert tried[0] == own and list(r.node_check) == tried
    assert r.node_check[own] == own // 2    # the regular 12-fold curve's own count passes ...
    assert tried == [own] and r.n == own    # ... and is the only full fit made


def test_count_rule_is_checked():
    with pytest.raises(fk.ParameterError, match="count = 'votes'"):
        _fit.fit_closed(np.c_[np.cos(np.linspace(0, 6, 40)), np.sin(np.linspace(0, 6, 40))],
                        count="votes")


def test_across_keeps_the_distance_and_frees_the_slide():
    """`_across`: a residual straight across its segment keeps its value; one matched at a
    segment's end is left as it is; sliding the matched point along the segment changes
    nothing to first order, moving it across does."""
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([[2.0, 0.0], [1.0, 3.0]])
    p = np.array([[0.5, 0.7], [2.5, 2.0]])
    t = np.array([0.25, 0.5])
    r = p - (a + t[:, None] * (b - a))        # across the segments (the nearest points)
    np.testing.assert_allclose(np.asarray(residuals._across(r, a, b, t)), r, atol=1e-14)
    end = np.array([[3.0, 0.4], [1.2, 3.5]])  # beyond the segments' ends: matched at t = 1
    r_end = end - b
    np.testing.assert_allclose(np.asarray(residuals._across(r_end, a, b, np.ones(2))), r_end,
                               atol=1e-14)
    along = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    normal = np.stack([-along[:, 1], along[:, 0]], 1)

    def moved(s, direction):
        return residuals._across(r - s * direction, a, b, t)

    slide = jax.jvp(lambda s: moved(s, along), (0.0,), (1.0,))[1]
    cross = jax.jvp(lambda s: moved(s, normal), (0.0,), (1.0,))[1]
    np.testing.assert_allclose(np.asarray(slide), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(cross), -normal, atol=1e-14)


def test_nearest_point_residuals_same_cost_and_gradient_across_or_not():
    """The across form changes the Gauss–Newton model only: on a closed target the cost and
    its gradient `Jᵀr` are those of the plain residual vectors."""
    p = fk.KochParams.round_circle(n=8, radius=20.0, fabric=1.4 * 2 * np.pi * 20.0, h=0.5,
                                   e1=0.2, k=2.0, f=0.2)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(5), points=300).points)
    target = _fit.prepare_closed_target(pts + np.random.default_rng(1).normal(scale=0.2,
                                                                            size=pts.shape))
    spec = _Spec(capacity=8, samples=64, loss="chamfer", fabric_free=False, turns=3,
                 closed=True)
    thetas, per, shared, _ = _best_starts(target, spec, [8], float(p.fabric), 0.05, 1)
    theta = jax.tree_util.tree_map(lambda v: np.asarray(v)[0], thetas)
    theta["turn"] = np.full_like(theta["turn"], 0.1)   # off the regular start
    args = jax.tree_util.tree_map(jax.numpy.asarray,
                                  {**shared, **jax.tree_util.tree_map(lambda v: v[0], per)})
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def cost_and_gradient(spec):
        def res(x):  # under jit, as the solver calls it (the closed model's k is traced)
            return _residuals(unravel(x), args, spec)
        r, jac = jax.jit(res)(flat), jax.jit(jax.jacfwd(res))(flat)
        return float(r @ r), np.asarray(jac.T @ r), np.asarray(jac)

    c_across, g_across, j_across = cost_and_gradient(spec)
    plain = spec._replace(options=fk.FitOptions(across=False))
    c_plain, g_plain, j_plain = cost_and_gradient(plain)
    assert c_across == pytest.approx(c_plain, rel=1e-12)
    np.testing.assert_allclose(g_across, g_plain, rtol=1e-8, atol=1e-10 * np.abs(g_plain).max())
    assert not np.allclose(j_across, j_plain)   # the Gauss–Newton model differs


def test_start_costs_in_blocks_equal_each_start_alone(target):
    """The grid's costs, evaluated in blocks that share their fold count's sampling matrix
    (`_start_costs`), equal each start's residuals evaluated alone with its own matrix."""
    t = _fit.prepare_target(target)
    spec = _Spec(capacity=8, samples=64, loss="arclength", fabric_free=False, turns=0)
    ns, signs = [5, 7], (1.0, -1.0)
    rows = [(m, sg, h, e1) for m in ns for sg in signs for h, e1 in starts.GRID]
    m, sg, h, e1 = (np.array(col) for col in zip(*rows))
    thetas = coords._thetas(spec, h, e1, 1.1, np.zeros(len(rows)), np.float64)
    thetas["div"] = np.random.default_rng(1).normal(scale=0.3, size=(len(rows), 7))
    shared = problems._shared(t, spec, 150.0, 0.05)
    blocks = sampling._sampling_args(ns, spec, np.float64)
    got = batch._start_costs(thetas, problems._per(spec, m, sg, np.float64, basis=False),
                             blocks, shared, spec)
    per = problems._per(spec, m, sg, np.float64)
    cost = jax.jit(lambda th, p: jnp.sum(_residuals(th, {**shared, **p}, spec) ** 2))
    want = [float(cost(_take(thetas, i), _take(per, i))) for i in range(len(rows))]
    assert len(set(np.round(want, 6))) > len(ns)    # the starts differ
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.fixture(scope="module")
def noise_draws():
    """The 8-fold hem of `TRUTH` under 12 draws of 0.1 cm noise, fitted at its fold count
    and fabric with the fixed prior (the default) and with the fitted one:
    `(params, curve, {"fixed": fits, "fitted": fits})`."""
    p = fk.KochParams(**TRUTH)
    curve = fk.buckling_curve(p, key=jax.random.key(3), points=300)
    clean = np.asarray(curve.points)
    rng = np.random.default_rng(11)
    draws = [clean + rng.normal(scale=0.1, size=clean.shape) for _ in range(12)]
    fits = {mode: [_fit.fit_hem(pts, n=8, fabric=150.0, prior=prior) for pts in draws]
            for mode, prior in (("fixed", 0.05), ("fitted", "fitted"))}
    return p, curve, fits


def _realised(p, curve) -> dict:
    """The amplitudes `k`, `f` of the draws a hem was made with (`sqrt(3)·rms`)."""
    return {"k": float(np.sqrt(3 * np.mean((p.k * np.asarray(curve.draws.div)) ** 2))),
            "f": float(np.sqrt(3 * np.mean((p.f * np.asarray(curve.draws.turn)) ** 2))),
            "h": p.h, "e1": p.e1}


def _rmse(fits, name, truth) -> float:
    return float(np.sqrt(np.mean([(getattr(r, name) - truth) ** 2 for r in fits])))


def test_fitted_prior_recovers_h_e1_and_f_better_over_noise_draws(noise_draws):
    """The prior whose scales are the amplitudes `k` and `f` (`prior="fitted"`, empirical
    Bayes) against the fixed weight, over the same 12 noise draws: the root mean square
    errors of `h`, `e1` and `f` about the truth are smaller (measured: 0.018 against 0.029,
    0.008 against 0.015, 0.12 against 0.19), `k`'s no more than 10 % larger, and the errors
    of `h` and `e1` stay within 1.6 times their median standard errors. `f` keeps much of
    its upward bias under noise (its mean 0.25 against a realised 0.15)."""
    p, curve, fits = noise_draws
    truth = _realised(p, curve)
    for name in ("h", "e1", "f"):
        assert _rmse(fits["fitted"], name, truth[name]) < _rmse(fits["fixed"], name,
                                                                truth[name]), name
    assert _rmse(fits["fitted"], "k", truth["k"]) <= 1.1 * _rmse(fits["fixed"], "k", truth["k"])
    for name in ("h", "e1"):
        se = np.median([r.stderr[name] for r in fits["fitted"]])
        assert _rmse(fits["fitted"], name, truth[name]) <= 1.6 * se, name
    assert all(r.converged and np.isfinite(r.f) for r in fits["fitted"])


def test_standard_errors_match_the_spread_over_noise_draws(noise_draws):
    """The same hem under 12 draws of 0.1 cm noise: the reported standard errors of `h` and
    `e1` agree with the spread of the fitted values (within a factor 1.6 either way, where
    12 draws put the spread's own uncertainty near ±20 %). When the nearest-point rows back
    from the model counted as data of their own, and each across-segment residual as two,
    they came out about four times too small here (spread / standard error 3.96 for h).

    The turns' amplitude `f` is biased upwards by the noise (each fitted turn's square
    carries its variance), here by more than its spread: its standard error includes the
    bias that the turns' variances imply. Its root mean square error about the realised
    amplitude is 2.2 times the median standard error (3.3 times without the bias term,
    which fails here); `k`'s, 1.4 times."""
    p, curve, by_mode = noise_draws
    fits = by_mode["fixed"]
    for name in ("h", "e1"):
        spread = np.std([getattr(r, name) for r in fits], ddof=1)
        se = np.median([r.stderr[name] for r in fits])
        assert 1 / 1.6 <= spread / se <= 1.6, (name, spread, se)
    realised = {"k": p.k * np.asarray(curve.draws.div), "f": p.f * np.asarray(curve.draws.turn)}
    for name, limit in (("k", 1.6), ("f", 2.5)):
        truth = np.sqrt(3 * np.mean(realised[name] ** 2))
        rmse = np.sqrt(np.mean([(getattr(r, name) - truth) ** 2 for r in fits]))
        se = np.median([r.stderr[name] for r in fits])
        assert 1 / limit <= rmse / se <= limit, (name, rmse, se)


def test_generator_params_draw_new_hems_of_the_fitted_amplitudes(noise_draws):
    """`params` holds the scales of the fit's `draws` (a researcher's parametric bootstrap
    from it drew folds three to four times as irregular as the fitted hem's); new hems
    like the fitted one come from `generator_params()`."""
    truth, _, fits = noise_draws
    for r in (fits["fixed"][0], fits["fitted"][0]):
        g = r.generator_params()
        assert (float(g.k), float(g.f)) == pytest.approx((r.k, r.f), rel=1e-12)
        assert (g.n, float(g.h), float(g.e1), float(g.fabric)) == (
            r.params.n, float(r.params.h), float(r.params.e1), float(r.params.fabric))
        drawn = [_realised(g, fk.buckling_curve(g, key=jax.random.key(s), points=300))
                 for s in range(20)]
        for name in ("k", "f"):
            mean = np.mean([d[name] for d in drawn])
            assert mean == pytest.approx(getattr(r, name), rel=0.25), (name, mean)
    big = fits["fixed"][0]
    with pytest.raises(fk.ParameterError, match="f = "):
        dataclasses.replace(big, f=2.0).generator_params()


def test_a_fit_as_a_json_row(noise_draws):
    """`FitResult.as_dict()`: the fit's fields of a `--json` row, strict JSON (there had
    been no way from the library: `json.dumps(fit)` refused, `fit.stderr` wrote `NaN`)."""
    import json

    _, _, fits = noise_draws
    r = fits["fixed"][0]
    d = r.as_dict()
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back["n"] == 8 and back["nodes"] == 4 and back["h"] == pytest.approx(r.h)
    assert back["ok"] == (r.converged and not r.warnings)
    assert back["outliers"] == {"count": len(r.outliers), "indices": list(r.outliers)}
    assert set(back["stderr"]) == set(r.stderr) and "radius" not in back
    held = dataclasses.replace(r, turns_fitted=False, f_upper=0.12, at_bound=("e1",),
                               stderr={**r.stderr, "f": float("nan")})
    d = held.as_dict()
    assert d["f_upper"] == 0.12 and d["stderr"]["f"] is None and d["stderr"]["e1"] is None
