"""Fitting the modified Koch model to hem curves (open curves).

The way through: target points -> alignment (`prepare_target`) -> residuals of the *same*
generator (`free_control_points` with a real fold count inside a padded capacity, the B-spline
on relaxed knots) -> optimistix Levenberg–Marquardt, many starts at once under `vmap` ->
fitted parameters, a fold count chosen by an information criterion, Gauss–Newton standard
errors.

Parameters are fitted through unconstrained coordinates: `h = sigmoid(u_h)`,
`e1 = sigmoid(u_e1)`, `fabric = chord·(1 + softplus(u_L))` (when free), division shifts
`k_cap·tanh(z)` with `k_cap = 0.45·chord/n` (so the crossings stay in order) and apex turns
`f_cap·tanh(w)`. The shifts and turns of the target (its standard draws) are latent
parameters with a Gaussian prior; `k` and `f` are reported as the uniform-equivalent
amplitudes `sqrt(3)·rms` of the fitted shifts and turns.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._koch import FREE_DEPTH, KochParams, StandardDraws, free_control_points
from ._params import ParameterError
from ._spline import bspline_basis, bspline_curve, relaxed_clamped_knots, resample_arclength

__all__ = ["HemTarget", "ClosedTarget", "prepare_target", "prepare_closed_target", "FitResult",
           "FitError", "fit_hem", "fit_closed", "fold_search"]

K_CAP = 0.45     # division shifts stay within K_CAP·chord/n
F_CAP = 1.2      # apex turns stay within F_CAP radians
DENSE = 4        # model samples per target sample


class HemTarget(eqx.Module):
    """An open hem target in the model's frame: its ends at `(0, 0)` and `(chord, 0)`.

    - `points`: the target's points in the model frame, `(N, 2)`.
    - `resampled`: the ordered points resampled evenly by arc length, `(M, 2)`.
    - `chord`: the distance between the ends.
    - `origin`, `angle`: the model frame in the target's coordinates: a model point `q` is
      `origin + R(angle)·q` there.
    - `ordered`: whether the points were taken as ordered along the curve.
    """

    points: jax.Array
    resampled: jax.Array
    chord: jax.Array
    origin: jax.Array
    angle: jax.Array
    ordered: bool = eqx.field(static=True)

    def to_target_frame(self, q):
        c, s = jnp.cos(self.angle), jnp.sin(self.angle)
        rot = jnp.array([[c, -s], [s, c]])
        return self.origin + q @ rot.T


def _looks_ordered(p: np.ndarray) -> bool:
    """Consecutive points of an ordered curve are about as close as nearest neighbours."""
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    sample = p[np.linspace(0, len(p) - 1, min(len(p), 400)).astype(int)]
    d = np.linalg.norm(sample[:, None] - p[None], axis=-1)
    d[d == 0] = np.inf
    return float(np.median(step)) <= 3.0 * float(np.median(d.min(axis=1)))


def prepare_target(points, *, ordered: bool | None = None, samples: int = 256) -> HemTarget:
    """Align an open hem target: chord from its end points, the first end at the origin, the
    other on the +x axis.

    **Arguments:** `points` `(N, 2)`; `ordered` (default: decide from the spacing) — ordered
    points run along the curve (either direction); unordered ones take as ends the two
    extremes along their principal axis; `samples`, the arc-length resampling size.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 4:
        raise ParameterError(f"a hem target needs at least 4 points (N, 2); got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ParameterError("the hem target contains values that are not finite")
    if ordered is None:
        ordered = _looks_ordered(p)
    if ordered:
        a, b = p[0], p[-1]
    else:
        centred = p - p.mean(0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        t = centred @ axis
        a, b = p[np.argmin(t)], p[np.argmax(t)]
    chord = float(np.linalg.norm(b - a))
    if not chord > 0:
        raise ParameterError("the hem target's end points coincide: no chord to fit")
    angle = math.atan2(b[1] - a[1], b[0] - a[0])
    c, s = math.cos(angle), math.sin(angle)
    local = (p - a) @ np.array([[c, -s], [s, c]])
    if ordered:
        res = np.asarray(resample_arclength(jnp.asarray(local), samples))
    else:
        order = np.argsort(local[:, 0])
        res = np.asarray(resample_arclength(jnp.asarray(local[order]), samples))
    return HemTarget(points=jnp.asarray(local), resampled=jnp.asarray(res),
                     chord=jnp.asarray(chord), origin=jnp.asarray(a), angle=jnp.asarray(angle),
                     ordered=bool(ordered))


class _Spec(NamedTuple):
    """Static description of one fit problem."""

    capacity: int
    samples: int
    loss: str          # "arclength" or "chamfer"
    fabric_free: bool
    turns: int         # apex turns fitted per fold: 1 (level 1) or 3 (all)
    closed: bool = False


def _chord(theta, args, spec: _Spec):
    """The chord: given by an open target's ends; a closed curve's base circumference is fitted
    as `2π·R0·exp(u_R)`."""
    if spec.closed:
        return 2 * math.pi * args["radius0"] * jnp.exp(theta["radius"])
    return args["chord"]


def _unpack(theta, chord, fabric, folds, spec: _Spec):
    """The natural parameters and standard draws of a parameter vector."""
    h = jax.nn.sigmoid(theta["h"])
    e1 = jax.nn.sigmoid(theta["e1"])
    if spec.fabric_free:
        fabric = chord * (1 + jax.nn.softplus(theta["fabric"]))
    kcap = K_CAP * chord / folds
    turn = jnp.tanh(theta["turn"])
    if spec.turns < 2**FREE_DEPTH - 1:
        turn = jnp.concatenate(
            [turn, jnp.zeros((spec.capacity, 2**FREE_DEPTH - 1 - spec.turns), turn.dtype)], 1)
    params = KochParams(n=spec.capacity, chord=chord, fabric=fabric, h=h, e1=e1, k=kcap, f=F_CAP,
                        closed=spec.closed)
    return params, StandardDraws(div=jnp.tanh(theta["div"]), turn=turn)


def _basis(folds, spec: _Spec, dtype):
    """The dense sampling matrix of the padded spline for a fold count (knots move with it)."""
    n_ctrl = 4 * spec.capacity + 1
    u = jnp.linspace(0, 1, DENSE * spec.samples, dtype=dtype)
    knots = relaxed_clamped_knots(n_ctrl, 4 * folds + 1)
    return bspline_basis(u, knots, xp=jnp)


def _place(curve, theta, spec: _Spec):
    """Closed curves: turn the model by the fitted phase and move it to the fitted centre."""
    if not spec.closed:
        return curve
    c, s = jnp.cos(theta["phase"]), jnp.sin(theta["phase"])
    return curve @ jnp.stack([jnp.stack([c, s]), jnp.stack([-s, c])]) + theta["centre"]


def _model(theta, args, spec: _Spec):
    """Dense samples of the model curve (uniform in the spline parameter)."""
    params, draws = _unpack(theta, _chord(theta, args, spec), args["fabric"], args["folds"], spec)
    if spec.closed:  # the exact closed generator (no padding): the fold count is fixed
        ctrl, _ = free_control_points(params, draws)
        return _place(bspline_curve(ctrl, DENSE * spec.samples, True), theta, spec)
    ctrl, _ = free_control_points(params, draws, folds=args["folds"])
    return _basis(args["folds"], spec, ctrl.dtype) @ ctrl


def _data_residuals(dense, args, spec: _Spec):
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    if spec.loss == "arclength":
        model = resample_arclength(dense, spec.samples)
        return (model - args["resampled"] * flip).reshape(-1)
    pts = args["points"] * flip
    d2 = jnp.sum((pts[:, None, :] - dense[None, :, :]) ** 2, -1)
    near = dense[jnp.argmin(d2, axis=1)]
    back = pts[jnp.argmin(d2[:, ::DENSE], axis=0)]
    return jnp.concatenate([(pts - near).reshape(-1), (dense[::DENSE] - back).reshape(-1)])


def _prior_residuals(theta, args, spec: _Spec):
    """Gaussian prior on the shifts and turns, as residuals (active folds only)."""
    folds = args["folds"]
    i = jnp.arange(spec.capacity, dtype=theta["div"].dtype)
    w_div = jnp.clip(folds - 1 - i[:-1], 0, 1)
    w_turn = jnp.clip(folds - i, 0, 1)[:, None]
    scale = args["prior"]
    return jnp.concatenate([scale * w_div * jnp.tanh(theta["div"]),
                            (scale * w_turn * jnp.tanh(theta["turn"])).reshape(-1)])


def _residuals(theta, args, spec: _Spec):
    dense = _model(theta, args, spec)
    return jnp.concatenate([_data_residuals(dense, args, spec), _prior_residuals(theta, args, spec)])


def _theta0(spec: _Spec, h, e1, fabric_ratio, dtype, phase=0.0):
    logit = lambda x: math.log(x / (1 - x))  # noqa: E731
    theta = {"h": jnp.asarray(logit(h), dtype), "e1": jnp.asarray(logit(e1), dtype),
             "div": jnp.zeros((spec.capacity - 1,), dtype),
             "turn": jnp.zeros((spec.capacity, spec.turns), dtype)}
    if spec.fabric_free:
        theta["fabric"] = jnp.asarray(math.log(math.expm1(fabric_ratio - 1)), dtype)
    if spec.closed:
        theta.update(radius=jnp.zeros((), dtype), phase=jnp.asarray(phase, dtype),
                     centre=jnp.zeros((2,), dtype))
    return theta


class FitResult(eqx.Module):
    """The fit of one hem target (see `fit_hem`)."""

    n: int = eqx.field(static=True)
    h: float = eqx.field(static=True)
    e1: float = eqx.field(static=True)
    k: float = eqx.field(static=True)
    f: float = eqx.field(static=True)
    chord: float = eqx.field(static=True)
    fabric: float = eqx.field(static=True)
    radius: float = eqx.field(static=True)
    rms: float = eqx.field(static=True)
    converged: bool = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    message: str = eqx.field(static=True)
    stderr: dict = eqx.field(static=True)
    criterion: dict = eqx.field(static=True)
    params: KochParams
    draws: StandardDraws
    curve: jax.Array
    sign: float = eqx.field(static=True)


def _solve_one(theta0, args, spec: _Spec, max_steps: int, rtol: float, atol: float):
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    sol = optx.least_squares(lambda th, a: _residuals(th, a, spec), solver, theta0, args,
                             max_steps=max_steps, throw=False)
    res = _residuals(sol.value, args, spec)
    n_data = _data_count(args, spec)
    value = jax.tree_util.tree_map(
        lambda v: jnp.where(jnp.all(jnp.isfinite(res)), v, jnp.nan), sol.value)
    return (value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"],
            jnp.sum(res[:n_data] ** 2), jnp.sum(res ** 2))


@eqx.filter_jit
def _solve_batch(thetas, args, spec: _Spec, max_steps: int, rtol: float, atol: float):
    """Solve every start at once: `thetas` and `args` carry a leading batch axis."""
    return jax.vmap(lambda th, a: _solve_one(th, a, spec, max_steps, rtol, atol))(thetas, args)


@eqx.filter_jit
def _cost0(theta, args, spec: _Spec):
    return jnp.sum(_residuals(theta, args, spec) ** 2)


def _data_count(args, spec: _Spec) -> int:
    if spec.loss == "arclength":
        return 2 * spec.samples
    return 2 * args["points"].shape[-2] + 2 * spec.samples


def _batch(tree_list):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *tree_list)


def _args(target: HemTarget, fabric, folds, sign, prior, spec: _Spec):
    dt = target.resampled.dtype
    a = {"chord": target.chord.astype(dt), "folds": jnp.asarray(folds, dt),
         "fabric": jnp.asarray(fabric if fabric is not None else 0.0, dt),
         "sign": jnp.asarray(sign, dt), "prior": jnp.asarray(prior, dt),
         "resampled": target.resampled if target.resampled.shape[0] == spec.samples
         else resample_arclength(target.resampled, spec.samples)}
    if spec.loss == "chamfer":
        a["points"] = _size_class(target.points.astype(dt))
    return a


def _free_params(n: int, spec: _Spec) -> int:
    return 2 + int(spec.fabric_free) + (n - 1) + spec.turns * n


def _criterion(rss, n_data_points: int, p: int) -> float:
    """BIC of a Gaussian residual model: `N·log(RSS/N) + p·log(N)`, `N` data points."""
    m = n_data_points
    return m * math.log(max(float(rss), 1e-300) / m) + p * math.log(m)


STARTS = ((0.35, 0.15), (0.65, 0.15), (0.5, 0.45))


def fold_search(target: HemTarget, *, fabric=None, n_range=(2, 24), loss: str = "arclength",
                prior: float = 0.05, max_steps: int = 120, samples: int = 128):
    """Choose the fold count by an information criterion over `n_range` (inclusive).

    Every candidate is fitted in one batched solve: the candidates share a padded capacity of
    `n_range[1]` folds (the padded ones have zero size), with latent division shifts and
    level-1 apex turns, from a few starts and both fold-1 sides. The criterion is BIC with
    the latent parameters counted, so many small jittered folds pay for what they add.

    **Returns:** `(n, table, theta, sign)`: the chosen count; for each candidate its BIC, RSS
    and the index of its best start; the chosen candidate's best solution and fold-1 side
    (a start for the full fit)."""
    lo, hi = int(n_range[0]), int(n_range[1])
    if not 1 <= lo <= hi:
        raise ParameterError(f"n_range = {n_range} must satisfy 1 <= low <= high")
    spec = _Spec(capacity=hi, samples=samples, loss=loss, fabric_free=fabric is None, turns=1)
    dt = target.resampled.dtype
    ratio = _fabric_ratio(target, fabric)
    thetas, argss, keys = [], [], []
    for m in range(lo, hi + 1):
        for h, e1 in STARTS:
            for sign in (1.0, -1.0):
                thetas.append(_theta0(spec, h, e1, ratio, dt))
                argss.append(_args(target, fabric, float(m), sign, prior, spec))
                keys.append(m)
    value, ok, steps, rss, cost = _solve_batch(_batch(thetas), _batch(argss), spec, max_steps,
                                               1e-6, 1e-8)
    cost = _finite(cost)
    rss = np.asarray(rss)
    table = {}
    n_pts = _data_count(argss[0], spec) // 2
    for m in range(lo, hi + 1):
        idx = [i for i, km in enumerate(keys) if km == m]
        best = idx[int(np.argmin(cost[idx]))]
        table[m] = {"bic": _criterion(rss[best], n_pts, _free_params(m, spec)),
                    "rss": float(rss[best]), "index": best}
    n = min(table, key=lambda m: table[m]["bic"])
    best = table[n]["index"]
    start = jax.tree_util.tree_map(lambda v: v[best], value)
    return n, table, start, float(argss[best]["sign"])


def _fabric_ratio(target: HemTarget, fabric) -> float:
    if fabric is not None:
        return float(fabric) / float(target.chord)
    res = np.asarray(target.resampled)
    return max(1.02, float(np.sum(np.linalg.norm(np.diff(res, axis=0), axis=1))) / float(target.chord))


def _distances(points, curve):
    """Distance from each point to the polyline `curve` (point-to-segment), numpy."""
    a, b = curve[:-1], curve[1:]
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", points[:, None] - a[None], ab) / np.maximum(
        np.sum(ab * ab, -1), 1e-300), 0, 1)
    proj = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None] - proj, axis=-1), axis=1)


def fit_hem(points, *, n: int | None = None, fabric=None, n_range=(2, 24),
            loss: str = "arclength", prior: float = 0.05, max_steps: int = 256,
            samples: int = 256, ordered: bool | None = None, polish: bool = True) -> FitResult:
    """Fit the free modified Koch curve to an open hem.

    **Arguments:**

    - `points`: `(N, 2)` target points (any position, rotation, spacing; either direction),
      or a `HemTarget`.
    - `n`: the fold count; `None` chooses it by `fold_search` over `n_range`.
    - `fabric`: the fabric length, if known (cm); `None` fits it.
    - `loss`: `"arclength"` (ordered points, arc-length residuals) or `"chamfer"`
      (nearest-point residuals both ways, for unordered points).
    - `prior`: weight of the Gaussian prior on the latent shifts and turns (a full-range shift
      costs as much as a residual of `prior` cm).
    - `polish`: after arc-length residuals, refine the best start with nearest-point
      residuals (robust to noise and uneven sampling).

    **Returns:** a `FitResult`."""
    if loss not in ("arclength", "chamfer"):
        raise ParameterError(f"loss = {loss!r}; valid losses: arclength, chamfer")
    target = points if isinstance(points, HemTarget) else prepare_target(
        points, ordered=ordered, samples=samples)
    if loss == "arclength" and not target.ordered:
        loss = "chamfer"
    if fabric is not None and not float(fabric) > float(target.chord):
        raise ParameterError(f"fabric = {float(fabric):g} must exceed the target's chord "
                             f"{float(target.chord):g}")
    criterion = {}
    seed = None
    if n is None:
        n, table, seed_theta, seed_sign = fold_search(target, fabric=fabric, n_range=n_range,
                                                      loss=loss, prior=prior)
        criterion = {m: round(v["bic"], 3) for m, v in table.items()}
        seed = (seed_theta, seed_sign)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"n = {n!r} must be an integer >= 1")
    n = int(n)
    spec = _Spec(capacity=n, samples=samples, loss=loss, fabric_free=fabric is None,
                 turns=2**FREE_DEPTH - 1)
    dt = target.resampled.dtype
    ratio = _fabric_ratio(target, fabric)
    if seed is not None:
        sign = seed[1]
    else:  # fold 1's side: the side whose regular start already fits better
        sign = min((1.0, -1.0), key=lambda sg: float(_cost0(
            _theta0(spec, 0.5, 0.2, ratio, dt), _args(target, fabric, float(n), sg, prior, spec),
            spec)))
    thetas = [_theta0(spec, h, e1, ratio, dt) for h, e1 in STARTS]
    argss = [_args(target, fabric, float(n), sign, prior, spec) for _ in STARTS]
    if seed is not None:
        th = seed[0]
        t0 = _theta0(spec, 0.5, 0.2, ratio, dt)
        t0["h"], t0["e1"] = th["h"], th["e1"]
        if spec.fabric_free:
            t0["fabric"] = th["fabric"]
        t0["div"] = th["div"][: n - 1]
        t0["turn"] = t0["turn"].at[:, 0].set(th["turn"][:n, 0])
        thetas.append(t0)
        argss.append(argss[0])
    if not (polish and loss == "arclength"):
        return _best_fit(target, thetas, argss, spec, max_steps, n, criterion)
    # Arc-length residuals find the basin; on noisy or unevenly sampled points their
    # correspondences drift, so the best start is polished with nearest-point residuals.
    theta, _, _, _, best = _solve_starts(thetas, argss, spec, max_steps)
    chamfer = spec._replace(loss="chamfer")
    args = _args(target, fabric, float(n), float(argss[best]["sign"]), prior, chamfer)
    return _best_fit(target, [theta], [args], chamfer, max_steps, n, criterion)


def _size_class(points, base: int = 256):
    """Pad a point set to the next power of two (at least `base`) by repeating points
    cyclically, so that targets of similar size share compiled code."""
    m = max(base, 1 << (int(points.shape[0]) - 1).bit_length())
    return jnp.asarray(points)[jnp.arange(m) % points.shape[0]]


def _finite(cost):
    """Costs as numpy, with failed (non-finite) solves ranked last."""
    cost = np.asarray(cost)
    return np.where(np.isfinite(cost), cost, np.inf)


def _solve_starts(thetas, argss, spec: _Spec, max_steps: int):
    """Solve from every start at once; the best start's solution and figures."""
    value, ok, steps, rss, cost = _solve_batch(_batch(thetas), _batch(argss), spec, max_steps,
                                               1e-8, 1e-10)
    cost = _finite(cost)
    if not np.any(np.isfinite(cost)):
        raise FitError("the fit failed from every start (non-finite residuals)")
    best = int(np.argmin(cost))
    return (jax.tree_util.tree_map(lambda v: v[best], value), bool(np.asarray(ok)[best]),
            int(np.asarray(steps)[best]), float(np.asarray(rss)[best]), best)


def _best_fit(target, thetas, argss, spec: _Spec, max_steps: int, n: int, criterion: dict):
    """Solve from every start at once and make the `FitResult` of the best."""
    theta, ok_best, steps_best, rss_best, best = _solve_starts(thetas, argss, spec, max_steps)
    args = argss[best]
    params, draws, curve_model = _final_curve(theta, args, spec)
    dist = _distances(np.asarray(target.points), np.asarray(curve_model))
    shifts = np.asarray(params.k * draws.div)
    turns = np.asarray(params.f * draws.turn)
    k_hat = math.sqrt(3) * float(np.sqrt(np.mean(shifts**2))) if n > 1 else 0.0
    f_hat = math.sqrt(3) * float(np.sqrt(np.mean(turns**2)))
    stderr = _stderr(theta, args, spec, rss_best)
    converged = ok_best
    return FitResult(
        n=n, h=float(params.h), e1=float(params.e1), k=k_hat, f=f_hat,
        chord=float(params.chord), fabric=float(params.fabric),
        radius=float(params.radius) if spec.closed else float("nan"),
        rms=float(np.sqrt(np.mean(dist**2))), converged=converged, steps=steps_best,
        message="converged" if converged else "the solver stopped before converging "
        f"({steps_best} steps)", stderr=stderr, criterion=criterion, params=params,
        draws=draws, curve=target.to_target_frame(curve_model), sign=float(args["sign"]))


class ClosedTarget(eqx.Module):
    """A closed hem target, centred: `points` (N, 2) relative to `centre`, `resampled` (M, 2)
    evenly by arc length round the loop, `radius0` the mean distance from the centre."""

    points: jax.Array
    resampled: jax.Array
    centre: jax.Array
    radius0: jax.Array
    ordered: bool = eqx.field(static=True)

    def to_target_frame(self, q):
        return q + self.centre


def prepare_closed_target(points, *, ordered: bool | None = None,
                          samples: int = 256) -> ClosedTarget:
    """Centre a closed hem target (the centroid of its outline) and resample it by arc length
    round the loop; unordered points are put in order of their angle about the centre."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 8:
        raise ParameterError(f"a closed hem target needs at least 8 points (N, 2); got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ParameterError("the hem target contains values that are not finite")
    if ordered is None:
        ordered = _looks_ordered(p)
    loop = p
    if not ordered:
        m = p.mean(0)
        loop = p[np.argsort(np.arctan2(p[:, 1] - m[1], p[:, 0] - m[0]))]
    x, y = loop[:, 0], loop[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if not abs(area) > 0:
        raise ParameterError("the closed hem target encloses no area")
    centre = np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)
    local = loop - centre
    res = np.asarray(resample_arclength(jnp.asarray(local), samples, closed=True))
    return ClosedTarget(points=jnp.asarray(p - centre), resampled=jnp.asarray(res),
                        centre=jnp.asarray(centre),
                        radius0=jnp.asarray(float(np.mean(np.linalg.norm(res, axis=1)))),
                        ordered=bool(ordered))


def _node_phase(resampled: np.ndarray, n: int) -> float:
    """The model's turn that puts its outward folds on the target's: the phase of the target
    radius's `n/2`-th harmonic, against fold 1 (outward) centred at angle `π/n`."""
    ang = np.arctan2(resampled[:, 1], resampled[:, 0])
    r = np.linalg.norm(resampled, axis=1)
    q = n // 2
    peak = -np.angle(np.sum((r - r.mean()) * np.exp(-1j * q * ang))) / q
    return float(peak - math.pi / n)


def fit_closed(points, *, n: int, fabric=None, prior: float = 0.05, max_steps: int = 256,
               samples: int = 256, ordered: bool | None = None) -> FitResult:
    """Fit the closed free modified Koch curve (round a base circle) to a closed hem.

    The base circle's radius, the centre and the phase are fitted with `h`, `e1` (and the
    fabric length when not given) and the latent shifts and turns; residuals are nearest-point
    (chamfer) both ways, so neither the starting point nor the direction of the target matter.
    The fold count `n` (even; `n/2` outward nodes) is given: a search over it is to come.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4 or n % 2:
        raise ParameterError(f"n = {n!r} must be an even integer >= 4 for a closed curve")
    n = int(n)
    target = points if isinstance(points, ClosedTarget) else prepare_closed_target(
        points, ordered=ordered, samples=samples)
    spec = _Spec(capacity=n, samples=samples, loss="chamfer", fabric_free=fabric is None,
                 turns=2**FREE_DEPTH - 1, closed=True)
    dt = target.resampled.dtype
    circumference = 2 * math.pi * float(target.radius0)
    if fabric is not None and not float(fabric) > 0:
        raise ParameterError(f"fabric = {float(fabric):g} must be > 0")
    res = np.asarray(target.resampled)
    length = float(np.sum(np.linalg.norm(res - np.roll(res, -1, 0), axis=1)))
    ratio = max(1.02, (float(fabric) if fabric is not None else length) / circumference)
    phase = _node_phase(res, n)
    args = {"radius0": target.radius0.astype(dt), "folds": jnp.asarray(float(n), dt),
            "fabric": jnp.asarray(fabric if fabric is not None else 0.0, dt),
            "sign": jnp.asarray(1.0, dt), "prior": jnp.asarray(prior, dt),
            "points": target.resampled}
    thetas = [_theta0(spec, h, e1, ratio, dt, phase) for h, e1 in STARTS]
    return _best_fit(target, thetas, [args] * len(thetas), spec, max_steps, n, {})


@eqx.filter_jit
def _final_curve(theta, args, spec: _Spec):
    params, draws = _unpack(theta, _chord(theta, args, spec), args["fabric"], args["folds"], spec)
    ctrl, _ = free_control_points(params, draws)
    if spec.closed:
        curve = _place(bspline_curve(ctrl, 8 * spec.samples, True), theta, spec)
        return params, draws, jnp.concatenate([curve, curve[:1]])
    flip = jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    return params, draws, bspline_curve(ctrl, 8 * spec.samples, False) * flip


class FitError(RuntimeError):
    """A fit could not produce a result."""


@eqx.filter_jit
def _jacobians(theta, args, spec: _Spec):
    """Jacobians at the solution: of the residuals, and of the reported quantities (h, e1,
    fabric, k, f), with respect to the flattened fit coordinates."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    J = jax.jacfwd(lambda x: _residuals(unravel(x), args, spec))(flat)

    def report(x):
        th = unravel(x)
        params, draws = _unpack(th, _chord(th, args, spec), args["fabric"], args["folds"], spec)
        shifts = params.k * draws.div
        turns = params.f * draws.turn
        out = [params.h, params.e1, params.fabric,
               jnp.sqrt(3 * jnp.mean(shifts**2) + 1e-30), jnp.sqrt(3 * jnp.mean(turns**2) + 1e-30),
               params.radius]
        return jnp.stack(out)

    return J, jax.jacfwd(report)(flat)


def _stderr(theta, args, spec: _Spec, rss: float) -> dict:
    """Gauss–Newton standard errors of h, e1, fabric (if fitted), k and f at the solution."""
    J, G = (np.asarray(x) for x in _jacobians(theta, args, spec))
    dof = max(_data_count(args, spec) - J.shape[1], 1)
    cov = (rss / dof) * np.linalg.pinv(J.T @ J, rcond=1e-12)
    var = np.einsum("ij,jk,ik->i", G, cov, G)
    names = ["h", "e1", "fabric", "k", "f", "radius"]
    out = {name: float(np.sqrt(max(v, 0.0))) for name, v in zip(names, var)}
    if not spec.fabric_free:
        out.pop("fabric")
    if not spec.closed:
        out.pop("radius")
    return out
