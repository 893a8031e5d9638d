"""Synthetic images of the test suite: drape silhouettes and traced lines drawn from known
curves (anti-aliased by 4x supersampling), so every outline has a truth to be compared with."""

import jax
import numpy as np
import shapely
import skimage.draw
import skimage.io

import fitkoch as fk

SCALE = 0.137            # cm per pixel, as the drape tests
SIZE = 256


def seg_distance(points, loop):
    """Distance from each point to the closed polyline `loop` (shapely, the oracle)."""
    return shapely.distance(shapely.points(np.asarray(points)),
                            shapely.LinearRing(np.asarray(loop)))


def raster(poly_px, shape=(SIZE, SIZE), line_width=None):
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


def save(path, grey):
    skimage.io.imsave(path, np.round(np.clip(grey, 0, 1) * 255).astype(np.uint8),
                      check_contrast=False)
    return path


def drape(n=12, k=0.0, f=0.0, seed=0, radius=10.5, shift=(3.0, -2.0)):
    """A closed hem (cm) and its outline in pixels about the image centre."""
    p = fk.KochParams.round_circle(n=n, radius=radius, fabric=94.25, h=0.5, e1=0.2, k=k, f=f)
    key = jax.random.key(seed) if (k or f) else None
    curve = np.asarray(fk.buckling_curve(p, key=key, points=720).points)
    px = curve / SCALE + np.array([SIZE / 2 + shift[0], SIZE / 2 + shift[1]])
    return curve, px
