"""The dress form of Fig. 7: a surface of revolution through a few measured girths.

Fig. 7 gives the form's waist girth 60 cm (radius `WR` 9.5) and hip girth 85 cm (`HR` 13.5),
15 cm from waist to hip and 11 cm of form below the hip (docs/model.md reads the OCR's "15" and
"11.0" so). The figure shows no torso above the waist; the one here is sized from the
Japanese women's size standard JIS L 4005, in which size 7YR has bust 80 cm and hip 85 cm
(the A body type's hip is 4 cm larger, size 9AR being bust 83, waist 64, hip 91; bust steps
by 3 cm a size): the paper's hip, with the bust of that size. The heights above the waist
(bust 18 cm, the shoulders 28.5 cm, neck 34 to 42 cm) and the neck and shoulder girths
are this project's choice for a form of that size, not measurements. Below the form a pole
and a foot plate stand it up, as a tailor's dummy stands.

Between two measured heights the radius follows a cosine ease (flat at every measured
height), so the waist is the narrowest and the bust and hip the widest places of the torso.
The skirt (`_skirt`) fits the same profile (`_lower_knots`), one source for both.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ._cloth import ClothMesh, _check_grid, _grid_uv, grid_faces
from ._defaults import FORM
from ._params import _require

__all__ = ["dress_form"]

_TWO_PI = 2 * math.pi
_POLE = 1.3    # the stand's pole radius, cm
_FOOT = 11.0   # the foot plate's radius, cm


def _lower_knots(waist_girth, hip_girth, waist_to_hip, below_hip, xp=np):
    """The form's measured heights and radii from the waist down, `(z, r)` (z = 0 at the
    waist, decreasing): waist, hip, and the form's lower edge, 4 % narrower than the hip."""
    wr, hr = waist_girth / _TWO_PI, hip_girth / _TWO_PI
    z = xp.stack([0.0 * wr, -waist_to_hip + 0.0 * wr, -(waist_to_hip + below_hip) + 0.0 * wr])
    return z, xp.stack([wr, hr, 0.96 * hr])


def _eased(z, zs, rs, xp=np):
    """The radius at heights `z` through the knots `(zs, rs)` (`zs` decreasing), by a cosine
    ease between neighbours; constant beyond the ends."""
    z = xp.clip(z, zs[-1], zs[0])
    i = xp.clip(xp.searchsorted(-zs, -z, side="right") - 1, 0, zs.shape[0] - 2)
    s = (zs[i] - z) / (zs[i] - zs[i + 1])
    return rs[i] + (rs[i + 1] - rs[i]) * (0.5 - 0.5 * xp.cos(math.pi * s))


def form_radius(z, waist_girth, hip_girth, waist_to_hip, below_hip, xp=np):
    """The form's radius at heights `z` (cm, 0 at the waist) from the waist to its lower
    edge (the part a skirt meets)."""
    zs, rs = _lower_knots(waist_girth, hip_girth, waist_to_hip, below_hip, xp)
    return _eased(z, zs, rs, xp)


def _form_knots(waist_girth, hip_girth, waist_to_hip, below_hip, bust_girth, stand):
    """All knots of the profile, top to bottom (numpy)."""
    upper = [(42.0, 34.0), (34.0, 36.0), (28.5, bust_girth - 6.0), (18.0, bust_girth)]
    z = [zz for zz, _ in upper]
    r = [g / _TWO_PI for _, g in upper]
    zl, rl = _lower_knots(waist_girth, hip_girth, waist_to_hip, below_hip)
    z, r = z + list(zl), r + list(rl)
    if stand > 0:
        bottom = z[-1]
        z += [bottom - 2.0, bottom - 2.0 - stand, bottom - 3.0 - stand, bottom - 5.0 - stand]
        r += [_POLE, _POLE, _FOOT, _FOOT]
    return np.asarray(z), np.asarray(r)


def _meridian(zs, rs, rows: int):
    """`rows` heights spread evenly by arc length along the profile's meridian, top first."""
    z = np.linspace(zs[0], zs[-1], 4096)
    r = _eased(z, zs, rs)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(z), np.diff(r)))])
    return np.interp(np.linspace(0.0, s[-1], rows), s, z)


def dress_form(waist_girth=FORM["waist_girth"], hip_girth=FORM["hip_girth"],
               waist_to_hip=FORM["waist_to_hip"], below_hip=FORM["below_hip"], *,
               bust_girth=80.0, stand=45.0, rows: int = 96, cols: int = 96) -> ClothMesh:
    """The dress form of Fig. 7 as a closed surface of revolution (top and bottom capped).

    **Arguments:** the paper's waist and hip girths (60, 85 cm), waist to hip (15 cm) and
    the form below the hip (11 cm); `bust_girth` (80 cm, JIS L 4005 size 7YR, see the module
    docs); `stand`, the length of the pole below the form (cm; 0 for none); `rows`, `cols`,
    the grid (rows spread evenly along the profile, angles round).

    **Returns:** a `ClothMesh` (`rows × cols` ring grid, then the top and bottom cap centres;
    z = 0 at the waist, outward normals; no curves, no draws)."""
    for name, v in (("waist_girth", waist_girth), ("hip_girth", hip_girth),
                    ("waist_to_hip", waist_to_hip), ("below_hip", below_hip),
                    ("bust_girth", bust_girth)):
        _require(name, v, np.asarray(v, float) > 0, f"{name} > 0 (cm)")
    _require("stand", stand, np.asarray(stand, float) >= 0, "stand >= 0 (cm)")
    _require("hip_girth", hip_girth, hip_girth > waist_girth, "hip_girth > waist_girth")
    _require("bust_girth", bust_girth, 36.0 < bust_girth - 6.0,
             "bust_girth > 42 cm (wider than the neck)")
    _check_grid(2, rows, cols)
    zs, rs = _form_knots(*(float(x) for x in (waist_girth, hip_girth, waist_to_hip, below_hip,
                                               bust_girth, stand)))
    z = _meridian(zs, rs, rows)
    r = _eased(z, zs, rs)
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
