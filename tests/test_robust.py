"""Targets as users bring them: ends cut, gaps, stray points (`fit_hem`, `fit_closed`).

The hem is made here with known parameters (jitter-free, so that `k` and `f` must come out
small); each defect is applied to its points, and the fit must be right or say why not.
"""

import jax
import numpy as np
import pytest

import fitkoch as fk
from fitkoch._fit import targets

TRUTH = dict(n=8, chord=120.0, fabric=180.0, h=0.5, e1=0.2)


@pytest.fixture(scope="module")
def hem():
    """A jitter-free 8-fold hem of 400 points with 0.05 cm noise, rotated and shifted."""
    p = fk.KochParams(**TRUTH, k=0.0, f=0.0)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(5), points=400,
                                       arclength=True).points)
    c, s = np.cos(0.4), np.sin(0.4)
    pts = pts @ np.array([[c, s], [-s, c]]) + [30.0, -12.0]
    return pts + np.random.default_rng(3).normal(scale=0.05, size=pts.shape)


def _measures_the_cloth(r):
    assert r.n == TRUTH["n"]
    assert abs(r.h - TRUTH["h"]) <= 0.05 and abs(r.e1 - TRUTH["e1"]) <= 0.05
    assert r.f <= 0.15 and r.k <= 0.05 * TRUTH["chord"] / TRUTH["n"]


def test_stray_points_are_found_and_their_neighbours_kept(hem):
    q = hem.copy()
    strays = [40, 41, 150, 260, 398]            # a pair side by side, and one next to an end
    q[strays] += [[0, 3.0], [0.5, 2.5], [-2.0, 2.0], [0, -4.0], [3.0, 0]]
    assert fk.prepare_target(q).dropped == tuple(strays)
    assert fk.prepare_target(hem).dropped == ()
    assert fk.prepare_target(q, drop=False).dropped == ()


def test_a_gap_is_marked_and_even_sampling_is_no_gap(hem):
    cut = np.delete(hem, np.arange(180, 230), axis=0)      # an eighth of the points hidden
    gaps = fk.prepare_target(cut).gaps
    assert gaps.shape == (1, 2)
    # the gap lies where the points are missing: about 180/400 .. 230/400 of the length
    assert 0.40 < gaps[0, 0] < 0.5 and 0.5 < gaps[0, 1] < 0.6
    assert fk.prepare_target(hem).gaps.shape == (0, 2)
    live = targets._live(gaps, 101)
    t = np.linspace(0, 1, 101)
    assert np.all(live[(t > gaps[0, 0] + 0.01) & (t < gaps[0, 1] - 0.01)] == 0)
    assert np.all(live[(t < gaps[0, 0]) | (t > gaps[0, 1])] == 1)


@pytest.mark.parametrize("defect", ["cut", "gap", "stray", "cut+gap+stray"])
def test_a_defective_tracing_still_measures_the_cloth(hem, defect):
    q, strays = hem, []
    if "gap" in defect:
        q = np.delete(q, np.arange(200, 240), axis=0)
    if "stray" in defect:
        q = q.copy()
        strays = [60, 170, 300]
        q[strays] += [[0, 3.0], [2.5, -2.5], [0, -4.0]]
    if "cut" in defect:
        q = q[8:-5]                                # 2 % and 1 % of the points cut off
        strays = [i - 8 for i in strays]
    r = fk.fit_hem(q, fabric=TRUTH["fabric"])
    _measures_the_cloth(r)
    assert set(r.outliers) == set(strays)
    codes = {w.split(":")[0] for w in r.warnings}
    assert codes == ({"outliers"} if strays else set())
    if "cut" in defect:   # the whole hem's span, from a piece of it
        assert abs(r.chord - TRUTH["chord"]) < 0.02 * TRUTH["chord"]


def test_cut_ends_held_as_the_hem_s_ends_go_wrong_and_say_so(hem):
    r = fk.fit_hem(hem[8:-5], fabric=TRUTH["fabric"], whole=True)
    wrong = (r.n != TRUTH["n"] or abs(r.h - TRUTH["h"]) > 0.05 or r.f > 0.15)
    assert wrong and r.warnings


def test_a_whole_hem_fits_with_its_ends_free_as_well_as_held(hem):
    free = fk.fit_hem(hem, fabric=TRUTH["fabric"])
    held = fk.fit_hem(hem, fabric=TRUTH["fabric"], whole=True)
    _measures_the_cloth(free)
    assert not free.warnings
    # held ends (the former default): the same folds, though its turns take up more noise
    assert held.n == free.n and abs(held.h - free.h) < 0.03 and abs(held.e1 - free.e1) < 0.03
    assert held.f >= free.f
    assert abs(free.chord - held.chord) < 0.005 * TRUTH["chord"]


def test_a_speck_on_a_closed_outline_is_left_out():
    p = fk.KochParams.round_circle(12, radius=12.0, fabric=110.0, h=0.5, e1=0.2)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=300,
                                       arclength=True).points)
    pts = pts + np.random.default_rng(4).normal(scale=0.05, size=pts.shape)
    specks = [30, 31, 200]
    pts[specks] *= 1.15                             # 1.5-2.5 cm outward
    r = fk.fit_closed(pts, fabric=110.0)
    assert r.n == 12 and abs(r.h - 0.5) <= 0.05 and abs(r.e1 - 0.2) <= 0.05
    assert set(r.outliers) == set(specks)


def test_too_few_points_left_is_a_clear_error():
    with pytest.raises(fk.ParameterError, match="too few points"):
        fk.prepare_target(np.c_[np.arange(6.0), np.zeros(6)], drop=[0, 1, 2])


def _strokes(hem, kind):
    """The hem traced in two or three strokes joined out of order (indices of `hem`)."""
    i = np.arange(len(hem))
    a, b, c = i[:150], i[150:260], i[260:]
    return {"second_reversed": np.concatenate([i[:200], i[200:][::-1]]),
            "halves_swapped": np.concatenate([i[200:], i[:200]]),
            "three": np.concatenate([c, a[::-1], b])}[kind]


@pytest.mark.parametrize("kind", ["second_reversed", "halves_swapped", "three"])
def test_strokes_joined_out_of_order_are_put_in_order(hem, kind):
    """A hem traced in strokes that a drawing program joined out of order (from the left
    end to the middle, then from the right end back; the second half first): the strokes
    are put in order (`targets._stroke_order`), the target is the one of the tracing in
    order, and `order` says where each point given went. Fitted as given, such points got
    9 folds, h at 0 and k of 13 cm (warned `misfit`, `scatter`, ...)."""
    idx = _strokes(hem, kind)
    t, ref = fk.prepare_target(hem[idx]), fk.prepare_target(hem)
    np.testing.assert_allclose(t.resampled, ref.resampled, atol=1e-9)
    assert t.gaps.shape == (0, 2) and t.ordered
    line = idx[t.order]                            # the given points, put in order
    assert (np.array_equal(line, np.arange(len(hem)))
            or np.array_equal(line, np.arange(len(hem))[::-1]))
    assert ref.order is None


def test_a_tracing_in_order_keeps_it_gaps_and_strays_too(hem):
    """The order is kept where the strokes already join shortest: a gap between two
    stretches (the same gap as before), stray points (no stroke of their own), the points
    reversed; and unordered points are not touched."""
    cut = np.delete(hem, np.arange(180, 230), axis=0)
    stray = hem.copy()
    stray[[60, 61, 200]] += [[0, 3.0], [0.3, 2.8], [0, -4.0]]
    for q in (hem, cut, stray, hem[::-1]):
        assert targets._stroke_order(q, closed=False).tolist() == list(range(len(q)))
        assert fk.prepare_target(q).order is None
    assert fk.prepare_target(cut).gaps.shape == (1, 2)
    shuffled = hem[np.random.default_rng(0).permutation(len(hem))]
    assert not fk.prepare_target(shuffled).ordered
    assert fk.prepare_target(shuffled).order is None


def test_strokes_out_of_order_measure_the_cloth_and_name_the_points_given(hem):
    """The fit of strokes joined out of order is the fit of the tracing in order, without
    warnings (`looks_closed` looked at the points' first and last as given: both in the
    middle of the hem); its stray points are named by their indices in the points given."""
    idx = _strokes(hem, "halves_swapped")
    q = hem[idx].copy()
    strays = [30, 250]
    q[strays] += [[0, 3.0], [0, -4.0]]
    r = fk.fit_hem(q, fabric=TRUTH["fabric"])
    _measures_the_cloth(r)
    assert set(r.outliers) == set(strays)
    assert {w.split(":")[0] for w in r.warnings} == {"outliers"}


def test_a_closed_outline_traced_in_strokes_out_of_order():
    """A closed outline in three strokes, one of them reversed: the loop is put in order,
    and the target is the one of the outline in order."""
    ang = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    ring = np.stack([(20 + 2 * np.cos(8 * ang)) * np.cos(ang),
                     (20 + 2 * np.cos(8 * ang)) * np.sin(ang)], 1)
    i = np.arange(300)
    idx = np.concatenate([i[:100], i[200:], i[100:200][::-1]])
    t, ref = fk.prepare_closed_target(ring[idx]), fk.prepare_closed_target(ring)
    np.testing.assert_allclose(t.resampled, ref.resampled, atol=1e-9)
    assert t.order is not None and ref.order is None


def test_an_outline_that_goes_round_twice_is_refused():
    """Two contours in one file (a tracing tool's two passes, an OpenCV dump of every
    contour) had been fitted as one outline without a word (rms six times a single one's);
    one outline, in either direction, from any start, goes round once."""
    ang = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    ring = np.stack([(20 + 2 * np.cos(8 * ang)) * np.cos(ang),
                     (20 + 2 * np.cos(8 * ang)) * np.sin(ang)], 1)
    with pytest.raises(fk.ParameterError, match="goes round its centre 2 times, where one "
                                                "outline goes round once"):
        fk.prepare_closed_target(np.vstack([ring, 1.03 * ring]))
    for once in (ring, ring[::-1], np.roll(ring, 77, axis=0), np.vstack([ring, ring[:1]])):
        assert targets._turns_round(once - once.mean(0)) in (1, -1)
        fk.prepare_closed_target(once)


def _round_hem(points=300):
    p = fk.KochParams.round_circle(12, radius=12.0, fabric=110.0, h=0.5, e1=0.2)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=points,
                                       arclength=True).points)
    return pts + np.random.default_rng(4).normal(scale=0.05, size=pts.shape)


def test_a_closed_outline_with_a_stretch_missing_marks_it_a_gap():
    """An ordered closed outline with a stretch of it missing (hidden, not traced) has the
    stretch as a gap (`ClosedTarget.gaps`, `gap_shares`: the share of the turn it hides),
    and its residuals there are weighted 0 both ways; a whole outline has none."""
    from fitkoch._fit.coords import _Spec
    from fitkoch._fit.problems import _shared

    pts = _round_hem()
    assert fk.prepare_closed_target(pts).gaps == ()
    cut = np.roll(pts, -100, axis=0)[:255]            # 15 % of the points gone
    t = fk.prepare_closed_target(cut)
    assert len(t.gaps) == 1
    # the turn between the last point and the first, the way round that holds no point
    share = ((np.arctan2(cut[-1, 1], cut[-1, 0]) - np.arctan2(cut[0, 1], cut[0, 0]))
             % (2 * np.pi)) / (2 * np.pi)
    assert t.gap_shares[0] == pytest.approx(min(share, 1 - share), abs=0.02)
    assert 0.1 < t.gap_shares[0] < 0.2
    spec = _Spec(capacity=12, samples=128, loss="chamfer", fabric_free=False, turns=3,
                 closed=True, polyline=True)
    args = _shared(t, spec, 110.0, 0.05)
    a, b = t.gaps[0]
    for live, m in ((args["live"], 128), (args["outline_live"], 4 * 128)):
        live = np.asarray(live)
        inside = (np.arange(m) / m > a + 0.01) & (np.arange(m) / m < b - 0.01)
        assert inside.any() and np.all(live[inside] == 0) and live[~inside].min() >= 0
        assert np.all(live[(np.arange(m) / m < a - 0.01) | (np.arange(m) / m > b + 0.01)] == 1)
    assert "outline_live" not in _shared(fk.prepare_closed_target(pts), spec, 110.0, 0.05)


def test_a_closed_outline_with_a_stretch_missing_measures_the_cloth_and_warns_gaps():
    """A fifth of a closed outline missing: fitted across the gap as if the straight jump
    were hem, a 12-fold outline got k of 2.9 cm (truth 0.3) and h 0.08 off, and no
    warning; with the gap kept out of the residuals it measures the cloth, and the row
    warns `gaps` (what lies in the gap is the model's guess: a closed fit spaces its folds
    freely)."""
    pts = _round_hem()
    r = fk.fit_closed(np.roll(pts, -100, axis=0)[:240], fabric=110.0, n=12)
    assert abs(r.h - 0.5) <= 0.05 and abs(r.e1 - 0.2) <= 0.05
    assert r.k <= 0.05 * 2 * np.pi * 12.0 / 12 + 0.5
    assert "gaps" in {w.split(":")[0] for w in r.warnings}
    whole = fk.fit_closed(pts, fabric=110.0, n=12)
    assert "gaps" not in {w.split(":")[0] for w in whole.warnings}


def test_two_hems_side_by_side_warn_gaps_and_a_small_gap_does_not():
    """Two traced 6-fold hems end to end, a gap of some three folds' width between them:
    the points were joined into one hem (the gap taken out of the residuals) and fitted
    with more folds than either has, with no word of the gap. The row now warns `gaps`
    (`GAP_FOLDS_OPEN` fold widths); a gap of one fold's width (`HemTarget.gap_lengths`,
    its straight length) does not warn."""
    from fitkoch._diagnose import GAP_FOLDS_OPEN

    p = fk.KochParams(n=6, chord=60.0, fabric=90.0, h=0.5, e1=0.2)
    one = np.asarray(fk.buckling_curve(p, points=240).points)
    two = np.vstack([one, one + [60.0 + 35.0, 0.0]])
    t = fk.prepare_target(two)
    assert t.gap_lengths == pytest.approx([35.0], abs=0.5)
    r = fk.fit_hem(two, fabric=180.0 * 155 / 120)
    widths = 35.0 / (float(r.chord) / r.n)
    assert widths > GAP_FOLDS_OPEN
    assert "gaps" in {w.split(":")[0] for w in r.warnings}, (r.n, r.warnings)
    gapped = np.vstack([one[:100], one[120:]])        # a stretch of 2.5 cm (a fold: 10)
    assert fk.prepare_target(gapped).gap_lengths[0] < 10.0
    small = fk.fit_hem(gapped, fabric=90.0)
    assert small.n == 6 and "gaps" not in {w.split(":")[0] for w in small.warnings}


def test_a_closed_outline_s_points_shuffled_count_its_own_nodes():
    """Unordered points round a closed outline (a scanner's, shuffled): the node rule
    (`count="nodes"`) counts the outline's nodes round it, as the fit orders the points.
    Counted in the order given, a 12-fold outline showed 2 nodes and was fitted with 4
    folds (warned only `misfit`)."""
    from pathlib import Path

    from fitkoch._fit import fits

    data = Path(__file__).resolve().parent.parent / "data_synthetic" / "hems"
    pts = fk.read_curve(data / "closed_n12_low_noise000_even.csv")
    shuffled = pts[np.random.default_rng(2).permutation(len(pts))]
    assert fits._own_count(fk.prepare_closed_target(shuffled, ordered=False)) == 12
    r = fk.fit_closed(shuffled, ordered=False, count="nodes")
    assert r.n == 12 and not r.warnings, (r.n, r.warnings)
