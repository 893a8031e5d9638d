"""An image fitted: its outline found, thinned, fitted (a silhouette by the closed model with
the drape-test node rule, a traced line by the open model), and compared with the image
(`fit_image`). The command line's `fitkoch fit IMAGE` is this function plus its output."""

from __future__ import annotations

import dataclasses
import warnings
from typing import NamedTuple

import numpy as np

from .._photo_warnings import blur_warnings, drape_warnings, shadow_warnings
from .._image import DrapeMetrics, Outline, drape_metrics, outline_from_image, outline_iou
from .._params import ParameterError
from .batch import _require_x64
from .fits import fit_closed, fit_hem
from .report import FitResult
from .search import _check_n
from .targets import thinned

# Outlines of images are dense and smooth: a nearest-point fit is called settled when 25 steps
# lower its cost by less than 1 % (on 20 real drape tests: the same median IoU as the default
# 50 steps and 0.1 %, in 30 % less time), within the library's 200 steps.
IMAGE_FIT = dict(settle=(25, 1e-2), max_steps=200)
IMAGE_COUNT = "nodes"   # the fold-count rule of silhouettes (`fit_closed`'s `count`)


class ImageFit(NamedTuple):
    """An image's fit (`fit_image`).

    - `result`: the `FitResult`, in cm when a scale was given, else in pixels;
    - `outline`: the image's `Outline` (pixels; its `mask` for a silhouette);
    - `kept`: the indices of the outline's points that were fitted (`None`: all of them;
      `MAX_POINTS` at most);
    - `metrics`: a silhouette's `DrapeMetrics` from the outline itself (else `None`);
    - `curve_px`: the fitted curve in the image's pixels (`x` = column, `y` = row);
    - `iou`: a silhouette's intersection over union of the fitted curve with the mask;
    - `units`: `"cm"` or `"px"`; `scale`: cm per pixel (or `None`)."""

    result: FitResult
    outline: Outline
    kept: np.ndarray | None
    metrics: DrapeMetrics | None
    curve_px: np.ndarray
    iou: float | None
    units: str
    scale: float | None


def image_fold_range(nodes: int) -> tuple:
    """The fold counts searched for a silhouette whose outline has `nodes` nodes: two nodes
    either side (even counts, at least 4 and up to at least 8)."""
    return max(4, 2 * nodes - 4), max(8, 2 * nodes + 4)


def _range(given, default, least: int) -> tuple:
    """`n_range` with its `None` ends filled from `default`, `lo >= least`, `hi >= lo`. A
    high end given below the default's low end takes the low end down to `least` (the
    user's bound rules: `--n-max 8` on a photo whose own range starts at 10 had been
    refused as "n_range = (10, 8)", a range the user never gave)."""
    lo, hi = (None, None) if given is None else given
    if lo is None:
        lo = default[0] if hi is None or hi >= default[0] else least
    hi = max(lo, default[1]) if hi is None else hi
    return max(least, lo), hi


def fit_image(image, *, scale: float | None = None, kind: str = "auto",
              threshold: float | None = None, n: int | None = None, fabric=None,
              n_range: tuple | None = None, prior: float | str = 0.05,
              count: str = IMAGE_COUNT, whole: bool = False, robust: bool = True,
              solver: str = "lm", specimen_diameter: float = 30.0,
              disc_diameter: float = 18.0, name: str | None = None,
              settle=IMAGE_FIT["settle"], max_steps: int = IMAGE_FIT["max_steps"]) -> ImageFit:
    """Fit the modified Koch model to the outline in an image.

    **Arguments:**

    - `image`: a file (PNG, JPEG, TIFF, BMP, GIF, WebP; `read_image`) or an image array
      (grey levels `(rows, cols)` in [0, 1], or 8 or 16 bits, colour, alpha: `grey_levels`;
      numpy, JAX or nested lists).
    - `scale`: cm per pixel; the fit is then in cm (else in pixels).
    - `kind`, `threshold`: as in `outline_from_image` (a silhouette, a traced line, or
      `"auto"`).
    - `n`, `fabric`, `prior`, `solver`, `robust`: as in `fit_closed` / `fit_hem`.
    - `n_range`: `(lo, hi)`, the fold counts searched, either end `None` for its default: a
      silhouette's `image_fold_range` of the outline's own node count (at least 4), a
      line's 2..24 (`hi` at least `lo`).
    - `count`: a silhouette's fold-count rule (`fit_closed`): `"nodes"` (default, a fold a
      drape-test node) or `"bic"`.
    - `whole`: a line is the whole hem, its ends held (`fit_hem`). A silhouette has no
      ends: there `whole=True` is not used, with a `UserWarning` that says so.
    - `specimen_diameter`, `disc_diameter`: the drape test's, for the drape coefficient
      (cm).
    - `settle`, `max_steps`: as in `fit_hem`; an image's defaults are `IMAGE_FIT`'s (a
      looser stop than a hem's: `benchmarks/settle_real.py` measures what it moves).

    **Returns:** an `ImageFit`. Raises `ImageError` for an unreadable file or an image with
    no outline, `ParameterError` for bad options."""
    _require_x64("fit_image")
    if scale is not None:
        if isinstance(scale, bool) or not isinstance(scale, (int, float, np.number)):
            raise ParameterError(f"scale = {scale!r} must be a number (cm per pixel)")
        if not (np.isfinite(scale) and scale > 0):
            raise ParameterError(f"scale = {scale!r} must be finite and > 0 (cm per pixel)")
        scale = float(scale)
    outline = outline_from_image(image, kind=kind, threshold=threshold, name=name)
    unit = 1.0 if scale is None else float(scale)
    fitted, kept = thinned(outline.points)
    points = fitted * unit
    metrics = None
    if outline.closed:
        if n is not None:
            try:
                _check_n(n, closed=True)
            except ParameterError:
                raise ParameterError(f"n = {n!r}: the image's outline is a closed "
                                     "silhouette, whose fold count is an even integer >= 4 "
                                     "(twice its nodes)") from None
        if whole:
            warnings.warn("whole=True not used: the image's outline is a closed silhouette, "
                          "which has no ends", UserWarning, stacklevel=2)
        metrics = drape_metrics(outline.points, scale=scale,
                                specimen_diameter=specimen_diameter,
                                disc_diameter=disc_diameter)
        result = fit_closed(points, n=n, fabric=fabric, ordered=True,
                            n_range=_range(n_range, image_fold_range(metrics.nodes), 4),
                            solver=solver, count=count, prior=prior, robust=robust,
                            settle=settle, max_steps=max_steps)
    else:
        result = fit_hem(points, n=n, fabric=fabric, ordered=True,
                         n_range=_range(n_range, (2, 24), 2), solver=solver,
                         prior=prior, whole=whole, robust=robust, settle=settle,
                         max_steps=max_steps)
    if metrics is not None:
        result = dataclasses.replace(result, warnings=result.warnings + drape_warnings(
            metrics, specimen_diameter=specimen_diameter, disc_diameter=disc_diameter)
            + blur_warnings(outline.edge, outline.points, result.n)
            + shadow_warnings(outline.tone))
    curve_px = np.asarray(result.curve) / unit
    iou = outline_iou(curve_px, outline.mask) if outline.closed else None
    return ImageFit(result=result, outline=outline, kept=kept, metrics=metrics,
                    curve_px=curve_px, iou=iou, units="px" if scale is None else "cm",
                    scale=scale)
