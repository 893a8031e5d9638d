"""The committed synthetic hem images (data_synthetic/images/): manifest, files, truth, and
bit-for-bit regeneration of raster images.

The pyvista renders are not regenerated here (slow, and their grey levels depend on the
OpenGL driver); set FITKOCH_RENDER_IMAGES=1 to compare one against a fresh render."""

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import fitkoch as fk

ROOT = Path(__file__).resolve().parents[1] / "data_synthetic"
IMAGES = ROOT / "images"
PROBLEMS = {"no object", "cut by the border", "two or more objects", "branches", "empty"}


def _load_make():
    spec = importlib.util.spec_from_file_location("data_synthetic_make_images",
                                                  ROOT / "make_images.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


make = _load_make()
DOC = json.loads((IMAGES / "manifest.json").read_text())
FILES = DOC["files"]
BAD = DOC["bad"]
BY_FILE = {e["file"]: e for e in FILES}


def _first(**want):
    return next(e for e in FILES if all(e[k] == v for k, v in want.items()))


def _shoelace(p):
    x, y = np.asarray(p, float).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _grey(entry):
    img = np.asarray(Image.open(IMAGES / entry["file"]))
    return img.astype(float) if img.ndim == 2 else img.astype(float).mean(axis=2)


def test_manifest_lists_exactly_the_files():
    assert len(BY_FILE) == len(FILES)
    on_disk = {p.relative_to(IMAGES).as_posix() for p in IMAGES.rglob("*") if p.is_file()}
    listed = ({e["file"] for e in FILES} | {e["truth"] for e in FILES}
              | {b["file"] for b in BAD} | {"manifest.json"})
    assert on_disk == listed


def test_manifest_matches_the_generator_table():
    table = make.specs()
    assert [s["file"] for s in table] == [e["file"] for e in FILES]
    added = ("seed", "truth", "truth_points", "standard_draws")
    for s, e in zip(table, FILES):
        assert {k: v for k, v in e.items() if k not in added} == \
            {k: v for k, v in s.items() if k != "seed"}
        assert (e["seed"] - s["seed"]) % make.SEED_STEP == 0 and e["seed"] >= s["seed"]


def test_the_set_covers_the_design():
    sil = [e for e in FILES if e["kind"] == "silhouette"]
    lines = [e for e in FILES if e["kind"] == "line"]
    assert len([e for e in sil if e["render"] == "raster"]) >= 6
    assert 2 <= len([e for e in sil if e["render"] == "pyvista"]) <= 3
    assert len(lines) >= 3
    assert {e["format"] for e in FILES} == {"png", "jpg"}
    assert all(e["closed"] and e["n"] % 2 == 0 and 10 <= e["n"] <= 18 for e in sil)
    assert all(not e["closed"] and 4 <= e["n"] <= 10 for e in lines)
    assert {e["jitter"] for e in sil} == {e["jitter"] for e in lines} == {"low", "high"}


@pytest.mark.parametrize("name", sorted(BY_FILE))
def test_image_size_dtype_and_parameters(name):
    e = BY_FILE[name]
    with Image.open(IMAGES / name) as im:
        assert im.format == {"png": "PNG", "jpg": "JPEG"}[e["format"]]
        assert im.mode == e["mode"]
        assert im.size == (e["shape"][1], e["shape"][0])
        img = np.asarray(im)
    assert img.dtype == np.uint8
    assert img.shape[:2] == tuple(e["shape"])
    assert e["nodes"] == (e["n"] // 2 if e["closed"] else -(-e["n"] // 2))
    assert len(e["standard_draws"]["div"]) == e["n"] - 1
    assert np.asarray(e["standard_draws"]["turn"]).shape == (e["n"], 3)
    if e["kind"] == "silhouette":
        assert e["fabric"] == pytest.approx(30 * np.pi, abs=0.01)
        assert e["scale_cm_per_px"] == 0.137 and e["shape"] == [256, 256]
    make.params_of(e)  # valid parameters


@pytest.mark.parametrize("name", sorted(BY_FILE))
def test_truth_lies_within_the_image(name):
    e = BY_FILE[name]
    pts = fk.read_curve(IMAGES / e["truth"])
    assert pts.shape == (e["truth_points"], 2)
    rows, cols = e["shape"]
    assert pts[:, 0].min() > 0 and pts[:, 0].max() < cols - 1
    assert pts[:, 1].min() > 0 and pts[:, 1].max() < rows - 1
    step = np.hypot(*np.diff(pts, axis=0).T)
    assert step.max() < 2.0 and step.max() < 1.5 * step.mean()    # ~even, ~1 px apart
    if e["closed"]:
        # about the base circle of the manifest, whose centre is origin_px
        r = np.hypot(*(pts - np.asarray(e["origin_px"])).T) * e["scale_cm_per_px"]
        assert 0.5 * e["radius"] < r.mean() < 1.2 * e["radius"]
    else:
        chord = np.hypot(*(pts[-1] - pts[0])) * e["scale_cm_per_px"]
        assert chord == pytest.approx(e["chord"], rel=1e-3)
        np.testing.assert_allclose(pts[0], e["origin_px"], atol=1e-3)


@pytest.mark.parametrize("name", [e["file"] for e in FILES if e["kind"] == "silhouette"])
def test_silhouette_area_agrees_with_the_truth(name):
    e = BY_FILE[name]
    grey = _grey(e)
    area = _shoelace(fk.read_curve(IMAGES / e["truth"]))
    if e["render"] == "raster":
        obj, bg = e["levels"]
        if e["mode"] == "RGB":
            bg, obj = bg * np.mean(make.RGB_TINT), obj * np.mean(make.RGB_TINT)
        measured = ((bg - grey) / (bg - obj)).sum()    # coverage: blur keeps it, noise averages
        assert measured == pytest.approx(area, rel=0.01)
    else:
        assert (grey < 200).sum() == pytest.approx(area, rel=0.02)
        inside = grey[grey < 200]
        assert inside.std() > 5                       # shaded, not a flat fill


@pytest.mark.parametrize("name", [e["file"] for e in FILES if e["kind"] == "line"])
def test_line_truth_runs_along_the_dark_line(name):
    e = BY_FILE[name]
    grey = _grey(e)
    obj, bg = e["levels"]
    pts = fk.read_curve(IMAGES / e["truth"])
    on = grey[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)]
    assert np.all(on < 0.5 * (obj + bg))
    dark = (grey < 0.5 * (obj + bg)).sum()
    length = np.hypot(*np.diff(pts, axis=0).T).sum()
    assert dark == pytest.approx(length * e["width_px"], rel=0.25)


@pytest.mark.parametrize("name", [_first(kind="silhouette", render="raster", format="png",
                                          jitter="high", blur=0.5)["file"],
                                  _first(kind="line", noise=6.0)["file"]])
def test_raster_image_regenerates_bit_for_bit(name, tmp_path):
    e = BY_FILE[name]
    (tmp_path / "truth").mkdir()
    draws = make.write_entry(e, tmp_path)
    assert (tmp_path / name).read_bytes() == (IMAGES / name).read_bytes()
    assert (tmp_path / e["truth"]).read_bytes() == (IMAGES / e["truth"]).read_bytes()
    assert draws == e["standard_draws"]


@pytest.mark.skipif(os.environ.get("FITKOCH_RENDER_IMAGES") != "1",
                    reason="pyvista render (slow); set FITKOCH_RENDER_IMAGES=1")
def test_pyvista_image_regenerates_closely():
    e = _first(render="pyvista")
    img, truth, _ = make.generate(e)
    committed = np.asarray(Image.open(IMAGES / e["file"])).astype(int)
    assert np.abs(img.astype(int) - committed).mean() < 1.0
    np.testing.assert_allclose(truth, fk.read_curve(IMAGES / e["truth"]), atol=1e-4)


def test_bad_images():
    assert {b["problem"] for b in BAD} == PROBLEMS
    for b in BAD:
        path = IMAGES / b["file"]
        assert path.is_file() and path.parent.name == "bad"
        if b["problem"] == "empty":
            assert path.stat().st_size == 0
            continue
        img = np.asarray(Image.open(path))
        assert img.dtype == np.uint8 and list(img.shape) == b["shape"]
        assert path.stat().st_size < 2000
        if b["problem"] == "no object":
            assert img.min() == img.max()
        else:
            assert img.min() < 50 and img.max() > 200


def test_the_folder_is_small():
    total = sum(p.stat().st_size for p in IMAGES.rglob("*") if p.is_file())
    assert total < 1.5e6
