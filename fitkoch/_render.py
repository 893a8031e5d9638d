"""Rendering: pyvista off-screen renders of the cloth and matplotlib plots of curves.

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
           "check_texture"]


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
    """A check (gingham-like) texture image, `(squares·pixels, squares·pixels, 3)` uint8."""
    i = np.arange(squares * pixels) // pixels
    board = (i[:, None] + i[None, :]) % 2
    c = np.asarray(colors, dtype=np.uint8)
    return c[board]


def _finish(plotter, path, window_size):
    img = plotter.screenshot(None, return_img=True, window_size=window_size)
    plotter.close()
    if path is not None:
        from matplotlib.image import imsave

        path = Path(path)
        if path.parent != Path("") and not path.parent.is_dir():
            raise FileNotFoundError(f"{path.parent}: no such folder")
        imsave(path, img)
    return img


def render_mesh(meshes, path=None, *, window_size=(1024, 768), camera=None, background="white"):
    """Render `(ClothMesh, options)` pairs off-screen; returns the image `(H, W, 3)` uint8 and
    writes it as PNG when `path` is given. `options` are `pyvista.Plotter.add_mesh` keywords;
    a `texture` given as an array becomes a repeating `pyvista.Texture`."""
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    plotter.set_background(background)
    for mesh, opts in meshes:
        opts = dict(opts)
        tex = opts.pop("texture", None)
        if tex is not None:
            tex = pv.Texture(np.asarray(tex))
            tex.repeat = True
            tex.interpolate = True
            opts["texture"] = tex
        plotter.add_mesh(to_pyvista(mesh), smooth_shading=True, **opts)
    if camera is not None:
        plotter.camera_position = camera
    plotter.enable_anti_aliasing("ssaa")
    return _finish(plotter, path, window_size)


def render_curtain(mesh, path=None, *, window_size=(1024, 768), color="#9c2f3f"):
    """The curtain (Fig. 8), lit from the front left, seen from the front and a little above."""
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(0), v.max(0)
    c = 0.5 * (lo + hi)
    span = float(np.max(hi - lo))
    cam = [(c[0] - 0.45 * span, c[1] - 1.9 * span, c[2] + 0.35 * span), tuple(c), (0, 0, 1)]
    return render_mesh([(mesh, dict(color=color, specular=0.25, specular_power=20,
                                    ambient=0.15, diffuse=0.85))],
                       path, window_size=window_size, camera=cam)


def render_skirt(mesh, form=None, path=None, *, window_size=(900, 900), texture=None):
    """The skirt with a check texture (Fig. 9), on the dress form when `form` is given."""
    tex = check_texture() if texture is None else texture
    items = [(mesh, dict(texture=tex, specular=0.15, ambient=0.2))]
    if form is not None:
        items.append((form, dict(color="#d8c8b0", specular=0.1, ambient=0.2)))
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(0), v.max(0)
    if form is not None:
        fv = np.asarray(form.vertices)
        lo, hi = np.minimum(lo, fv.min(0)), np.maximum(hi, fv.max(0))
    c = 0.5 * (lo + hi)
    span = float(np.max(hi - lo))
    cam = [(c[0] + 1.6 * span, c[1] - 2.0 * span, c[2] + 1.0 * span), tuple(c), (0, 0, 1)]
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
