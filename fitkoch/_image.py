"""From an image to a hem outline (scikit-image), and drape-test metrics of an outline.

The way through: an image file or array -> grey levels in [0, 1] (`read_image`,
`grey_levels`, in `_greys`) -> a threshold (Otsu unless given) -> the object (the class
that does not hold the image border), cleaned by morphology -> its largest component,
checked (no object, cut by the border, two comparable objects) ->

- a **silhouette** (a filled blob: a drape seen from above): its boundary, a closed curve
  traced with sub-pixel `find_contours` on the grey levels at the threshold;
- a **traced line** (a dark line: an open hem drawn over a photo): its skeleton, reduced to
  the longest geodesic path between two ends; side branches up to a few line widths are
  spurs of the skeleton and are dropped, longer ones are an error.

Outlines are in pixel coordinates, `x` = column and `y` = row (the pixel centres at integers,
`(0, 0)` the top-left pixel), the convention of the CLI's `--curve-out`.

`drape_metrics` measures an outline the way a drape test does (nodes from the radius profile
about the outline's centroid, the drape coefficient from its area) without the fitted model.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._boards import on_a_board, on_a_sheet
from ._greys import ImageError, grey_levels, image_levels, read_image
from ._lines import line_pieces, trace_line
from ._pixels import (dilate, edge_width, erode, fill_holes, hull_area, label, otsu,
                      second_tone, smooth_periodic)

__all__ = ["ImageError", "Outline", "IMAGE_SUFFIXES", "read_image", "grey_levels",
           "outline_from_image", "image_outline", "outline_iou", "DrapeMetrics",
           "drape_metrics"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".gif", ".webp")

MIN_AREA = 20          # components smaller than this many pixels are specks
COMPARABLE = 0.25      # a second component this large (relative) makes the object ambiguous
SOLID = 0.5            # a silhouette's solidity is above this; a line's below
THREAD = 2             # a silhouette's protrusions that an opening of this many pixels removes ...
THREAD_AREA = 8        # ... are trimmed where they hold this many pixels (threads, pins)


class Outline(NamedTuple):
    """The outline of an image's object.

    - `points`: `(N, 2)` pixel coordinates (`x` = column, `y` = row); a silhouette's closed
      boundary (the end not repeated), or a line's ordered path from one end to the other.
    - `kind`: `"silhouette"` or `"line"`.
    - `mask`: the object's pixels (filled, for a silhouette), boolean, the image's shape.
    - `threshold`: the grey level that separated the object (0..1).
    - `dark`: whether the object is darker than its background.
    - `trimmed`: a silhouette's pixels left out as thin protrusions (`trim_threads`: a loose
      thread, a pin; 0 when there were none); they are not in `mask`.
    - `edge`: a silhouette's edge width (`_pixels.edge_width`, px: about 2 in a sharp photo,
      more where it is blurred); NaN for a line.
    - `tone`: a silhouette's second tone (`_pixels.second_tone`): `(share, threshold)`, the
      share of its inside of a lighter grey than the rest (a shadow taken in) and a
      threshold that leaves it out; `(0, nan)` for one tone or a line.
    """

    points: np.ndarray
    kind: str
    mask: np.ndarray
    threshold: float
    dark: bool
    trimmed: int = 0
    edge: float = float("nan")
    tone: tuple = (0.0, float("nan"))

    @property
    def closed(self) -> bool:
        return self.kind == "silhouette"


def _components(mask):
    labels = label(mask, connectivity=2)
    areas = np.bincount(labels.ravel())[1:]
    order = np.argsort(areas)[::-1]
    return labels, areas, order


def outline_from_image(image, *, kind: str = "auto", threshold: float | None = None,
                       name: str | None = None) -> Outline:
    """The outline of the object in an image.

    **Arguments:** `image`: a file (`read_image`), grey levels `(rows, cols)` in [0, 1], or
    any array that `grey_levels` reads (8 or 16 bits, colour, alpha: an array as
    `skimage.io.imread` gives it); `kind`, `"auto"` (a
    silhouette when the object is solid, else a line), `"silhouette"` or `"line"`;
    `threshold`, the grey level separating object and background (default Otsu's); `name`,
    how errors call the image (default: the file's path, or "the image").

    **Raises:** `ImageError` when there is no object, a silhouette touches the image border
    (a line may: a photo cropped through the hem is a piece of it),
    two or more comparable objects are found, or a line branches beyond repair."""
    if kind not in ("auto", "silhouette", "line"):
        raise ImageError(f"kind = {kind!r}; valid kinds: auto, silhouette, line")
    grey, name = image_levels(image, name)
    return _outline(grey, kind, threshold, name, board=True)


def _outline(grey, kind: str, threshold, name: str, board: bool) -> Outline:
    """`outline_from_image` of grey levels; `board`: an object on a board framed by the
    other class, or a sheet of its own, may be looked for inside it (`_boards`), once."""
    if float(np.ptp(grey)) < 1e-3:
        raise ImageError(f"{name}: no object: the image is uniform")
    if threshold is None:
        t = otsu(grey)
    else:
        t = float(threshold)
        if not 0 < t < 1:
            raise ImageError(f"threshold = {t:g} is out of range; valid range: 0 < threshold < 1")
    dark_px = grey < t
    border = np.concatenate([dark_px[0], dark_px[-1], dark_px[:, 0], dark_px[:, -1]])
    dark = bool(border.mean() < 0.5)  # the background holds the border
    obj = dark_px if dark else ~dark_px
    if not obj.any() or obj.all():
        raise ImageError(f"{name}: no object at threshold {t:.3f}")
    labels, areas, order = _components(obj)
    order = order[areas[order] >= MIN_AREA]   # specks left out
    if order.size == 0:
        raise ImageError(f"{name}: no object at threshold {t:.3f} (only specks)")
    if order.size > 1 and areas[order[1]] >= COMPARABLE * areas[order[0]]:
        # comparable pieces of one hem line broken by gaps are traced and joined
        pieces = [labels == i + 1 for i in order if areas[i] >= COMPARABLE * areas[order[0]]]
        line = None
        if kind != "silhouette":
            try:
                line = line_pieces(pieces, name)
            except ImageError:
                # A solid blob among them (a drape beside a ruler or a label) is not a piece
                # of a line: its tracing's failure ("the line closes on itself") would blame
                # the wrong thing, and --silhouette would then name the real one.
                if kind == "line" or not any(_solid(p) for p in pieces):
                    raise
        if line is None:
            raise ImageError(f"{name}: two or more comparable objects ({int(areas[order[0]])} "
                             f"and {int(areas[order[1]])} pixels): crop the image to one")
        return Outline(points=line[0], kind="line", mask=line[1], threshold=t, dark=dark)
    main = labels == order[0] + 1
    filled = fill_holes(main)
    if board and not dark and on_a_board(main, filled, MIN_AREA):
        # The board's outside (the frame) at the board's own level, and the board read
        # again: the threshold is then the object's against the board (unless given).
        level = float(np.median(grey[main]))
        return _outline(np.where(filled, grey, level), kind, threshold, name, board=False)
    on_it = on_a_sheet(grey, filled, dark, MIN_AREA) if board and threshold is None else None
    if on_it is not None:   # the same, a sheet of the object's class (read again, Otsu's)
        return _outline(np.where(filled, grey, on_it), kind, None, name, board=False)
    if kind == "auto":
        kind = "silhouette" if _solid(main, filled) else "line"
    if kind == "silhouette":
        # The threads are trimmed before the holes are filled (a thread laid across a
        # valley between two folds closes it off, and the valley would be filled as a
        # hole), and the border is judged after: a thread or a string that runs on to the
        # image's edge does not make the drape "cut by the border".
        body, cut = trim_threads(main)
        if cut.sum() > body.sum():   # mostly thin strokes: its "silhouette" was a speck
            raise ImageError(f"{name}: the object is mostly thin strokes ({int(cut.sum())} of "
                             f"{int(main.sum())} pixels), a line rather than a silhouette: "
                             "give it as a line (--line, kind='line')")
        body = fill_holes(body)
        _require_inside(body, name)
        points = _boundary(grey, body, t, dark, name, cut)
        levels = (float(np.median(grey[body])), float(np.median(grey[~body])))
        return Outline(points=points, kind=kind, mask=body, threshold=t, dark=dark,
                       trimmed=int(cut.sum()), edge=edge_width(grey, points, *levels),
                       tone=second_tone(grey, body, t, dark, levels[0]))
    # A line may run off the image: a photo cropped through the hem is a piece of it, whose
    # ends the open fit places on the model hem (a silhouette cut so is refused above).
    return Outline(points=trace_line(main, name), kind=kind, mask=main, threshold=t, dark=dark)


def _solid(mask, filled=None) -> bool:
    """Whether the object `mask` is a silhouette (a filled blob) rather than a line: its
    holes filled, it covers `SOLID` of its convex hull, and it is `SOLID` of that filled
    area itself."""
    filled = fill_holes(mask) if filled is None else filled
    solid = filled.sum() / max(hull_area(filled), 1.0)
    return bool(solid >= SOLID and mask.sum() >= SOLID * filled.sum())


def _require_inside(mask, name: str) -> None:
    """An `ImageError` where the object `mask` touches the image border (it is cut), naming
    the edges it reaches: a rod or a stand that crosses the photo reaches two. Three or four
    are more often a background that fell below the threshold (a photo lit from one side
    had been called cut), and the message says so."""
    edges = [side for side, row in (("top", mask[0]), ("bottom", mask[-1]),
                                    ("left", mask[:, 0]), ("right", mask[:, -1])) if row.any()]
    if edges:
        where = " and ".join([", ".join(edges[:-1]), edges[-1]] if len(edges) > 1 else edges)
        dim = ("; or part of the background is as dark as the object (uneven light): light "
               "it evenly, or give a --threshold (0..1) between the two" if len(edges) > 2
               else "")
        raise ImageError(f"{name}: the object is cut by the image border (it reaches the "
                         f"{where} edge{'s' if len(edges) > 1 else ''}){dim}")


def image_outline(path, *, kind: str = "auto", threshold: float | None = None) -> Outline:
    """`outline_from_image(read_image(path))`."""
    return outline_from_image(read_image(path), kind=kind, threshold=threshold, name=str(path))


def trim_threads(filled):
    """A silhouette without its thin protrusions: what an opening (`THREAD` erosions, then as
    many dilations) takes from the filled silhouette, beyond its largest part, in pieces of
    at least `THREAD_AREA` pixels: a loose thread or a pin lying across the edge (features
    up to some 4 pixels wide), or a speck joined to the silhouette by one. Single pixels of
    the edge's jaggedness stay. A thread of 25 by 1-2 pixels on a real drape test moved its
    fitted fold count from 16 to 12 or 18 (with a `misfit` warning); fold lobes, some 30
    pixels wide on those photos, are left as they are. **Returns:** `(body, cut)`, boolean
    masks: the silhouette kept (holes filled where a piece was cut) and the pixels left
    out."""
    opened = dilate(erode(filled, THREAD), THREAD) & filled
    labels, areas, order = _components(opened)
    if order.size == 0:            # all of it thin: nothing to tell apart
        return filled, np.zeros_like(filled)
    thin = filled & (labels != order[0] + 1)
    pieces, sizes, _ = _components(thin)
    cut = np.isin(pieces, 1 + np.flatnonzero(sizes >= THREAD_AREA))
    if not cut.any():
        return filled, cut
    return fill_holes(filled & ~cut), cut


def _boundary(grey, filled, t: float, dark: bool, name: str, cut=None) -> np.ndarray:
    """The silhouette's boundary with sub-pixel precision: the iso-line of the grey levels at
    the threshold, with everything away from the object (and its trimmed pixels, `cut`) set
    to background and its holes to object, so that the one closed contour left is the
    object's outer boundary."""
    import skimage.measure

    near = dilate(filled, 2)
    if cut is not None:
        near &= ~cut
    inside, outside = (0.0, 1.0) if dark else (1.0, 0.0)
    g = np.where(near, grey, outside)
    g = np.where(filled & ((grey >= t) if dark else (grey < t)), inside, g)  # holes: object
    g = np.pad(g, 1, constant_values=outside)
    contours = [c for c in skimage.measure.find_contours(g, t)
                if len(c) > 8 and np.allclose(c[0], c[-1])]
    if not contours:
        raise ImageError(f"{name}: the silhouette has no closed boundary")
    areas = [abs(_shoelace(c[:, 1], c[:, 0])) for c in contours]
    c = contours[int(np.argmax(areas))][:-1] - 1.0   # drop the repeated end and the padding
    return np.stack([c[:, 1], c[:, 0]], axis=1)


def _shoelace(x, y) -> float:
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def outline_iou(curve, mask) -> float:
    """Intersection over union of the filled closed `curve` (pixel coordinates, `x` = column,
    `y` = row) and the boolean `mask`, both on the mask's pixel grid (`_fill_polygon`)."""
    c = np.asarray(curve, dtype=float)
    filled = _fill_polygon(mask.shape, c[:, 1], c[:, 0])
    union = np.logical_or(filled, mask).sum()
    return float(np.logical_and(filled, mask).sum() / union) if union else 0.0


def _fill_polygon(shape, rows, cols) -> np.ndarray:
    """The pixels of an image of `shape` whose centres lie inside the closed polygon with
    vertices `(rows, cols)` (even–odd rule): the pixels of `skimage.draw.polygon2mask`
    (which also counts a centre that lies exactly on an edge), found by scan lines. skimage
    tests every pixel of the bounding box against every edge, some 0.17 s for a 256² drape
    outline of 800 vertices (a third of its fit); a scan line crosses few edges, and this
    takes a few milliseconds."""
    r0, c0 = np.asarray(rows, float), np.asarray(cols, float)
    r1, c1 = np.roll(r0, -1), np.roll(c0, -1)
    out = np.zeros(shape, bool)
    lines = np.arange(max(0, int(np.ceil(r0.min()))), min(shape[0], int(np.floor(r0.max())) + 1))
    if lines.size == 0:
        return out
    y = lines[:, None].astype(float)
    # Each edge crosses the scan lines in [min, max) of its rows (half-open: a vertex on a
    # line counts once; a horizontal edge never).
    crosses = (np.minimum(r0, r1) <= y) & (y < np.maximum(r0, r1))
    t = (y - r0) / np.where(r1 != r0, r1 - r0, 1.0)
    x = np.where(crosses, c0 + t * (c1 - c0), np.inf)
    x.sort(axis=1)
    centres = np.arange(shape[1], dtype=float)
    for i, row in enumerate(lines):
        xs = x[i][np.isfinite(x[i])]
        out[row] = np.searchsorted(xs, centres, side="right") % 2 == 1
    return out


# ------------------------------------------------------------------ drape metrics


class DrapeMetrics(NamedTuple):
    """Drape-test measures of a closed outline (see `drape_metrics`).

    Angles are in degrees, counter-clockwise from the +x axis as the image is displayed
    (`y` pointing down); lengths and areas are in the outline's units (`units`)."""

    nodes: int
    node_angles: list
    node_amplitudes: list
    node_spacing_cv: float
    mean_radius: float
    area: float
    drape_coefficient: float | None
    units: str
    perimeter: float = float("nan")

    def as_dict(self) -> dict:
        d = self._asdict()
        d["node_angles"] = [round(a, 2) for a in self.node_angles]
        d["node_amplitudes"] = [round(a, 4) for a in self.node_amplitudes]
        return d


PROFILE_BINS = 360
PROMINENCE = 0.2     # a node rises above its troughs by this fraction of the largest rise ...
MIN_RISE = 0.01      # ... and by at least this fraction of the mean radius


def radius_profile(points, centre=None, bins: int = PROFILE_BINS):
    """The outline's radius about `centre` (default: its centroid) in `bins` angle bins: the
    largest radius in each (the shadow's edge), gaps filled periodically, lightly smoothed.
    Angles counter-clockwise as displayed (image `y` down). **Returns:** `(angles, radius,
    centre)`, angles in radians at the bins' centres."""
    p = np.asarray(points, dtype=float)
    if centre is None:
        centre = _centroid(p)
    # Dense along the outline, so every bin is hit.
    seg = np.linalg.norm(np.roll(p, -1, 0) - p, axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    u = np.linspace(0, s[-1], 8 * bins, endpoint=False)
    loop = np.vstack([p, p[:1]])
    q = np.stack([np.interp(u, s, loop[:, 0]), np.interp(u, s, loop[:, 1])], axis=1) - centre
    ang = np.mod(np.arctan2(-q[:, 1], q[:, 0]), 2 * np.pi)
    r = np.linalg.norm(q, axis=1)
    idx = np.minimum((ang / (2 * np.pi) * bins).astype(int), bins - 1)
    prof = np.full(bins, -np.inf)
    np.maximum.at(prof, idx, r)
    have = np.isfinite(prof)
    centres = (np.arange(bins) + 0.5) * 2 * np.pi / bins
    prof = np.interp(centres, centres[have], prof[have], period=2 * np.pi)
    return centres, smooth_periodic(prof, 1.5), centre


def _centroid(p):
    x, y = p[:, 0], p[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = cross.sum() / 2
    if abs(a) < 1e-12:
        return p.mean(0)
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * a)


def peak_prominences(x):
    """The local maxima of the 1-D array `x` and their prominences, as
    `scipy.signal.find_peaks(x, prominence=0)` finds them (a flat peak at its middle, rounded
    down; the ends are no peaks), without importing `scipy.signal` (over a second of a
    one-photo command's start). **Returns:** `(peaks, prominences, left_bases, right_bases)`,
    each `(P,)`: a peak's prominence is its height above the higher of the lowest points
    between it and the nearest higher point on either side (or the array's end)."""
    x = np.asarray(x, dtype=float)
    rising = np.flatnonzero(x[1:-1] > x[:-2]) + 1            # x[i - 1] < x[i]
    peaks, i = [], 0
    for r in rising:
        if r < i:
            continue
        ahead = r + 1
        while ahead < x.size - 1 and x[ahead] == x[r]:
            ahead += 1
        if ahead < x.size and x[ahead] < x[r]:
            peaks.append((r + ahead - 1) // 2)
        i = ahead
    peaks = np.asarray(peaks, dtype=int)
    prom = np.empty(peaks.size)
    left, right = np.empty(peaks.size, dtype=int), np.empty(peaks.size, dtype=int)
    for j, pk in enumerate(peaks):
        higher = np.flatnonzero(x[:pk] > x[pk])
        lo = higher[-1] + 1 if higher.size else 0
        seg = x[lo:pk + 1]
        left[j] = lo + seg.size - 1 - int(np.argmin(seg[::-1]))   # the nearest lowest point
        higher = np.flatnonzero(x[pk + 1:] > x[pk])
        hi = pk + 1 + higher[0] if higher.size else x.size
        seg = x[pk:hi]
        right[j] = pk + int(np.argmin(seg))
        prom[j] = x[pk] - max(x[left[j]], x[right[j]])
    return peaks, prom, left, right


def _angle_order(points) -> np.ndarray:
    """The order of unordered points (a scanner's, shuffled) round a closed outline: by
    their angle about their centroid. `prepare_closed_target`'s loop and `_nodes_of`'s
    count both take it, so that the fit and the node rule see one outline."""
    d = points - points.mean(axis=0)
    return np.argsort(np.arctan2(d[:, 1], d[:, 0]))


def _nodes_of(points, ordered: bool = True) -> int | None:
    """The drape-test node count of a closed outline's points (`drape_metrics`), or None
    where there are too few points to count them. Points not `ordered` round the outline
    are put in `_angle_order` first: taken in the order given, every unordered outline of
    `data_synthetic/` showed other nodes than its folds, and its fits warned `nodes`."""
    points = np.asarray(points, dtype=float)
    if not ordered:
        points = points[_angle_order(points)]
    try:
        return drape_metrics(points).nodes
    except ValueError:
        return None


def drape_metrics(points, *, scale: float | None = None, specimen_diameter: float = 30.0,
                  disc_diameter: float = 18.0) -> DrapeMetrics:
    """Drape-test measures of a closed outline (a silhouette's boundary), from the outline
    itself, not from a fitted model.

    - `nodes`, `node_angles`: the peaks of the radius profile about the outline's centroid
      that rise above both neighbouring troughs by at least `PROMINENCE` of the largest such
      rise and `MIN_RISE` of the mean radius (the peak prominence, periodic);
    - `node_amplitudes`: each node's radius minus the mean of its two troughs;
    - `node_spacing_cv`: the coefficient of variation of the angles between neighbouring
      nodes (0: evenly spaced);
    - `perimeter`: the outline's length (the hem seen from above: 0.90-0.97 of the
      specimen's circumference on real drape tests, `drape_warnings`);
    - `area`: the area inside the outline; `drape_coefficient`
      `DC = (A_shadow − A_disc) / (A_specimen − A_disc)` when `scale` (cm per outline unit)
      is known, else `None`.

    **Arguments:** `points` `(N, 2)`; `scale`, cm per unit of `points` (pixels, say), or
    `None`; the specimen's and the support disc's diameters (cm). A coefficient outside
    [0, 1] (a wrong scale or diameter, half an outline) is returned as it is:
    `drape_warnings` says so."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 8 or not np.all(np.isfinite(p)):
        raise ValueError("drape metrics need a closed outline of at least 8 finite points (N, 2)")
    if scale is not None and not scale > 0:
        raise ValueError(f"scale = {scale:g} must be > 0 (cm per pixel)")
    if not 0 < disc_diameter < specimen_diameter:
        raise ValueError(f"the disc diameter ({disc_diameter:g} cm) must be > 0 and below the "
                         f"specimen's ({specimen_diameter:g} cm)")
    ang, prof, _ = radius_profile(p)
    bins = prof.size
    tiled = np.concatenate([prof, prof, prof])
    peaks, prom, left, right = peak_prominences(tiled)
    mid = (peaks >= bins) & (peaks < 2 * bins)
    peaks, prom, left, right = peaks[mid], prom[mid], left[mid], right[mid]
    keep = np.zeros(peaks.size, bool)
    if peaks.size:
        keep = (prom >= PROMINENCE * prom.max()) & (prom >= MIN_RISE * prof.mean())
    peaks, left, right = peaks[keep], left[keep], right[keep]
    # Troughs between neighbouring nodes: the profile's minimum between them.
    amps = []
    for i, pk in enumerate(peaks):
        prev = peaks[i - 1] - (bins if i == 0 else 0)
        nxt = peaks[(i + 1) % peaks.size] + (bins if i == peaks.size - 1 else 0)
        lo_l = tiled[prev:pk + 1].min() if peaks.size > 1 else tiled[left[i]]
        lo_r = tiled[pk:nxt + 1].min() if peaks.size > 1 else tiled[right[i]]
        amps.append(float(tiled[pk] - 0.5 * (lo_l + lo_r)))
    angles = np.degrees(ang[peaks - bins])
    if peaks.size >= 2:
        gaps = np.diff(np.concatenate([angles, angles[:1] + 360.0]))
        cv = float(np.std(gaps) / np.mean(gaps))
    else:
        cv = float("nan")
    area = abs(_shoelace(p[:, 0], p[:, 1]))
    from ._spline import _seg_lengths
    dc = None
    unit = 1.0 if scale is None else float(scale)
    if scale is not None:
        a_disc = math.pi * disc_diameter**2 / 4
        a_spec = math.pi * specimen_diameter**2 / 4
        dc = (area * unit**2 - a_disc) / (a_spec - a_disc)
    return DrapeMetrics(nodes=int(peaks.size), node_angles=[float(a) for a in angles],
                        node_amplitudes=[a * unit for a in amps], node_spacing_cv=cv,
                        mean_radius=float(prof.mean()) * unit, area=area * unit**2,
                        drape_coefficient=dc, units="cm" if scale is not None else "px",
                        perimeter=float(_seg_lengths(p, True, np).sum()) * unit)
