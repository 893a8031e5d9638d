"""The two-panel flared skirt of Fig. 9 on the dress form of Fig. 7.

The cut: the waistband is the form's waist (a circle `waist_gap` off it, no folds); from the
waist to the hip the skirt follows the form (the base circle `clearance` off it at the hip,
the fabric `ease` longer than the base circle there, so only ease ripples); from the hip down
the base circle widens by `flare` cm per cm and the fabric girth grows linearly to
`hem_fabric` at the hem: the excess fabric goes into the folds below the hip. Each section
below the waist is a closed free Koch curve round its base circle, as long as the fabric's
girth there (`_cloth._matched`). Above the hip it cannot quite be: the second Koch level
bulges every leg by `(1 - e1)·h·s/2` however little the excess, so a section is at least
some 3 % longer than its base circle (at `h = 0.5`, `e1 = 0.1`), and the fitted part shows
ease ripples of about a centimetre; there the length matching stops at the paper's section.

Two panels: their seams lie at angles `2π·j/panels`, at a crossing point of the folds that no
draw moves (`n/panels` folds to a panel, each panel's folds its own); each row is resampled
panel by panel, so the seam is a column of the grid, repeated (one per panel, the mesh is
`panels` sheets) and raised by a small ridge, `seam` cm along the section's normal.

The texture coordinates are in checks of the cloth (`check` cm each): `u` the arc length
along the row from the panel's centre line (its straight grain), `v` the distance down the
cloth, so a check is as large at the hem as at the waist.

Departures from the paper, which blends the sections' points: the loft here blends each
section's angle and radial offset from its base circle (the `_koch` closed curves' own
frame), and puts the blended offsets round the base circle of the row's own depth, so that
the surface follows the form between the sections rather than cutting the corner from the
waist to the hip. The waist is a circle, not a sine (the waistband holds no folds).
"""

from __future__ import annotations

import functools
import math
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._cloth import (
    _DENSE,
    ClothMesh,
    _asfloat,
    _require_numbers,
    _static_int,
    _check_grid,
    _matched,
    _overlap_error,
    _section_draws,
    grid_faces,
)
from ._defaults import FORM, SKIRT
from ._form import form_radius
from ._koch import (
    KochParams,
    StandardDraws,
    free_control_points,
)
from ._params import (ParameterError, _concrete, _require, _require_key_for_jitter,
                      validate_koch)
from ._spline import bezier_blend, bspline_curve, resample_arclength, sample_matrix

__all__ = ["SkirtParams", "skirt", "skirt_surface", "form_gap"]

_TWO_PI = 2 * math.pi
_SEAM_TAPER = 2.0  # cm below the waistband over which the seam ridge rises to full height
_FLARE_IN = 6.0    # cm below the hip over which the base circle's flare sets in


class SkirtParams(eqx.Module):
    """A two-panel flared skirt on the dress form of Fig. 7 (Fig. 9).

    - `n`: folds (half-waves) round the skirt, even and a multiple of `panels`.
    - `waist_girth`, `hip_girth`, `waist_to_hip`, `below_hip`: the form (cm).
    - `length`: waist to hem (cm).
    - `hem_fabric`: the fabric's girth at the hem (cm).
    - `flare`: how fast the base circle's radius grows below the hip (cm per cm).
    - `clearance`: the base circle's gap to the form at the hip (cm).
    - `waist_gap`: the waistband's gap to the form (cm).
    - `ease`: the fabric's excess over the base circle's girth at the hip (0.01 = 1 %);
      it grows from 0 at the waist.
    - `h`, `e1`, `k`, `f`: Koch coefficients; `k = f = 0` (the default) gives the regular
      folds of Fig. 9, jitter growing to the hem as for the curtain otherwise. Each
      section is as long as its fabric, so `h` and `e1` shape the folds more than they set
      their depth (`CurtainParams`).
    - `check`: the texture's check size on the cloth (cm).
    - `seam`: the height of the seams' ridge (cm).
    - `curves`, `rows`, `cols`: sections and the surface grid (`cols` a multiple of
      `panels`, at least 4 a panel); `panels`: the pieces of cloth round the skirt.
    """

    n: int = eqx.field(static=True, converter=_static_int, default=SKIRT["n"])
    waist_girth: jax.Array = eqx.field(converter=_asfloat, default=FORM["waist_girth"])
    hip_girth: jax.Array = eqx.field(converter=_asfloat, default=FORM["hip_girth"])
    waist_to_hip: jax.Array = eqx.field(converter=_asfloat, default=FORM["waist_to_hip"])
    below_hip: jax.Array = eqx.field(converter=_asfloat, default=FORM["below_hip"])
    length: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["length"])
    hem_fabric: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["hem_fabric"])
    flare: jax.Array = eqx.field(converter=_asfloat, default=0.15)
    clearance: jax.Array = eqx.field(converter=_asfloat, default=1.5)
    waist_gap: jax.Array = eqx.field(converter=_asfloat, default=0.05)
    ease: jax.Array = eqx.field(converter=_asfloat, default=0.01)
    h: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["h"])
    e1: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["e1"])
    k: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["k"])
    f: jax.Array = eqx.field(converter=_asfloat, default=SKIRT["f"])
    check: jax.Array = eqx.field(converter=_asfloat, default=4.0)
    seam: jax.Array = eqx.field(converter=_asfloat, default=0.3)
    curves: int = eqx.field(static=True, converter=_static_int, default=SKIRT["curves"])
    rows: int = eqx.field(static=True, converter=_static_int, default=SKIRT["rows"])
    cols: int = eqx.field(static=True, converter=_static_int, default=SKIRT["cols"])
    panels: int = eqx.field(static=True, converter=_static_int, default=2)

    def __check_init__(self):
        _require_numbers(self)
        if isinstance(self.panels, bool) or not isinstance(self.panels, int) or self.panels < 1:
            raise ParameterError(f"panels = {self.panels!r} must be an integer >= 1")
        _check_grid(self.curves, self.rows, self.cols)
        if self.cols % self.panels or self.cols // self.panels < 4:
            raise ParameterError(f"cols = {self.cols} must be a multiple of panels = "
                                 f"{self.panels}, at least 4 a panel")
        if isinstance(self.n, int) and not isinstance(self.n, bool) and self.n % self.panels:
            raise ParameterError(f"n = {self.n} must be a multiple of panels = {self.panels}, "
                                 "so that each panel has its own folds")
        leaves = (self.waist_girth, self.hip_girth, self.waist_to_hip, self.below_hip,
                  self.length, self.hem_fabric, self.flare, self.clearance, self.waist_gap,
                  self.ease, self.h, self.e1, self.k, self.f, self.check, self.seam)
        if not _concrete(*leaves):
            return
        for name in ("waist_girth", "hip_girth", "waist_to_hip", "below_hip", "ease", "check"):
            v = getattr(self, name)
            _require(name, v, np.asarray(v) > 0, f"{name} > 0")
        for name in ("flare", "clearance", "waist_gap", "seam"):
            v = getattr(self, name)
            _require(name, v, np.asarray(v) >= 0, f"{name} >= 0")
        _require("hip_girth", self.hip_girth,
                 np.asarray(self.hip_girth) > np.asarray(self.waist_girth), "hip_girth > waist_girth")
        _require("length", self.length, np.asarray(self.length) > np.asarray(self.waist_to_hip),
                 f"length > waist_to_hip = {float(self.waist_to_hip):g} cm")
        hip = float(_profile(self, jnp.asarray(self.waist_to_hip))[1])
        _require("hem_fabric", self.hem_fabric, np.asarray(self.hem_fabric) > hip,
                 f"hem_fabric > the fabric's girth at the hip, {hip:.4g} cm")
        radius, fabric = (np.asarray(x) for x in _profile(self, jnp.asarray(self.length)))
        validate_koch(self.n, _TWO_PI * radius, fabric, self.h, self.e1, self.k, self.f, True)


def _profile(p: SkirtParams, depth):
    """The base circle's radius and the fabric's girth at depths below the waist (cm)."""
    hr = p.hip_girth / _TWO_PI
    s = jnp.clip(depth / p.waist_to_hip, 0, 1)
    fit = form_radius(-jnp.minimum(depth, p.waist_to_hip), p.waist_girth, p.hip_girth,
                      p.waist_to_hip, p.below_hip, xp=jnp)
    fit = fit + p.waist_gap + (p.clearance - p.waist_gap) * jnp.sin(0.5 * math.pi * s)
    below = depth > p.waist_to_hip
    # the flare sets in over `_FLARE_IN` cm below the hip (slope 0 to `flare`, no crease)
    x = jnp.maximum(depth - p.waist_to_hip, 0)
    spread = jnp.where(x < _FLARE_IN, x * x / (2 * _FLARE_IN), x - 0.5 * _FLARE_IN)
    radius = jnp.where(below, hr + p.clearance + p.flare * spread, fit)
    at_hip = _TWO_PI * (hr + p.clearance) * (1 + p.ease)
    flared = at_hip + (p.hem_fabric - at_hip) * (depth - p.waist_to_hip) / (
        p.length - p.waist_to_hip)
    least = _TWO_PI * radius * (1 + p.ease * s)
    return radius, jnp.where(below, jnp.maximum(flared, least), least)


def _depths(p: SkirtParams):
    return p.length * jnp.arange(p.curves, dtype=jnp.result_type(p.length)) / (p.curves - 1)


def _seam_folds(p: SkirtParams):
    """The division points (interior, 1-based) at the seams between panels."""
    return [j * p.n // p.panels for j in range(1, p.panels)]


def _pin_seams(p: SkirtParams):
    """`draws -> draws` with no shift of the seams' division points."""
    idx = np.asarray(_seam_folds(p), dtype=int) - 1

    def pin(d: StandardDraws) -> StandardDraws:
        return d if idx.size == 0 else eqx.tree_at(lambda s: s.div, d, d.div.at[idx].set(0))
    return pin


def _koch_sections(p: SkirtParams, draws) -> KochParams:
    """The closed Koch sections below the waist, batched, each as long as the fabric's girth
    at its depth; jitter grows to the hem."""
    radius, fabric = _profile(p, _depths(p)[1:])
    w = jnp.arange(1, p.curves, dtype=radius.dtype) / (p.curves - 1)
    ones = jnp.ones_like(w)
    paper = KochParams(n=p.n, chord=_TWO_PI * radius, fabric=fabric, h=p.h * ones,
                       e1=p.e1 * ones, k=w * p.k, f=w * p.f, closed=True)
    return _matched(paper, draws, fabric, _dense_points(p))


def _dense_points(p: SkirtParams) -> int:
    """Spline samples per section: a multiple of the control points (4 per fold), so that
    every crossing point's knot is a sample."""
    per = -(-_DENSE * p.cols // (4 * p.n))
    return 4 * p.n * per


@functools.lru_cache(maxsize=32)
def _first_knot(n_ctrl: int, points: int) -> int:
    """The sample at which a closed spline's knot of control point 0 lies (its weight 2/3)."""
    index, weight = sample_matrix(n_ctrl, points, True)
    c0 = int(index[0, int(np.argmax(weight[0]))])
    return (-c0 * (points // n_ctrl)) % points


def _panel_row(dense, panels: int, per_panel: int, start: int):
    """A closed curve's samples from the knot at sample `start` round, cut at the seams and
    resampled panel by panel: `(panels·per_panel, 2)`, each panel from seam to seam."""
    ring = jnp.roll(dense, -start, axis=0)
    ring = jnp.concatenate([ring, ring[:1]], axis=0)
    step = dense.shape[0] // panels
    return jnp.concatenate([resample_arclength(ring[j * step: (j + 1) * step + 1], per_panel)
                            for j in range(panels)], axis=0)


def _flat(points, radius):
    """Points round a base circle as `(angle, radial offset)`, the angle unwrapped along."""
    return jnp.stack([jnp.unwrap(jnp.arctan2(points[:, 1], points[:, 0])),
                      jnp.hypot(points[:, 0], points[:, 1]) - radius], axis=-1)


def _seam_ridge(p: SkirtParams, xy, depth):
    """Raise each seam (its two columns) by `seam` cm along the row's outward normal, from
    nothing at the waistband to full height `_SEAM_TAPER` cm below it. `xy`: `(R, C, 2)`."""
    per, cols = p.cols // p.panels, p.cols
    height = p.seam * jnp.clip(depth / _SEAM_TAPER, 0, 1)
    for j in range(p.panels):
        a, b = (j * per - 1) % cols, j * per               # the seam's two columns
        t = xy[:, (b + 1) % cols] - xy[:, (a - 1) % cols]
        normal = jnp.stack([t[:, 1], -t[:, 0]], -1) / jnp.linalg.norm(t, axis=-1, keepdims=True)
        lift = height[:, None] * normal
        xy = xy.at[:, a].add(lift).at[:, b].add(lift)
    return xy


@eqx.filter_jit
def skirt_surface(params: SkirtParams, draws: StandardDraws):
    """The skirt's vertex grid `(rows, cols, 3)` and curve stack `(curves, cols, 3)`, for
    given standard draws (no interference check); `jit`-compiled."""
    p = params
    per = p.cols // p.panels
    depth = _depths(p)
    radius, _ = _profile(p, depth)
    sections = _koch_sections(p, draws)
    points = _dense_points(p)
    start = _first_knot(4 * p.n, points)

    def section(q, r):
        dense = bspline_curve(free_control_points(q, draws)[0], points, True)
        return _flat(_panel_row(dense, p.panels, per, start), r)

    below = jax.vmap(section)(sections, radius[1:])
    edges = jnp.arange(p.panels + 1, dtype=radius.dtype) * (_TWO_PI / p.panels)
    waist = jnp.concatenate([jnp.linspace(edges[j], edges[j + 1], per) for j in range(p.panels)])
    waist = jnp.stack([waist, jnp.zeros_like(waist)], -1)
    flat = jnp.concatenate([waist[None], below], axis=0)            # (m+1, cols, 2)
    t = jnp.linspace(0, 1, p.rows, dtype=radius.dtype)
    blend = bezier_blend(flat, t)
    row_depth = p.length * t
    row_radius = _profile(p, row_depth)[0]

    def place(fl, r, d):
        rad = r[:, None] + fl[..., 1]
        xy = jnp.stack([rad * jnp.cos(fl[..., 0]), rad * jnp.sin(fl[..., 0])], -1)
        xy = _seam_ridge(p, xy, d)
        z = jnp.broadcast_to(-d[:, None, None], xy.shape[:2] + (1,))
        return jnp.concatenate([xy, z], -1)

    return place(blend, row_radius, row_depth), place(flat, radius, depth)


@functools.lru_cache(maxsize=32)
def _panel_faces(rows: int, cols: int, panels: int) -> np.ndarray:
    """The grid's faces without the cells that would join one panel's last column to the
    next panel's first (the seams' columns are repeated)."""
    faces = grid_faces(rows, cols)
    cell = np.tile(np.arange(cols - 1), 2 * (rows - 1))
    seam = np.isin(cell, [j * (cols // panels) - 1 for j in range(1, panels)])
    return faces[~seam]


def _cloth_uv(grid: np.ndarray, panels: int, check: float) -> np.ndarray:
    """Texture coordinates in checks of the cloth: `u` the arc length along each row from its
    panel's centre line, `v` minus the distance down each column from the waist."""
    rows, cols, _ = grid.shape
    per = cols // panels
    u = np.empty((rows, cols))
    for j in range(panels):
        part = grid[:, j * per: (j + 1) * per]
        s = np.concatenate([np.zeros((rows, 1)), np.cumsum(
            np.linalg.norm(np.diff(part, axis=1), axis=-1), axis=1)], axis=1)
        u[:, j * per: (j + 1) * per] = s - 0.5 * s[:, -1:]
    down = np.concatenate([np.zeros((1, cols)), np.cumsum(
        np.linalg.norm(np.diff(grid, axis=0), axis=-1), axis=0)], axis=0)
    return np.stack([u, -down], -1).reshape(-1, 2) / check


@eqx.filter_jit
def _skirt_draws(params: SkirtParams, key, draws, max_tries: int):
    return _section_draws(lambda d: _koch_sections(params, d), params.n,
                          jnp.result_type(params.length), key, draws, max_tries,
                          pin=_pin_seams(params))


def skirt(params: SkirtParams | None = None, *, key=None, draws=None,
          max_tries: int = 100) -> ClothMesh:
    """A two-panel flared skirt on the dress form (Figs. 7, 9): the waistband on the form,
    the sections below closed free Koch curves round base circles that follow the form to
    the hip and widen below it, lofted by the Bézier blend (see the module docs). Regular
    folds by default; give `k`, `f` and a `key` for random ones.

    **Returns:** a `ClothMesh` (`rows × cols` grid, `cols/panels` columns a panel, each
    panel from seam to seam, so every seam column is there twice; `uv` in checks of the
    cloth).

    **Raises:** `InterferenceError` when folds still overlap after `max_tries` redraws."""
    p = SkirtParams() if params is None else params
    _require_key_for_jitter(p.k, p.f, key, draws)
    draws, ok, low = _skirt_draws(p, key, draws, max_tries)
    if not bool(ok):
        raise _overlap_error("skirt", p, max_tries, "hem_fabric")
    if float(low) <= 0:
        raise ParameterError("inward folds reach past the skirt's axis; lower hem_fabric")
    grid, stack = skirt_surface(p, draws)
    uv = _cloth_uv(np.asarray(grid, dtype=float), p.panels, float(p.check))
    mesh = ClothMesh(vertices=grid.reshape(-1, 3),
                     faces=jnp.asarray(_panel_faces(p.rows, p.cols, p.panels)),
                     uv=jnp.asarray(uv, dtype=grid.dtype), curves=stack,
                     shape=(p.rows, p.cols), draws=draws)
    gap = form_gap(mesh, p)
    if gap < 0:
        warnings.warn(f"the skirt cuts into the dress form by {-gap:.2f} cm; raise clearance, "
                      "lower hem_fabric, give more folds (n) or a longer length", stacklevel=2)
    return mesh


def form_gap(mesh: ClothMesh, params: SkirtParams) -> float:
    """The smallest radial gap (cm) between a skirt mesh and the dress form, over the depths
    where the form is; negative where the skirt cuts into it."""
    p = params
    v = np.asarray(mesh.vertices, dtype=float)
    on_form = -v[:, 2] <= float(p.waist_to_hip + p.below_hip)
    if not np.any(on_form):
        return float("inf")
    form = form_radius(v[on_form, 2], *(float(x) for x in (
        p.waist_girth, p.hip_girth, p.waist_to_hip, p.below_hip)))
    return float(np.min(np.hypot(v[on_form, 0], v[on_form, 1]) - form))
