"""A fit drawn for reading: the target with the fitted curve (on its image, for an image fit),
and beside it the signed residuals along the curve, the outliers marked, the warnings in the
title (`plot_fit`); `save_figure` writes it whole or not at all. matplotlib is imported
inside the functions, so `import fitkoch` stays light."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_fit", "save_figure"]


def _parts(fit, points):
    """`(result, fitted points in the fit's units, the same in the drawing's frame, the
    fitted curve in the drawing's frame, closed, image fit or None)` of a `FitResult` with
    its `points`, or of an `ImageFit` (drawn in the image's pixels)."""
    if hasattr(fit, "result") and hasattr(fit, "outline"):          # an ImageFit
        px = fit.outline.points if fit.kept is None else fit.outline.points[fit.kept]
        unit = 1.0 if fit.scale is None else float(fit.scale)
        return fit.result, px * unit, px, np.asarray(fit.curve_px), fit.outline.closed, fit
    if points is None:
        raise ValueError("plot_fit needs the target's points with a FitResult")
    pts = np.asarray(points, dtype=float)
    closed = bool(np.isfinite(fit.radius))
    return fit, pts, pts, np.asarray(fit.curve), closed, None


def plot_fit(fit, points=None, *, image=None, title: str | None = None):
    """A figure of a fit: left, the target's points (or the image with its outline) and the
    fitted curve, the outliers marked; right, each point's signed distance to the fitted
    curve against its position along it (`fitkoch.residuals_along`): noise scatters about
    zero, a misfit shows as a wave.

    **Arguments:** `fit`, a `FitResult` (then `points`, the target it was fitted to, in the
    same units) or an `ImageFit` (`image`: the grey image to draw under it; a silhouette's
    nodes are drawn from its drape metrics); `title`, the first line of the title (the
    rest says `n`, rms and the warnings' codes).

    **Returns:** the matplotlib figure (close it, or `save_figure` it)."""
    import matplotlib.pyplot as plt

    from ._diagnose import residuals_along

    result, pts, drawn, curve, closed, image_fit = _parts(fit, points)
    res = residuals_along(result, pts, closed=closed)
    outliers = np.asarray(result.outliers, dtype=int)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.4),
                                      gridspec_kw=dict(width_ratios=(1.0, 1.3)))
    if image is not None:
        left.imshow(image, cmap="gray", vmin=0, vmax=1)
    loop = np.vstack([drawn, drawn[:1]]) if closed else drawn
    left.plot(loop[:, 0], loop[:, 1], "-" if image is not None else ".", lw=1.0, ms=2.5,
              color="C0" if image is not None else "0.45", label="target")
    left.plot(curve[:, 0], curve[:, 1], "--" if image is not None else "-", lw=1.2,
              color="C3", label="fit")
    if outliers.size:
        left.plot(drawn[outliers, 0], drawn[outliers, 1], "x", color="C1", ms=5,
                  label=f"outliers ({outliers.size})")
    if image_fit is not None and image_fit.metrics is not None:
        _nodes(left, image_fit, image)
    if image is None:
        left.set_aspect("equal")
    else:
        left.set_axis_off()
    left.legend(fontsize="small", loc="lower right")
    order = res.order
    right.plot(res.position[order], res.residual[order], "-", lw=0.8, color="C0")
    if outliers.size:
        right.plot(res.position[outliers], res.residual[outliers], "x", color="C1", ms=5)
    right.axhline(0.0, color="0.3", lw=0.6)
    units = image_fit.units if image_fit is not None else "target units"
    right.set_xlabel(f"position along the fitted curve ({units})")
    right.set_ylabel(f"signed residual ({units})")
    codes = [w.split(":", 1)[0] for w in result.warnings]
    head = title or ("fit" if image_fit is None else "image fit")
    fig.suptitle(f"{head}: n = {result.n}, rms = {result.rms:.3g} {units}"
                 + (f"\nwarnings: {', '.join(codes)}" if codes else "\nno warnings"),
                 fontsize="small")
    fig.tight_layout()
    return fig


def _nodes(ax, image_fit, image) -> None:
    """A silhouette's drape-test nodes (from its outline): rays from the outline's centre."""
    from ._image import radius_profile

    _, _, centre = radius_profile(image_fit.outline.points)
    reach = 0.5 * max(image.shape) if image is not None else 0.5 * float(
        np.ptp(image_fit.outline.points, axis=0).max())
    for i, a in enumerate(np.radians(image_fit.metrics.node_angles)):
        d = np.array([np.cos(a), -np.sin(a)])
        end = centre + reach * d
        ax.plot([centre[0], end[0]], [centre[1], end[1]], ":", lw=0.8, color="C2")
        ax.text(*(centre + 0.8 * reach * d), str(i + 1), color="C2", fontsize=8,
                ha="center", va="center")


def save_figure(fig, path) -> None:
    """Save `fig` as a PNG at `path` and close it, whole or not at all (a temporary file
    renamed into place, `fitkoch._io.atomic_path`)."""
    import matplotlib.pyplot as plt

    from ._io import atomic_path

    try:
        with atomic_path(Path(path)) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
