"""Images to outlines (silhouettes, traced lines), drape metrics, and image fits
(the command line's image fits: tests/test_cli.py).

The images are drawn here from known curves (anti-aliased by 4x supersampling), so every
outline has a truth to be compared with."""


from pathlib import Path

import imageio.v3
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
import skimage.color
import skimage.draw
import skimage.io
import skimage.transform

import fitkoch as fk

from _images import SCALE, drape as _drape, raster as _raster, save as _save
from _images import seg_distance as _seg_distance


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


@pytest.mark.parametrize("board", ["sheet", "disc"])
def test_a_drape_on_a_board_framed_by_the_dark_table(drape_png, board):
    """A drape on a white sheet or a paper disc, photographed with the dark table round it:
    the border is dark, so the sheet had been taken for a light object and the drape for
    a hole in it (a real drape test in a dark frame: a 4-node square, IoU 1.000, no
    warning). Now the drape is found on the board, its outline the unframed photo's. A
    dark drape with a light hole in it stays one drape, its hole filled."""
    path, truth = drape_png
    grey = fk.read_image(path)
    pad = 30
    big = np.pad(grey, pad, constant_values=1.0)          # the board round the photo
    if board == "sheet":
        framed = np.pad(big[pad - 20:-(pad - 20), pad - 20:-(pad - 20)], 25,
                        constant_values=0.05)             # the table's dark frame
        offset = 25 + 20
    else:
        rr, cc = np.mgrid[:big.shape[0], :big.shape[1]]
        centre = (np.array(big.shape) - 1) / 2
        outside = np.hypot(rr - centre[0], cc - centre[1]) > big.shape[0] / 2 - 4
        framed, offset = np.where(outside, 0.05, big), pad
    o = fk.outline_from_image(framed)
    assert o.kind == "silhouette" and o.dark
    np.testing.assert_allclose(o.points, fk.outline_from_image(grey).points + offset,
                               atol=1e-6)
    holed = grey.copy()
    holed[120:136, 120:136] = 1.0                          # a light hole in the drape
    o = fk.outline_from_image(holed)
    assert o.dark and np.median(_seg_distance(o.points, truth)) < 0.15


def test_a_blurred_photo_warns_blur_and_a_sharp_one_at_any_size_does_not(drape_png):
    """The edge's width (`Outline.edge`: the grey's 10-90 % rise across it) is about 2 px in
    a sharp image at any resolution and grows with a blur (2.6 sigma); `blur_warnings`
    warns where the blur takes more than a tenth of a fold's width. A real drape test
    blurred by sigma 2 px had kept its fold count and drape coefficient but lost 28 % of
    its `second_level`, with no warning."""
    import scipy.ndimage

    path, _ = drape_png
    grey = fk.read_image(path)
    sharp = fk.outline_from_image(grey)
    assert 1.0 <= sharp.edge <= 2.5
    assert fk.blur_warnings(sharp.edge, sharp.points, 12) == ()
    for size in (0.5, 2.0):
        o = fk.outline_from_image(skimage.transform.rescale(grey, size, anti_aliasing=True))
        assert fk.blur_warnings(o.edge, o.points, 12) == (), (size, o.edge)
    soft = fk.outline_from_image(scipy.ndimage.gaussian_filter(grey, 4.0))
    assert soft.edge == pytest.approx(2.6 * 4.0, rel=0.25)
    (w,) = fk.blur_warnings(soft.edge, soft.points, 12)
    assert w.startswith("blur: the silhouette's edge is soft (its grey rises over ")
    assert np.isnan(fk.outline_from_image(_raster(_sine_line(), (256, 320), 3.0)).edge)


@pytest.mark.parametrize("dark", [True, False])
def test_a_shadow_taken_into_the_silhouette_warns_and_its_threshold_leaves_it_out(drape_png,
                                                                                  dark):
    """A shadow beside the drape (grey 0.43, the drape's shape 8 px aside) lies below Otsu's
    threshold and was taken into the outline, warned only by the fit's misfit; its second
    tone (`Outline.tone`) now warns `shadow`, and the threshold it names traces the drape
    alone. The plain drape has one tone."""
    path, truth = drape_png
    grey = fk.read_image(path)
    assert fk.outline_from_image(grey).tone[0] == 0.0
    shaded = np.minimum(grey, np.where(np.roll(grey, (8, 8), axis=(0, 1)) < 0.5, 0.43, 1.0))
    image = shaded if dark else 1.0 - shaded
    o = fk.outline_from_image(image)
    assert np.quantile(_seg_distance(o.points, truth), 0.75) > 3.0   # the shadow is in it
    (w,) = fk.shadow_warnings(o.tone)
    assert w.startswith("shadow: ") and f"--threshold {o.tone[1]:.2f}" in w
    again = fk.outline_from_image(image, threshold=o.tone[1])
    assert np.quantile(_seg_distance(again.points, truth), 0.9) < 1.0
    assert fk.shadow_warnings(again.tone) == ()


def test_a_hem_line_on_grey_paper_turned_with_white_round_it_is_the_line():
    """A traced hem line on grey paper (`data_synthetic`'s, paper at about 0.89 with noise),
    the photo turned 20 degrees with white filling the new corners: Otsu's threshold fell
    between the paper and the white, and the paper was fitted as a 4-node silhouette
    (warned only by the misfit). The paper is now a sheet under the object
    (`_boards.on_a_sheet`), and the line is traced on it, where the unturned photo's is."""
    from PIL import Image

    path = Path(__file__).resolve().parent.parent / "data_synthetic" / "images" / \
        "line_n08_low_noise6_blur10.png"
    flat = fk.image_outline(path)
    image = Image.open(path).convert("L")
    turned = np.asarray(image.rotate(20, expand=True, fillcolor=255), float) / 255.0
    o = fk.outline_from_image(turned)
    assert o.kind == "line"
    a = np.deg2rad(20)   # PIL turns counter-clockwise on the screen (y down)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    centre_in = (np.array(turned.shape[::-1]) - 1) / 2
    centre_out = (np.array(image.size) - 1) / 2
    unturned = (o.points - centre_in) @ rot.T + centre_out
    d = _seg_distance(unturned, flat.points)
    assert np.median(d) < 1.0 and np.quantile(d, 0.95) < 2.5, (np.median(d), d.max())


def test_arrays_as_users_have_them_give_the_file_s_outline(drape_png):
    """`outline_from_image` (and `fit_image`) of an array as `skimage.io.imread` or numpy
    give it: 8 and 16 bits, grey or RGB(A), other integer types holding 8-bit levels: the
    outline of the file itself. A float image on 0..255 is refused with what to do; it had
    been read on the wrong scale (its threshold's background set to 1.0 below it), a real
    drape test's coefficient 4.7 points off without a warning."""
    path, _ = drape_png
    raw = skimage.io.imread(path)
    assert raw.dtype == np.uint8 and raw.ndim == 2
    want = fk.image_outline(path).points
    alpha = np.full_like(raw, 255)
    for arr in (raw, raw.astype(np.uint16) * 257, raw.astype(np.int64), np.stack([raw] * 3, -1),
                np.stack([raw, alpha], -1), raw[..., None], raw / 255.0):
        got = fk.outline_from_image(arr).points
        assert got.shape == want.shape, arr.dtype
        np.testing.assert_allclose(got, want, atol=1e-6, err_msg=str((arr.dtype, arr.shape)))
    with pytest.raises(fk.ImageError, match=r"float levels from 0 to 255; give them in "
                                            r"\[0, 1\] \(divide by 255\)"):
        fk.outline_from_image(raw.astype(float))
    # rounding past the ends (a filter's): clipped, the same outline
    np.testing.assert_allclose(fk.outline_from_image(raw / 255.0 * (1 + 1e-9) - 1e-12).points,
                               want, atol=1e-6)
    with pytest.raises(fk.ImageError, match="integer levels from -1 to 255"):
        fk.outline_from_image(np.where(raw > 0, raw.astype(np.int32), -1))
    with pytest.raises(fk.ImageError, match="not all finite"):
        fk.outline_from_image(np.where(raw > 0, raw / 255.0, np.nan))
    with pytest.raises(fk.ImageError, match="at least 8x8"):
        fk.outline_from_image(np.zeros((4, 300)))
    np.testing.assert_array_equal(fk.grey_levels(raw > 128), raw > 128)


def test_files_by_name_and_arrays_of_every_kind_are_one_image(drape_png):
    """A file named by a `str` or a path, and the same pixels as a JAX array or nested
    lists: `outline_from_image` gives one outline for all (a `str` had been refused as
    "not an image of grey or colour levels (<U65)"), and its errors name the file.
    `grey_levels` of a file name says what to do instead."""
    path, _ = drape_png
    want = fk.image_outline(path).points
    raw = skimage.io.imread(path)
    for image in (str(path), path, jnp.asarray(raw), raw.tolist()):
        np.testing.assert_allclose(fk.outline_from_image(image).points, want, atol=1e-6,
                                   err_msg=type(image).__name__)
    with pytest.raises(fk.ImageError, match=r"^/nowhere/x\.png: no such file"):
        fk.outline_from_image("/nowhere/x.png")
    with pytest.raises(fk.ImageError, match=r"'a\.png' is a file name, not an image array"):
        fk.grey_levels("a.png")
    with pytest.raises(fk.ImageError, match="^mine: "):
        fk.outline_from_image(np.ones((20, 20)), name="mine")


def test_colour_jpeg_reads_as_grey(drape_png, tmp_path):
    path, truth = drape_png
    grey = skimage.io.imread(path)
    rgb = np.stack([grey, grey, np.full_like(grey, 255)], axis=-1)   # a blue tint
    jpg = tmp_path / "drape.jpg"
    imageio.v3.imwrite(jpg, rgb, quality=92)
    o = fk.image_outline(jpg)
    assert np.median(_seg_distance(o.points, truth)) < 0.4


@pytest.mark.parametrize("object_, background", [((200, 60, 60), (60, 120, 60)),
                                                 ((20, 30, 90), (15, 15, 15))])
def test_a_colour_photo_of_little_contrast_in_brightness_reads_along_its_colours(
        drape_png, tmp_path, object_, background):
    """A red drape on a green table, a navy one on black: their brightnesses differ by a
    tenth, or less, of their colours'. Read by brightness the red one's outline came out
    with an IoU of 0.964 (its drape coefficient 3.7 points low), the navy one's with other
    nodes; read along the colour axis both are as good as the black-on-white drape's. A
    grey image in colour keeps its brightness to the bit."""
    from fitkoch import _pixels

    path, truth = drape_png
    dark = skimage.io.imread(path) < 128
    rgb = np.where(dark[..., None], np.array(object_), np.array(background))
    rgb = np.clip(rgb + np.random.default_rng(0).normal(0, 6, rgb.shape), 0, 255)
    png = _save(tmp_path / "colour.png", rgb.astype(np.uint8) / 255.0)
    o = fk.image_outline(png)
    assert o.kind == "silhouette" and fk.outline_iou(truth, o.mask) > 0.98
    grey = fk.read_image(png)
    assert grey.min() == 0.0 and grey.max() == 1.0      # along the axis, scaled
    brightness = skimage.color.rgb2gray(skimage.io.imread(png))
    assert _pixels.separation(grey) > _pixels.separation(brightness) + 0.1
    shades = np.repeat(skimage.io.imread(path)[..., None], 3, axis=-1)
    np.testing.assert_array_equal(_pixels.colour_axis(shades / 255.0, shades[..., 0] / 255.0),
                                  shades[..., 0] / 255.0)


def test_grey_with_alpha_16_bits_and_animations_read_as_grey(drape_png, tmp_path):
    """Valid images that were refused: grey plus alpha (`LA`, shape (rows, cols, 2): alpha
    composited on white, as RGBA is), 16-bit grey, an animated PNG or GIF (its first
    frame), a CMYK JPEG (its ink had been read as colour and alpha: "no object"), a WebP;
    all give the same outline as the plain grey PNG."""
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
    Image.fromarray(grey).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    Image.fromarray(grey).save(tmp_path / "lossless.webp", lossless=True)
    for name in ("la.png", "g16.png", "anim.png", "anim.gif", "cmyk.jpg", "lossless.webp"):
        image = fk.read_image(tmp_path / name)
        assert image.shape == grey.shape and image.dtype == np.float64, name
        want = np.where(np.arange(len(grey))[:, None] < 8, 1.0, plain) if name == "la.png" \
            else plain
        np.testing.assert_allclose(image, want, err_msg=name,
                                   atol={"anim.gif": 0.02, "cmyk.jpg": 0.05}.get(name, 1e-12))
        o = fk.outline_from_image(image)
        assert np.median(_seg_distance(o.points, truth)) < 0.15, name


def test_tiff_and_bmp_read_as_the_png_does(drape_png, tmp_path):
    """A lab camera's TIFF (8 and 16 bits) and a BMP are images (`IMAGE_SUFFIXES`): the
    same grey levels as the PNG. A TIFF was read as a CSV and refused with a
    `UnicodeDecodeError`."""
    from PIL import Image

    path, _ = drape_png
    grey = skimage.io.imread(path)
    plain = fk.read_image(path)
    Image.fromarray(grey).save(tmp_path / "g.tif")
    Image.fromarray(grey.astype(np.uint16) * 257).save(tmp_path / "g16.tiff")
    Image.fromarray(grey).convert("RGB").save(tmp_path / "g.bmp")
    for name in ("g.tif", "g16.tiff", "g.bmp"):
        assert Path(name).suffix in fk.IMAGE_SUFFIXES
        np.testing.assert_allclose(fk.read_image(tmp_path / name), plain, atol=1e-12,
                                   err_msg=name)


@pytest.mark.parametrize("orientation, quarter_turns", [(6, 1), (8, -1), (3, 2)])
def test_a_phone_photo_is_read_upright_by_its_exif_orientation(drape_png, tmp_path,
                                                               orientation, quarter_turns):
    """A phone stores a photo on its side with an EXIF orientation: read as stored, its
    drape's node angles came out 90° off and its overlay turned. Turned by the tag, the
    grey levels are the upright photo's to the bit (JPEG's and PNG's tags alike)."""
    from PIL import Image

    path, _ = drape_png
    upright = skimage.io.imread(path)
    stored = Image.fromarray(np.ascontiguousarray(np.rot90(upright, quarter_turns)))
    exif = Image.Exif()
    exif[0x0112] = orientation
    stored.save(tmp_path / "phone.png", exif=exif)
    stored.save(tmp_path / "phone.jpg", exif=exif, quality=100)
    np.testing.assert_array_equal(fk.read_image(tmp_path / "phone.png"), fk.read_image(path))
    jpeg = fk.read_image(tmp_path / "phone.jpg")
    assert jpeg.shape == upright.shape and np.abs(jpeg - fk.read_image(path)).max() < 0.1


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
    # Forcing the kind: as a silhouette, its strokes are trimmed as threads; it had then
    # been the outline of the 5-by-5 pixel speck left over, now it is refused.
    with pytest.raises(fk.ImageError, match="mostly thin strokes"):
        fk.image_outline(path, kind="silhouette")


def test_a_photo_cropped_through_the_hem_line_is_a_piece_of_it():
    """A hem line that runs off the image (the photo cropped through it) is traced to the
    border: a piece of the hem, whose ends the open fit places (README). It had been
    refused as "cut by the image border", as a cut silhouette is (and still is:
    `test_bad_images_say_why`)."""
    truth = _sine_line()
    grey = _raster(truth, shape=(256, 320), line_width=3.0)
    for cols in (slice(80, None), slice(80, 240)):
        o = fk.outline_from_image(grey[:, cols])
        assert o.kind == "line"
        d = _seg_distance(o.points + [cols.start, 0], truth)
        assert np.median(d) < 0.6 and d.max() < 1.6
        ends = sorted([o.points[0, 0], o.points[-1, 0]])
        assert ends[0] <= 1 and (cols.stop is None or ends[1] >= 160 - 2 - 1)
    # Forced to be a silhouette, a line had given the outline of an 18-pixel speck.
    with pytest.raises(fk.ImageError, match=r"mostly thin strokes \(\d+ of \d+ pixels\), a "
                                            r"line rather than a silhouette"):
        fk.outline_from_image(grey[:, 80:], kind="silhouette")


@pytest.mark.parametrize("gaps", [[(140, 150)], [(90, 96), (200, 230)]])
def test_a_hem_line_broken_by_gaps_is_traced_in_one_piece(tmp_path, gaps):
    """A traced hem line broken by one gap or two (a pin over it, a pen that skipped):
    each piece is traced and the pieces joined in order (`_lines.line_pieces`), the jump
    across each gap and no other; it was refused as "two or more comparable objects:
    crop the image to one". Two lines side by side (two hems) still are; so is a line
    and a blob."""
    truth = _sine_line()
    img = _raster(truth, shape=(256, 320), line_width=3.0)
    for a, b in gaps:
        img[:, a:b] = 1.0
    o = fk.image_outline(_save(tmp_path / "gapped.png", img))
    assert o.kind == "line" and not o.closed
    d = _seg_distance(o.points, truth)
    assert np.median(d) < 0.6 and d.max() < 1.6
    steps = np.linalg.norm(np.diff(o.points, axis=0), axis=1)
    jumps = np.sort(steps[steps > 1.5])
    assert len(jumps) == len(gaps)
    widths = np.sort([b - a for a, b in gaps])
    assert np.all(jumps >= widths) and np.all(jumps < widths + 40)
    assert np.all(np.diff(o.points[:, 0]) * np.sign(o.points[-1, 0] - o.points[0, 0]) > -1.5)
    two = np.minimum(_raster(truth, (256, 320), 3.0),
                     _raster(truth + [0, 60], (256, 320), 3.0))
    three = np.minimum(two, _raster(truth - [0, 60], (256, 320), 3.0))
    for name, img in (("two", two), ("three", three)):
        with pytest.raises(fk.ImageError, match="two or more comparable objects"):
            fk.image_outline(_save(tmp_path / f"{name}.png",
                                   np.where(np.arange(320) < 160, img, 1.0)))
    dashed = _raster(truth, (256, 320), 3.0)
    for a in range(50, 290, 20):                    # 12 dashes: not joined, and at once
        dashed[:, a:a + 6] = 1.0
    with pytest.raises(fk.ImageError, match="two or more comparable objects"):
        fk.image_outline(_save(tmp_path / "dashed.png", dashed))
    blob = _raster(truth[:200], (256, 320), 3.0)
    rr, cc = skimage.draw.disk((128, 250), 25)
    blob[rr, cc] = 0
    with pytest.raises(fk.ImageError, match="two or more comparable objects"):
        fk.image_outline(_save(tmp_path / "blob.png", blob))


@pytest.mark.parametrize("case, message", [
    ("uniform", "no object"),
    ("specks", "no object"),
    ("two", "two or more comparable objects"),
    ("cut", r"cut by the image border \(it reaches the left edge\)"),
    ("rod", r"cut by the image border \(it reaches the left and right edges\)$"),
    # lit from one side: the dim background falls below the threshold, reaching 3 edges
    ("side_light", r"reaches the top, bottom and right edges\); or part of the background "
                   r"is as dark as the object \(uneven light\).*--threshold"),
    ("cross", "branches"),
    ("ring", "closes on itself"),     # a hem line drawn round: had been called branching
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
    elif case == "rod":   # a drape with a 7-px rod across the photo, thicker than a thread
        rr, cc = skimage.draw.disk((64, 64), 30)
        grey[rr, cc] = 0
        grey[61:68, :] = 0
    elif case == "ring":
        t = np.linspace(0, 2 * np.pi, 400)
        r = 40 + 5 * np.cos(8 * t)
        grey = _raster(np.c_[64 + r * np.cos(t), 64 + r * np.sin(t)], (128, 128), 3.0)
    elif case == "side_light":   # a drape at grey 0.2, the light falling off to 0.35
        rr, cc = skimage.draw.disk((64, 64), 30)
        grey[rr, cc] = 0.2
        grey = grey * (1 - 0.65 * np.linspace(0, 1, 128))[None, :]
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


def test_a_drape_beside_a_ruler(tmp_path):
    """A dark bar (a ruler, a label) in the photo beside the drape: under a quarter of the
    drape's area it is left out and the drape's outline is the one without it; as large as
    that, the image is refused as holding two objects, by the default kind too (it had
    been traced as a broken hem line and refused as "the line closes on itself", and
    `--silhouette`, which that message advised, then named the real problem)."""
    _, px = _drape()
    grey = _raster(px)
    alone = fk.outline_from_image(grey)
    small, large = grey.copy(), grey.copy()
    small[236:250, 10:246] = 0                        # 3300 px against the drape's 18600
    large[228:252, 10:246] = 0                        # 5660 px
    with_bar = fk.outline_from_image(small)
    assert with_bar.kind == "silhouette"
    np.testing.assert_allclose(with_bar.points, alone.points, atol=1e-9)
    for kind in ("auto", "silhouette"):
        with pytest.raises(fk.ImageError, match=r"two or more comparable objects \(\d+ and "
                                                r"\d+ pixels\): crop the image to one"):
            fk.outline_from_image(large, kind=kind)


def test_bad_threshold_and_kind(drape_png):
    path, _ = drape_png
    with pytest.raises(fk.ImageError, match="threshold"):
        fk.image_outline(path, threshold=1.5)
    with pytest.raises(fk.ImageError, match="kind"):
        fk.image_outline(path, kind="blob")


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


@pytest.mark.parametrize("seed", range(4))
def test_binary_operations_of_an_outline_are_scipy_s(seed):
    """`fitkoch._pixels` against the functions it stands in for (the oracles): `label`
    against `skimage.measure.label`, `fill_holes`, `dilate` and `smooth_periodic` against
    `scipy.ndimage`, `otsu` against `skimage.filters.threshold_otsu`, `hull_area` against
    `skimage.morphology.convex_hull_image`'s pixel count; blobs with holes and specks,
    touching the border or not."""
    import scipy.ndimage as ndi
    import skimage.filters
    import skimage.measure
    import skimage.morphology

    from fitkoch._pixels import dilate, erode, fill_holes, hull_area, label, otsu, smooth_periodic

    rng = np.random.default_rng(seed)
    shape = (60 + 17 * seed, 90 - 9 * seed)
    rr, cc = np.mgrid[: shape[0], : shape[1]]
    blob = ((rr - shape[0] / 2) / (0.3 * shape[0])) ** 2 + ((cc - shape[1] / 2) / (0.35 * shape[1])) ** 2 \
        < 1 + 0.3 * np.sin(5 * np.arctan2(rr - shape[0] / 2, cc - shape[1] / 2))
    mask = blob & ~(rng.random(shape) < 0.05)          # holes inside
    mask |= rng.random(shape) < 0.02                     # specks, some on the border
    if seed % 2:
        mask[:, : 3] = rng.random((shape[0], 3)) < 0.5   # a ragged border
    for c in (1, 2):
        for m in (mask, ~mask):
            np.testing.assert_array_equal(label(m, c), skimage.measure.label(m, connectivity=c))
    np.testing.assert_array_equal(label(np.zeros(shape, bool)), 0)
    np.testing.assert_array_equal(fill_holes(mask), ndi.binary_fill_holes(mask))
    for it in (1, 2, 3):
        np.testing.assert_array_equal(dilate(mask, it), ndi.binary_dilation(mask, iterations=it))
        np.testing.assert_array_equal(erode(mask, it), ndi.binary_erosion(mask, iterations=it))
    x = rng.normal(size=shape[1])
    np.testing.assert_allclose(smooth_periodic(x, 1.5),
                               ndi.gaussian_filter1d(x, 1.5, mode="wrap"), rtol=0, atol=1e-14)
    grey = rng.random(shape) ** (0.5 + seed)
    for g in (grey, np.round(grey, 1), np.where(mask, 0.2, 0.9) + 0.05 * rng.random(shape)):
        assert otsu(g) == float(skimage.filters.threshold_otsu(g))
    filled = ndi.binary_fill_holes(blob)
    hull = skimage.morphology.convex_hull_image(filled).sum()
    assert hull_area(filled) == pytest.approx(hull, rel=0.03)
    assert hull_area(np.zeros(shape, bool)) == 0.0


def test_an_outline_imports_neither_scipy_ndimage_nor_skimage_morphology(drape_png):
    """A silhouette's outline and its drape metrics need neither (about 0.3 s of a photo's
    start to import); the outline is the drawn one."""
    import subprocess
    import sys

    path, _ = drape_png
    code = ("import sys\n"
            "import fitkoch._image as im\n"
            f"o = im.image_outline({str(path)!r})\n"
            "m = im.drape_metrics(o.points)\n"
            "assert o.kind == 'silhouette', o.kind\n"
            "bad = [m for m in ('scipy.ndimage', 'skimage.morphology') if m in sys.modules]\n"
            "assert not bad, bad\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _with_thread(path, tmp_path, rows, cols, name):
    """The drape image with dark pixels painted at `rows, cols` (a thread, a pin)."""
    img = skimage.io.imread(path) / 255.0
    img[rows, cols] = img.min()
    return _save(tmp_path / name, img)


def test_threads_and_pins_across_a_silhouette_edge_are_trimmed(drape_png, tmp_path):
    """A loose thread (25 by 1 or 2 pixels) or a pin (4 by 12) lying across the edge of the
    silhouette is left out of its outline (`Outline.trimmed` counts its pixels), which is
    then the outline of the image without it; a bar 8 pixels wide is part of the object
    (it is not thin), and the clean image trims nothing."""
    path, truth = drape_png
    clean = fk.image_outline(path)
    assert clean.trimmed == 0
    rows, cols = np.nonzero(clean.mask)
    r, c = int(np.median(rows[cols == cols.max()])), int(cols.max())
    cases = {"thread1": (slice(r, r + 1), slice(c - 4, c + 25)),
             "thread2": (slice(r, r + 2), slice(c - 4, c + 25)),
             "pin": (slice(r - 2, r + 2), slice(c - 4, c + 12))}
    for name, (rr, cc) in cases.items():
        o = fk.image_outline(_with_thread(path, tmp_path, rr, cc, f"{name}.png"))
        assert o.trimmed >= 20, (name, o.trimmed)
        d = _seg_distance(o.points, truth)
        # the outline of the image without it, but for a stub of a pixel or two at its foot
        assert np.median(d) < 0.15 and d.max() < 2.0, (name, np.median(d), d.max())
        assert not o.mask[rr, c + 3:].any()           # the protrusion is not object
        assert abs(int(o.mask.sum()) - int(clean.mask.sum())) <= 12
    bar = fk.image_outline(_with_thread(path, tmp_path, slice(r - 4, r + 4),
                                        slice(c - 4, c + 20), "bar.png"))
    assert bar.trimmed == 0 and bar.mask[r, c + 15]


def test_a_thread_across_the_whole_image_is_trimmed_not_cut_by_the_border(drape_png, tmp_path):
    """A thread (2 pixels) laid across the whole photo, from one edge to the other over the
    drape and across the valleys between its folds, was refused: "the object is cut by the
    image border". Now it is trimmed: the outline is the clean image's, the valleys it
    closed off are not filled in, and a drape that is itself cut by the border is still
    refused."""
    path, truth = drape_png
    clean = fk.image_outline(path)
    # through the drape where it crosses most edges: across the valleys between folds
    crossings = np.abs(np.diff(clean.mask.astype(int), axis=1)).sum(1)
    r = int(np.argmax(crossings[:-1] + crossings[1:]))
    o = fk.image_outline(_with_thread(path, tmp_path, slice(r, r + 2), slice(None),
                                      "across.png"))
    assert o.kind == "silhouette" and o.trimmed >= 40
    d = _seg_distance(o.points, truth)
    assert np.median(d) < 0.15 and d.max() < 2.0, (np.median(d), d.max())
    # a stub of a pixel or two at each place where the thread crosses the edge
    edges = int(np.abs(np.diff(clean.mask[r].astype(int))).sum())
    assert edges >= 4                                 # it crosses a valley, at least
    assert abs(int(o.mask.sum()) - int(clean.mask.sum())) <= 12 * edges
    img = skimage.io.imread(path) / 255.0
    cut = _save(tmp_path / "cut.png", img[:, int(np.median(np.nonzero(clean.mask)[1])):])
    with pytest.raises(fk.ImageError, match=r"cut by the image border \(it reaches the left "
                                            r"edge\)"):
        fk.image_outline(cut)


def test_trim_threads_keeps_the_edge_s_single_pixels():
    """`trim_threads` on masks: a disc keeps every pixel, single pixels stuck on its edge
    (the threshold's jaggedness) too; a thread of 2 by 20 pixels and a speck hung on it are
    cut but for a stub of a pixel or two at the thread's foot, the disc's own pixels not."""
    from fitkoch._image import trim_threads

    rr, cc = np.mgrid[:120, :120]
    disc = (rr - 60) ** 2 + (cc - 60) ** 2 < 40**2
    body, cut = trim_threads(disc)
    assert not cut.any() and (body == disc).all()
    jagged = disc.copy()
    jagged[[20, 60, 100], [60, 100, 60]] = True        # one pixel proud of the edge, three times
    body, cut = trim_threads(jagged)
    assert not cut.any() and (body == jagged).all()
    threaded = disc.copy()
    threaded[59:61, 99:118] = True                      # a thread from the edge ...
    threaded[55:65, 108:114] = True                     # ... with a speck on it
    body, cut = trim_threads(threaded)
    assert (body >= disc).all() and not (cut & disc).any()
    assert (body & ~disc).sum() <= 4 and not body[:, 102:].any()
