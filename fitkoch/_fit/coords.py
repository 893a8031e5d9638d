"""Fit coordinates: a problem's static description (`_Spec`) and its unconstrained
coordinates `theta` carried to the model's parameters and standard draws.

`h = sigmoid(u_h)`, `e1 = sigmoid(u_e1)`, `fabric = chord·(1 + softplus(u_L))` (when free),
division shifts `K_CAP·(chord/n)·tanh(z)` (open curves: the crossings stay in order; closed
curves: the folds' log-widths, `_free_spacing`), apex turns `F_CAP·tanh(w)`, a closed
curve's shares of the excess fabric (log-shares, `_gather`); the fold
count given, or fitted in a range (`_folds`); a closed curve's size, phase and centre, an open
one's span, turn and place with free ends (`_chord`, `_place`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._koch import FREE_DEPTH, KochParams, StandardDraws
from .options import FitOptions

K_CAP = 0.45     # division shifts stay within K_CAP·chord/n (open curves)
F_CAP = 1.2      # apex turns stay within F_CAP radians


class _Spec(NamedTuple):
    """Static description of one fit problem (its shapes, the branches taken and the
    `FitOptions` it is solved with): a static argument of every traced program, so that
    another description compiles another program."""

    capacity: int      # folds held (padded past the fold count)
    samples: int       # arc-length samples of the target; the model has DENSE times as many
    loss: str          # "arclength" or "chamfer"
    fabric_free: bool
    turns: int         # apex turns fitted per fold: 0 (none), 1 (level 1) or 3 (all)
    closed: bool = False
    relaxed: bool = False   # the fold count is a fitted real number (open curves)
    solver: str = "lm"
    polyline: bool = True   # the target's points are ordered (chamfer: match to segments)
    ends_free: bool = False  # open curves: the target's ends lie somewhere on the model hem
    options: FitOptions = FitOptions()


def _chord(theta, args, spec: _Spec):
    """The chord: given by an open target's ends (free ends: fitted as `chord·exp(u_span)`,
    the whole hem's span); a closed curve's base circumference is fitted as
    `2π·R0·exp(u_R)`."""
    if spec.closed:
        return 2 * math.pi * args["radius0"] * jnp.exp(theta["radius"])
    if spec.ends_free:
        return args["chord"] * jnp.exp(theta["span"])
    return args["chord"]


def _folds(theta, args, spec: _Spec):
    """The fold count: given (`args`), or fitted in `[n_lo, n_hi]` through a sigmoid."""
    if spec.relaxed:
        return args["n_lo"] + (args["n_hi"] - args["n_lo"]) * jax.nn.sigmoid(theta["folds"])
    return args["folds"]


def _unpack(theta, args, spec: _Spec):
    """The natural parameters, standard draws and fold count of a parameter vector."""
    chord, fabric, folds = _chord(theta, args, spec), args["fabric"], _folds(theta, args, spec)
    h = jax.nn.sigmoid(theta["h"])
    e1 = jax.nn.sigmoid(theta["e1"])
    if spec.fabric_free:
        fabric = chord * (1 + jax.nn.softplus(theta["fabric"]))
    kscale = _shift_scale(chord, folds, spec)
    div = _free_spacing(theta["div"], folds, spec) if spec.closed else jnp.tanh(theta["div"])
    turn = jnp.tanh(theta["turn"]) * args["turns_on"]  # 0: the turns are held at zero
    if spec.turns < 2**FREE_DEPTH - 1:
        turn = jnp.concatenate(
            [turn, jnp.zeros((spec.capacity, 2**FREE_DEPTH - 1 - spec.turns), turn.dtype)], 1)
    params = KochParams(n=spec.capacity, chord=chord, fabric=fabric, h=h, e1=e1, k=kscale,
                        f=F_CAP, closed=spec.closed)
    gather = _gather(theta["gather"], chord, fabric, folds, spec) if spec.closed else None
    return params, StandardDraws(div=div, turn=turn, gather=gather), folds


def _shift_scale(chord, folds, spec: _Spec):
    """The unit of the standard draws of the shifts: the fold width `chord/n` of a closed
    curve, the cap `K_CAP·chord/n` of an open one."""
    return chord / folds if spec.closed else K_CAP * chord / folds


def _free_spacing(z, folds, spec: _Spec):
    """Closed curves: the division points from the folds' log-widths. Fold `j`'s width is
    `l·exp(s_j)/Σ exp(s)` over the active folds, `s_j = z_j` and the last active fold's
    `s = 0`; the crossings are the running sums. Any ordered set of crossings round the loop
    is reached (with the phase), so a drape whose nodes bunch on one side, further than the
    paper's bounded jitter (`|shift| < l/(2n)`) allows, is still fitted. **Returns:** the
    standard draws `ξ` of `division_points` for `k = l/n`: the crossings' shifts from their
    regular places in units of `l/n` (not bounded by 1)."""
    i = jnp.arange(spec.capacity, dtype=z.dtype)
    s = jnp.where(i == folds - 1, 0.0, jnp.concatenate([z, jnp.zeros((1,), z.dtype)]))
    active = i < folds
    e = jnp.where(active, jnp.exp(jnp.where(active, jnp.clip(s, -30, 30), 0.0)), 0.0)
    cross = jnp.cumsum(e / jnp.sum(e))[:-1]            # crossings 1 .. capacity-1 (fractions)
    return (cross - i[1:] / folds) * folds


def _gather(z, chord, fabric, folds, spec: _Spec):
    """Closed curves: how the excess fabric `L - l` is shared out among the folds, from
    log-shares as the widths are (`_free_spacing`): fold `j` keeps `(L - l)·exp(s_j)/Σ exp(s)`,
    all equal at `z = 0` (the paper's model). **Returns:** `StandardDraws.gather` for
    `k = l/n`: the fabric division points' extra shifts in units of `l/n`."""
    return _free_spacing(z, folds, spec) * (fabric - chord) / chord


def _place(curve, theta, spec: _Spec):
    """Closed curves and open ones with free ends: turn the model by the fitted phase and move
    it by the fitted centre (open: the model's first end from the target's)."""
    if not (spec.closed or spec.ends_free):
        return curve
    c, s = jnp.cos(theta["phase"]), jnp.sin(theta["phase"])
    return curve @ jnp.stack([jnp.stack([c, s]), jnp.stack([-s, c])]) + theta["centre"]


def _thetas(spec: _Spec, h, e1, fabric_ratio: float, phase, dtype):
    """Starting parameter vectors, one per entry of the arrays `h`, `e1`, `phase` (numpy, with
    a leading batch axis): the given `h`, `e1`, regular folds (latents zero), the fabric
    ratio, a closed curve at the target's size and centre turned by `phase`."""
    h, e1, phase = (np.asarray(x, dtype=dtype) for x in (h, e1, phase))
    b = h.shape[0]
    theta = {"h": np.log(h / (1 - h)), "e1": np.log(e1 / (1 - e1)),
             "div": np.zeros((b, spec.capacity - 1), dtype),
             "turn": np.zeros((b, spec.capacity, spec.turns), dtype)}
    if spec.fabric_free:
        theta["fabric"] = np.full(b, math.log(math.expm1(fabric_ratio - 1)), dtype)
    if spec.closed:
        theta.update(radius=np.zeros(b, dtype), phase=phase, centre=np.zeros((b, 2), dtype),
                     gather=np.zeros((b, spec.capacity - 1), dtype))
    elif spec.ends_free:
        theta.update(span=np.zeros(b, dtype), phase=np.zeros(b, dtype),
                     centre=np.zeros((b, 2), dtype))
    return theta


def _resize(theta, spec: _Spec):
    """A solution carried to another capacity or number of fitted turns: the first folds'
    latents kept, new ones zero (regular), the rest dropped. (numpy: a solution is on the
    host, and `jnp.pad` compiled a program for each shape.)"""
    out = dict(theta)
    div = np.asarray(theta["div"])[: spec.capacity - 1]
    out["div"] = np.pad(div, (0, spec.capacity - 1 - div.shape[0]))
    turn = np.asarray(theta["turn"])[: spec.capacity, : spec.turns]
    out["turn"] = np.pad(turn, ((0, spec.capacity - turn.shape[0]),
                                (0, spec.turns - turn.shape[1])))
    if "gather" in theta:
        g = np.asarray(theta["gather"])[: spec.capacity - 1]
        out["gather"] = np.pad(g, (0, spec.capacity - 1 - g.shape[0]))
    out.pop("folds", None)
    return out


def _free_params(n: int, spec: _Spec) -> int:
    """The fitted coordinates of `n` active folds (the criterion's parameter count)."""
    extra = 4 if spec.closed or spec.ends_free else 0  # radius (span), phase, centre
    shares = (n - 1) * (2 if spec.closed else 1)       # widths (and a closed curve's excess)
    return 2 + int(spec.fabric_free) + extra + shares + spec.turns * n
