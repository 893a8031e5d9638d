"""Hems traced by hand with a few points a fold (`fit_hem`, `fit_closed`): the fit takes the
target's own points as its data, counts them as they are, and warns `sparse` below 6 points
a fold. The hems are jitter-free ones of the defects set (`data_synthetic/defects`), thinned
evenly by index, and must come out as their 400 points do."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import fitkoch as fk
from fitkoch._fit import problems
from fitkoch._fit.coords import _Spec

DEFECTS = Path(__file__).resolve().parent.parent / "data_synthetic" / "defects"
ENTRY = {e["file"]: e for e in json.loads((DEFECTS / "manifest.json").read_text())["files"]}


def thinned(name: str, per_fold: float):
    e = ENTRY[name]
    pts = fk.read_curve(DEFECTS / name)
    count = int(round(per_fold * e["n"]))
    return e, pts[np.round(np.linspace(0, len(pts) - 1, count)).astype(int)]


def measures_the_cloth(r, e):
    length = 2 * math.pi * e["radius"] if e["closed"] else e["chord"]
    assert r.n == e["n"]
    assert abs(r.h - e["h"]) <= 0.05 and abs(r.e1 - e["e1"]) <= 0.05, (r.h, r.e1)
    assert r.f <= 0.15 and r.k <= 0.05 * length / e["n"], (r.f, r.k)


def test_a_sparse_target_s_forward_rows_are_its_own_points():
    """Fewer points than the rows: the points themselves, padded with rows that carry no
    residual; as many or more: resampled along the polyline, as before (no new fields)."""
    _, few = thinned("open_n10_free_noise010_none.csv", 6)
    spec = _Spec(capacity=12, samples=128, loss="chamfer", fabric_free=False, turns=3)
    for closed, prepare in ((False, fk.prepare_target), (True, fk.prepare_closed_target)):
        target = prepare(few if not closed else fk.read_curve(
            DEFECTS / "closed_n12_free_noise005_stray.csv")[::5])
        a = problems._shared(target, spec._replace(closed=closed), 100.0, 0.05)
        m = int(target.points.shape[0])
        assert m < 128 and a["points"].shape == (128, 2)
        np.testing.assert_array_equal(a["points"][:m], np.asarray(target.points))
        np.testing.assert_array_equal(a["live"], np.arange(128) < m)
        assert float(a["data_rows"]) == m and problems._point_rows(a) == m
    dense = fk.prepare_target(fk.read_curve(DEFECTS / "open_n10_free_noise010_none.csv"))
    a = problems._shared(dense, spec, 100.0, 0.05)
    assert "data_rows" not in a and problems._point_rows(a) == 128
    np.testing.assert_array_equal(a["points"], np.asarray(dense.resampled))


@pytest.mark.parametrize("name, per_fold", [("open_n10_free_noise010_none.csv", 8),
                                            ("closed_n12_free_noise005_stray.csv", 8)])
def test_a_hem_traced_with_few_points_a_fold_measures_the_cloth(name, per_fold):
    """8 points a fold. Resampled along the polyline and counted as 256 data, the open hem
    got apex turns of 0.55 rad and the closed one `h`, `f` and `k` beyond their limits,
    neither with a warning."""
    e, pts = thinned(name, per_fold)
    fit = fk.fit_closed if e["closed"] else fk.fit_hem
    r = fit(pts, fabric=e["fabric"])
    measures_the_cloth(r, e)
    assert not [w for w in r.warnings if not w.startswith("outliers")], r.warnings
    assert abs(r.h - e["h"]) <= 3 * r.stderr["h"] + 0.01


def test_four_points_a_fold_warn_sparse():
    e, pts = thinned("open_n10_free_noise010_none.csv", 4)
    r = fk.fit_hem(pts, fabric=e["fabric"])
    assert any(w.startswith("sparse: 40 points for 10 folds") for w in r.warnings), r.warnings


def test_a_point_clicked_twice_counts_once():
    """Every fourth of 80 points clicked twice (100 rows; or a hundredth of a mm apart): the
    second click carries no residual, and the fit is the fit of the 80. Counted as 100
    points, the criterion fitted apex turns of 0.56 rad to the jitter-free hem."""
    e, pts = thinned("open_n10_free_noise010_none.csv", 8)
    again = np.arange(len(pts)) % 4 == 0
    twice = np.repeat(pts, np.where(again, 2, 1), axis=0)
    a = problems._shared(fk.prepare_target(twice), _Spec(
        capacity=12, samples=128, loss="chamfer", fabric_free=False, turns=3), 100.0, 0.05)
    assert float(a["data_rows"]) == len(pts) and float(np.sum(a["live"])) == len(pts)
    once = fk.fit_hem(pts, fabric=e["fabric"])
    for q in (twice, twice + np.where(np.arange(len(twice)) % 2, 1e-3, 0.0)[:, None]):
        both = fk.fit_hem(q, fabric=e["fabric"])
        measures_the_cloth(both, e)
        assert abs(both.h - once.h) < 0.01 and both.turns_fitted == once.turns_fitted
