"""Regenerate the synthetic hem images in `data_synthetic/images/` (known truth, fixed seeds).

    .venv/bin/python data_synthetic/make_images.py [OUTDIR]

writes into `OUTDIR` (default: `data_synthetic/images/`):

- `*.png`, `*.jpg`: the good images, with their truth in `manifest.json`;
- `truth/<stem>.csv`: each good image's true hem curve in PIXEL coordinates (CSV `x,y`;
  `x` the column, `y` the row, origin at the centre of the top-left pixel, so pixel `(r, c)`
  covers `[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]`);
- `bad/*`: small deliberately bad images for error tests (listed under `"bad"`);
- `manifest.json`.

Three kinds of good image:

1. raster silhouettes (drape-test geometry, like Cusick drape photographs seen from above): the
   closed hem of a 30 cm specimen (`fabric` = 30π cm) round a base circle, filled, dark on
   light, `SIZE`² pixels at `SCALE` cm per pixel; anti-aliased by filling a `SUPER`-times
   finer grid (a scanline fill: fine pixel centres inside the hem) and averaging blocks;
2. pyvista silhouettes: the same kind of hem lofted down from the edge of a horizontal disc of
   radius `DISC_RADIUS` cm (height 0) to height `-DROP` cm, plus the disc top, rendered from
   above with a parallel projection (exact scale) and the default lights, at `SUPER`·`SIZE`
   pixels, then averaged down to `SIZE`;
3. traced hem lines: an open hem drawn as a dark line `width` pixels wide (round caps, exact
   distance to the curve on the fine grid) on a light background, `LINE_SHAPE` pixels.

Then (all kinds) a Gaussian blur of `blur` pixels (standard deviation; 0: none) and Gaussian
noise of `noise` grey levels (standard deviation, of 0..255), rounded and clipped to uint8.

Every number comes from fixed seeds: the parameter table from
`numpy.random.default_rng(MASTER_SEED)`, each curve's standard draws from
`jax.random.key(seed)` (a seed whose folds interfere, or whose curve leaves the image, is
replaced by `seed + SEED_STEP`), its noise from `numpy.random.default_rng(seed)`. With float64
on, a rerun gives byte-identical raster PNGs (same library versions, same machine type); the
pyvista renders depend on the OpenGL driver, and JPEG on libjpeg, so those may differ in the
last grey level from one machine to another.

Truth in the model's frame: with `c_i` the model curve
(`fitkoch.buckling_curve(params, key=jax.random.key(seed), points=..., arclength=True).points`,
cm; closed curves round the origin, open ones from `(0, 0)` to `(chord, 0)`),
`x_px = ox + (cos t·x - sin t·y) / scale`, `y_px = oy - (sin t·x + cos t·y) / scale` with
`(ox, oy) = origin_px` and `t = rotation` (the row axis points down, the model's y up).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402
from scipy.ndimage import gaussian_filter  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

import fitkoch as fk  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from make import params_of  # noqa: E402  (the point-set targets' generator: one reading of an entry)
IMAGES = HERE / "images"
MASTER_SEED = 20240917
SEED_STEP = 1000
MAX_SEED_TRIES = 20

SIZE = 256                 # silhouette images are SIZE x SIZE pixels
SCALE = 0.137              # cm per pixel of the silhouettes (256 px = 35.07 cm)
SUPER = 4                  # supersampling factor (per axis) of the anti-aliasing
FABRIC = round(30 * math.pi, 2)   # 94.25 cm: circumference of a 30 cm drape specimen
RADIUS = (11.5, 13.0)      # base-circle radius range (cm): hem radius ~9.1..14.8 cm
MAX_SHIFT = 6.0            # largest shift of the centre from the image centre (pixels)
DISC_RADIUS = 9.0          # pyvista: the support disc (cm), 18 cm across as in the Cusick test
DROP = 8.0                 # pyvista: the hem hangs this far below the disc top (cm)
RINGS = 24                 # pyvista: rings of the loft from the disc edge to the hem
CLOTH_RGB = (0.42, 0.42, 0.44)
DENSE_CLOSED = 4096        # dense closed curve (rasterising); truth keeps every TRUTH_EVERY-th
DENSE_OPEN = 3201          # dense open curve, both ends kept in the truth
TRUTH_EVERY = 8
LINE_SHAPE = (256, 320)    # rows, columns of the line images
LINE_SCALE = 0.5           # cm per pixel of the line images
CHORD = (95.0, 110.0)      # open chord range (cm): 190..220 pixels
MARGIN = 8.0               # pixels the truth keeps from the image border
JITTER = {"low": (0.1, 0.1), "high": (0.6, 0.5)}   # (k / (chord/(2n)), f in radians)
JPEG_QUALITY = 90

# silhouettes: (n, jitter, render, noise in grey levels, blur in px, format, mode)
SILHOUETTES = [
    (10, "low", "raster", 0.0, 0.0, "png", "L"),
    (10, "high", "raster", 4.0, 0.0, "png", "L"),
    (12, "low", "raster", 0.0, 1.0, "png", "L"),
    (12, "high", "raster", 6.0, 1.0, "jpg", "L"),
    (14, "low", "raster", 3.0, 0.7, "png", "RGB"),
    (14, "high", "raster", 0.0, 0.0, "png", "L"),
    (16, "low", "raster", 8.0, 1.5, "png", "L"),
    (18, "high", "raster", 4.0, 0.5, "png", "L"),
    (10, "high", "pyvista", 3.0, 0.7, "png", "L"),
    (14, "low", "pyvista", 5.0, 1.0, "png", "L"),
    (18, "high", "pyvista", 4.0, 0.5, "png", "L"),
]
# lines: (n, jitter, noise, blur, width in px, background grey level)
LINES = [
    (4, "low", 0.0, 0.0, 3.0, 255),
    (6, "high", 0.0, 0.0, 2.0, 255),
    (8, "low", 6.0, 1.0, 3.0, 225),
    (10, "high", 0.0, 0.0, 4.0, 240),
]
RGB_TINT = (1.0, 0.97, 0.90)   # an "RGB" raster image: a warm light background


# --------------------------------------------------------------------------- the table


def _stem(kind, n, jitter, render, noise, blur):
    tag = "clean" if noise == 0 and blur == 0 else f"noise{round(noise):d}_blur{round(blur * 10):02d}"
    return f"{kind}_{render + '_' if kind == 'silhouette' else ''}n{n:02d}_{jitter}_{tag}"


def specs() -> list[dict]:
    """The good images' table (the manifest's entries without `standard_draws`), drawn from
    `default_rng(MASTER_SEED)`; the seeds are the first try (see `resolve_seed`)."""
    rng = np.random.default_rng(MASTER_SEED)
    out = []
    for i, (n, jitter, render, noise, blur, fmt, mode) in enumerate(SILHOUETTES):
        kk, f = JITTER[jitter]
        radius = round(float(rng.uniform(*RADIUS)), 2)
        chord = 2 * math.pi * radius
        shift = rng.uniform(-MAX_SHIFT, MAX_SHIFT, 2)
        e = {"file": f"{_stem('silhouette', n, jitter, render, noise, blur)}.{fmt}",
             "kind": "silhouette", "closed": True, "n": n, "nodes": n // 2,
             "h": round(float(rng.uniform(0.35, 0.75)), 3),
             "e1": round(float(rng.uniform(0.05, 0.4)), 3),
             "k": kk * chord / (2 * n), "f": f, "jitter": jitter,
             "fabric": FABRIC, "radius": radius, "scale_cm_per_px": SCALE,
             "render": render, "noise": noise, "blur": blur, "seed": 2000 + i,
             "format": fmt, "mode": mode, "shape": [SIZE, SIZE],
             "rotation": round(float(rng.uniform(0.0, 2 * math.pi)), 4),
             "origin_px": [round((SIZE - 1) / 2 + float(s), 3) for s in shift]}
        if render == "raster":
            e["levels"] = [0, 255] if noise == 0 and blur == 0 else [20, 240]
        else:
            e["disc_radius"] = DISC_RADIUS
            e["drop"] = DROP
        if fmt == "jpg":
            e["quality"] = JPEG_QUALITY
        out.append(e)
    rows, cols = LINE_SHAPE
    for i, (n, jitter, noise, blur, width, bg) in enumerate(LINES):
        kk, f = JITTER[jitter]
        chord = round(float(rng.uniform(*CHORD)), 1)
        ratio = float(rng.uniform(1.3, 1.6))
        rotation = round(float(rng.uniform(-0.08, 0.08)), 4)
        shift = rng.uniform(-10.0, 10.0, 2)
        ox = (cols - 1) / 2 - 0.5 * chord / LINE_SCALE * math.cos(rotation) + float(shift[0])
        oy = (rows - 1) / 2 + 0.5 * chord / LINE_SCALE * math.sin(rotation) + float(shift[1])
        e = {"file": f"{_stem('line', n, jitter, 'raster', noise, blur)}.png",
             "kind": "line", "closed": False, "n": n, "nodes": math.ceil(n / 2),
             "h": round(float(rng.uniform(0.35, 0.75)), 3),
             "e1": round(float(rng.uniform(0.05, 0.4)), 3),
             "k": kk * chord / (2 * n), "f": f, "jitter": jitter,
             "fabric": round(chord * ratio, 2), "chord": chord, "scale_cm_per_px": LINE_SCALE,
             "render": "raster", "noise": noise, "blur": blur, "seed": 3000 + i,
             "format": "png", "mode": "L", "shape": [rows, cols],
             "rotation": rotation, "origin_px": [round(ox, 3), round(oy, 3)],
             "width_px": width, "levels": [30, bg]}
        out.append(e)
    names = [e["file"] for e in out]
    assert len(set(names)) == len(names), "file names must be unique"
    return out




# --------------------------------------------------------------------------- geometry


def model_curve(entry: dict):
    """The dense model curve (cm, model frame) and its standard draws.

    **Raises:** `fitkoch.InterferenceError` when the folds of this seed cannot be separated."""
    dense = DENSE_CLOSED if entry["closed"] else DENSE_OPEN
    out = fk.buckling_curve(params_of(entry), key=jax.random.key(entry["seed"]), points=dense,
                            arclength=True)
    draws = {"div": np.asarray(out.draws.div).tolist(), "turn": np.asarray(out.draws.turn).tolist()}
    return np.asarray(out.points, dtype=np.float64), draws


def rotate(curve, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.asarray(curve, float) @ np.array([[c, -s], [s, c]]).T


def to_pixels(curve_cm, entry: dict) -> np.ndarray:
    """Model-frame cm to pixel `(x, y)`: rotate, scale, flip the y axis, move to `origin_px`."""
    p = rotate(curve_cm, entry["rotation"]) / entry["scale_cm_per_px"]
    ox, oy = entry["origin_px"]
    return np.stack([ox + p[:, 0], oy - p[:, 1]], axis=1)


def truth_points(dense_px) -> np.ndarray:
    """The truth written to CSV: every `TRUTH_EVERY`-th dense point (open: both ends)."""
    return dense_px[::TRUTH_EVERY].copy()


def fits(px, shape) -> bool:
    rows, cols = shape
    return bool(px[:, 0].min() >= MARGIN and px[:, 0].max() <= cols - 1 - MARGIN
                and px[:, 1].min() >= MARGIN and px[:, 1].max() <= rows - 1 - MARGIN)


def _fine(px):
    """Pixel coordinates on the `SUPER`-times finer grid (whose pixel centres sit at
    `(j + 0.5) / SUPER - 0.5` in coarse pixels)."""
    return (np.asarray(px, float) + 0.5) * SUPER - 0.5


def _block_mean(fine, shape):
    rows, cols = shape
    return fine.reshape(rows, SUPER, cols, SUPER).mean(axis=(1, 3))


def scanline_fill(poly, shape) -> np.ndarray:
    """Boolean mask of the pixels whose centres `(c, r)` lie inside the closed polygon
    `poly` `(N, 2)` (`x, y` in the mask's pixels), by the even-odd rule: an edge crosses row
    `r` when `min(y0, y1) <= r < max(y0, y1)`, and a row is filled between pairs of crossings
    (columns `ceil(x_a) .. ceil(x_b) - 1`)."""
    rows, cols = shape
    p0 = np.asarray(poly, float)
    p1 = np.roll(p0, -1, axis=0)
    lo, hi = np.minimum(p0[:, 1], p1[:, 1]), np.maximum(p0[:, 1], p1[:, 1])
    first = np.clip(np.ceil(lo), 0, rows).astype(np.int64)
    last = np.clip(np.ceil(hi), 0, rows).astype(np.int64)        # rows first .. last - 1
    count = last - first
    edge = np.repeat(np.arange(len(p0)), count)
    row = np.repeat(first, count) + (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count))
    a, b = p0[edge], p1[edge]
    x = a[:, 0] + (row - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    order = np.lexsort((x, row))
    row, x = row[order], x[order]
    if len(row) % 2 or np.any(row[0::2] != row[1::2]):
        raise ValueError("polygon crossings do not pair up row by row")
    start = np.clip(np.ceil(x[0::2]), 0, cols).astype(np.int64)
    stop = np.clip(np.ceil(x[1::2]), 0, cols).astype(np.int64)
    acc = np.zeros((rows, cols + 1), dtype=np.int64)
    np.add.at(acc, (row[0::2], start), 1)
    np.add.at(acc, (row[0::2], stop), -1)
    return np.cumsum(acc, axis=1)[:, :cols] > 0


def fill_coverage(polygons_px, shape) -> np.ndarray:
    """Fraction `[0, 1]` of each pixel inside the closed polygons `(N, 2)` (pixel `x, y`)."""
    rows, cols = shape
    fine = np.zeros((rows * SUPER, cols * SUPER), dtype=np.float64)
    for poly in polygons_px:
        fine[scanline_fill(_fine(poly), fine.shape)] = 1.0
    return _block_mean(fine, shape)


def line_coverage(polylines_px, shape, width: float, step: float = 0.05) -> np.ndarray:
    """Fraction `[0, 1]` of each pixel within `width / 2` pixels of the polylines (round caps);
    distances to the polylines resampled every `step` pixels, on the fine grid."""
    rows, cols = shape
    pts = []
    for line in polylines_px:
        line = np.asarray(line, float)
        seg = np.hypot(*np.diff(line, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        u = np.linspace(0.0, s[-1], max(2, int(math.ceil(s[-1] / step)) + 1))
        pts.append(np.stack([np.interp(u, s, line[:, 0]), np.interp(u, s, line[:, 1])], 1))
    tree = cKDTree(_fine(np.concatenate(pts)))
    jj, ii = np.meshgrid(np.arange(cols * SUPER, dtype=float), np.arange(rows * SUPER, dtype=float))
    centres = np.stack([jj.ravel(), ii.ravel()], axis=1)
    half = 0.5 * width * SUPER
    d, _ = tree.query(centres, distance_upper_bound=half + 1.0)
    fine = (d <= half).astype(np.float64).reshape(rows * SUPER, cols * SUPER)
    return _block_mean(fine, shape)


def shade(coverage, levels) -> np.ndarray:
    """Grey levels (float): `levels[0]` where covered, `levels[1]` where not."""
    obj, bg = levels
    return bg + (obj - bg) * np.asarray(coverage, float)


def finish(grey, entry: dict, rng) -> np.ndarray:
    """Blur, noise, round and clip to uint8; `mode` "RGB" tints the light background."""
    g = np.asarray(grey, float)
    if entry["blur"] > 0:
        g = gaussian_filter(g, entry["blur"], mode="nearest")
    if entry["noise"] > 0:
        g = g + rng.normal(0.0, entry["noise"], g.shape)
    if entry["mode"] == "RGB":
        g = g[..., None] * np.asarray(RGB_TINT)
    return np.clip(np.round(g), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- pyvista


def drape_meshes(hem_cm):
    """The loft from the disc edge (height 0) to the hem (height `-DROP`) and the disc top,
    as pyvista meshes; `hem_cm` `(M, 2)`, closed, counter-clockwise, in the world frame."""
    import pyvista as pv

    m = len(hem_cm)
    ang = np.unwrap(np.arctan2(hem_cm[:, 1], hem_cm[:, 0]))
    edge = DISC_RADIUS * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    t = np.linspace(0.0, 1.0, RINGS)
    xy = edge[None] + t[:, None, None] * (hem_cm - edge)[None]        # (RINGS, M, 2)
    z = -DROP * t ** 1.5
    verts = np.concatenate([xy, np.broadcast_to(z[:, None, None], (RINGS, m, 1))], axis=2)
    r, c = np.meshgrid(np.arange(RINGS - 1), np.arange(m), indexing="ij")
    a, b = r * m + c, r * m + (c + 1) % m
    quads = np.stack([np.full(a.size, 4), a.ravel(), b.ravel(), (b + m).ravel(), (a + m).ravel()], 1)
    loft = pv.PolyData(verts.reshape(-1, 3), faces=quads.ravel())
    k = 256
    th = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    rim = np.stack([DISC_RADIUS * np.cos(th), DISC_RADIUS * np.sin(th), np.zeros(k)], 1)
    disc = pv.PolyData(np.vstack([[0.0, 0.0, 0.0], rim]),
                       faces=np.stack([np.full(k, 3), np.zeros(k, int), 1 + np.arange(k),
                                       1 + (np.arange(k) + 1) % k], 1).ravel())
    return loft, disc


def render_from_above(entry: dict, dense_cm) -> np.ndarray:
    """Grey levels (float, `SIZE`²) of the drape seen from straight above: parallel
    projection, `SUPER`·`SIZE` pixels averaged down, white background."""
    from fitkoch._render import _pyvista

    pv = _pyvista()
    hem = rotate(dense_cm[::4], entry["rotation"])
    loft, disc = drape_meshes(hem)
    big = SIZE * SUPER
    plotter = pv.Plotter(off_screen=True, window_size=[big, big])
    plotter.set_background("white")
    opts = dict(color=CLOTH_RGB, smooth_shading=True, ambient=0.15, diffuse=0.85,
                specular=0.1, specular_power=15)
    plotter.add_mesh(loft, **opts)
    plotter.add_mesh(disc, **opts)
    plotter.enable_parallel_projection()
    s = entry["scale_cm_per_px"]
    ox, oy = entry["origin_px"]
    # world (X, Y) -> pixel (ox + X/s, oy - Y/s); the view centre is pixel ((SIZE-1)/2)².
    fx, fy = ((SIZE - 1) / 2 - ox) * s, (oy - (SIZE - 1) / 2) * s
    plotter.camera.position = (fx, fy, 100.0)
    plotter.camera.focal_point = (fx, fy, 0.0)
    plotter.camera.up = (0.0, 1.0, 0.0)
    plotter.camera.parallel_scale = 0.5 * SIZE * s
    plotter.camera.clipping_range = (50.0, 150.0)
    img = plotter.screenshot(None, return_img=True, window_size=[big, big])
    plotter.close()
    rgb = np.asarray(img[..., :3], dtype=np.float64)
    grey = rgb @ np.array([0.299, 0.587, 0.114])
    return _block_mean(grey, (SIZE, SIZE))


# --------------------------------------------------------------------------- files


def save(img: np.ndarray, path: Path, entry: dict):
    im = Image.fromarray(img, mode=entry["mode"])
    if entry["format"] == "jpg":
        im.save(path, format="JPEG", quality=entry["quality"])
    else:
        im.save(path, format="PNG")


def write_truth(path: Path, px):
    """CSV `x,y` (pixels, 4 decimals: 1e-4 px, about 1e-5 cm)."""
    with open(path, "w", newline="") as fh:
        fh.write("x,y\n")
        np.savetxt(fh, np.asarray(px, float), delimiter=",", fmt="%.4f")


def truth_name(entry: dict) -> str:
    return f"truth/{Path(entry['file']).stem}.csv"


def generate(entry: dict):
    """The image (uint8), the truth (pixels) and the standard draws of one entry, its seed as
    given. **Raises:** `fitkoch.InterferenceError`; `ValueError` when the curve leaves the
    image (or the render does not match the hem)."""
    dense_cm, draws = model_curve(entry)
    dense_px = to_pixels(dense_cm, entry)
    shape = tuple(entry["shape"])
    if not fits(dense_px, shape):
        raise ValueError(f"{entry['file']}: the hem comes within {MARGIN} px of the border")
    rng = np.random.default_rng(entry["seed"])
    if entry["kind"] == "line":
        grey = shade(line_coverage([dense_px], shape, entry["width_px"]), entry["levels"])
    elif entry["render"] == "raster":
        grey = shade(fill_coverage([dense_px], shape), entry["levels"])
    else:
        grey = render_from_above(entry, dense_cm)
        check_render(grey, dense_px, entry)
    return finish(grey, entry, rng), truth_points(dense_px), draws


def check_render(grey, hem_px, entry):
    """The render's silhouette (grey below 200) must match the filled hem: the same area
    within 1 % and the same centroid within 0.25 px (this checks the camera and the scale)."""
    mask = grey < 200.0
    cover = fill_coverage([hem_px], (SIZE, SIZE))
    rr, cc = np.indices(mask.shape)
    a_r, a_f = mask.sum(), cover.sum()
    cen_r = np.array([(cc * mask).sum(), (rr * mask).sum()]) / a_r
    cen_f = np.array([(cc * cover).sum(), (rr * cover).sum()]) / a_f
    if abs(a_r / a_f - 1) > 0.01 or np.hypot(*(cen_r - cen_f)) > 0.25:
        raise ValueError(f"{entry['file']}: render area {a_r} vs hem {a_f:.1f} px, centroid "
                         f"{cen_r} vs {cen_f}")


def resolve_seed(entry: dict):
    """`generate`, replacing the seed by `seed + SEED_STEP` while the folds interfere or the
    curve leaves the image."""
    entry = dict(entry)
    for _ in range(MAX_SEED_TRIES):
        try:
            return (entry, *generate(entry))
        except fk.InterferenceError:
            entry["seed"] += SEED_STEP
        except ValueError as err:
            if "border" not in str(err):
                raise
            entry["seed"] += SEED_STEP
    raise RuntimeError(f"{entry['file']}: no seed tried gives a usable curve")


def write_entry(entry: dict, outdir: Path):
    """Generate one manifest entry with its seed and write its image and truth CSV into
    `outdir` (`outdir/truth/` must exist); returns the standard draws."""
    img, truth, draws = generate(entry)
    save(img, Path(outdir) / entry["file"], entry)
    write_truth(Path(outdir) / truth_name(entry), truth)
    return draws


# --------------------------------------------------------------------------- bad images


def bad_images(outdir: Path) -> list[dict]:
    """Small images with a known problem, into `outdir/bad/`; returns their manifest rows."""
    bad = Path(outdir) / "bad"
    bad.mkdir(parents=True, exist_ok=True)
    rows = []

    def put(name, coverage, kind, problem):
        img = np.clip(np.round(shade(coverage, (0, 255))), 0, 255).astype(np.uint8)
        Image.fromarray(img, mode="L").save(bad / name, format="PNG")
        rows.append({"file": f"bad/{name}", "kind": kind, "problem": problem,
                     "shape": list(img.shape)})

    def circle(cx, cy, r, m=400):
        t = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
        return np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], 1)

    put("blank.png", np.zeros((64, 64)), "any", "no object")
    put("cut_by_border.png", fill_coverage([circle(6.0, 33.0, 20.0)], (64, 64)),
        "silhouette", "cut by the border")
    put("two_blobs.png", fill_coverage([circle(24.0, 32.0, 14.0), circle(71.0, 31.0, 13.0)],
                                       (64, 96)), "silhouette", "two or more objects")
    centre = np.array([48.0, 44.0])
    arms = [np.array([centre, centre + d]) for d in ([0.0, 36.0], [-30.0, -26.0], [30.0, -26.0])]
    put("branching_line.png", line_coverage(arms, (96, 96), 3.0), "line", "branches")
    (bad / "empty.png").write_bytes(b"")
    rows.append({"file": "bad/empty.png", "kind": "any", "problem": "empty", "shape": None})
    return rows


# --------------------------------------------------------------------------- main


def main(outdir=IMAGES) -> dict:
    """Write the images, their truth, the bad images and `outdir/manifest.json`; returns the
    manifest."""
    outdir = Path(outdir)
    (outdir / "truth").mkdir(parents=True, exist_ok=True)
    for old in [*outdir.glob("*.png"), *outdir.glob("*.jpg"), *(outdir / "truth").glob("*.csv")]:
        old.unlink()
    files = []
    for spec in specs():
        entry, img, truth, draws = resolve_seed(spec)
        save(img, outdir / entry["file"], entry)
        write_truth(outdir / truth_name(entry), truth)
        entry["truth"] = truth_name(entry)
        entry["truth_points"] = len(truth)
        entry["standard_draws"] = draws
        files.append(entry)
        print(f"{entry['file']}: n={entry['n']} nodes={entry['nodes']} seed={entry['seed']}")
    doc = {
        "description": "Synthetic hem images of the modified Koch curve with known truth; "
                       "made by data_synthetic/make_images.py (see its docstring).",
        "units": "fabric, radius, chord, k, disc_radius, drop: cm; f, rotation: radians; "
                 "scale_cm_per_px: cm per pixel; origin_px, width_px, blur: pixels; noise, "
                 "levels ([object, background]): grey levels of 0..255; shape: [rows, columns]",
        "pixels": "x = column, y = row, origin at the centre of the top-left pixel",
        "transform": "truth_px = origin_px + (x', -y') / scale_cm_per_px, (x', y') = "
                     "R(rotation) @ c_i, c_i: fitkoch.buckling_curve(params, "
                     "key=jax.random.key(seed), points=..., arclength=True).points (free mode, cm)",
        "files": files,
        "bad": bad_images(outdir),
    }
    (outdir / "manifest.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else IMAGES)
