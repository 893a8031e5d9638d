"""Images to outlines (silhouettes, traced lines), drape metrics, and image fits by the CLI.

The images are drawn here from known curves (anti-aliased by 4x supersampling), so every
outline has a truth to be compared with."""

import csv
import json

import imageio.v3
import jax
import numpy as np
import pytest
import shapely
import skimage.draw
import skimage.io
import skimage.transform

import fitkoch as fk
from fitkoch._cli import main

SCALE = 0.137            # cm per pixel, as the drape tests
SIZE = 256


def _seg_distance(points, loop):
    """Distance from each point to the closed polyline `loop` (shapely, the oracle)."""
    return shapely.distance(shapely.points(np.asarray(points)),
                            shapely.LinearRing(np.asarray(loop)))


def _raster(poly_px, shape=(SIZE, SIZE), line_width=None):
    """Grey image (object black on white), anti-aliased: coverage on a 4x grid."""
    s = 4
    big = np.zeros((shape[0] * s, shape[1] * s), bool)
    rc = (np.asarray(poly_px)[:, ::-1] + 0.5) * s - 0.5
    if line_width is None:
        big = skimage.draw.polygon2mask(big.shape, rc)
    else:
        for p, q in zip(rc[:-1], rc[1:]):
            rr, cc = skimage.draw.disk((p[0], p[1]), line_width * s / 2, shape=big.shape)
            big[rr, cc] = True
            n = int(np.ceil(np.linalg.norm(q - p))) + 1
            for t in np.linspace(0, 1, n):
                c = p + t * (q - p)
                rr, cc = skimage.draw.disk((c[0], c[1]), line_width * s / 2, shape=big.shape)
                big[rr, cc] = True
    cover = big.reshape(shape[0], s, shape[1], s).mean(axis=(1, 3))
    return 1.0 - cover


def _save(path, grey):
    skimage.io.imsave(path, np.round(np.clip(grey, 0, 1) * 255).astype(np.uint8),
                      check_contrast=False)
    return path


def _drape(n=12, k=0.0, f=0.0, seed=0, radius=10.5, shift=(3.0, -2.0)):
    """A closed hem (cm) and its outline in pixels about the image centre."""
    p = fk.KochParams.round_circle(n=n, radius=radius, fabric=94.25, h=0.5, e1=0.2, k=k, f=f)
    key = jax.random.key(seed) if (k or f) else None
    curve = np.asarray(fk.buckling_curve(p, key=key, points=720).points)
    px = curve / SCALE + np.array([SIZE / 2 + shift[0], SIZE / 2 + shift[1]])
    return curve, px


@pytest.fixture(scope="module")
def drape_png(tmp_path_factory):
    _, px = _drape()
    path = tmp_path_factory.mktemp("img") / "drape.png"
    return _save(path, _raster(px)), px


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("size", [(40, 200), (900, 1500)])   # brute force; KD-tree pruned
def test_polyline_distance_matches_shapely(closed, size, rng):
    vertices, points = size
    curve = np.cumsum(rng.normal(size=(vertices, 2)) * rng.uniform(0.05, 2, (vertices, 1)), axis=0)
    pts = rng.normal(size=(points, 2)) * 5 + curve[rng.integers(0, vertices, points)]
    line = (shapely.LinearRing if closed else shapely.LineString)(curve)
    np.testing.assert_allclose(fk.polyline_distance(pts, curve, closed=closed),
                               shapely.distance(shapely.points(pts), line), atol=1e-9)


def test_silhouette_outline_is_subpixel(drape_png):
    path, truth = drape_png
    o = fk.image_outline(path)
    assert o.kind == "silhouette" and o.closed and o.dark
    d = _seg_distance(o.points, truth)
    assert np.median(d) < 0.15 and d.max() < 0.6, (np.median(d), d.max())
    back = _seg_distance(truth[::4], o.points)          # and the whole truth is covered
    assert back.max() < 0.6
    iou = fk.outline_iou(truth, o.mask)
    assert iou > 0.99


def test_light_object_on_dark_background(drape_png, tmp_path):
    path, truth = drape_png
    inverted = _save(tmp_path / "inv.png", 1 - skimage.io.imread(path) / 255.0)
    o = fk.image_outline(inverted)
    assert not o.dark and o.kind == "silhouette"
    assert np.median(_seg_distance(o.points, truth)) < 0.15


def test_colour_jpeg_reads_as_grey(drape_png, tmp_path):
    path, truth = drape_png
    grey = skimage.io.imread(path)
    rgb = np.stack([grey, grey, np.full_like(grey, 255)], axis=-1)   # a blue tint
    jpg = tmp_path / "drape.jpg"
    imageio.v3.imwrite(jpg, rgb, quality=92)
    o = fk.image_outline(jpg)
    assert np.median(_seg_distance(o.points, truth)) < 0.4


def test_grey_with_alpha_16_bits_and_animations_read_as_grey(drape_png, tmp_path):
    """Valid images that were refused: grey plus alpha (`LA`, shape (rows, cols, 2): alpha
    composited on white, as RGBA is), 16-bit grey, and an animated PNG or GIF (its first
    frame); all give the same outline as the plain grey PNG."""
    from PIL import Image

    path, truth = drape_png
    grey = skimage.io.imread(path)
    plain = fk.read_image(path)
    alpha = np.full_like(grey, 255)
    alpha[:8] = 0                                    # transparent: white once composited
    Image.fromarray(np.dstack([grey, alpha]), "LA").save(tmp_path / "la.png")
    Image.fromarray(grey.astype(np.uint16) * 257).save(tmp_path / "g16.png")
    frames = [Image.fromarray(grey), Image.fromarray(255 - grey)]
    frames[0].save(tmp_path / "anim.png", save_all=True, append_images=frames[1:])
    frames[0].convert("RGB").save(tmp_path / "anim.gif", save_all=True,
                                  append_images=[f.convert("RGB") for f in frames[1:]])
    for name in ("la.png", "g16.png", "anim.png", "anim.gif"):
        image = fk.read_image(tmp_path / name)
        assert image.shape == grey.shape and image.dtype == np.float64, name
        want = np.where(np.arange(len(grey))[:, None] < 8, 1.0, plain) if name == "la.png" \
            else plain
        np.testing.assert_allclose(image, want, atol=0.02 if name == "anim.gif" else 1e-12,
                                   err_msg=name)
        o = fk.outline_from_image(image)
        assert np.median(_seg_distance(o.points, truth)) < 0.15, name


def test_folders_and_link_loops_are_not_called_missing(tmp_path):
    import os

    folder, loop = tmp_path / "folder.png", tmp_path / "loop.png"
    folder.mkdir()
    os.symlink(loop.name, loop)
    for path, words in ((folder, "a folder, not a file"),
                        (loop, "a symbolic link loop, not a file"),
                        (tmp_path / "none.png", "no such file")):
        with pytest.raises(fk.ImageError) as err:
            fk.read_image(path)
        assert str(err.value) == f"{path}: {words}"


def test_drape_metrics_of_regular_folds(drape_png):
    path, truth = drape_png
    m = fk.drape_metrics(fk.image_outline(path).points, scale=SCALE)
    assert m.nodes == 6
    assert m.node_spacing_cv < 0.03                      # evenly spaced
    gaps = np.diff(np.sort(m.node_angles))
    np.testing.assert_allclose(gaps, 60.0, atol=2.0)
    assert min(m.node_amplitudes) > 0.5 and m.units == "cm"
    # The same outline in cm gives the same nodes and DC.
    m_cm = fk.drape_metrics(truth * SCALE, scale=1.0)
    assert m_cm.nodes == 6
    assert abs(m_cm.drape_coefficient - m.drape_coefficient) < 0.01


def test_drape_coefficient_of_a_circle():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    r = 12.0
    circle = np.stack([r * np.cos(t), r * np.sin(t)], 1) / 0.1      # pixels at 0.1 cm
    m = fk.drape_metrics(circle, scale=0.1)
    assert abs(m.drape_coefficient - (r**2 - 81) / (225 - 81)) < 1e-4
    assert m.nodes == 0
    assert fk.drape_metrics(circle).drape_coefficient is None       # no scale, no DC
    m2 = fk.drape_metrics(circle, scale=0.1, specimen_diameter=36, disc_diameter=20)
    assert abs(m2.drape_coefficient - (r**2 - 100) / (324 - 100)) < 1e-4


def test_drape_metrics_jittered_nodes():
    _, px = _drape(n=16, k=0.8, f=0.15, seed=3)
    m = fk.drape_metrics(px)
    assert m.nodes == 8 and 0 < m.node_spacing_cv < 0.3


def _sine_line(width=3.0):
    x = np.linspace(30, 290, 400)
    y = 128 + 35 * np.sin((x - 30) / 260 * 3 * np.pi)
    return np.stack([x, y], 1)


def test_traced_line_is_one_ordered_path(tmp_path):
    truth = _sine_line()
    path = _save(tmp_path / "line.png", _raster(truth, shape=(256, 320), line_width=3.0))
    o = fk.image_outline(path)
    assert o.kind == "line" and not o.closed
    d = _seg_distance(o.points, truth)[:]
    assert np.median(d) < 0.6 and d.max() < 1.6
    steps = np.linalg.norm(np.diff(o.points, axis=0), axis=1)
    assert steps.max() < 1.5                              # neighbouring pixels, in order
    ends = sorted([o.points[0, 0], o.points[-1, 0]])
    assert abs(ends[0] - 30) < 3 and abs(ends[1] - 290) < 3
    # Forcing the kind: the same image as a silhouette is a (thin) closed outline.
    assert fk.image_outline(path, kind="silhouette").kind == "silhouette"


@pytest.mark.parametrize("case, message", [
    ("uniform", "no object"),
    ("specks", "no object"),
    ("two", "two or more comparable objects"),
    ("cut", "cut by the image border"),
    ("cross", "branches"),
    ("empty", "empty"),
    ("garbage", "not a readable image"),
    ("missing", "no such file"),
])
def test_bad_images_say_why(case, message, tmp_path):
    path = tmp_path / f"{case}.png"
    grey = np.ones((128, 128))
    if case == "specks":
        grey[10, 10] = grey[50, 70] = 0
    elif case == "two":
        rr, cc = skimage.draw.disk((40, 40), 20)
        grey[rr, cc] = 0
        rr, cc = skimage.draw.disk((90, 90), 18)
        grey[rr, cc] = 0
    elif case == "cut":
        rr, cc = skimage.draw.disk((64, 10), 30, shape=grey.shape)
        grey[rr, cc] = 0
    elif case == "cross":
        grey = _raster(np.array([[20.0, 64], [108, 64]]), (128, 128), 3.0)
        grey = np.minimum(grey, _raster(np.array([[64.0, 20], [64, 108]]), (128, 128), 3.0))
    if case == "empty":
        path.write_bytes(b"")
    elif case == "garbage":
        path.write_bytes(b"this is not a PNG")
    elif case != "missing":
        _save(path, grey)
    with pytest.raises(fk.ImageError, match=message):
        fk.image_outline(path)


def test_bad_threshold_and_kind(drape_png):
    path, _ = drape_png
    with pytest.raises(fk.ImageError, match="threshold"):
        fk.image_outline(path, threshold=1.5)
    with pytest.raises(fk.ImageError, match="kind"):
        fk.image_outline(path, kind="blob")


# --------------------------------------------------------------------------- CLI


@pytest.fixture(autouse=True)
def _cache_home(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def test_cli_fits_a_silhouette_and_summarises(drape_png, tmp_path, capsys):
    path, truth = drape_png
    bad = path.parent / "blank.png"                        # the same folder: one folder mean
    _save(bad, np.ones((64, 64)))
    curves, plots = tmp_path / "curves", tmp_path / "plots"
    curves.mkdir()
    plots.mkdir()
    summary = tmp_path / "results.csv"
    # In this process (worker processes: tests/test_fit.py's CLI test).
    rc = main(["fit", str(path), str(bad), "--scale", str(SCALE), "--jobs", "1",
               "--json", "--curve-out", str(curves), "--plot", str(plots),
               "--summary", str(summary)])
    out, err = capsys.readouterr()
    assert rc == 1                                          # the blank image failed ...
    rows = [json.loads(line) for line in out.splitlines()]
    assert "no object" in rows[1]["error"]                  # ... on its own line
    r = rows[0]
    assert "error" not in r, r
    assert r["kind"] == "silhouette" and r["units"] == "cm"
    assert r["nodes"] == 6 and r["outline_nodes"] == 6 and r["n"] == 12
    assert r["node_check"]["6"] == 6                        # the node rule held at 6 nodes
    assert r["iou"] >= 0.98
    assert abs(r["drape_coefficient"] - fk.drape_metrics(truth, scale=SCALE).drape_coefficient) < 0.01
    assert len(r["node_angles"]) == 6 and r["rms"] < 0.1
    for key in ("h", "e1", "k", "f", "fabric", "radius", "converged", "steps", "seconds",
                "stderr", "node_amplitudes", "node_spacing_cv"):
        assert key in r
    fitted = fk.read_curve(curves / "drape.csv")             # pixel coordinates
    assert np.median(_seg_distance(fitted, truth)) < 0.5
    assert (plots / "drape.png").stat().st_size > 10_000
    with open(summary) as fh:
        table = list(csv.DictReader(fh))
    assert [t["row"] for t in table] == ["target", "target", "folder mean"]
    assert table[0]["nodes"] == "6" and "no object" in table[1]["error"]
    assert table[2]["error"] == "1 of 2 failed" and float(table[2]["nodes"]) == 6


def test_fit_image_from_python_is_the_command_line_s_fit(drape_png, tmp_path, capsys):
    """`fk.fit_image` on a file and on its grey levels gives the row that `fitkoch fit`
    prints; a given `n_range` end is kept, the other filled in; bad images say why."""
    path, _ = drape_png
    fit = fk.fit_image(path, scale=SCALE)
    again = fk.fit_image(fk.read_image(path), scale=SCALE)
    assert fit.result.n == again.result.n == 12 and fit.iou == again.iou
    rc = main(["fit", str(path), "--scale", str(SCALE), "--jobs", "1", "--json"])
    row = json.loads(capsys.readouterr().out)
    assert rc == 0 and row["n"] == fit.result.n and row["iou"] == fit.iou
    assert row["h"] == fit.result.h and row["excess_cv"] == fit.result.excess_cv
    px = fk.fit_image(path, n_range=(None, 12))               # pixels, 8..12 searched
    assert px.units == "px" and px.result.n == 12 and max(px.result.criterion) <= 12
    with pytest.raises(fk.ImageError, match="no object"):
        fk.fit_image(np.ones((64, 64)))


def test_cli_image_errors_and_options(drape_png, tmp_path, capsys):
    path, _ = drape_png
    rc = main(["fit", str(path), "--scale", "-1"])
    _, err = capsys.readouterr()
    assert rc == 2 and "--scale" in err and "Traceback" not in err
    rc = main(["fit", str(path), "--silhouette", "--line"])
    _, err = capsys.readouterr()
    assert rc == 2 and "not allowed" in err
    rc = main(["fit", str(path), "--disc-diameter", "40"])
    _, err = capsys.readouterr()
    assert rc == 2 and "disc" in err
    rc = main(["fit", str(path), "--summary", str(tmp_path / "x.txt")])
    _, err = capsys.readouterr()
    assert rc == 2 and ".csv" in err


def test_cli_error_line_names_the_file_once(tmp_path, capsys):
    blank = _save(tmp_path / "blank.png", np.ones((64, 64)))
    rc = main(["fit", str(blank)])
    out, err = capsys.readouterr()
    assert rc == 1 and out == ""
    assert err == f"{blank}: error: no object: the image is uniform\n"


def test_polygon_fill_is_skimage_polygon2mask():
    """The scan-line fill behind `outline_iou` gives the pixels of skimage's `polygon2mask`
    (the oracle) for star-shaped and self-intersecting polygons, cut by the border or not."""
    from fitkoch._image import _fill_polygon

    rng = np.random.default_rng(7)
    for k in range(60):
        m = int(rng.integers(3, 80))
        ang = rng.uniform(0, 2 * np.pi, m)
        ang = np.sort(ang) if k % 2 else ang          # odd: simple; even: self-intersecting
        rad = rng.uniform(5, 45, m)
        rows, cols = 32 + rad * np.sin(ang) + rng.uniform(-3, 3), 30 + rad * np.cos(ang)
        want = skimage.draw.polygon2mask((64, 70), np.stack([rows, cols], 1))
        np.testing.assert_array_equal(_fill_polygon((64, 70), rows, cols), want)
    assert not _fill_polygon((10, 10), np.array([20.0, 30, 25]), np.array([1.0, 2, 8])).any()


def test_outline_iou_of_a_disc_and_its_shifted_copy():
    yy, xx = np.mgrid[:200, :200]
    mask = (xx - 100.2) ** 2 + (yy - 99.7) ** 2 < 60.0**2
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    disc = np.stack([100.2 + 60 * np.cos(t), 99.7 + 60 * np.sin(t)], 1)
    assert fk.outline_iou(disc, mask) > 0.998
    shifted = disc + [6.0, 0.0]     # two discs of radius r, centres d apart
    d, r = 6.0, 60.0
    lens = 2 * r**2 * np.arccos(d / (2 * r)) - d / 2 * np.sqrt(4 * r**2 - d**2)
    assert fk.outline_iou(shifted, mask) == pytest.approx(lens / (2 * np.pi * r**2 - lens),
                                                           abs=2e-3)


@pytest.mark.parametrize("seed", range(6))
def test_peak_prominences_are_scipy_s(seed):
    """`fitkoch._image.peak_prominences` against `scipy.signal.find_peaks(x, prominence=0)`
    (the oracle): smooth and noisy profiles, flat peaks and plateaus, ties."""
    import scipy.signal

    from fitkoch._image import peak_prominences

    rng = np.random.default_rng(seed)
    t = np.linspace(0, 6 * np.pi, 900)
    x = np.sin(t * rng.uniform(0.5, 3)) + rng.normal(0, 0.05 * seed, t.size)
    if seed % 2:
        x = np.round(x, 1)          # plateaus, flat peaks and ties
    peaks, props = scipy.signal.find_peaks(x, prominence=0)
    got = peak_prominences(x)
    np.testing.assert_array_equal(got[0], peaks)
    np.testing.assert_allclose(got[1], props["prominences"], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got[2], props["left_bases"])
    np.testing.assert_array_equal(got[3], props["right_bases"])
