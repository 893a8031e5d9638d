"""The pixel operations of an image's outline, in numpy (and scipy's sparse graphs): a
region's labels, holes filled, a dilation and an erosion, the convex hull's area, Otsu's
threshold and a periodic Gaussian smoothing; and a colour image's grey levels along its
colour axis, where brightness barely tells its object from its background.

They stand in for `scipy.ndimage`, `skimage.morphology`, `skimage.filters` and
`skimage.measure.label`, which took some 0.3 s of every photo's start to import (scipy builds
its docstrings at import); each gives what its original gives (tests/test_image.py holds them
against it, and every outline of the 240 real drape tests came out the same).
"""

from __future__ import annotations

import numpy as np


def label(mask, connectivity: int = 2):
    """`skimage.measure.label(mask, connectivity=...)` (whose module imports
    `scipy.ndimage`): the connected regions of a boolean image numbered 1, 2, ... in the
    order a raster scan meets them, 0 the background; `connectivity` 1 joins a pixel's 4
    neighbours, 2 its 8. Found on the rows' runs of pixels: a run joins the runs of the next
    row that it touches, and the runs' graph has few nodes (a silhouette: two a row)."""
    import scipy.sparse
    import scipy.sparse.csgraph

    mask = np.asarray(mask, bool)
    rows, cols = mask.shape
    edges = np.diff(np.pad(mask, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    r, s = np.nonzero(edges == 1)     # each run: its row, first column, column after it
    e = np.nonzero(edges == -1)[1]
    labels = np.zeros(mask.shape, np.int64)
    if r.size == 0:
        return labels
    width, k = cols + 2, connectivity - 1   # runs' keys in raster order; 8-neighbours reach 1 further
    start_key, end_key = r * width + s, r * width + e
    lo = np.searchsorted(end_key, (r + 1) * width + s - k, side="right")
    hi = np.searchsorted(start_key, (r + 1) * width + e + k, side="left")
    count = np.maximum(hi - lo, 0)
    a = np.repeat(np.arange(r.size), count)
    b = np.repeat(lo - np.cumsum(count) + count, count) + np.arange(count.sum())
    graph = scipy.sparse.coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(r.size,) * 2)
    _, comp = scipy.sparse.csgraph.connected_components(graph, directed=False)
    labels[mask] = np.repeat(comp + 1, e - s)   # the runs cover the mask in raster order
    return labels


def fill_holes(mask):
    """`scipy.ndimage.binary_fill_holes(mask)`: the mask with every background region that
    does not reach the border (4-connected, as scipy's default structure) filled."""
    bg = ~mask
    lab = label(bg, connectivity=1)
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    return mask | (bg & ~np.isin(lab, edge))


def dilate(mask, iterations: int):
    """`scipy.ndimage.binary_dilation(mask, iterations=...)`: grown by the 4-neighbourhood
    (scipy's default structure) `iterations` times, nothing beyond the border."""
    d = np.asarray(mask, bool)
    for _ in range(iterations):
        e = d.copy()
        e[1:] |= d[:-1]
        e[:-1] |= d[1:]
        e[:, 1:] |= d[:, :-1]
        e[:, :-1] |= d[:, 1:]
        d = e
    return d


def erode(mask, iterations: int):
    """`scipy.ndimage.binary_erosion(mask, iterations=...)`: shrunk by the 4-neighbourhood
    `iterations` times (pixels beyond the border count as background, scipy's default)."""
    d = np.pad(np.asarray(mask, bool), 1)
    return ~dilate(~d, iterations)[1:-1, 1:-1]


def hull_area(mask) -> float:
    """The area (pixels) of the convex hull of the mask's pixel squares, which is about the
    pixel count of `skimage.morphology.convex_hull_image(mask)`: the hull of each row's
    outermost pixels' corners."""
    import scipy.spatial

    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return 0.0
    sub = mask[rows]
    first = np.argmax(sub, axis=1)
    last = sub.shape[1] - 1 - np.argmax(sub[:, ::-1], axis=1)
    x = np.concatenate([first - 0.5, last + 0.5])
    y = np.concatenate([rows, rows]).astype(float)
    pts = np.concatenate([np.stack([x, y - 0.5], 1), np.stack([x, y + 0.5], 1)])
    try:
        return float(scipy.spatial.ConvexHull(pts).volume)
    except scipy.spatial.QhullError:   # all on one line: no area
        return float(mask.sum())


def otsu(grey, bins: int = 256) -> float:
    """Otsu's threshold, as `skimage.filters.threshold_otsu(grey)` gives it (whose module
    imports `scipy.ndimage`): of 256 equal bins over the grey levels' range, the centre of
    the bin after which a split makes the between-class variance largest."""
    counts, edges = np.histogram(grey, bins=bins, range=(float(grey.min()), float(grey.max())))
    counts = counts.astype(np.float32)   # as scikit-image keeps them: its near-ties, broken alike
    centres = (edges[:-1] + edges[1:]) / 2
    below, above = np.cumsum(counts), np.cumsum(counts[::-1])[::-1]
    mean_below = np.cumsum(counts * centres) / np.maximum(below, 1)
    mean_above = (np.cumsum((counts * centres)[::-1]) / np.maximum(above[::-1], 1))[::-1]
    between = below[:-1] * above[1:] * (mean_below[:-1] - mean_above[1:]) ** 2
    return float(centres[np.argmax(between)])


COLOUR_GAIN = 0.02   # the colour axis is taken where it separates this much better


def separation(grey) -> float:
    """How well Otsu's threshold splits `grey` into two classes: the between-class variance
    over the total (1: two flat levels; for a drape silhouette's 256 px photo, 0.99)."""
    x = np.asarray(grey, float).ravel()
    if not x.var() > 0:
        return 0.0
    low = x <= otsu(x)
    w = low.mean()
    if w in (0.0, 1.0):
        return 0.0
    return float(w * (1 - w) * (x[low].mean() - x[~low].mean()) ** 2 / x.var())


def colour_axis(rgb, grey):
    """The grey levels of a colour image `rgb` (`(rows, cols, 3)`: 8 or 16 bits, or floats
    in [0, 1]): its brightness `grey` as given, or, where the colours' first principal
    axis separates (`separation`) by `COLOUR_GAIN` more, the image along that axis, scaled
    to [0, 1] and turned to rise with the brightness. A red drape on a green table differs little in
    brightness (separation 0.74 against 0.99 along the colour axis): read by brightness its
    drape coefficient came out 3.7 points low and its fit warned `misfit`. Grey and nearly
    grey images (the 240 real drape tests: the same separation both ways) keep their
    brightness, to the bit. The axis and the choice come from a sample of some 40 000
    pixels, so that a large photo is converted to floats whole only where its colour axis
    is taken."""
    import skimage.util   # (grey_levels has imported it already)

    x = np.asarray(rgb).reshape(-1, 3)
    step = max(1, x.shape[0] // 40000)
    sample = skimage.util.img_as_float64(x[::step])
    mean = sample.mean(axis=0)
    axis = np.linalg.svd(sample - mean, full_matrices=False)[2][0]
    along = (sample - mean) @ axis
    g = np.asarray(grey, float)
    if not separation(along) > separation(g.ravel()[::step]) + COLOUR_GAIN:
        return grey
    full = ((skimage.util.img_as_float64(x) - mean) @ axis).reshape(g.shape)
    if np.corrcoef(full.ravel()[::step], g.ravel()[::step])[0, 1] < 0:
        full = -full
    span = float(full.max() - full.min())
    return (full - full.min()) / span if span > 0 else grey


def smooth_periodic(x, sigma: float):
    """`scipy.ndimage.gaussian_filter1d(x, sigma, mode="wrap")`: the same kernel (truncated
    at 4 sigma, normalised), the series taken as periodic."""
    radius = int(4.0 * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    w = np.exp(-0.5 * (offsets / sigma) ** 2)
    w /= w.sum()
    idx = (np.arange(x.size)[None, :] + offsets[:, None]) % x.size
    return np.sum(w[:, None] * np.asarray(x)[idx], axis=0)


EDGE_REACH = 15.0   # px: how far along each normal the edge's grey profile is sampled


def edge_width(grey, points, inside: float, outside: float) -> float:
    """How soft a silhouette's edge is: the median over its boundary `points` (closed, in
    order, `(x, y)` px) of the distance along the normal over which the grey level rises
    from 10 % to 90 % of the way from the object's level `inside` to the background's
    `outside` (bilinear samples every quarter pixel, `EDGE_REACH` px either side). A sharp
    photo's edge takes about 2 px (every real drape test: 1.75-2); a Gaussian blur of
    sigma adds about 2.6 sigma. NaN where no profile crosses both levels."""
    g = np.asarray(grey, float)
    p = np.asarray(points, float)
    tangent = np.roll(p, -1, 0) - np.roll(p, 1, 0)
    normal = np.c_[tangent[:, 1], -tangent[:, 0]]
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    s = np.arange(-EDGE_REACH, EDGE_REACH + 1e-9, 0.25)
    xy = p[:, None, :] + s[None, :, None] * normal[:, None, :]
    x = np.clip(xy[..., 0], 0, g.shape[1] - 1)
    y = np.clip(xy[..., 1], 0, g.shape[0] - 1)
    x0 = np.minimum(np.floor(x).astype(int), g.shape[1] - 2)
    y0 = np.minimum(np.floor(y).astype(int), g.shape[0] - 2)
    fx, fy = x - x0, y - y0
    prof = ((1 - fy) * ((1 - fx) * g[y0, x0] + fx * g[y0, x0 + 1])
            + fy * ((1 - fx) * g[y0 + 1, x0] + fx * g[y0 + 1, x0 + 1]))
    q = (prof - inside) / (outside - inside)
    if np.median(q[:, -1] - q[:, 0]) < 0:   # the normals point into the object
        q = q[:, ::-1]
    low, high = np.argmax(q > 0.1, axis=1), np.argmax(q > 0.9, axis=1)
    rows = np.arange(len(q))
    ok = (q[rows, low] > 0.1) & (q[rows, high] > 0.9) & (high > low)
    return float(np.median(high[ok] - low[ok]) * 0.25) if ok.any() else float("nan")


def second_tone(grey, body, threshold: float, dark: bool,
                inside: float) -> tuple[float, float]:
    """A silhouette's second tone: the share of its inside (`body` eroded by 2 px, clear of
    the anti-aliased edge) whose grey lies between the object's own level (`inside`, its
    median grey) and the threshold, nearer the threshold (a shadow taken into the outline
    is such a band), and a threshold between the object's level and that band's, which
    would leave it out.
    `(0, nan)` where there is none: every real drape test's silhouette is one tone."""
    g = np.asarray(grey, float) if dark else 1.0 - np.asarray(grey, float)
    t = threshold if dark else 1.0 - threshold
    core = erode(body, 2)
    if not core.any():
        return 0.0, float("nan")
    level = inside if dark else 1.0 - inside
    values = g[core]
    band = values[(values > (level + t) / 2) & (values < t)]
    if band.size == 0:
        return 0.0, float("nan")
    cut = (level + float(np.median(band))) / 2
    return band.size / values.size, cut if dark else 1.0 - cut

