"""Shared shapes and parameter sets of the test suite (imported after conftest has set up JAX)."""

import functools
import math

import jax
import numpy as np

import fitkoch as fk

# Shapes shared across modules (one compile each).
N_FOLDS = 8
POINTS = 1000  # the library's default: the CLI and the demo share its compiles
GRID = dict(rows=32, cols=32, curves=5)
RADIUS = 20.0


def open_params(**kw) -> fk.KochParams:
    """An open curve with jitter: 8 folds over 100 cm, 150 cm of fabric."""
    base = dict(n=N_FOLDS, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.5, f=0.35)
    base.update(kw)
    return fk.KochParams(**base)


def closed_params(**kw) -> fk.KochParams:
    """A closed curve round a 20 cm base circle, 8 folds, 1.4 times its girth of fabric."""
    base = dict(n=N_FOLDS, radius=RADIUS, fabric=1.4 * 2 * math.pi * RADIUS, h=0.5, e1=0.2,
                k=2.0, f=0.35)
    base.update(kw)
    return fk.KochParams.round_circle(**base)


def overlap_params(closed: bool = False, fabric_ratio: float = 2.0, f: float = 1.2,
                   h: float = 0.9) -> fk.KochParams:
    """Parameters for which same-side folds often overlap (section 3.4): large turns, high h,
    no recovery, fold-size jitter near its limit."""
    n = N_FOLDS
    if closed:
        chord = 2 * math.pi * RADIUS
        return fk.KochParams.round_circle(n=n, radius=RADIUS, fabric=fabric_ratio * chord, h=h,
                                          e1=0.0, k=0.9 * chord / (2 * n), f=f)
    return fk.KochParams(n=n, chord=100.0, fabric=fabric_ratio * 100.0, h=h, e1=0.0,
                         k=0.9 * 100.0 / (2 * n), f=f)


# Jitted forms of the geometry helpers: eager op-by-op calls compile every primitive once per
# shape, which costs more than one jit per depth.
fold_polylines = jax.jit(fk.fold_polylines, static_argnames=("depth", "constrained"))
free_control_points = jax.jit(fk.free_control_points)


def generate(params, *, key=None, draws=None, mode="free", points=POINTS, max_depth=8,
             max_tries=100, arclength=False, tau=None):
    """`fk.generate_curve` called with every keyword, as `fk.buckling_curve` calls it, so that
    both share one compile (filter_jit caches on the keywords given)."""
    return fk.generate_curve(params, key=key, draws=draws, mode=mode, points=points,
                             max_depth=max_depth, max_tries=max_tries, arclength=arclength,
                             tau=tau)


# A low-jitter open hem fitted by tests/test_fit.py and by the command line's tests.
HEM_TRUTH = dict(n=8, chord=100.0, fabric=150.0, h=0.6, e1=0.2, k=1.5, f=0.15)


def low_jitter_hem() -> np.ndarray:
    """`HEM_TRUTH` with 0.1 cm noise, rotated, shifted and given in reverse order."""
    return _low_jitter_hem().copy()


@functools.cache
def _low_jitter_hem():
    p = fk.KochParams(**HEM_TRUTH)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(3), points=300).points)
    pts = pts + np.random.default_rng(0).normal(scale=0.1, size=pts.shape)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (pts @ rot.T + [30.0, -5.0])[::-1]
