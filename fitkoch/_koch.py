"""The modified Koch buckling curve (docs/model.md, "One buckling curve").

One code path for the geometry. `fold_polylines` builds the folds level by level; each level
`j >= 2` is multiplied by a gate in [0, 1]:

- free mode: two levels, both gates 1;
- constrained mode: gate `j` is 1 while the fold is still shorter than its fabric length
  `L_i` (the paper's "subdivide until the fold is as long as its fabric"), else 0, up to a
  maximum depth; a gated-off level only inserts midpoints, so the polyline is unchanged;
- relaxed (`tau > 0`): the same gates are sigmoids of the fold's relative shortfall
  `(L_i - length) / (tau·L_i)`, a smooth surrogate whose `tau -> 0` limit is the hard rule.

The random parts are the standard draws `ξ ∈ [-1, 1]` (`StandardDraws`), one per interior
division point (shift `k·ξ`) and one per apex (turn `f·ξ`), from a key or given (a fit's latents).
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._params import KochParams, ParameterError, _require_key_for_jitter, validate_koch
from ._spline import bspline_curve, resample_arclength

__all__ = [
    "StandardDraws",
    "BucklingCurve",
    "InterferenceError",
    "draw_standard",
    "division_points",
    "fold_polylines",
    "free_control_points",
    "round_circle",
    "fold_interference",
    "generate_curve",
    "buckling_curve",
]

FREE_DEPTH = 2


class InterferenceError(RuntimeError):
    """Folds on the same side still overlap after the allowed number of fresh draws."""


class StandardDraws(eqx.Module):
    """The standard random draws of one curve, all in [-1, 1].

    - `div`: shape `(n - 1,)`, the interior division points' shifts in units of `k`.
    - `turn`: shape `(n, 2**depth - 1)`, each apex's turn in units of `f`, level by level:
      level `j` uses columns `2**(j-1) - 1` to `2**j - 2` (one per segment it subdivides).
    - `gather`: `None` (the paper's model), or shape `(n - 1,)`: extra shifts of the fabric's
      division points `b_i` alone, in units of `k`. The paper shifts `a_i` and `b_i` by the
      same amount, so every fold keeps the same excess fabric `(L - l)/n`; with `gather`
      fold `i` keeps `(L - l)/n + k·(gather_i - gather_{i-1})`: the excess is shared out
      unevenly, a fold may be deep and narrow or wide and shallow. Not a paper draw (random
      generation never makes it): the closed fits use it, because the folds of real drape
      tests share their excess very unevenly (docs/design.md, "Uneven excess").
    """

    div: jax.Array
    turn: jax.Array
    gather: jax.Array | None = None

    @property
    def depth(self) -> int:
        return int(math.log2(self.turn.shape[-1] + 1))

    @classmethod
    def zeros(cls, n: int, depth: int = 2, dtype=None) -> "StandardDraws":
        """All-zero draws: regular folds (no shifts, no turns)."""
        return _zero_draws(n, depth, jnp.result_type(float) if dtype is None else dtype)


def draw_standard(*, key, n: int, depth: int = FREE_DEPTH, dtype=None) -> StandardDraws:
    """Uniform standard draws in [-1, 1] for a curve of `n` folds subdivided `depth` levels.
    They depend on the key and on `dtype`: one seed draws other jitter in float32 than in
    float64 (measured: curves up to 3 cm apart on a 100 cm hem)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    xi = jax.random.uniform(key, (n - 1 + n * (2**depth - 1),), dtype, -1.0, 1.0)
    return StandardDraws(div=xi[: n - 1], turn=xi[n - 1:].reshape(n, 2**depth - 1))


def _zero_draws(n: int, depth: int, dtype) -> StandardDraws:
    return StandardDraws(div=jnp.zeros((n - 1,), dtype), turn=jnp.zeros((n, 2**depth - 1), dtype))


def _default_draws(n: int, depth: int, dtype, key, draws) -> StandardDraws:
    """The given draws; else fresh ones from `key`; else all zero (regular folds)."""
    if draws is not None:
        return draws
    if key is not None:
        return draw_standard(key=key, n=n, depth=depth, dtype=dtype)
    return _zero_draws(n, depth, dtype)


def _length_rtol(dtype) -> float:
    """Relative tolerance for "a fold is as long as its fabric" (rounding of the lengths)."""
    return 64 * float(jnp.finfo(dtype).eps)


def division_points(params: KochParams, div, folds=None, gather=None):
    """Division points (eqs. 7, 10, 11): `a_i = i·l/n + k·ξ_i`, `b_i = i·L/n + k·ξ_i`
    (`gather` given, `(n - 1,)`: `b_i` shifted by `k·gather_i` more, see `StandardDraws`).

    With `folds` (a real number `m <= n`, may be traced) the `n` folds are a padded capacity
    of which the first `m` are used: `a_i = min(i, m)·l/m + k·ξ_i·clip(m - i, 0, 1)` (and `b_i`
    alike), so folds past `m` have zero size and a fractional last fold grows continuously
    from nothing as `m` passes an integer. `folds=None` means `m = n`, the exact model.

    **Returns:** `(a, b)`, each of shape `(n + 1,)`; the curve crosses the line at `(a_i, 0)`,
    fold `i` spans `[a_{i-1}, a_i]` and has fabric length `b_i - b_{i-1}`."""
    n, dt = params.n, params.dtype
    zero = jnp.zeros((1,), dt)
    shift = jnp.concatenate([zero, params.k * div.astype(dt), zero])
    extra = 0.0 if gather is None else jnp.concatenate([zero, params.k * gather.astype(dt), zero])
    i = jnp.arange(n + 1, dtype=dt)
    if folds is None:
        return i * (params.chord / n) + shift, i * (params.fabric / n) + shift + extra
    m = jnp.asarray(folds, dt)
    frac = jnp.minimum(i, m) / m
    on = jnp.clip(m - i, 0, 1)
    return frac * params.chord + shift * on, frac * params.fabric + (shift + extra) * on


def _safe_sqrt(x):
    """sqrt with a finite gradient (0) where x <= 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1)), 0)


def _rotate(v, theta):
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _lengths(pts):
    """Length of each fold's polyline, `pts` of shape (n, P, 2); safe at zero-length pieces."""
    d = pts[:, 1:] - pts[:, :-1]
    return jnp.sum(_safe_sqrt(jnp.sum(d * d, axis=-1)), axis=-1)


def fold_polylines(params: KochParams, draws: StandardDraws, depth: int, *,
                   constrained: bool = False, tau=None, folds=None):
    """Each fold's polyline after `depth` levels of the modified Koch subdivision.

    Level 1 (eqs. 8, 9, 5, 6) puts an isosceles apex on the fold's base at height
    `(1 - e1)·v0`, `v0 = ½·sqrt(L_i² - s_i²)`; level `j >= 2` (eqs. 3-6) puts one on every
    segment, outward on the fold's side, at `(1 - e1)·h^(j-1)·s/2`. Every apex is turned away
    from the perpendicular by `f·ξ`. Folds alternate sides, fold 1 to +y.

    **Arguments:**

    - `params`, `draws`: the parameters and the standard draws (`draws.turn` needs at least
      `2**depth - 1` columns).
    - `depth`: the number of levels (at least 1).
    - `constrained`: gate levels `j >= 2` by the fold's length (see the module docs).
    - `tau`: relaxation temperature of the gates; `None` or 0 gives the exact (hard) gates.
    - `folds`: use only the first `folds` (real, `<= n`) of the `n` folds; see
      `division_points`.

    **Returns:** `(pts, gates)`: `pts` of shape `(n, 2**depth + 1, 2)` in the flat frame (x
    along the line, y across it), each fold from its left crossing to its right; `gates` of
    shape `(n, depth)`, the factor each level was applied with (level 1 always 1).
    """
    if depth < 1:
        raise ValueError(f"depth = {depth} must be at least 1")
    if draws.turn.shape[-1] < 2**depth - 1:
        raise ValueError(f"draws hold turns for depth {draws.depth}, but depth {depth} was asked")
    n, dt = params.n, params.dtype
    turn = draws.turn.astype(dt)
    a, b = division_points(params, draws.div, folds, draws.gather)
    base = a[1:] - a[:-1]
    fab = b[1:] - b[:-1]
    sigma = jnp.where(jnp.arange(n) % 2 == 0, 1, -1).astype(dt)
    zeros = jnp.zeros((n,), dt)
    p0 = jnp.stack([a[:-1], zeros], axis=-1)
    p1 = jnp.stack([a[1:], zeros], axis=-1)
    v0 = 0.5 * _safe_sqrt(fab * fab - base * base)
    nu = _rotate(jnp.stack([zeros, sigma], axis=-1), params.f * turn[:, 0])
    apex = 0.5 * (p0 + p1) + ((1 - params.e1) * v0)[:, None] * nu
    pts = jnp.stack([p0, apex, p1], axis=1)
    gate = jnp.ones((n,), dt)
    gates = [gate]
    rtol = _length_rtol(dt)
    for j in range(2, depth + 1):
        if constrained:
            short = fab - _lengths(pts)
            if tau is None or (isinstance(tau, (int, float)) and tau == 0):
                step = (short > rtol * fab).astype(dt)
            else:  # zero-size (padded) folds: fab = 0, short = 0, gate 1/2 on nothing
                step = jax.nn.sigmoid(short / (tau * jnp.where(fab > 0, fab, 1)))
            gate = gate * step
        gates.append(gate)
        p, q = pts[:, :-1], pts[:, 1:]
        d = q - p
        normal = sigma[:, None, None] * jnp.stack([-d[..., 1], d[..., 0]], axis=-1)
        first = 2 ** (j - 1) - 1
        theta = params.f * turn[:, first:first + 2 ** (j - 1)]
        scale = (1 - params.e1) * params.h ** (j - 1) / 2
        new = 0.5 * (p + q) + (gate * scale)[:, None, None] * _rotate(normal, theta)
        pts = jnp.concatenate(
            [jnp.stack([p, new], axis=2).reshape(n, -1, 2), pts[:, -1:]], axis=1)
    return pts, jnp.stack(gates, axis=-1)


def round_circle(flat, radius):
    """Place flat-frame points round a base circle: `x -> angle x/R`, `y -> radius R + y`."""
    ang = flat[..., 0] / radius
    rad = radius + flat[..., 1]
    return jnp.stack([rad * jnp.cos(ang), rad * jnp.sin(ang)], axis=-1)


def _polyline(params: KochParams, pts):
    """Join fold polylines (n, P, 2) into one curve in the plane; closed curves drop the end
    point (it is the start point again)."""
    joined = jnp.concatenate([pts[:, :-1].reshape(-1, 2), pts[-1:, -1]], axis=0)
    if params.closed:
        return round_circle(joined[:-1], params.radius)
    return joined


def free_control_points(params: KochParams, draws: StandardDraws, folds=None):
    """Free folds (section 3.3): two levels, then every crossing and vertex in order.

    `folds`: see `division_points` (open curves; the padded folds collapse onto the end).

    **Returns:** `(ctrl, hulls)`: the control points in the plane, `(4n + 1, 2)` for an open
    curve and `(4n, 2)` for a closed one, and each fold's five hull points (two crossings, three
    vertices) in the plane, `(n, 5, 2)`."""
    pts, _ = fold_polylines(params, draws, FREE_DEPTH, folds=folds)
    return _free_from_folds(params, pts)


def _free_from_folds(params: KochParams, pts):
    """`free_control_points` from the folds' flat polylines after two levels."""
    hulls = round_circle(pts, params.radius) if params.closed else pts
    return _polyline(params, pts), hulls


def _min_radius(params: KochParams, pts):
    """Closed curves: the smallest `R + y` of the folds' flat polylines (must be > 0)."""
    return params.radius + jnp.min(pts[..., 1])


def _pair_normals(p):
    """Normals of the lines through every pair of points of `p` (..., P, 2), (..., P(P-1)/2, 2);
    built from slices (no gathers, which are slow on CPUs under vmap)."""
    e = jnp.concatenate([p[..., d:, :] - p[..., :-d, :] for d in range(1, p.shape[-2])], axis=-2)
    return jnp.stack([-e[..., 1], e[..., 0]], axis=-1)


def _separated(pa, pb):
    """True where the point sets `pa`, `pb` (..., P, 2) have disjoint convex hulls.

    Separating-axis test on the normals of every pair of points of each set: a superset of the
    hulls' edge normals, so it is exact for convex hulls."""
    ax = jnp.concatenate([_pair_normals(pa), _pair_normals(pb)], axis=-2)   # (..., A, 2)

    # Projections on every axis, reduced over the few points one at a time: elementwise
    # work that fuses and vectorises (tiny dots and minor-axis reductions do not).
    def extent(p):
        proj = [ax[..., 0] * p[..., k, None, 0] + ax[..., 1] * p[..., k, None, 1]
                for k in range(p.shape[-2])]
        return functools.reduce(jnp.minimum, proj), functools.reduce(jnp.maximum, proj)

    (lo_a, hi_a), (lo_b, hi_b) = extent(pa), extent(pb)
    return jnp.any((lo_b > hi_a) | (lo_a > hi_b), axis=-1)


def fold_interference(hulls, closed: bool):
    """Interference check (section 3.4) between same-side neighbours (folds `i` and `i + 2`).

    **Returns:** a boolean array `(n,)`: fold `i` overlaps a same-side neighbour."""
    n = hulls.shape[0]
    if n < 3 or (closed and n < 4):
        return jnp.zeros((n,), bool)
    if closed:  # pairs (i, i + 2 mod n) for every i
        hit = ~_separated(hulls, jnp.roll(hulls, -2, axis=0))
        return hit | jnp.roll(hit, 2)
    hit = ~_separated(hulls[:-2], hulls[2:])
    false = jnp.zeros((2,), bool)
    return jnp.concatenate([hit, false]) | jnp.concatenate([false, hit])


def _redraw(key, draws: StandardDraws, bad, tries):
    """Fresh draws for the folds in `bad` and for the division points at their ends."""
    n = draws.turn.shape[0]
    fresh = draw_standard(key=jax.random.fold_in(key, tries), n=n, depth=draws.depth,
                          dtype=draws.turn.dtype)
    turn = jnp.where(bad[:, None], fresh.turn, draws.turn)
    div = jnp.where(bad[:-1] | bad[1:], fresh.div, draws.div)
    return StandardDraws(div=div, turn=turn, gather=draws.gather)


def _regenerate(key, draws, bad_fn, max_tries: int):
    """Redraw overlapping folds until none overlap or `max_tries` redraws were made."""
    def cond(state):
        tries, _, bad = state
        return jnp.any(bad) & (tries < max_tries)

    def body(state):
        tries, d, bad = state
        d = _redraw(key, d, bad, tries + 1)
        return tries + 1, d, bad_fn(d)

    tries, draws, bad = jax.lax.while_loop(cond, body, (jnp.asarray(0), draws, bad_fn(draws)))
    return draws, ~jnp.any(bad), tries


class BucklingCurve(eqx.Module):
    """A generated buckling curve.

    - `points`: the curve sampled in the plane, `(points, 2)` (cm). Open curves run from
      `(0, 0)` to `(chord, 0)`; closed ones run counter-clockwise, the constrained polyline
      from angle 0, the free mode's periodic B-spline from near its first control point.
    - `control`: the free mode's B-spline control points, or the constrained mode's polyline.
    - `draws`: the standard draws used (after any regeneration).
    - `ok`: no same-side folds overlap (always true in constrained mode, which does not check).
    - `tries`: how many times overlapping folds were redrawn.
    - `depth`: levels applied to each fold, `(n,)` (free mode: 2).
    - `reached`: constrained mode: each fold's polyline reached its fabric length `L_i`
      (false where subdivision stopped at `max_depth` short of it), `(n,)`; free mode: true
      (the free mode does not aim at `L_i`; its B-spline is a little shorter, as the paper says).
    - `min_radius`: closed curves: the smallest distance of a control point from the centre,
      `R + min(y)` in the flat frame (must be > 0); open curves: `inf`.
    """

    points: jax.Array
    control: jax.Array
    draws: StandardDraws
    ok: jax.Array
    tries: jax.Array
    depth: jax.Array
    reached: jax.Array
    min_radius: jax.Array


@eqx.filter_jit
def generate_curve(params: KochParams, *, key=None, draws=None, mode: str = "free",
                   points: int = 1000, max_depth: int = 8, max_tries: int = 100,
                   arclength: bool = False, tau=None) -> BucklingCurve:
    """Generate one buckling curve; `jit`- and `vmap`-able (no Python-side checks).

    **Arguments:**

    - `params`: a `KochParams`.
    - `key`: a JAX PRNG key for the standard draws (and for redrawing overlapping folds).
    - `draws`: standard draws to use instead (latent parameters of a fit). With a key as well,
      they are the first try and the key redraws overlapping folds; without one they are used
      as they are. With neither key nor draws, all draws are 0 (regular folds).
    - `mode`: `"free"` (two levels, interference check, B-spline) or `"constrained"`
      (subdivide each fold until it is as long as its fabric, at most `max_depth` levels;
      the polyline is the curve). The free curve is shorter than its fabric, as the paper
      accepts (docs/model.md, step 7): two levels of triangles fall short (`e1 > 0`) and the
      B-spline cuts their corners: 137 cm for 150 over 100 (8 folds, h 0.5, e1 0.2).
    - `points`: number of samples of the curve.
    - `max_tries`: free mode: redraws allowed before giving up (`ok` is then false).
    - `arclength`: space the samples evenly by arc length instead of by spline parameter.
    - `tau`: constrained mode: relax the stopping rule to sigmoid gates of temperature `tau`
      (`None`: the exact rule). Smooth in every parameter; tends to the exact curve as
      `tau -> 0`.
    """
    n, dt = params.n, params.dtype
    if mode == "free":
        depth = FREE_DEPTH
    elif mode == "constrained":
        depth = max_depth
    else:
        raise ValueError(f"mode = {mode!r}; valid modes: 'free', 'constrained'")
    draws = _default_draws(n, depth, dt, key, draws)
    if mode == "free":
        def bad_fn(d):
            return fold_interference(free_control_points(params, d)[1], params.closed)

        if key is not None:
            draws, ok, tries = _regenerate(key, draws, bad_fn, max_tries)
        else:
            ok, tries = ~jnp.any(bad_fn(draws)), jnp.asarray(0)
        pts, _ = fold_polylines(params, draws, FREE_DEPTH)
        ctrl, _ = _free_from_folds(params, pts)
        curve = bspline_curve(ctrl, points, params.closed)
        levels = jnp.full((n,), FREE_DEPTH)
        reached = jnp.ones((n,), bool)
    else:
        pts, gates = fold_polylines(params, draws, depth, constrained=True, tau=tau)
        ctrl = _polyline(params, pts)
        curve = resample_arclength(ctrl, points, params.closed)
        ok, tries = jnp.asarray(True), jnp.asarray(0)
        levels = jnp.sum(gates > 0.5, axis=-1)
        _, b = division_points(params, draws.div, gather=draws.gather)
        fab = b[1:] - b[:-1]
        reached = _lengths(pts) >= fab * (1 - _length_rtol(dt))
    if arclength and mode == "free":
        dense = bspline_curve(ctrl, 8 * points, params.closed)
        curve = resample_arclength(dense, points, params.closed)
    min_radius = _min_radius(params, pts) if params.closed else jnp.asarray(jnp.inf, dt)
    return BucklingCurve(points=curve, control=ctrl, draws=draws, ok=ok, tries=tries,
                         depth=levels, reached=reached, min_radius=min_radius)


def _check_gather(params: KochParams, gather) -> None:
    """`draws.gather`: shape `(n - 1,)`, finite, and every fold keeps some excess fabric."""
    g = np.asarray(gather, dtype=float)
    if g.shape != (params.n - 1,):
        raise ParameterError(f"draws.gather has shape {g.shape}; expected {(params.n - 1,)}")
    if not np.all(np.isfinite(g)):
        raise ParameterError("draws.gather must be finite")
    excess = (float(params.fabric) - float(params.chord)) / params.n \
        + float(params.k) * np.diff(np.concatenate([[0.0], g, [0.0]]))
    if np.any(excess < 0):
        raise ParameterError(f"draws.gather leaves fold {int(np.argmin(excess)) + 1} less fabric "
                             "than its base: every fold needs some excess")


SAMPLES_PER_FOLD = 4   # `buckling_curve`'s fewest samples a fold (a fold is 4 segments)


def _require_one_curve(params, draws) -> None:
    """`buckling_curve`'s checks: a valid `KochParams` of one curve (scalar, not traced;
    `eqx.tree_at` builds one unchecked), `StandardDraws` or None; one line where not."""
    if not isinstance(params, KochParams):
        raise TypeError(f"buckling_curve needs a KochParams; got {type(params).__name__}")
    leaves = (params.chord, params.fabric, params.h, params.e1, params.k, params.f)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        raise TypeError("buckling_curve checks its parameters and so cannot be traced (jit, "
                        "vmap, grad): use generate_curve, its traceable form")
    for name, x in zip(("chord", "fabric", "h", "e1", "k", "f"), leaves):
        if np.ndim(x):
            raise ParameterError(f"buckling_curve draws one curve, but {name} has shape "
                                 f"{tuple(np.shape(x))}: give numbers, or jax.vmap "
                                 "generate_curve over a batch")
    if draws is not None and not isinstance(draws, StandardDraws):
        raise TypeError(f"draws must be StandardDraws (or None); got {type(draws).__name__}")
    validate_koch(params.n, *leaves, params.closed)


def buckling_curve(params: KochParams, *, key=None, draws=None, mode: str = "free",
                   points: int = 1000, max_depth: int = 8, max_tries: int = 100,
                   arclength: bool = False, tau=None) -> BucklingCurve:
    """`generate_curve` with its checks: raises `ParameterError` for bad draws or options and
    `InterferenceError` when the folds still overlap after `max_tries` redraws.

    Arguments as for `generate_curve`."""
    _require_one_curve(params, draws)
    if mode not in ("free", "constrained"):
        raise ParameterError(f"mode = {mode!r} is not valid; valid modes: free, constrained")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise ParameterError(f"points = {points!r} must be an integer >= 2")
    if tau is not None:
        try:
            t = float(tau) if np.ndim(tau) == 0 and not isinstance(tau, (bool, str)) else math.nan
        except (TypeError, ValueError):
            t = math.nan
        if not (math.isfinite(t) and t >= 0):
            raise ParameterError(f"tau = {tau!r} must be a number >= 0 (or None)")
        if mode != "constrained" and t > 0:
            raise ParameterError(f"tau = {tau!r} relaxes the constrained mode's stopping rule; "
                                 "the free mode has none (give mode='constrained')")
    n = int(params.n)
    if points < SAMPLES_PER_FOLD * n:
        # Fewer samples than that alias the folds away: 2000 folds in 1000 samples drew a
        # flat curve 100.002 cm long for a fabric of 150.
        raise ParameterError(f"points = {points} cannot draw n = {n} folds: give at least "
                             f"{SAMPLES_PER_FOLD} a fold ({SAMPLES_PER_FOLD * n}), or fewer folds")
    if mode == "constrained" and not (isinstance(max_depth, (int, np.integer)) and 1 <= max_depth <= 16):
        raise ParameterError(f"max_depth = {max_depth!r} is out of range; valid range: 1..16")
    _require_key_for_jitter(params.k, params.f, key, draws)
    if draws is not None:
        depth = FREE_DEPTH if mode == "free" else max_depth
        want = {"div": (params.n - 1,), "turn": (params.n, 2**depth - 1)}
        for name, shape in want.items():
            got = getattr(draws, name)
            if tuple(got.shape) != shape:
                raise ParameterError(f"draws.{name} has shape {tuple(got.shape)}; expected {shape}")
            v = np.asarray(got)
            if not np.all(np.isfinite(v)) or np.any(np.abs(v) > 1):
                raise ParameterError(f"draws.{name} must be finite and within [-1, 1]")
        if draws.gather is not None:
            _check_gather(params, draws.gather)
    out = generate_curve(params, key=key, draws=draws, mode=mode, points=int(points),
                         max_depth=int(max_depth), max_tries=int(max_tries), arclength=arclength,
                         tau=tau)
    if not bool(out.ok):
        k, f = float(params.k), float(params.f)
        why = (f"still overlap after {max_tries} fresh draws; lower the jitter (k = {k:g} cm, "
               f"f = {f:g} rad) or h" if k or f else   # no jitter: nothing to redraw
               f"overlap with no jitter (fabric {float(params.fabric):g} cm): lower h or "
               "raise e1 (the second level's reach, (1 - e1)·h), or lower the fabric")
        raise InterferenceError(f"same-side folds {why}")
    if params.closed and float(out.min_radius) <= 0:
        raise ParameterError(
            "inward folds reach past the centre of the base circle "
            f"(radius {float(params.radius):g} cm); raise the radius or lower fabric")
    return out
