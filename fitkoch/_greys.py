"""From a file or an array to grey levels in [0, 1] (`read_image`, `grey_levels`), and the
error of an image that gives no usable outline (`ImageError`): what every image of
`fitkoch._image` goes through first."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ._io import is_file_name
from ._pixels import colour_axis

__all__ = ["ImageError", "read_image", "grey_levels"]

ROUNDING = 1e-6   # float levels this far past 0 or 1 are rounding, clipped; further, refused


class ImageError(ValueError):
    """An image that gives no usable outline (unreadable, empty, no object, cut, ambiguous,
    a line that branches)."""


def read_image(path) -> np.ndarray:
    """An image file (PNG, JPEG, TIFF, BMP, GIF or WebP: grey, colour, either with alpha,
    8 or 16 bits, CMYK; of an animated image its first frame; turned upright by its EXIF
    orientation) as grey levels in [0, 1], float64 `(rows, cols)`; an image with alpha is
    composited on white, and a colour image whose object differs from its background more
    in colour than in brightness is read along its colours' first principal axis
    (`_pixels.colour_axis`). A clear `ImageError` for a missing, empty or unreadable file,
    a folder or a symbolic link loop."""
    import imageio.v3 as iio

    from ._io import not_a_file

    p = Path(path)
    if not p.is_file():
        raise ImageError(f"{p}: {not_a_file(p)}")
    if p.stat().st_size == 0:
        raise ImageError(f"{p}: the file is empty")
    try:
        with warnings.catch_warnings():  # the readers warn as they try one plugin after another
            warnings.simplefilter("ignore")
            img = _upright(iio, p)   # the first frame of an animated PNG or GIF
            if img.ndim == 3 and img.shape[-1] == 4 and _mode(iio, p) == "CMYK":
                # a print shop's JPEG: its four channels are ink, not colour and alpha
                img = _upright(iio, p, mode="RGB")
    except Exception as err:  # the imaging plugins raise many kinds  # noqa: BLE001
        raise ImageError(f"{p}: not a readable image ({type(err).__name__})") from None
    return grey_levels(img, str(p))


def _upright(iio, path, **kw) -> np.ndarray:
    """The image's first frame as a viewer shows it: turned by its EXIF orientation, where
    it has one (a phone's photo, stored on its side, had been fitted on its side: its
    node angles off by 90° and its overlay turned)."""
    try:
        return iio.imread(path, index=0, rotate=True, **kw)
    except TypeError:   # a reader without orientations (TIFF's)
        return iio.imread(path, index=0, **kw)


def _mode(iio, path) -> str | None:
    """The colour mode a file's reader names (Pillow's: "RGBA", "CMYK", ...), if any."""
    try:
        return iio.immeta(path, index=0).get("mode")
    except Exception:  # noqa: BLE001  (a plugin without metadata)
        return None


# The first bytes of the image files `read_image` reads (WebP: "RIFF", size, "WEBP").
_MAGIC = (b"\x89PNG", b"\xff\xd8\xff", b"GIF87a", b"GIF89a", b"BM", b"II*\x00", b"MM\x00*")
POINT_SUFFIXES = (".csv", ".txt", ".tsv", ".dat", ".npy", ".npz")


def is_image_file(path) -> bool:
    """Whether the command line takes `path` as an image: its suffix is an image's
    (`IMAGE_SUFFIXES`), or it has none of a point file's and its first bytes are an
    image's (a photo saved without a suffix had been read as a point file: "not a text
    file")."""
    from ._image import IMAGE_SUFFIXES

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return True
    if suffix in POINT_SUFFIXES:
        return False
    try:
        with open(p, "rb") as fh:
            head = fh.read(12)
    except OSError:
        return False
    return head.startswith(_MAGIC) or (head[:4] == b"RIFF" and head[8:12] == b"WEBP")


def image_levels(image, name: str | None = None) -> tuple:
    """`(grey levels, name)` of a file (`read_image`; named by its path unless `name`) or
    of an image array (`grey_levels`; numpy, JAX, nested lists; "the image" unless
    `name`): what the image entry points take."""
    if is_file_name(image):
        label = os.fsdecode(image) if name is None else name
        return read_image(os.fsdecode(image)), label
    label = "the image" if name is None else name
    return grey_levels(image, label), label


def grey_levels(image, name: str = "the image") -> np.ndarray:
    """An image array as grey levels in [0, 1], float64 `(rows, cols)`, as `read_image`
    makes them of a file's pixels: grey or colour (`(rows, cols, 3)`), either with alpha
    (composited on white), 8 or 16 bits (`uint8`, `uint16`), other integers holding 8- or
    16-bit levels (as `np.array` of a list makes them), booleans, or floats in [0, 1]. A
    clear `ImageError` otherwise: a float image beyond [0, 1] (0..255 floats: its
    threshold and boundary would be read on the wrong scale, a drape coefficient 4.7
    points off without a warning), levels not finite, not an image of at least 8x8."""
    import skimage.color
    import skimage.util

    img = np.asarray(image)
    if img.dtype.kind == "b":
        img = img.astype(np.float64)
    elif img.dtype.kind in "iu" and img.dtype not in (np.uint8, np.uint16) and img.size:
        lo, hi = int(img.min()), int(img.max())
        if lo < 0 or hi > 65535:
            raise ImageError(f"{name}: integer levels from {lo} to {hi}: give 8 or 16 bits "
                             "(0..255, 0..65535) or floats in [0, 1]")
        img = img / (255.0 if hi <= 255 else 65535.0)
    elif img.dtype.kind == "f" and img.size:
        if not np.all(np.isfinite(img)):
            raise ImageError(f"{name}: the grey levels are not all finite")
        lo, hi = float(img.min()), float(img.max())
        if lo < -ROUNDING or hi > 1 + ROUNDING:
            raise ImageError(f"{name}: float levels from {lo:g} to {hi:g}; give them in "
                             f"[0, 1]{' (divide by 255)' if hi <= 255 else ''}")
        if lo < 0 or hi > 1:    # rounding past the ends (a filter's, a sum's): clipped
            img = np.clip(img, 0.0, 1.0)
    elif img.dtype.kind in "US" and img.ndim == 0:   # a file name (`read_image` reads one)
        raise ImageError(f"{name}: {str(img)!r} is a file name, not an image array: read the "
                         "file with read_image, or give the name to fit_image or "
                         "outline_from_image")
    elif img.dtype.kind not in "uif":
        raise ImageError(f"{name}: not an image of grey or colour levels ({img.dtype})")
    if img.ndim == 3 and img.shape[-1] == 1:
        img = img[..., 0]
    if img.ndim == 3 and img.shape[-1] in (2, 4):
        img = skimage.util.img_as_float64(img)
        alpha = img[..., -1:]
        img = img[..., :-1] * alpha + (1.0 - alpha)   # composited on white
        img = img[..., 0] if img.shape[-1] == 1 else img
    if img.ndim == 3 and img.shape[-1] == 3:   # brightness, or the colour axis (`_pixels`)
        img = colour_axis(img, skimage.color.rgb2gray(img))
    if img.ndim != 2 or min(img.shape) < 8:
        raise ImageError(f"{name}: not a 2-D image of at least 8x8 pixels (shape {img.shape})")
    return skimage.util.img_as_float64(img)
