"""Cloth surfaces (section 4, Figs. 6-9): what the curtain and the skirt share.

`m + 1` curves `Q(0)` (top edge) ... `Q(m)` (hem) at depths spread over the hanging length,
each resampled at the same arc-length fractions, are the control rows of the Bézier loft
`S(u, t) = Σ_i B_i^m(t)·Q_i(u)`: it passes through the top edge and the hem, and the curves
between damp the twist that the random draws would cause.

How this project reads "a fold, once formed, stays stable down the cloth" and "the shape
loses its regularity bit by bit from top to hem": all curves of one surface share the same
standard draws, and the jitter amplitudes `k`, `f` grow linearly with depth, from 0 at the top
edge to their full value at the hem. Interference is checked on every curve of the stack;
overlapping folds are redrawn for the whole stack.

Departure from the paper: each Koch section is made as long as the fabric it stands for
(`_matched`). A free Koch curve is shorter than its fabric parameter (`e1` takes back part of
every apex displacement, and the B-spline cuts the corners; section 3.3 accepts the error),
so the paper's sections would be some 9 % shorter than the sine top edge just above them,
a step in length that woven cloth does not make. The fabric parameter of each section is
raised until its spline is as long as the fabric.

The curtain lives in `_curtain`, the skirt in `_skirt`, the dress form in `_form`.
Coordinates: x along the rail (curtain) or the waist's first axis (skirt), z up (the top edge
at z = 0, the hem at z = -drop), cm.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._koch import (
    FREE_DEPTH,
    InterferenceError,
    KochParams,
    StandardDraws,
    _default_draws,
    _min_radius,
    _regenerate,
    fold_interference,
    fold_polylines,
    free_control_points,
)
from ._params import ParameterError, _integral
from ._spline import bezier_blend, bspline_curve, polyline_length, resample_arclength

__all__ = ["ClothMesh", "grid_faces"]

_DENSE = 8  # spline samples per output sample before arc-length resampling
_MATCH_STEPS = 8  # fixed-point steps of the length matching (converges to ~1e-6 in 5)


def _asfloat(x):
    """A number field's value as a float JAX array; a string or None is left as it is, for
    `_require_numbers` to name its field (JAX's own error named none)."""
    if isinstance(x, (str, bytes)) or x is None:
        return x
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def _static_int(x):
    """A static count field's value: a numpy or 0-d integer array as a Python `int`
    (`np.int64(2)` panels had been refused as "not an integer"); anything else as it is,
    for the count's own check."""
    return int(x) if _integral(x) else x


def _require_numbers(params) -> None:
    """A `ParameterError` naming the first number field of `params` (an `eqx.Module`) that
    holds no number (`CurtainParams(width="200")`)."""
    import dataclasses

    for field in dataclasses.fields(params):
        value = getattr(params, field.name)
        if not field.metadata.get("static", False) and not isinstance(value, jax.Array):
            raise ParameterError(f"{field.name} = {value!r} must be a number")


class ClothMesh(eqx.Module):
    """A triangle mesh with texture coordinates.

    - `vertices`: `(V, 3)` float (cm).
    - `faces`: `(F, 3)` int32, counter-clockwise seen from the outside / the front.
    - `uv`: `(V, 2)` texture coordinates: the curtain and the dress form `0..1` over the
      grid; the skirt in checks of the cloth (`SkirtParams.check` cm each, `_skirt`).
    - `curves`: the stack of buckling curves the surface was lofted from, `(m + 1, U, 3)`
      (empty for the dress form).
    - `shape`: `(rows, cols)` of the vertex grid.
    - `draws`: the standard draws the sections share (after any regeneration), so that
      `curtain(params, draws=mesh.draws)` rebuilds the same mesh; `None` for the dress form.
    """

    vertices: jax.Array
    faces: jax.Array
    uv: jax.Array
    curves: jax.Array
    shape: tuple = eqx.field(static=True)
    draws: StandardDraws | None = None


@functools.lru_cache(maxsize=32)
def grid_faces(rows: int, cols: int) -> np.ndarray:
    """Two triangles per cell of a `rows × cols` vertex grid (row-major), `(F, 3)` int32."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    v00 = (r * cols + c).ravel()
    v01, v10 = v00 + 1, v00 + cols
    v11 = v10 + 1
    tri = np.concatenate([np.stack([v00, v10, v01], -1), np.stack([v01, v10, v11], -1)])
    return tri.astype(np.int32)


@functools.lru_cache(maxsize=32)
def _grid_uv(rows: int, cols: int, repeat_u: float) -> np.ndarray:
    u = np.linspace(0.0, repeat_u, cols)
    v = np.linspace(1.0, 0.0, rows)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], -1)


# The most sections of a loft: its Bézier degree is `curves - 1`, whose binomial
# coefficients overflow float64 beyond 1029 (`--curves 10000` ended in an OverflowError).
MAX_CURVES = 1000


def _check_grid(curves, rows, cols):
    for name, v, lo in (("curves", curves, 2), ("rows", rows, 2), ("cols", cols, 4)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ParameterError(f"{name} = {v!r} must be an integer >= {lo}")
    if curves > MAX_CURVES:
        raise ParameterError(f"curves = {curves} is more than a loft takes (at most "
                             f"{MAX_CURVES}: its Bézier degree is curves - 1)")


def _sample_row(points, cols: int, closed: bool):
    """`cols` samples of a section by arc length; closed rows repeat the seam point so that
    texture coordinates can run 0..1."""
    if not closed:
        return resample_arclength(points, cols)
    row = resample_arclength(points, cols - 1, closed=True)
    return jnp.concatenate([row, row[:1]], axis=0)


def _spline_of(p: KochParams, draws, points: int):
    """The free Koch curve of one section, its B-spline sampled at `points` parameters."""
    ctrl, _ = free_control_points(p, draws)
    return bspline_curve(ctrl, points, p.closed)


def _matched(sections: KochParams, draws, target, points: int) -> KochParams:
    """The sections with their fabric parameter raised so that each one's spline (sampled at
    `points` parameters) is `target` long (`target`: one length per section).

    Fixed-point steps on the excess `e = fabric - chord`: `e <- e·(target - chord)/(length -
    chord)`. The spline's excess length grows about in proportion to `e`, so the steps
    converge fast; they start from `e = target - chord` (the paper's section)."""
    chord = sections.chord
    want = target - chord

    def length(p):
        return polyline_length(_spline_of(p, draws, points), closed=p.closed)

    def step(_, e):
        got = jax.vmap(length)(eqx.tree_at(lambda s: s.fabric, sections, chord + e)) - chord
        return e * want / jnp.where(got > 0, got, want)

    # a section that is longer than `target` even with no excess (the second level's
    # bulges alone) tends to `e -> 0`; the paper's fabric is then kept
    e = jax.lax.fori_loop(0, _MATCH_STEPS, step, want)
    e = jnp.where(e < 1e-3 * want, want, e)
    return eqx.tree_at(lambda s: s.fabric, sections, chord + e)


def _koch_rows(sections: KochParams, draws, cols: int):
    """Free Koch curves of a batch of sections (`KochParams` with batched leaves) sharing the
    same standard draws, each resampled to `cols` samples by arc length."""
    def one(p):
        return _sample_row(_spline_of(p, draws, _DENSE * cols), cols, p.closed)

    return jax.vmap(one)(sections)


def _loft(top, rows_below, drop, rows: int):
    """Stack the top edge and the sections below (flat `(cols, 2)` rows) at depths spread
    evenly down to `-drop`, and loft them: the surface grid and the 3-D curve stack."""
    flat = jnp.concatenate([top[None], rows_below], axis=0)             # (m+1, cols, 2)
    m = flat.shape[0] - 1
    z = -drop * jnp.arange(m + 1, dtype=flat.dtype) / m
    stack = jnp.concatenate(
        [flat, jnp.broadcast_to(z[:, None, None], flat.shape[:2] + (1,))], axis=-1)
    return bezier_blend(stack, jnp.linspace(0, 1, rows, dtype=flat.dtype)), stack


def _section_draws(make, n: int, dtype, key, draws, max_tries: int, pin=lambda d: d):
    """Standard draws shared by a batch of sections, redrawn (from `key`) until no section has
    overlapping same-side folds.

    `make(draws)` gives the batch of sections (`KochParams`) for given draws (their fabric
    may depend on the draws, `_matched`); `pin(draws)` fixes the draws that must not change
    (the skirt's seams). **Returns:** `(draws, ok, min_radius)`, the last the smallest `R + y`
    of any section's folds (closed sections; it must be > 0)."""
    draws = pin(_default_draws(n, FREE_DEPTH, dtype, key, draws))

    def bad(d):
        d = pin(d)
        sections = make(d)
        hulls = jax.vmap(lambda p: free_control_points(p, d)[1])(sections)
        return jnp.any(jax.vmap(lambda h: fold_interference(h, sections.closed))(hulls), axis=0)

    if key is None:
        ok = ~jnp.any(bad(draws))
    else:
        draws, ok, _ = _regenerate(key, draws, bad, max_tries)
        draws = pin(draws)
    sections = make(draws)
    low = jax.vmap(lambda p: _min_radius(p, fold_polylines(p, draws, FREE_DEPTH)[0]))(sections)
    return draws, ok, jnp.min(low)


def _overlap_error(what: str, p, max_tries: int, fabric: str) -> InterferenceError:
    """The error of a surface whose folds overlap in every draw: with jitter, after
    `max_tries` fresh draws; without (`k = f = 0`) there was nothing to redraw, and lowering
    the jitter is no advice (a skirt of 1000 cm of hem had been told "lower k, f or h")."""
    k, f = float(p.k), float(p.f)
    if k or f:
        why = (f"still overlap after {max_tries} fresh draws; lower the jitter (k = {k:g} cm, "
               f"f = {f:g} rad) or h")
    else:
        why = f"overlap with no jitter, so nothing to redraw: lower h or {fabric}"
    return InterferenceError(f"{what} folds {why}")
