"""Residuals: the data residuals of a problem (by arc length, or nearest-point both ways,
matched at every evaluation) and the prior's residuals on the latent shifts and turns; the
Jacobian of a fixed-count nearest-point problem's residuals from their structure
(`_jacobian`, for the solver's normal equations).
"""

from __future__ import annotations

import jax
import jax.flatten_util
import jax.numpy as jnp

from .._spline import SplineBand, resample_spline, spline_band
from .coords import _Spec, _folds, _place
from .sampling import _control
from .targets import DENSE

LEASH = 0.1      # the prior's weight on the latents' coordinates, relative to the draws'
FIXED_PRIOR = 0.05   # the latents' fixed prior weight (the fits' default; starts a fitted prior)
# Free ends: the weight (cm) of the prior that pulls the whole hem's span, turn and shift
# towards the target's own, per 5 % of the chord (or 0.05 rad): a ridge that keeps a model
# hem reaching past the target's ends from drifting, far below what the data say.
PLACE_WEIGHT = 0.01


def _nearest_index(pts, curve):
    """For each of `pts` (N, 2), the index of the nearest of `curve` (M, 2). The (M, N) table
    is built per coordinate and reduced over its major axis, which XLA vectorises on CPUs
    (twice as fast as the (N, M, 2) form reduced over its minor axis)."""
    table = ((curve[:, None, 0] - pts[None, :, 0]) ** 2
             + (curve[:, None, 1] - pts[None, :, 1]) ** 2)
    return jnp.argmin(table, axis=0)


def _match(pts, curve, closed: bool, stride: int = 1):
    """Where each of `pts` is nearest to the polyline `curve`: `(j0, j1, t)`, the segment's
    ends and the place along it (`(1 - t)·curve[j0] + t·curve[j1]`). No derivative flows
    through the match. With `stride > 1` the nearest vertex is looked for among every
    `stride`-th vertex first, then among the `2·stride + 1` around it (a quarter of the
    work for a curve sampled `stride` times denser than the points; the same vertex unless
    two stretches of the curve come within a few samples of each other)."""
    fixed = jax.lax.stop_gradient(curve)
    m = curve.shape[0]
    if stride > 1:
        rough = stride * _nearest_index(pts, fixed[::stride])
        window = rough[:, None] + jnp.arange(-stride, stride + 1)
        window = window % m if closed else jnp.clip(window, 0, m - 1)
        d = jnp.sum((fixed[window] - pts[:, None, :]) ** 2, -1)
        i = jnp.take_along_axis(window, jnp.argmin(d, axis=1)[:, None], axis=1)[:, 0]
    else:
        i = _nearest_index(pts, fixed)
    if closed:
        lo, hi = (i - 1) % m, (i + 1) % m
    else:
        lo, hi = jnp.maximum(i - 1, 0), jnp.minimum(i + 1, m - 1)

    def on_segment(j0, j1):
        a, b = fixed[j0], fixed[j1]
        ab = b - a
        t = jnp.clip(jnp.sum((pts - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-300),
                     0, 1)
        return t, jnp.sum((a + t[:, None] * ab - pts) ** 2, -1)

    t_lo, d_lo = on_segment(lo, i)
    t_hi, d_hi = on_segment(i, hi)
    use_lo = d_lo <= d_hi
    return (jnp.where(use_lo, lo, i), jnp.where(use_lo, i, hi),
            jax.lax.stop_gradient(jnp.where(use_lo, t_lo, t_hi)))


def _at(curve, j0, j1, t):
    """The points at `t` on the segments `curve[j0] -> curve[j1]`."""
    return (1 - t)[:, None] * curve[j0] + t[:, None] * curve[j1]


def _target_points(args, spec: _Spec, name: str = "points"):
    """The target's `points` (or `outline`) as the model sees them: an open target flipped
    to the side of fold 1 (`sign`)."""
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    return args[name] if spec.closed else args[name] * flip


def _matches(dense, args, spec: _Spec):
    """The nearest-point matches both ways at the model curve `dense`: each target point to
    the model's polyline, and each of `samples` model points to the target's outline (`DENSE`
    times as dense as its points; or its nearest point, unordered targets). Each match keeps
    its segment's ends (fixed) and its place `t` along it, for `_across`."""
    pts = _target_points(args, spec)
    fixed = jax.lax.stop_gradient(dense)
    coarse = fixed[::DENSE]
    j0, j1, t = _match(pts, dense, spec.closed, stride=DENSE)
    out = {"near_j0": j0, "near_j1": j1, "near_t": t, "near_a": fixed[j0], "near_b": fixed[j1]}
    if spec.polyline:
        line = _target_points(args, spec, "outline")
        # The outline is DENSE times as dense as the model's samples: coarse to fine, as
        # the forward match (a quarter of the distance table; docs/design.md).
        b0, b1, tb = _match(coarse, line, spec.closed, stride=DENSE)
        out.update(back=_at(line, b0, b1, tb), back_a=line[b0], back_b=line[b1], back_t=tb,
                   back_j0=b0, back_j1=b1)
    else:
        out["back"] = pts[_nearest_index(coarse, pts)]
    return out


def _across(r, a, b, t):
    """The residual vectors `r` (K, 2) of matches at `t` on the fixed segments `a -> b`:
    where the match lies inside its segment, `r`'s part across the segment (the same value:
    a nearest point inside a segment is straight across from the point); at a segment's end,
    `r` itself. What changes is the Jacobian: a point that slides along the curve keeps its
    distance, and the Gauss–Newton model no longer charges the solver for the slide (the
    point-to-plane form of the matching). With plain point-to-point vectors the solver
    crept along the curve in small steps and seldom met its tolerance. Taken where
    `FitOptions.across` (the default) says so (`_data_residuals`)."""
    e = b - a
    sq = jnp.sum(e * e, -1)
    inside = (t > 0) & (t < 1) & (sq > 0)
    normal = jnp.stack([-e[:, 1], e[:, 0]], -1) / jnp.sqrt(jnp.where(sq > 0, sq, 1.0))[:, None]
    across = normal * jnp.sum(normal * r, -1)[:, None]
    return jnp.where(inside[:, None], across, r)


def _across_for(spec: _Spec):
    """The map of a nearest-point residual's vectors: `_across` where `FitOptions.across`
    says so, else the vectors as they are."""
    return _across if spec.options.across else (lambda r, a, b, t: r)


def _data_residuals(theta, args, spec: _Spec):
    """The data residuals: by arc length (the model resampled evenly against the target's
    resampled points), or nearest-point both ways (`_matches`)."""
    ctrl, basis = _control(theta, args, spec)
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    if spec.loss == "arclength":  # open curves (no placing)
        # A relaxed count's matrix moves with the count; a fixed count's band comes with it.
        band = (spline_band(basis) if spec.relaxed
                else SplineBand(args["band_first"], args["band_lo"]))
        model = resample_spline(ctrl, basis, spec.samples, band)
        return (model - args["resampled"] * flip).reshape(-1)
    # Nearest-point residuals both ways: from the target's points to the model curve, and
    # from `samples` points of the model to the target, matched at every evaluation. The
    # matched model points are rows of the sampling matrix times the control points (the
    # rows sum to one, so placing commutes), which keeps the Jacobian a matrix product.
    across = _across_for(spec)
    pts = _target_points(args, spec)
    m, rows = _matched_rows(ctrl, basis, theta, args, spec)
    near = _place(rows @ ctrl, theta, spec)
    coarse = _place(basis[::DENSE] @ ctrl, theta, spec)
    fwd = across(pts - near, m["near_a"], m["near_b"], m["near_t"]) * args["live"][:, None]
    back = coarse - m["back"]
    if spec.polyline:
        back = across(back, m["back_a"], m["back_b"], m["back_t"])
    return jnp.concatenate([fwd.reshape(-1), (back * _back_weights(m, args, spec)[:, None]
                                              ).reshape(-1)])


def _matched_rows(ctrl, basis, theta, args, spec: _Spec):
    """The nearest-point matches at the model (`_matches`) and the rows of the sampling
    matrix that give the model points matched to the target's points (fixed weights)."""
    m = _matches(_place(basis @ ctrl, theta, spec), args, spec)
    t = m["near_t"][:, None]
    return m, (1 - t) * basis[m["near_j0"]] + t * basis[m["near_j1"]]


def _data_jacobian(theta, args, spec: _Spec):
    """The Jacobian of the nearest-point data residuals (`_data_residuals`, fixed fold
    count) as `(rows, coordinates)`, built from its structure instead of one forward pass
    of the whole model per coordinate: the control points' Jacobian (one forward pass of
    the Koch construction per coordinate) times the matched rows of the sampling matrix
    in one matrix product, then each point's placing and its across projection, which are
    linear in the point and are applied as the 2×2 maps they are. Equal to `jax.jacfwd` of
    the residuals to rounding (tested); `lm._NormalLevenbergMarquardt` forms the normal
    equations from it (`batch._solve_one`)."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def control(x):  # the control points, with themselves and the sampling matrix as aux
        ctrl, basis = _control(unravel(x), args, spec)
        return ctrl, (ctrl, basis)

    jc, (ctrl, basis) = jax.jacfwd(control, has_aux=True)(flat)   # jc: (C, 2, p)
    m, rows = _matched_rows(ctrl, basis, theta, args, spec)
    both = jnp.concatenate([rows, basis[::DENSE]])
    y = both @ ctrl
    # Placing is a turn and a shift: `dy` turned, plus the placing's own coordinates.
    turn = jax.jacfwd(lambda v: _place(v[None], theta, spec)[0])(jnp.zeros(2, y.dtype))
    jy = (jnp.einsum("ij,njp->nip", turn, jnp.einsum("nc,cjp->njp", both, jc))
          + jax.jacfwd(lambda x: _place(y, unravel(x), spec))(flat))
    k = rows.shape[0]

    across = _across_for(spec)

    def project(a, b, t):  # the residuals' map is linear in its vectors: its 2×2 at each
        return jax.vmap(jax.jacfwd(lambda r, a, b, t: across(r[None], a[None], b[None],
                                                             t[None])[0]))(
            jnp.zeros_like(a), a, b, t)

    fwd = -jnp.einsum("nij,njp->nip", project(m["near_a"], m["near_b"], m["near_t"]),
                      jy[:k]) * args["live"][:, None, None]
    back = jy[k:]
    if spec.polyline:
        back = jnp.einsum("nij,njp->nip", project(m["back_a"], m["back_b"], m["back_t"]),
                          back)
    back = back * _back_weights(m, args, spec)[:, None, None]
    return jnp.concatenate([fwd.reshape(-1, flat.size), back.reshape(-1, flat.size)])


def _jacobian(args, theta, spec: _Spec):
    """The Jacobian of every residual (`_residuals`) of a fixed-count nearest-point
    problem: the data's by `_data_jacobian`, the prior's by forward mode (each row an
    elementwise function of one coordinate)."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    prior = jax.jacfwd(lambda x: _prior_residuals(
        unravel(x), _folds(unravel(x), args, spec), args, spec))(flat)
    return jnp.concatenate([_data_jacobian(theta, args, spec), prior])


def _back_weights(m, args, spec: _Spec):
    """Which of the model's `samples` points are matched back to the target: not those
    matched into a gap of the target's outline (its bridging segments, open or closed), and,
    with free ends, only those between the model places that the target's live points match
    (the rest of the model hem lies beyond the target's ends); for a sparse target's own
    points, all of them weighted by `sqrt(data_rows / rows)`. Piecewise constant: no
    derivative."""
    w = jnp.ones(m["back"].shape[0], m["back"].dtype)
    if "data_rows" in args:   # a sparse target's own points (`problems._sparse_points`)
        w = w * jnp.sqrt(args["data_rows"] / args["points"].shape[-2])
    if spec.polyline and "outline_live" in args:   # (a closed outline's: where it has gaps)
        w = w * args["outline_live"][m["back_j0"]] * args["outline_live"][m["back_j1"]]
    if spec.ends_free:
        j = jnp.arange(w.shape[0]) * DENSE
        live = args["live"] > 0
        big = jnp.iinfo(m["near_j0"].dtype).max
        lo = jnp.min(jnp.where(live, m["near_j0"], big))
        hi = jnp.max(jnp.where(live, m["near_j1"], -1))
        w = w * ((j >= lo) & (j <= hi)).astype(w.dtype)
    return jax.lax.stop_gradient(w)


def _prior_residuals(theta, folds, args, spec: _Spec):
    """Gaussian prior on the shifts, turns (and a closed curve's excess shares), as residuals (active folds only): weights
    `prior = (w_shift, w_turn)` on the standard draws `tanh(z)`, and `LEASH` times those on
    the coordinates `z` themselves, which keeps a draw that runs into the cap from drifting
    off to infinity (where its gradient vanishes and the solver never settles)."""
    i = jnp.arange(spec.capacity, dtype=theta["div"].dtype)
    w_div = jnp.clip(folds - 1 - i[:-1], 0, 1)
    w_turn = jnp.clip(folds - i, 0, 1)[:, None]

    def prior(z, w, scale):
        return jnp.concatenate([(scale * w * jnp.tanh(z)).reshape(-1),
                                (LEASH * scale * w * z).reshape(-1)])

    out = [prior(theta["div"], w_div, args["prior"][0]),
           prior(theta["turn"], w_turn, args["prior"][1])]
    if spec.closed:   # the excess's log-shares, weighted as the widths' are
        out.append(prior(theta["gather"], w_div, args["prior"][0]))
    if spec.ends_free:  # a weak pull of the hem's ends towards the target's (a ridge)
        out.append(PLACE_WEIGHT * jnp.concatenate([
            theta["span"][None] / 0.05, theta["phase"][None] / 0.05,
            theta["centre"] / (0.05 * args["chord"])]))
    if spec.relaxed:  # what each fold costs in the criterion, as a residual
        out.append((jnp.sqrt(args["penalty"]) * jnp.sqrt(folds))[None])  # finite at penalty 0
    return jnp.concatenate(out)


def _residuals(theta, args, spec: _Spec):
    """Every residual of a problem: the data's (`_data_residuals`), then the prior's."""
    return jnp.concatenate([_data_residuals(theta, args, spec),
                            _prior_residuals(theta, _folds(theta, args, spec), args, spec)])


def _data_count(args, spec: _Spec) -> int:
    """How many of the residuals are the data's (they come first)."""
    if spec.loss == "arclength":
        return 2 * spec.samples
    return 2 * args["points"].shape[-2] + 2 * spec.samples
