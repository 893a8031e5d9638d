"""Cloth surfaces (section 4, Figs. 6-9): a stack of buckling curves lofted by a Bézier blend.

`m + 1` curves `Q(0)` (top edge) ... `Q(m)` (hem) at depths spread over the hanging length,
each resampled at the same arc-length fractions, are the control rows of the Bézier loft
`S(u, t) = Σ_i B_i^m(t)·Q_i(u)`: it passes through the top edge and the hem, and the curves
between damp the twist that the random draws would cause.

The top edge is the regular sine of eq. 1 (amplitude solved for the fabric length); the other
curves are free modified Koch curves. How this project reads "a fold, once formed, stays
stable down the cloth" and "the shape loses its regularity bit by bit from top to hem": all
curves of one surface share the same standard draws, and the jitter amplitudes `k`, `f` grow
linearly with depth, from 0 at the top edge to their full value at the hem. Interference is
checked on every curve of the stack; overlapping folds are redrawn for the whole stack.

Coordinates: x along the rail (curtain) or the waist's first axis (skirt), z up (the top edge
at z = 0, the hem at z = -drop), cm.
"""

from __future__ import annotations

import functools
import math
import warnings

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
    _require_key_for_jitter,
)
from ._fourier import sine_curve
from ._params import ParameterError, _concrete, _require, validate_koch
from ._spline import bezier_blend, bspline_curve, resample_arclength

__all__ = [
    "ClothMesh",
    "CurtainParams",
    "SkirtParams",
    "curtain",
    "curtain_surface",
    "skirt",
    "skirt_surface",
    "dress_form",
    "form_gap",
    "grid_faces",
]

_DENSE = 8  # spline samples per output sample before arc-length resampling


def _asfloat(x):
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


class ClothMesh(eqx.Module):
    """A triangle mesh with texture coordinates.

    - `vertices`: `(V, 3)` float (cm).
    - `faces`: `(F, 3)` int32, counter-clockwise seen from the outside / the front.
    - `uv`: `(V, 2)` texture coordinates.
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


def _check_grid(curves, rows, cols):
    for name, v, lo in (("curves", curves, 2), ("rows", rows, 2), ("cols", cols, 4)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ParameterError(f"{name} = {v!r} must be an integer >= {lo}")


def _sample_row(points, cols: int, closed: bool):
    """`cols` samples of a section by arc length; closed rows repeat the seam point so that
    texture coordinates can run 0..1."""
    if not closed:
        return resample_arclength(points, cols)
    row = resample_arclength(points, cols - 1, closed=True)
    return jnp.concatenate([row, row[:1]], axis=0)


def _koch_rows(sections: KochParams, draws, cols: int):
    """Free Koch curves of a batch of sections (`KochParams` with batched leaves) sharing the
    same standard draws, each resampled to `cols` samples by arc length."""
    def one(p):
        ctrl, _ = free_control_points(p, draws)
        return _sample_row(bspline_curve(ctrl, _DENSE * cols, p.closed), cols, p.closed)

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


def _section_draws(sections: KochParams, n: int, key, draws, max_tries: int):
    """Standard draws shared by a batch of sections, redrawn (from `key`) until no section has
    overlapping same-side folds. **Returns:** `(draws, ok, min_radius)`, the last the smallest
    `R + y` of any section's folds (closed sections; it must be > 0)."""
    draws = _default_draws(n, FREE_DEPTH, jnp.result_type(sections.chord), key, draws)

    def bad(d):
        hulls = jax.vmap(lambda p: free_control_points(p, d)[1])(sections)
        return jnp.any(jax.vmap(lambda h: fold_interference(h, sections.closed))(hulls), axis=0)

    if key is None:
        ok = ~jnp.any(bad(draws))
    else:
        draws, ok, _ = _regenerate(key, draws, bad, max_tries)
    low = jax.vmap(lambda p: _min_radius(p, fold_polylines(p, draws, FREE_DEPTH)[0]))(sections)
    return draws, ok, jnp.min(low)


# --------------------------------------------------------------------------- curtain


class CurtainParams(eqx.Module):
    """A curtain hung from a straight rail (Fig. 8). Defaults: 200 × 200 cm.

    - `n`: folds (half-waves) across; the top edge has exactly `n` regular folds.
    - `width`: the rail span (the chord of every section), cm.
    - `drop`: hanging length from the rail to the hem, cm.
    - `fabric`: the fabric width gathered onto the rail (cm), `> width`.
    - `h`, `e1`: the Koch coefficients of every section below the top edge.
    - `k`, `f`: the hem's jitter; section `i` of `m` gets `i/m` of it.
    - `curves`: number of sections `m + 1` (top edge and hem included).
    - `rows`, `cols`: the surface grid (down × across).
    """

    n: int = eqx.field(static=True, default=10)
    width: jax.Array = eqx.field(converter=_asfloat, default=200.0)
    drop: jax.Array = eqx.field(converter=_asfloat, default=200.0)
    fabric: jax.Array = eqx.field(converter=_asfloat, default=300.0)
    h: jax.Array = eqx.field(converter=_asfloat, default=0.5)
    e1: jax.Array = eqx.field(converter=_asfloat, default=0.2)
    k: jax.Array = eqx.field(converter=_asfloat, default=4.0)
    f: jax.Array = eqx.field(converter=_asfloat, default=0.35)
    curves: int = eqx.field(static=True, default=9)
    rows: int = eqx.field(static=True, default=256)
    cols: int = eqx.field(static=True, default=256)

    def __check_init__(self):
        leaves = (self.width, self.drop, self.fabric, self.h, self.e1, self.k, self.f)
        if _concrete(*leaves):
            _require("width", self.width, np.asarray(self.width) > 0, "width > 0 (cm)")
            _require("drop", self.drop, np.asarray(self.drop) > 0, "drop > 0 (cm)")
            validate_koch(self.n, self.width, self.fabric, self.h, self.e1, self.k, self.f, False)
            _check_grid(self.curves, self.rows, self.cols)

    def sections(self) -> KochParams:
        """The Koch parameters of the sections below the top edge, batched (leading axis):
        section `i` of `m` has `i/m` of the hem's jitter."""
        m = self.curves - 1
        w = jnp.arange(1, m + 1, dtype=jnp.result_type(self.width)) / m
        ones = jnp.ones_like(w)
        return KochParams(n=self.n, chord=self.width * ones, fabric=self.fabric * ones,
                          h=self.h * ones, e1=self.e1 * ones, k=w * self.k, f=w * self.f)


@eqx.filter_jit
def curtain_surface(params: CurtainParams, draws: StandardDraws):
    """The curtain's vertex grid `(rows, cols, 3)` and its curve stack `(curves, cols, 3)`,
    for given standard draws (no interference check); `jit`-compiled."""
    p = params
    top = resample_arclength(sine_curve(p.n, p.width, p.fabric, _DENSE * p.cols), p.cols)
    return _loft(top, _koch_rows(p.sections(), draws, p.cols), p.drop, p.rows)


@eqx.filter_jit
def _curtain_draws(params: CurtainParams, key, draws, max_tries: int):
    return _section_draws(params.sections(), params.n, key, draws, max_tries)[:2]


def curtain(params: CurtainParams | None = None, *, key=None, draws=None,
            max_tries: int = 100) -> ClothMesh:
    """A curtain mesh (Fig. 8): top edge a regular sine, sections below free Koch curves with
    jitter growing to the hem, lofted by the Bézier blend.

    **Arguments:** `params` (defaults: `CurtainParams()`); `key`, a PRNG key for the draws;
    `draws`, standard draws to use instead (shape `(n-1,)` and `(n, 3)`); `max_tries`.

    **Returns:** a `ClothMesh` (`rows × cols` grid, x across, z up, front towards -y).

    **Raises:** `InterferenceError` when folds still overlap after `max_tries` redraws."""
    p = CurtainParams() if params is None else params
    _require_key_for_jitter(p.k, p.f, key, draws)
    draws, ok = _curtain_draws(p, key, draws, max_tries)
    if not bool(ok):
        raise InterferenceError(f"curtain folds still overlap after {max_tries} fresh draws; "
                                "lower k, f or h")
    grid, stack = curtain_surface(p, draws)
    return ClothMesh(vertices=grid.reshape(-1, 3), faces=jnp.asarray(grid_faces(p.rows, p.cols)),
                     uv=jnp.asarray(_grid_uv(p.rows, p.cols, 1.0), dtype=grid.dtype),
                     curves=stack, shape=(p.rows, p.cols), draws=draws)


# --------------------------------------------------------------------------- dress form


def _form_profile(z, waist_r, hip_r, waist_to_hip, below_hip, above_waist):
    """Radius of the dress form at height `z` (0 at the waist, negative below): a smooth
    (cosine-eased) profile through the bust, waist, hip and the form's lower edge."""
    zs = np.array([above_waist, 0.55 * above_waist, 0.0, -waist_to_hip, -(waist_to_hip + below_hip)])
    rs = np.array([0.92 * hip_r, 0.97 * hip_r, waist_r, hip_r, 0.96 * hip_r])
    z = np.clip(np.asarray(z, float), zs[-1], zs[0])
    i = np.clip(np.searchsorted(-zs, -z, side="right") - 1, 0, len(zs) - 2)
    s = (zs[i] - z) / (zs[i] - zs[i + 1])
    ease = 0.5 - 0.5 * np.cos(np.pi * s)
    return rs[i] + (rs[i + 1] - rs[i]) * ease


def dress_form(waist_girth=60.0, hip_girth=85.0, waist_to_hip=15.0, below_hip=11.0,
               above_waist=22.0, rows: int = 96, cols: int = 96) -> ClothMesh:
    """The dress form of Fig. 7 as a closed surface of revolution (top and bottom capped).

    Waist girth 60 cm (radius 9.5), hip girth 85 cm (radius 13.5), waist to hip 15 cm and
    11 cm of form below the hip, as the figure reads; the torso above the waist is a plain
    dummy shape, `above_waist` cm high."""
    for name, v in (("waist_girth", waist_girth), ("hip_girth", hip_girth),
                    ("waist_to_hip", waist_to_hip), ("below_hip", below_hip),
                    ("above_waist", above_waist)):
        _require(name, v, np.asarray(v, float) > 0, f"{name} > 0 (cm)")
    _check_grid(2, rows, cols)
    wr, hr = waist_girth / (2 * math.pi), hip_girth / (2 * math.pi)
    z = np.linspace(above_waist, -(waist_to_hip + below_hip), rows)
    r = _form_profile(z, wr, hr, waist_to_hip, below_hip, above_waist)
    ang = np.linspace(0, 2 * math.pi, cols)
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    side = np.concatenate([r[:, None, None] * ring[None], np.broadcast_to(
        z[:, None, None], (rows, cols, 1))], -1).reshape(-1, 3)
    faces = grid_faces(rows, cols)  # rows run down, angles counter-clockwise: outward
    top_c, bot_c = rows * cols, rows * cols + 1
    top = np.stack([np.full(cols - 1, top_c), np.arange(cols - 1), np.arange(1, cols)], -1)
    last = (rows - 1) * cols
    bot = np.stack([np.full(cols - 1, bot_c), last + np.arange(1, cols), last + np.arange(cols - 1)], -1)
    verts = np.concatenate([side, [[0, 0, z[0]], [0, 0, z[-1]]]])
    uv = np.concatenate([_grid_uv(rows, cols, 1.0), [[0.5, 1.0], [0.5, 0.0]]])
    return ClothMesh(vertices=jnp.asarray(verts), faces=jnp.asarray(np.concatenate(
        [faces, top, bot]).astype(np.int32)), uv=jnp.asarray(uv), curves=jnp.zeros((0, 0, 3)),
        shape=(rows, cols))


# --------------------------------------------------------------------------- skirt


class SkirtParams(eqx.Module):
    """A two-panel flared skirt on the dress form of Fig. 7 (Fig. 9).

    - `n`: folds (half-waves) round the skirt, even; `n/2` outward folds (nodes).
    - `waist_girth`, `hip_girth`, `waist_to_hip`, `below_hip`: the form (cm).
    - `length`: waist to hem (cm).
    - `hem_fabric`: the fabric's girth at the hem (cm). The fabric's girth grows linearly
      from the waist girth at the waist to `hem_fabric` at the hem (a flared, circle-type cut),
      but never below `1 + ease` times the girth of the base circle it hangs round.
    - `flare`: how fast the base circle's radius grows below the hip (cm per cm).
    - `clearance`: gap between the form and the base circle above the hip (cm).
    - `h`, `e1`, `k`, `f`: Koch coefficients; `k = f = 0` (the default) gives the regular
      folds of Fig. 9, jitter growing to the hem as for the curtain otherwise.
    - `curves`, `rows`, `cols`: sections and the surface grid; `panels`: the texture repeats
      once per panel round the skirt.
    """

    n: int = eqx.field(static=True, default=12)
    waist_girth: jax.Array = eqx.field(converter=_asfloat, default=60.0)
    hip_girth: jax.Array = eqx.field(converter=_asfloat, default=85.0)
    waist_to_hip: jax.Array = eqx.field(converter=_asfloat, default=15.0)
    below_hip: jax.Array = eqx.field(converter=_asfloat, default=11.0)
    length: jax.Array = eqx.field(converter=_asfloat, default=60.0)
    hem_fabric: jax.Array = eqx.field(converter=_asfloat, default=200.0)
    flare: jax.Array = eqx.field(converter=_asfloat, default=0.15)
    clearance: jax.Array = eqx.field(converter=_asfloat, default=2.0)
    ease: jax.Array = eqx.field(converter=_asfloat, default=0.02)
    h: jax.Array = eqx.field(converter=_asfloat, default=0.5)
    e1: jax.Array = eqx.field(converter=_asfloat, default=0.1)
    k: jax.Array = eqx.field(converter=_asfloat, default=0.0)
    f: jax.Array = eqx.field(converter=_asfloat, default=0.0)
    curves: int = eqx.field(static=True, default=9)
    rows: int = eqx.field(static=True, default=128)
    cols: int = eqx.field(static=True, default=256)
    panels: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        leaves = (self.waist_girth, self.hip_girth, self.waist_to_hip, self.below_hip,
                  self.length, self.hem_fabric, self.flare, self.clearance, self.ease,
                  self.h, self.e1, self.k, self.f)
        if not _concrete(*leaves):
            return
        for name in ("waist_girth", "hip_girth", "waist_to_hip", "below_hip", "ease"):
            v = getattr(self, name)
            _require(name, v, np.asarray(v) > 0, f"{name} > 0")
        for name in ("flare", "clearance"):
            v = getattr(self, name)
            _require(name, v, np.asarray(v) >= 0, f"{name} >= 0")
        _require("hip_girth", self.hip_girth, np.asarray(self.hip_girth) > np.asarray(self.waist_girth),
                 "hip_girth > waist_girth")
        _require("length", self.length, np.asarray(self.length) > np.asarray(self.waist_to_hip),
                 f"length > waist_to_hip = {float(self.waist_to_hip):g} cm")
        _check_grid(self.curves, self.rows, self.cols)
        if isinstance(self.panels, bool) or not isinstance(self.panels, int) or self.panels < 1:
            raise ParameterError(f"panels = {self.panels!r} must be an integer >= 1")
        radius, fabric = (np.asarray(x) for x in _skirt_sections(self, np))
        _require("hem_fabric", self.hem_fabric,
                 np.asarray(self.hem_fabric) > np.asarray(self.waist_girth),
                 "hem_fabric > waist_girth")
        validate_koch(self.n, 2 * math.pi * radius[-1], fabric[-1], self.h, self.e1, self.k,
                      self.f, True)


def _skirt_sections(p: SkirtParams, xp=jnp):
    """Base radius and fabric girth of each section, top (waist) to hem."""
    dt = xp.result_type(p.length, p.hip_girth) if xp is jnp else float
    frac = xp.arange(p.curves, dtype=dt) / (p.curves - 1)
    depth = frac * p.length
    wr, hr = p.waist_girth / (2 * math.pi), p.hip_girth / (2 * math.pi)
    s = xp.clip(depth / p.waist_to_hip, 0, 1)
    form = wr + (hr - wr) * xp.sin(0.5 * math.pi * s)
    radius = form + p.clearance + p.flare * xp.maximum(depth - p.waist_to_hip, 0)
    fabric = p.waist_girth + (p.hem_fabric - p.waist_girth) * frac
    return radius, xp.maximum(fabric, (1 + p.ease) * 2 * math.pi * radius)


def _skirt_koch_sections(p: SkirtParams) -> KochParams:
    """The closed Koch sections below the waist, batched; jitter grows to the hem."""
    radius, fabric = _skirt_sections(p)
    w = jnp.arange(p.curves, dtype=radius.dtype)[1:] / (p.curves - 1)
    ones = jnp.ones_like(w)
    return KochParams(n=p.n, chord=2 * math.pi * radius[1:], fabric=fabric[1:], h=p.h * ones,
                      e1=p.e1 * ones, k=w * p.k, f=w * p.f, closed=True)


@eqx.filter_jit
def skirt_surface(params: SkirtParams, draws: StandardDraws):
    """The skirt's vertex grid `(rows, cols, 3)` and curve stack; `jit`-compiled."""
    p = params
    radius, fabric = _skirt_sections(p)
    top = sine_curve(p.n, 2 * math.pi * radius[0], fabric[0], _DENSE * p.cols, closed=True)
    top = _sample_row(top, p.cols, True)
    return _loft(top, _koch_rows(_skirt_koch_sections(p), draws, p.cols), p.length, p.rows)


@eqx.filter_jit
def _skirt_draws(params: SkirtParams, key, draws, max_tries: int):
    return _section_draws(_skirt_koch_sections(params), params.n, key, draws, max_tries)


def skirt(params: SkirtParams | None = None, *, key=None, draws=None,
          max_tries: int = 100) -> ClothMesh:
    """A two-panel flared skirt on the dress form (Figs. 7, 9): the waist a regular closed
    sine, the sections below closed free Koch curves round widening base circles, lofted by
    the Bézier blend. Regular folds by default; give `k`, `f` and a `key` for random ones.

    **Returns:** a `ClothMesh` (`rows × cols` grid; the seam column is repeated so that the
    texture coordinates run `0..panels` round the skirt)."""
    p = SkirtParams() if params is None else params
    _require_key_for_jitter(p.k, p.f, key, draws)
    draws, ok, low = _skirt_draws(p, key, draws, max_tries)
    if not bool(ok):
        raise InterferenceError(f"skirt folds still overlap after {max_tries} fresh draws; "
                                "lower k, f or h")
    if float(low) <= 0:
        raise ParameterError("inward folds reach past the skirt's axis; lower hem_fabric")
    grid, stack = skirt_surface(p, draws)
    mesh = ClothMesh(vertices=grid.reshape(-1, 3), faces=jnp.asarray(grid_faces(p.rows, p.cols)),
                     uv=jnp.asarray(_grid_uv(p.rows, p.cols, float(p.panels)), dtype=grid.dtype),
                     curves=stack, shape=(p.rows, p.cols), draws=draws)
    gap = form_gap(mesh, p)
    if gap < 0:
        warnings.warn(f"the skirt cuts into the dress form by {-gap:.2f} cm; raise clearance "
                      "or lower hem_fabric", stacklevel=2)
    return mesh


def form_gap(mesh: ClothMesh, params: SkirtParams) -> float:
    """The smallest radial gap (cm) between a skirt mesh and the dress form, over the depths
    where the form is; negative where the skirt cuts into it."""
    p = params
    v = np.asarray(mesh.vertices, dtype=float)
    z = -v[:, 2]
    on_form = z <= float(p.waist_to_hip + p.below_hip)
    if not np.any(on_form):
        return float("inf")
    wr, hr = float(p.waist_girth) / (2 * math.pi), float(p.hip_girth) / (2 * math.pi)
    form = _form_profile(-z[on_form], wr, hr, float(p.waist_to_hip), float(p.below_hip), 1.0)
    return float(np.min(np.hypot(v[on_form, 0], v[on_form, 1]) - form))
