"""The curtain of Fig. 8: a 200 × 200 cm cloth hung from a straight rail, random folds.

The top edge is the regular sine of eq. 1 (amplitude solved for the fabric length, the hooks
fixing the folds); the sections below are free modified Koch curves sharing one set of
standard draws, their jitter growing linearly to the hem (`_cloth`), each as long as the
fabric (`_cloth._matched`: a rectangle of cloth is as wide at the hem as at the rail), lofted
by the Bézier blend.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._cloth import (
    _DENSE,
    ClothMesh,
    _asfloat,
    _check_grid,
    _grid_uv,
    _koch_rows,
    _loft,
    _matched,
    _section_draws,
    grid_faces,
)
from ._fourier import sine_curve
from ._koch import InterferenceError, KochParams, StandardDraws, _require_key_for_jitter
from ._params import _concrete, _require, validate_koch
from ._spline import resample_arclength

__all__ = ["CurtainParams", "curtain", "curtain_surface"]


class CurtainParams(eqx.Module):
    """A curtain hung from a straight rail (Fig. 8). Defaults: 200 × 200 cm.

    - `n`: folds (half-waves) across; the top edge has exactly `n` regular folds.
    - `width`: the rail span (the chord of every section), cm.
    - `drop`: hanging length from the rail to the hem, cm.
    - `fabric`: the fabric width gathered onto the rail (cm), `> width`; every section,
      the top edge's sine and the Koch curves below it, is this long.
    - `h`, `e1`: the Koch coefficients of every section below the top edge.
    - `k`, `f`: the hem's jitter; section `i` of `m` gets `i/m` of it. The defaults are
      large enough to see: fold widths at the hem range over `chord/n ± 2k` (8 to 32 cm
      against 20), and each apex turns by up to `f` = 0.5 rad (29°), so neighbouring folds
      differ in width, depth and lean.
    - `curves`: number of sections `m + 1` (top edge and hem included).
    - `rows`, `cols`: the surface grid (down × across).
    """

    n: int = eqx.field(static=True, default=10)
    width: jax.Array = eqx.field(converter=_asfloat, default=200.0)
    drop: jax.Array = eqx.field(converter=_asfloat, default=200.0)
    fabric: jax.Array = eqx.field(converter=_asfloat, default=400.0)
    h: jax.Array = eqx.field(converter=_asfloat, default=0.5)
    e1: jax.Array = eqx.field(converter=_asfloat, default=0.2)
    k: jax.Array = eqx.field(converter=_asfloat, default=8.0)
    f: jax.Array = eqx.field(converter=_asfloat, default=0.6)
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
        section `i` of `m` has `i/m` of the hem's jitter. Their `fabric` is the paper's (the
        fabric width); `curtain_surface` raises it so that each spline is that long."""
        m = self.curves - 1
        w = jnp.arange(1, m + 1, dtype=jnp.result_type(self.width)) / m
        ones = jnp.ones_like(w)
        return KochParams(n=self.n, chord=self.width * ones, fabric=self.fabric * ones,
                          h=self.h * ones, e1=self.e1 * ones, k=w * self.k, f=w * self.f)


def _length_matched(p: CurtainParams, draws) -> KochParams:
    sections = p.sections()
    return _matched(sections, draws, sections.fabric, _DENSE * p.cols)


@eqx.filter_jit
def curtain_surface(params: CurtainParams, draws: StandardDraws):
    """The curtain's vertex grid `(rows, cols, 3)` and its curve stack `(curves, cols, 3)`,
    for given standard draws (no interference check); `jit`-compiled."""
    p = params
    top = resample_arclength(sine_curve(p.n, p.width, p.fabric, _DENSE * p.cols), p.cols)
    return _loft(top, _koch_rows(_length_matched(p, draws), draws, p.cols), p.drop, p.rows)


@eqx.filter_jit
def _curtain_draws(params: CurtainParams, key, draws, max_tries: int):
    return _section_draws(lambda d: _length_matched(params, d), params.n,
                          jnp.result_type(params.width), key, draws, max_tries)[:2]


def curtain(params: CurtainParams | None = None, *, key=None, draws=None,
            max_tries: int = 100) -> ClothMesh:
    """A curtain mesh (Fig. 8): top edge a regular sine, sections below free Koch curves as
    long as the fabric, with jitter growing to the hem, lofted by the Bézier blend.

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
