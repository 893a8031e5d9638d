"""The committed synthetic images (data_synthetic/images): outlines against their truth,
drape metrics, the bad images' errors, and fits of a silhouette and a traced line."""

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

import fitkoch as fk

HERE = Path(__file__).resolve().parent.parent / "data_synthetic" / "images"
MANIFEST = json.loads((HERE / "manifest.json").read_text())
GOOD = {e["file"]: e for e in MANIFEST["files"]}


def _distance(points, curve, closed):
    """Distance from each point to the polyline `curve` (closed: back to its start); shapely,
    the oracle."""
    line = (shapely.LinearRing if closed else shapely.LineString)(np.asarray(curve))
    return shapely.distance(shapely.points(np.asarray(points)), line)


def _truth(entry):
    return fk.read_curve(HERE / "truth" / (Path(entry["file"]).stem + ".csv"))


@pytest.mark.parametrize("name", sorted(GOOD))
def test_outline_follows_the_truth(name):
    e = GOOD[name]
    o = fk.image_outline(HERE / name)
    assert o.kind == e["kind"]
    d = _distance(o.points, _truth(e), o.closed)
    if o.closed:      # sub-pixel boundary, even through noise, blur, JPEG and shading
        assert np.median(d) < 0.2 and d.max() < 0.6, (np.median(d), d.max())
        assert fk.outline_iou(_truth(e), o.mask) > 0.995
        m = fk.drape_metrics(o.points, scale=e["scale_cm_per_px"])
        assert m.nodes == e["nodes"]
    else:             # a skeleton: whole pixels
        assert np.median(d) < 0.4 and d.max() < 1.6, (np.median(d), d.max())


@pytest.mark.parametrize("entry", MANIFEST["bad"], ids=lambda e: e["file"])
def test_bad_images_fail_clearly(entry):
    words = {"no object": "no object", "cut by the border": "cut by the image border",
             "two or more objects": "two or more comparable objects",
             "branches": "branches", "empty": "empty"}[entry["problem"]]
    with pytest.raises(fk.ImageError, match=words):
        fk.image_outline(HERE / entry["file"])


def test_fit_a_shaded_render():
    """The pyvista render (shading, noise, blur) fitted from Python (`fk.fit_image`, what
    `fitkoch fit IMAGE --scale S` runs) with the fabric length free: the node count, the
    IoU, and the curve in pixels where the fit's curve in cm says."""
    name = "silhouette_pyvista_n14_low_noise5_blur10.png"
    e = GOOD[name]
    s = e["scale_cm_per_px"]
    fit = fk.fit_image(HERE / name, scale=s)
    r = fit.result
    assert r.n == e["n"] and fit.metrics.nodes == e["n"] // 2 and fit.units == "cm"
    assert fit.iou >= 0.98 and fit.iou == fk.outline_iou(fit.curve_px, fit.outline.mask)
    np.testing.assert_allclose(fit.curve_px * s, np.asarray(r.curve))
    assert r.rms < 0.1 and np.isfinite(r.h) and np.isfinite(r.fabric)
    assert 0 <= r.excess_cv < 1


def test_fit_a_traced_line():
    name = "line_n06_high_clean.png"
    e = GOOD[name]
    o = fk.image_outline(HERE / name)
    s = e["scale_cm_per_px"]
    r = fk.fit_hem(o.points * s, ordered=True, n=e["n"])     # the search: tests/test_fit.py
    assert r.rms < 2.5 * s              # within a few pixels of the traced skeleton
    assert abs(r.chord - e["chord"]) < 0.05 * e["chord"]    # the skeleton's ends


def test_fabric_free_reports_what_it_identifies():
    """Fitted in pixels with the fabric length free: `h`, `e1` and the fabric trade off and
    are flagged so; the fold height and `(1 - e1)·h` are recovered (in pixels, so the scale
    is not needed for either)."""
    name = "silhouette_raster_n12_low_noise0_blur10.png"
    e = GOOD[name]
    o = fk.image_outline(HERE / name)
    r = fk.fit_closed(o.points, ordered=True, n=e["n"])
    assert set(r.unidentified) == {"fabric", "e1", "h"}
    base = 2 * np.pi * e["radius"]
    height = (1 - e["e1"]) * 0.5 * np.sqrt(e["fabric"] ** 2 - base**2) / e["n"]
    assert abs(r.fold_height * e["scale_cm_per_px"] - height) < 0.03 * height
    assert abs(r.second_level - (1 - e["e1"]) * e["h"]) < 0.02
    assert abs(r.radius * e["scale_cm_per_px"] - e["radius"]) < 0.02 * e["radius"]
    given = fk.fit_closed(o.points * e["scale_cm_per_px"], ordered=True, n=e["n"],
                          fabric=e["fabric"])
    assert given.unidentified == ()
    assert abs(given.h - e["h"]) < 0.05 and abs(given.e1 - e["e1"]) < 0.05
