"""Rendering: pyvista off-screen renders of the cloth, matplotlib plots of curves, and a fit
drawn for reading (`plot_fit`: the overlay and the residuals along the curve; `save_figure`).

pyvista and matplotlib are imported inside the functions, so `import fitkoch` stays light.
Headless machines render through EGL: when no display is set, `VTK_DEFAULT_OPENGL_WINDOW`
defaults to `vtkEGLRenderWindow` (a value set by the user is kept). VTK crashes the process,
rather than raising, when the EGL/GL libraries are missing, so they are looked for first.
"""

from __future__ import annotations

import ctypes.util
import os
from pathlib import Path

import numpy as np

from ._io import to_pyvista

__all__ = ["RenderError", "render_curtain", "render_skirt", "render_mesh", "plot_curves",
           "check_texture", "plot_fit", "save_figure"]


class RenderError(RuntimeError):
    """Off-screen rendering is not possible on this machine."""


def _pyvista():
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        if os.environ["VTK_DEFAULT_OPENGL_WINDOW"] == "vtkEGLRenderWindow":
            # VTK's EGL window needs libEGL (and Mesa's drivers behind it), not libGL.
            if ctypes.util.find_library("EGL") is None:
                raise RenderError(
                    "headless rendering needs libEGL: on Debian, "
                    "apt-get install libegl1 libgl1-mesa-dri (./dev setup does this)")
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def check_texture(squares: int = 8, pixels: int = 32, colors=((236, 232, 220), (40, 60, 120))):
    """A check (gingham-like) texture image, `(squares·pixels, squares·pixels, 3)` uint8:
    `squares` checks along each side of one repeat."""
    i = np.arange(squares * pixels) // pixels
    board = (i[:, None] + i[None, :]) % 2
    c = np.asarray(colors, dtype=np.uint8)
    return c[board]


def _finish(plotter, path, window_size):
    img = plotter.screenshot(None, return_img=True, window_size=window_size)
    plotter.close()
    if path is not None:
        _save_png(path, img)
    return img


def _save_png(path, img) -> None:
    from matplotlib.image import imsave

    path = Path(path)
    if path.parent != Path("") and not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent}: no such folder")
    imsave(path, img)


def render_mesh(meshes, path=None, *, window_size=(1024, 768), camera=None, background="white"):
    """Render `(ClothMesh, options)` pairs off-screen; returns the image `(H, W, 3)` uint8 and
    writes it as PNG when `path` is given. `options` are `pyvista.Plotter.add_mesh` keywords;
    a `texture` given as an array becomes a repeating `pyvista.Texture`, and `texture_scale`
    (a number) multiplies the mesh's texture coordinates first (one texture repeat spans
    `1/texture_scale` units of `uv`)."""
    from ._io import _require_mesh

    if hasattr(meshes, "vertices"):
        raise TypeError("render_mesh takes (ClothMesh, options) pairs: render_mesh([(mesh, {})])")
    meshes = list(meshes)
    for item in meshes:
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise TypeError("render_mesh takes (ClothMesh, options) pairs, e.g. "
                            f"[(mesh, {{}})]; got a {type(item).__name__}")
        _require_mesh(item[0], "render_mesh")
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    plotter.set_background(background)
    for mesh, opts in meshes:
        opts = dict(opts)
        tex = opts.pop("texture", None)
        scale = opts.pop("texture_scale", None)
        if tex is not None:
            tex = pv.Texture(np.asarray(tex))
            tex.repeat = True
            tex.interpolate = True
            tex.mipmap = True
            opts["texture"] = tex
        poly = to_pyvista(mesh)
        if scale is not None:
            poly.active_texture_coordinates = (
                np.asarray(poly.active_texture_coordinates) * float(scale)).astype(np.float32)
        plotter.add_mesh(poly, smooth_shading=True, **opts)
    if camera is not None:
        plotter.camera_position = camera
    plotter.enable_anti_aliasing("ssaa")
    return _finish(plotter, path, window_size)


def _camera(meshes, direction, fill=1.0):
    """A camera looking at the meshes' bounding box from `direction` (scaled by the box's
    largest side / `fill`), z up."""
    v = np.concatenate([np.asarray(m.vertices) for m in meshes])
    lo, hi = v.min(0), v.max(0)
    c = 0.5 * (lo + hi)
    span = float(np.max(hi - lo)) / fill
    return [tuple(c + span * np.asarray(direction, float)), tuple(c), (0, 0, 1)]


def render_curtain(mesh, path=None, *, window_size=(1024, 768), color="#9c2f3f"):
    """The curtain (Fig. 8), lit from the front left, seen from the front and a little above."""
    cam = _camera([mesh], (-0.5, -1.9, 0.45), fill=0.95)
    return render_mesh([(mesh, dict(color=color, specular=0.25, specular_power=20,
                                    ambient=0.15, diffuse=0.85))],
                       path, window_size=window_size, camera=cam)


SKIRT_STYLES = ("checks", "plain", "both")


def render_skirt(mesh, form=None, path=None, *, window_size=(600, 800), texture=None,
                 texture_checks: int = 8, style: str = "checks", color="#c8ccd4"):
    """The skirt (Fig. 9) on the dress form when `form` is given.

    **Arguments:** `style`: `"checks"`, the check texture mapped in the cloth's own units
    (the skirt's `uv` counts checks, `SkirtParams.check` cm each); `"plain"`, untextured
    (`color`), where the folds' shading shows alone; `"both"`, the two side by side, as the
    paper's Fig. 9 shows them (the image is then twice as wide as `window_size`).
    `texture`: an image to map instead of `check_texture()`, holding `texture_checks`
    checks along each side of one repeat.

    **Returns:** the image `(H, W, 3)` uint8 (written as PNG when `path` is given)."""
    if style not in SKIRT_STYLES:
        raise ValueError(f"style = {style!r}; use one of {', '.join(SKIRT_STYLES)}")
    if style == "both":
        img = np.concatenate([render_skirt(mesh, form, window_size=window_size, texture=texture,
                                           texture_checks=texture_checks, style=s, color=color)
                              for s in ("checks", "plain")], axis=1)
        if path is not None:
            _save_png(path, img)
        return img
    if style == "checks":
        tex = check_texture() if texture is None else texture
        cloth = dict(texture=tex, texture_scale=1.0 / texture_checks, specular=0.15, ambient=0.2)
    else:
        cloth = dict(color=color, specular=0.2, specular_power=15, ambient=0.15, diffuse=0.85)
    items = [(mesh, cloth)]
    if form is not None:
        items.append((form, dict(color="#d8c8b0", specular=0.1, ambient=0.2)))
    cam = _camera([m for m, _ in items], (0.95, -2.1, 0.5), fill=1.15)
    return render_mesh(items, path, window_size=window_size, camera=cam)


def plot_curves(curves, ax=None, *, labels=None, offset=0.0, equal=True, **style):
    """Plot `(N, 2)` curves (a list, or an array `(K, N, 2)`) with matplotlib, one above the
    other when `offset` is given; returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 3))
    for i, c in enumerate(curves):
        c = np.asarray(c)
        ax.plot(c[:, 0], c[:, 1] - i * offset, label=None if labels is None else labels[i], **style)
    if equal:
        ax.set_aspect("equal")
    if labels is not None:
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    return ax


# ------------------------------------------------------------ fits, drawn ----


def _parts(fit, points):
    """`(result, fitted points in the fit's units, the same in the drawing's frame, the
    fitted curve in the drawing's frame, closed, image fit or None)` of a `FitResult` with
    its `points`, or of an `ImageFit` (drawn in the image's pixels)."""
    if hasattr(fit, "result") and hasattr(fit, "outline"):          # an ImageFit
        px = fit.outline.points if fit.kept is None else fit.outline.points[fit.kept]
        unit = 1.0 if fit.scale is None else float(fit.scale)
        return fit.result, px * unit, px, np.asarray(fit.curve_px), fit.outline.closed, fit
    if not all(hasattr(fit, name) for name in ("curve", "radius", "outliers")):
        raise TypeError(f"plot_fit needs a FitResult (with the points) or an ImageFit; got "
                        f"{type(fit).__name__}")
    if points is None:
        raise ValueError("plot_fit needs the target's points with a FitResult")
    from ._params import points_array

    pts = points_array(points, "plot_fit")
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

    from ._along import residuals_along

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
