"""The curtain of Fig. 8: a 200 × 200 cm cloth hung from a straight rail, random folds.

The top edge is the regular sine of eq. 1 (amplitude solved for the fabric length, the hooks
fixing the folds); the sections below are free modified Koch curves sharing one set of
standard draws, their jitter growing linearly to the hem (`_cloth`), each as long as the
fabric (`_cloth._matched`: a rectangle of cloth is as wide at the hem as at the rail), lofted
by the Bézier blend.

Departure from the paper: besides its `k` (fold sizes) and `f` (turns), a random curtain
shares its excess fabric out unevenly among the folds (`uneven`, through
`StandardDraws.gather`). With the paper's draws every fold keeps the same excess
`(L - l)/n`, so fold depths vary only with fold widths (by some 20 % at the defaults) and
the hem reads as nearly regular; the closed fits found the folds of real drape tests sharing
their excess very unevenly (docs/design.md, "Uneven excess"), and so do curtains.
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
    _require_numbers,
    _static_int,
    _check_grid,
    _grid_uv,
    _koch_rows,
    _loft,
    _matched,
    _overlap_error,
    _section_draws,
    grid_faces,
)
from ._defaults import CURTAIN
from ._fourier import sine_curve
from ._koch import (
    KochParams,
    StandardDraws,
    draw_standard,
)
from ._params import _concrete, _require, _require_key_for_jitter, validate_koch
from ._spline import resample_arclength

__all__ = ["CurtainParams", "curtain", "curtain_surface"]


class CurtainParams(eqx.Module):
    """A curtain hung from a straight rail (Fig. 8). Defaults: 200 × 200 cm.

    - `n`: folds (half-waves) across; the top edge has exactly `n` regular folds.
    - `width`: the rail span (the chord of every section), cm.
    - `drop`: hanging length from the rail to the hem, cm.
    - `fabric`: the fabric width gathered onto the rail (cm), `> width`; every section,
      the top edge's sine and the Koch curves below it, is this long.
    - `h`, `e1`: the Koch coefficients of every section below the top edge. Each section
      is made as long as its fabric (`_cloth`: the departure from the paper), so they shape
      the folds more than they set their depth, which the cloth gathered sets: with no
      jitter the hem's depth (front to back) goes from 30.0 to 33.8 cm as `e1` goes from 0
      to 0.9 (the length that `e1` takes back is put back), and from 33.9 to 27.3 cm as
      `h` goes from 0.05 to 0.95. A free `buckling_curve`, not matched, is flattened by
      `e1` (3.1 cm deep at 0.9) and shortened with it (203 cm of 400).
    - `k`, `f`: the hem's jitter; section `i` of `m` gets `i/m` of it. The defaults are
      large enough to see: fold widths at the hem range over `chord/n ± 2k` (8 to 32 cm
      against 20), and each apex turns by up to `f` = 0.6 rad (34°), so neighbouring folds
      differ in width, depth and lean.
    - `uneven`: how unevenly the hem's folds share the excess fabric, `0 <= uneven < 1`:
      fold `i` of the hem keeps `(L - l)/n·(1 + uneven·(ξ_i - ξ_{i-1})/2)`, `ξ` uniform in
      [-1, 1] (drawn with the key; section `i` of `m` gets `i/m` of it, as of `k`). 0 is
      the paper's model.
    - `curves`: number of sections `m + 1` (top edge and hem included).
    - `rows`, `cols`: the surface grid (down × across).
    """

    n: int = eqx.field(static=True, converter=_static_int, default=CURTAIN["n"])
    width: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["width"])
    drop: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["drop"])
    fabric: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["fabric"])
    h: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["h"])
    e1: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["e1"])
    k: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["k"])
    f: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["f"])
    uneven: jax.Array = eqx.field(converter=_asfloat, default=CURTAIN["uneven"])
    curves: int = eqx.field(static=True, converter=_static_int, default=CURTAIN["curves"])
    rows: int = eqx.field(static=True, converter=_static_int, default=CURTAIN["rows"])
    cols: int = eqx.field(static=True, converter=_static_int, default=CURTAIN["cols"])

    def __check_init__(self):
        _require_numbers(self)
        leaves = (self.width, self.drop, self.fabric, self.h, self.e1, self.k, self.f,
                  self.uneven)
        if _concrete(*leaves):
            u = np.asarray(self.uneven)
            _require("uneven", self.uneven, (u >= 0) & (u < 1), "0 <= uneven < 1")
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


_GATHER_STREAM = 0x6A7  # the key's sub-stream for the uneven shares of the excess


def _uneven_draws(p: CurtainParams, key, draws):
    """The given draws; else, with a key, fresh ones whose `gather` shares the excess out
    unevenly (`CurtainParams.uneven`); else `None` (regular folds)."""
    if draws is not None or key is None:
        return draws
    dt = jnp.result_type(p.width)
    d = draw_standard(key=key, n=p.n, dtype=dt)
    if not (float(p.uneven) > 0 and float(p.k) > 0) or p.n < 2:
        return d
    xi = jax.random.uniform(jax.random.fold_in(key, _GATHER_STREAM), (p.n - 1,), dt, -1.0, 1.0)
    excess = (p.fabric - p.width) / p.n
    return StandardDraws(div=d.div, turn=d.turn, gather=p.uneven * excess / (2 * p.k) * xi)


@eqx.filter_jit
def _curtain_draws(params: CurtainParams, key, draws, max_tries: int):
    return _section_draws(lambda d: _length_matched(params, d), params.n,
                          jnp.result_type(params.width), key, draws, max_tries)[:2]


def curtain(params: CurtainParams | None = None, *, key=None, draws=None,
            max_tries: int = 100) -> ClothMesh:
    """A curtain mesh (Fig. 8): top edge a regular sine, sections below free Koch curves as
    long as the fabric, with jitter growing to the hem, lofted by the Bézier blend.

    **Arguments:** `params` (defaults: `CurtainParams()`, whose jitter `k = 8`, `f = 0.6`
    needs a key: `curtain(key=jax.random.key(0))`); `key`, a PRNG key for the draws; `draws`,
    standard draws to use instead (shape `(n-1,)` and `(n, 3)`, and `gather` `(n-1,)` or
    `None`), such as `mesh.draws`; `max_tries`.

    **Returns:** a `ClothMesh` (`rows × cols` grid, x across, z up, front towards -y).

    **Raises:** `InterferenceError` when folds still overlap after `max_tries` redraws."""
    p = CurtainParams() if params is None else params
    _require_key_for_jitter(p.k, p.f, key, draws)
    draws, ok = _curtain_draws(p, key, _uneven_draws(p, key, draws), max_tries)
    if not bool(ok):
        raise _overlap_error("curtain", p, max_tries, "fabric")
    grid, stack = curtain_surface(p, draws)
    return ClothMesh(vertices=grid.reshape(-1, 3), faces=jnp.asarray(grid_faces(p.rows, p.cols)),
                     uv=jnp.asarray(_grid_uv(p.rows, p.cols, 1.0), dtype=grid.dtype),
                     curves=stack, shape=(p.rows, p.cols), draws=draws)
