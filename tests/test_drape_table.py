"""The fabric-separation tables of benchmarks/drape_real.py on synthetic rows (no images, no
fitting): name parsing, the re-drape difference against the fabrics' spread, and the
leave-one-sample-out nearest-centroid accuracy (separable, noise, sample-only features, the
hold-out split)."""

import math
import statistics
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from drape_real import (  # noqa: E402
    HOLDOUT, METRICS, MODEL, gain_interval, nearest_centroid_accuracy, nearest_centroid_predictions,
    parse_name, redrape_table, separation, value)

FABRICS = (1, 3, 5, 7, 9)
SAMPLES = range(1, 13)
CAPTURES = range(1, 5)


def _row(fabric, sample, capture, **values):
    return dict(file=f"/data/fabric_{fabric:02d}/Fabric_{fabric}_Sample_{sample}_Capture_"
                     f"{capture}.jpg", **values)


def _rows(make):
    """One row per fabric, sample and capture; make(fabric index, fabric, sample, capture)
    gives its values."""
    return [_row(f, s, c, **make(i, f, s, c))
            for i, f in enumerate(FABRICS) for s in SAMPLES for c in CAPTURES]


def _binomial_bounds(n, p=1 / len(FABRICS), sigmas=5.0):
    """Chance +- `sigmas` binomial standard deviations for n images. The leave-one-sample-out
    predictions share most of their training images, so they are not quite independent: on
    pure noise their accuracy spreads some 1.3 times the binomial's (40 seeds), hence 5."""
    sd = math.sqrt(p * (1 - p) / n)
    return p - sigmas * sd, p + sigmas * sd


def test_parse_name():
    assert parse_name("/x/fabric_01/Fabric_1_Sample_10_Capture_3.jpg") == (1, 10, 3)
    assert parse_name("Fabric_9_Sample_2_Capture_4.jpg") == (9, 2, 4)
    assert parse_name(Path("a/fabric_05/fabric_05_sample_07_capture_1.JPG")) == (5, 7, 1)
    assert parse_name("/x/other.jpg") is None
    assert parse_name("Fabric_1_Sample_2.jpg") is None


def test_value_mean_amplitude_and_missing():
    assert value({"node_amplitudes": [1.0, 2.0, 6.0]}, "mean_amplitude") == 3.0
    assert value({"node_amplitudes": []}, "mean_amplitude") is None
    assert value({"k": 2}, "k") == 2.0
    assert value({"k": None}, "k") is None
    assert value({"k": float("nan")}, "k") is None
    assert value({"k": 1.0, "error": "boom"}, "k") is None
    assert value({}, "k") is None


def test_redrape_hand_made():
    # Two fabrics, two samples: |c1 - c2| = 0.1, 0.3 (fabric 1), 0.2, 0.5 (fabric 2);
    # captures 3 and 4 count in the fabric means but not in the re-drape difference.
    q = {(1, 1): (1.0, 1.1, 1.0, 1.0), (1, 2): (2.0, 1.7, 2.0, 2.0),
         (2, 1): (5.0, 5.2, 9.0, 9.0), (2, 2): (6.0, 6.5, 6.0, 6.0)}
    rows = [_row(f, s, c + 1, k=v) for (f, s), vals in q.items() for c, v in enumerate(vals)]
    rows.append(_row(2, 3, 1, k=100.0, error="failed"))            # failed rows are ignored
    rows.append(_row(2, 4, 1, k=None))                             # and missing values
    rows.append(dict(file="/x/unnamed.jpg", k=50.0))               # and unparsed names
    t = redrape_table(rows, ["k"])["k"]
    assert t["pairs"] == 4 and t["fabrics"] == 2
    assert t["redrape"] == pytest.approx(statistics.median([0.1, 0.3, 0.2, 0.5]))
    m1 = statistics.fmean(q[1, 1] + q[1, 2])
    m2 = statistics.fmean(q[2, 1] + q[2, 2])
    assert t["spread"] == pytest.approx(abs(m1 - m2) / math.sqrt(2))    # stdev, n - 1
    assert t["ratio"] == pytest.approx(t["redrape"] / t["spread"])
    assert t["mean_redrape"] == pytest.approx(0.275) and t["changed"] == 1.0
    rows = [_row(f, s, c, n=8 + (f == 2 and s == 1 and c == 2)) for f in (1, 2)
            for s in (1, 2) for c in (1, 2, 3)]
    t = redrape_table(rows, ["n"])["n"]
    assert (t["redrape"], t["mean_redrape"], t["changed"]) == (0.0, 0.25, 0.25)


def test_redrape_mean_amplitude_and_undefined():
    rows = [_row(1, 1, 1, node_amplitudes=[1.0, 3.0]), _row(1, 1, 2, node_amplitudes=[2.5]),
            _row(2, 1, 3, node_amplitudes=[4.0])]
    t = redrape_table(rows, ["mean_amplitude", "k"])
    assert t["mean_amplitude"]["redrape"] == pytest.approx(0.5)
    assert t["mean_amplitude"]["spread"] == pytest.approx(statistics.stdev([2.25, 4.0]))
    assert t["k"] == {"redrape": None, "spread": None, "ratio": None, "mean_redrape": None,
                      "changed": None, "pairs": 0, "fabrics": 0}


def test_separated_fabrics_are_named():
    rng = np.random.default_rng(0)
    rows = _rows(lambda i, f, s, c: {"a": 10.0 * i + rng.normal(), "b": 4.0 * i + rng.normal(),
                                     "c": -3.0 * i + 0.5 * rng.normal()})
    acc = nearest_centroid_accuracy(rows, ["a", "b", "c"])
    assert acc["chance"] == pytest.approx(0.2)
    assert acc["all"] == {"accuracy": 1.0, "correct": 240, "images": 240}
    assert acc["samples_1_9"]["images"] == 5 * 9 * 4
    assert acc["holdout"]["images"] == 5 * 3 * 4
    assert acc["samples_1_9"]["accuracy"] == acc["holdout"]["accuracy"] == 1.0


def test_noise_is_near_chance():
    rng = np.random.default_rng(1)
    rows = _rows(lambda i, f, s, c: {q: rng.normal() for q in ("a", "b", "c")})
    acc = nearest_centroid_accuracy(rows, ["a", "b", "c"])
    lo, hi = _binomial_bounds(acc["all"]["images"])
    assert lo < acc["all"]["accuracy"] < hi


@pytest.mark.parametrize("classifier", ["centroid", "lda"])
def test_sample_identity_does_not_help(classifier):
    """A feature shared by a sample's four captures but unrelated to the fabric: were the
    image's own sample in the training set, its captures would pull their fabric's centroid
    towards the image; left out, it is as good as noise."""
    rng = np.random.default_rng(2)
    per_sample = {(f, s): rng.normal(scale=5.0) for f in FABRICS for s in SAMPLES}
    rows = _rows(lambda i, f, s, c: {"who": per_sample[f, s]})
    acc = nearest_centroid_accuracy(rows, ["who"], classifier=classifier)
    lo, hi = _binomial_bounds(len(per_sample))       # the samples are the independent units
    assert lo < acc["all"]["accuracy"] < hi

    # Exactly: an image's prediction does not depend on the other captures of its sample.
    rows = _rows(lambda i, f, s, c: {"a": i + rng.normal(scale=2.0), "b": rng.normal()})
    before = {(f, s, c): p for f, s, c, p in nearest_centroid_predictions(
        rows, ["a", "b"], classifier=classifier)}
    for r in rows:
        f, s, c = parse_name(r["file"])
        if (f, s) == (3, 4) and c != 1:
            r["a"], r["b"] = 1e6 * c, -1e6
    after = {(f, s, c): p for f, s, c, p in nearest_centroid_predictions(
        rows, ["a", "b"], classifier=classifier)}
    assert after[3, 4, 1] == before[3, 4, 1]
    assert any(after[k] != before[k] for k in before if k[:2] != (3, 4))  # others do move


def test_discriminant_weighs_features_by_their_drape_to_drape_spread():
    """Two features carry the fabric, one with 8 times the other's within-fabric spread
    compared to its fabric spacing; six carry nothing. In z-scores, nearest centroid weighs
    all eight the same and loses the fabric in the noise; the discriminant weighs each by
    its within-fabric covariance."""
    rng = np.random.default_rng(5)
    rows = _rows(lambda i, f, s, c: {"a": i + 0.25 * rng.normal(), "b": i + 2.0 * rng.normal(),
                                     **{f"n{j}": rng.normal() for j in range(6)}})
    feats = ["a", "b"] + [f"n{j}" for j in range(6)]
    lda = nearest_centroid_accuracy(rows, feats, classifier="lda")["all"]["accuracy"]
    centroid = nearest_centroid_accuracy(rows, feats, classifier="centroid")["all"]["accuracy"]
    assert lda > 0.9 and centroid < 0.8


def test_discriminant_logs_and_duplicates():
    """A scale quantity spread in proportion to its size (k) is compared as a logarithm,
    floored at 0; a feature repeated exactly (a singular covariance) still works."""
    rng = np.random.default_rng(6)
    rows = _rows(lambda i, f, s, c: {"k": (0.0 if (i, s) == (0, 1) else 2.0 ** i)
                                     * math.exp(0.1 * rng.normal()), "a": 0.0})
    for r in rows:
        r["k2"] = r["k"]
    acc = nearest_centroid_accuracy(rows, ["k", "k2", "a"], classifier="lda")
    assert acc["all"]["images"] == 240 and acc["all"]["accuracy"] > 0.95
    with pytest.raises(ValueError, match="classifier 'knn'"):
        nearest_centroid_predictions(rows, ["k"], classifier="knn")


def test_gain_interval_resamples_specimens():
    """A separating feature against noise: a gain near 1 - chance, its interval around it;
    a feature against itself: exactly 0; the specimens counted, not the images."""
    rng = np.random.default_rng(7)
    rows = _rows(lambda i, f, s, c: {"good": 10.0 * i + rng.normal(), "noise": rng.normal()})
    g = gain_interval(rows, ["good"], ["noise"])
    for part, n in (("samples_1_9", 45), ("holdout", 15)):
        assert g[part]["specimens"] == n
        assert g[part]["low"] <= g[part]["gain"] <= g[part]["high"]
        assert 0.6 < g[part]["gain"] < 0.95 and g[part]["high"] - g[part]["low"] < 0.4
    same = gain_interval(rows, ["good"], ["good"])
    assert same["holdout"] == {"gain": 0.0, "low": 0.0, "high": 0.0, "specimens": 15}
    # deterministic for the same seed
    assert gain_interval(rows, ["good"], ["noise"]) == g


def test_holdout_split_and_missing_rows():
    # Hold-out samples sharp, the others blurred: the split is by sample number.
    rng = np.random.default_rng(3)
    rows = _rows(lambda i, f, s, c: {"a": 10.0 * i + rng.normal(
        scale=0.3 if s in HOLDOUT else 6.0)})
    rows.append(_row(1, 1, 5, error="failed"))
    rows.append(_row(1, 2, 5, a=None))
    acc = nearest_centroid_accuracy(rows, ["a"])
    assert acc["all"]["images"] == 240 and acc["holdout"]["images"] == 60
    assert acc["holdout"]["accuracy"] == 1.0
    assert acc["samples_1_9"]["accuracy"] < 0.9
    assert acc["all"]["correct"] == acc["holdout"]["correct"] + acc["samples_1_9"]["correct"]
    other = nearest_centroid_accuracy(rows, ["a"], holdout={1})
    assert other["all"] == acc["all"] and other["holdout"]["images"] == 20
    assert nearest_centroid_accuracy([], ["a"])["all"]["accuracy"] is None


def test_separation_report():
    rng = np.random.default_rng(4)

    def make(i, f, s, c):
        r = {q: rng.normal() for q in MODEL + METRICS if q != "mean_amplitude"}
        r["drape_coefficient"] += 20.0 * i
        r["node_amplitudes"] = list(rng.normal(size=3))
        return r

    sep = separation(_rows(make))
    assert sep["classifier"] == "lda" and set(sep["accuracy_centroid"]) == set(sep["accuracy"])
    assert sep["gains"]["both_over_metrics"]["holdout"]["gain"] == pytest.approx(
        sep["holdout_gain_both_over_metrics"])
    assert set(sep["redrape"]) == set(MODEL + METRICS)
    assert sep["redrape"]["drape_coefficient"]["ratio"] < 0.5 < sep["redrape"]["k"]["ratio"]
    assert sep["accuracy"]["metrics"]["all"]["accuracy"] > 0.5   # one of four separates
    lo, hi = _binomial_bounds(240)
    assert lo < sep["accuracy"]["model"]["all"]["accuracy"] < hi
    assert sep["holdout_gain_both_over_metrics"] == pytest.approx(
        sep["accuracy"]["both"]["holdout"]["accuracy"]
        - sep["accuracy"]["metrics"]["holdout"]["accuracy"])


def test_orientation_tables_on_hand_made_rows(tmp_path):
    """benchmarks/orientation_real.py: the copies (a mirror image exact to the pixel, a
    turned one the same size) and the table of original against copy: the differences'
    median and 90th percentile, over the original's standard error, the share beyond two
    of them, beside the originals' re-drape difference; a copy that changes the fold count
    is left out of the differences and counted apart; hold-out samples apart."""
    import skimage.io
    from orientation_real import _copies, compare

    img = np.full((40, 50), 255, np.uint8)
    img[10:30, 5:20] = 0
    png = tmp_path / "Fabric_1_Sample_3_Capture_1.png"
    skimage.io.imsave(png, img, check_contrast=False)
    copies = _copies([png], tmp_path / "copies", 37.0)
    assert [p.name for p in copies["mirror"]] == [png.name]
    np.testing.assert_array_equal(skimage.io.imread(copies["mirror"][0]), img[:, ::-1])
    assert skimage.io.imread(copies["turned"][0]).shape == img.shape

    def rows(shift):
        out = []
        for s in (1, 2, 3, 10):
            for c in (1, 2):
                k = 1.0 + 0.1 * c + (shift * s if s < 10 else 0.5)
                out.append(_row(1, s, c, n=8 if (s, c) != (3, 2) or not shift else 10,
                                rms=0.02 - 0.001 * shift, k=k, stderr={"k": 0.05},
                                **{q: 1.0 for q in ("fold_height", "second_level", "f",
                                                    "excess_cv", "radius",
                                                    "drape_coefficient")}))
        return out

    original, copy = rows(0.0), rows(0.01)
    t = compare(original, copy, holdout=False)
    assert (t["photos"], t["same_n"], t["lower_rms"]) == (6, 5, 5)
    k = t["quantities"]["k"]
    moved = sorted([0.01, 0.01, 0.02, 0.02, 0.03])            # shift · sample, (3, 2) left out
    assert k["median"] == pytest.approx(statistics.median(moved))
    assert k["p90"] == pytest.approx(moved[-1])
    assert k["median_over_stderr"] == pytest.approx(0.02 / 0.05)
    assert k["beyond_2_stderr"] == 0
    assert k["redrape"] == pytest.approx(0.1) and k["over_redrape"] == pytest.approx(0.2)
    assert t["quantities"]["radius"]["median"] == 0
    held = compare(original, copy, holdout=True)
    assert held["photos"] == 2 and held["quantities"]["k"]["median"] == pytest.approx(0.0)
