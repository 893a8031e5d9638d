"""The result of a fit: `FitResult` from the best solve (`_result`): the fitted curve, the
reported quantities (`k`, `f` as amplitudes of the fitted shifts and turns), Gauss–Newton
covariance and standard errors; `polyline_distance`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .. import _traced
from .._koch import KochParams, StandardDraws, division_points, free_control_points
from .._params import points_array
from .._spline import apply_samples
from .batch import _Solved, _status
from .coords import _Spec, _place, _unpack
from .problems import _point_rows
from .residuals import _data_count, _residuals
from .sampling import _sampling

__all__ = ["FitResult", "polyline_distance"]


class FitResult(eqx.Module):
    """The fit of one hem target (see `fit_hem`, `fit_closed`).

    `n`, `h`, `e1`, `k`, `f`, `chord` (open; a closed curve's base circumference),
    `fabric`, `radius` (closed; else NaN): the fitted model; `rms`: the distance from the
    target's points to the fitted curve (cm); `converged`, `steps`, `message`: the solver's
    status; `stderr`: Gauss–Newton standard errors (those of `k` and `f` with the noise
    bias of an amplitude added, see `_stderr`); `criterion`: the BIC of each candidate
    fold count the search fitted, when it was searched (an open hem's search stops once a
    count is decisive, see `fold_search`); `params`, `draws`: the fitted model as the generator
    takes it, to rebuild this hem (`generate_curve(params, draws=draws)`). `k` and `f` above
    are the amplitudes `sqrt(3)·rms` of the fitted folds' actual shifts and turns (the
    generator's `k`, `f` draw folds of these amplitudes on average), not `params`' scales
    of `draws`, which may be several times larger: new hems like this one are drawn from
    `generator_params()`, not from `params`; where a fit warns `large_turns`, `f` may
    exceed the generator's range `f < π/2`. `curve`:
    the fitted curve in the target's coordinates (an open one running as the target's
    points run; `params`, `draws` from its end towards −x); `sign`: the side of
    fold 1 (open curves, `+1` or `-1` in the model frame); `turns_fitted`: whether the
    criterion kept the apex turns (else they are zero and `f` is 0: no turn stands above
    the noise). Where it held them, `f = 0` is the model chosen, not a measurement: its
    standard error is NaN (it was 0, which read as `f` measured to be exactly 0), and
    `f_upper` bounds it at 90 % (`staged._turns_bound`: the turns' scale that the data
    allow, as `posterior` bounds it, linearised at the fit with the turns free; NaN where
    the turns are fitted, or that fit failed).

    What a fit identifies: with the fabric length given, everything above. With it free,
    the fabric length, `e1` and `h` trade off against one another (notebook 04): along a
    line in `(fabric, e1, h)` the fitted curve hardly changes. What stays identified are
    `fold_height`, the level-1 apex height of a regular fold `(1 − e1)·½·sqrt(L² − l²)/n`
    (`L` the fabric, `l` the chord), and `second_level`, the level-2 apex ratio
    `(1 − e1)·h`; `excess_cv` (closed fits; else NaN): how unevenly the folds share the
    excess fabric `L − l`, the coefficient of variation of the folds' excess `L_i − s_i`
    (0: every fold keeps `(L − l)/n`, the paper's model; see `StandardDraws.gather`);
    `unidentified` then names `fabric`, `e1` and `h`, whose values are one
    point of that line and whose standard errors are not to be trusted. `at_bound` names
    the parameters of `h`, `e1` that ended within 1e-3 of their range's ends (where the
    Gauss–Newton standard errors collapse to zero). `node_check` (closed fits with
    `count="nodes"`): for each fold count fitted in full, the drape-test node count of its
    fitted curve (`drape_metrics`). `outliers`: the indices (into the points given) of the
    points the fit treated as outliers and left out. `warnings`: why the row is not to be
    taken as a measurement of the cloth (`fitkoch._diagnose`), each `"code: text"`; empty
    when all is well. `rss`, `points_count`, `solution`: the solve itself (the data's sum of
    squares, the target's points, and `(theta, args, spec)`), for `posterior`."""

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
    turns_fitted: bool = eqx.field(static=True, default=True)
    f_upper: float = eqx.field(static=True, default=float("nan"))
    excess_cv: float = eqx.field(static=True, default=float("nan"))
    fold_height: float = eqx.field(static=True, default=float("nan"))
    second_level: float = eqx.field(static=True, default=float("nan"))
    unidentified: tuple = eqx.field(static=True, default=())
    at_bound: tuple = eqx.field(static=True, default=())
    node_check: dict = eqx.field(static=True, default_factory=dict)
    outliers: tuple = eqx.field(static=True, default=())
    warnings: tuple = eqx.field(static=True, default=())
    rss: float = eqx.field(static=True, default=float("nan"))
    points_count: int = eqx.field(static=True, default=0)
    solution: tuple | None = eqx.field(default=None, repr=False)

    def as_dict(self) -> dict:
        """The fit as a `fitkoch fit --json` row has it, in numbers, strings and lists
        (NaN as None, which strict JSON takes): `json.dumps(fit.as_dict())` is a row's fit.
        See `_row_fields`; the command line adds what only it knows (the file, the units,
        `fabric_given`, `prior`, the points, the time)."""
        return _row_fields(self)

    def generator_params(self) -> KochParams:
        """The fitted cloth as the generator's parameters, to draw new hems like this one
        (a parametric bootstrap, a simulation): `params` with `k` and `f` the fitted
        amplitudes. (`params.k`, `params.f` are the scales of `draws`: a hem drawn from
        them with a fresh key had folds three to four times as irregular as the fitted
        one's.) A closed fit's new hems share the excess fabric evenly, as the paper's
        model does. Raises `ParameterError` where the amplitudes lie outside the
        generator's range: `f ≥ π/2` (which the fit warns `large_turns`), or `k ≥
        chord/(2n)` (a closed fit's free fold widths may reach past it)."""
        import dataclasses

        p = self.params
        return dataclasses.replace(p, k=jnp.asarray(self.k, p.dtype),
                                   f=jnp.asarray(self.f, p.dtype))


def _row_fields(result) -> dict:
    """A fit's fields of a JSON row (`FitResult.as_dict`, the command line's rows): `n`,
    `nodes` (its outward folds: `n/2` closed, `(n+1)/2` open), `radius` and `excess_cv`
    (closed fits), `chord`, `h`, `e1`, `k`, `f`, `f_upper` (where the turns were held,
    else None), `fabric`, `rms`, `fold_height`, `second_level`, `unidentified`, `at_bound`,
    `turns_fitted`, `converged`, `steps`, `ok` (converged, and no warnings), `warnings`,
    `outliers` (`count`, `indices` into the points fitted) and `stderr` (None for what
    `unidentified` or `at_bound` names, where the Gauss–Newton error says nothing, and for
    one the fit does not give). Any object with `FitResult`'s fields will do."""
    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    nan = float("nan")
    closed = math.isfinite(float(getattr(result, "radius", nan)))
    n = int(result.n)
    warnings = [str(w) for w in result.warnings]
    outliers = [int(i) for i in result.outliers]
    void = set(result.unidentified) | set(result.at_bound)
    out = dict(n=n, nodes=n // 2 if closed else (n + 1) // 2)
    if closed:
        out.update(radius=num(result.radius), excess_cv=num(getattr(result, "excess_cv", nan)))
    out.update(chord=num(result.chord), h=num(result.h), e1=num(result.e1), k=num(result.k),
               f=num(result.f),
               f_upper=None if result.turns_fitted else num(getattr(result, "f_upper", nan)),
               fabric=num(result.fabric), rms=num(result.rms),
               fold_height=num(result.fold_height), second_level=num(result.second_level),
               unidentified=list(result.unidentified), at_bound=list(result.at_bound),
               turns_fitted=bool(result.turns_fitted), converged=bool(result.converged),
               steps=int(result.steps), ok=bool(result.converged) and not warnings,
               warnings=warnings, outliers=dict(count=len(outliers), indices=outliers),
               stderr={name: None if name in void else num(v)
                       for name, v in result.stderr.items()})
    return out


# The quantities `_reported` computes, in order (and whose standard errors `_stderr` gives).
REPORTED = ("h", "e1", "fabric", "k", "f", "radius", "fold_height", "second_level",
            "excess_cv")
CLOSED_ONLY = ("radius", "excess_cv")   # closed curves' quantities (open: NaN, no errors)


def _result(target, s: _Solved, spec: _Spec, n: int, criterion: dict,
            f_upper: float = float("nan"), covariance=None) -> FitResult:
    """The `FitResult` of a solve (`f_upper`: where it held the turns, their bound;
    `covariance`: the solve's `_covariance`, where the caller has it already)."""
    index, weight = _sampling(n, spec._replace(samples=2 * spec.samples), s.args["fabric"].dtype)
    params, draws, curve_model, report = _final_curve(s.theta, s.args, spec, index, weight)
    params, draws = _exact(params, draws, n)
    report = dict(zip(REPORTED, np.asarray(report).tolist()))
    dist = polyline_distance(target.points, curve_model)
    distinct = int(target.points.shape[0])
    stderr = _stderr(s.theta, s.args, spec, s.rss, distinct=distinct, covariance=covariance)
    held = not bool(s.args["turns_on"] > 0)
    if held:
        stderr["f"] = float("nan")
    return FitResult(
        n=n, h=report["h"], e1=report["e1"], k=report["k"], f=report["f"],
        chord=float(params.chord), fabric=report["fabric"],
        radius=report["radius"] if spec.closed else float("nan"),
        excess_cv=report["excess_cv"] if spec.closed else float("nan"),
        rms=float(np.sqrt(np.mean(dist**2))), converged=s.code == 0, steps=s.steps,
        message=_status(s.code, s.steps),
        stderr=stderr, criterion=criterion, params=params, draws=draws,
        curve=_curve_as_given(target, target.to_target_frame(curve_model)),
        sign=float(s.args["sign"]),
        turns_fitted=not held,
        f_upper=float(f_upper),
        fold_height=report["fold_height"], second_level=report["second_level"],
        unidentified=("fabric", "e1", "h") if spec.fabric_free else (),
        at_bound=tuple(name for name in ("h", "e1")
                       if min(report[name], 1 - report[name]) < 1e-3),
        rss=float(s.rss), points_count=distinct,
        solution=(s.theta, s.args, spec))


def _curve_as_given(target, curve):
    """The fitted curve running as the target's points were given (an open tracing taken
    reversed, `HemTarget.reversed`, gets its curve reversed back)."""
    return curve[::-1] if getattr(target, "reversed", False) else curve


def _jitter_values(params, draws, folds, spec: _Spec):
    """What the reported `k` and `f` are amplitudes of, with where each is active (broadcast
    to the values): `(shifts, shifts_active, turns, turns_active)`. The shifts are the
    active crossings' shifts from their regular places. A closed curve's regular ring may
    turn freely (the phase), so there the shifts of all `n` crossings (crossing 0's is zero)
    are taken about their mean. The turns are every apex turn of the active folds."""
    i = jnp.arange(spec.capacity, dtype=folds.dtype)
    shifts, active = params.k * draws.div, i[:-1] < folds - 1
    if spec.closed:
        w = active.astype(shifts.dtype)
        mean = jnp.sum(w * shifts) / (jnp.sum(w) + 1)
        shifts, active = jnp.append(shifts - mean, -mean), jnp.append(active, True)
    turns = params.f * draws.turn
    return shifts, active, turns, jnp.broadcast_to((i < folds)[:, None], turns.shape)


def _amplitude(values, active, xp=jnp):
    """`sqrt(3)·rms` of `values` where `active` (broadcast to them): the amplitude of a
    uniform draw with that spread, as the reported `k` and `f` are. Zero values give 0 and a
    zero (not NaN) derivative. `xp=numpy` for numpy arrays."""
    w = xp.broadcast_to(active, xp.shape(values)).astype(values.dtype)
    sq = 3 * xp.sum(w * values**2) / xp.maximum(xp.sum(w), 1)
    return xp.where(sq > 0, xp.sqrt(xp.where(sq > 0, sq, 1.0)), 0.0)


def _fold_height(params, folds):
    """The level-1 apex height of a regular fold, `(1 − e1)·½·sqrt(L² − l²)/n`, `n` the
    active fold count `folds` (of a padded model)."""
    return (1 - params.e1) * 0.5 * jnp.sqrt(jnp.maximum(
        params.fabric**2 - params.chord**2, 0.0)) / folds


@eqx.filter_jit
def _exact(params: KochParams, draws: StandardDraws, n: int):
    """The first `n` folds of a padded model: the exact model of `n` folds (built under
    `jit`, as the padded one was: a closed fit's spacing scale `k = l/n` and its free
    crossings lie outside the paper's jitter range that eager validation enforces)."""
    exact = KochParams(n=n, chord=params.chord, fabric=params.fabric, h=params.h, e1=params.e1,
                       k=params.k, f=params.f, closed=params.closed)
    gather = None if draws.gather is None else draws.gather[: n - 1]
    return exact, StandardDraws(div=draws.div[: n - 1], turn=draws.turn[:n], gather=gather)


@eqx.filter_jit
def _final_curve(theta, args, spec: _Spec, index, weight):
    """The fitted curve, densely sampled by the sampling matrix `(index, weight)` of its
    fold count, and the reported quantities (`_reported`); fold counts of one capacity share
    this compiled code."""
    params, draws, folds = _unpack(theta, args, spec)
    ctrl, _ = free_control_points(params, draws, folds=folds)
    curve = _place(apply_samples(ctrl, index, weight), theta, spec)
    if spec.closed:
        curve = jnp.concatenate([curve, curve[:1]])
    else:
        curve = curve * jnp.stack([jnp.ones_like(args["sign"]), args["sign"]])
    return params, draws, curve, _reported(params, draws, folds, spec)


def _reported(params, draws, folds, spec: _Spec):
    """The reported quantities `REPORTED` of a padded model with `folds` active folds: `k` and
    `f` are the amplitudes of its active shifts and turns."""
    shifts, shifts_on, turns, turns_on = _jitter_values(params, draws, folds, spec)
    return jnp.stack([params.h, params.e1, params.fabric, _amplitude(shifts, shifts_on),
                      _amplitude(turns, turns_on), params.radius, _fold_height(params, folds),
                      (1 - params.e1) * params.h, _excess_cv(params, draws, folds, spec)])


def _excess_cv(params, draws, folds, spec: _Spec):
    """The coefficient of variation of the active folds' excess fabric `L_i − s_i` (0 where
    the fit shares it evenly: open curves, and the paper's model)."""
    if draws.gather is None:
        return jnp.zeros((), params.dtype)
    a, b = division_points(params, draws.div, folds, draws.gather)
    excess = (b[1:] - b[:-1]) - (a[1:] - a[:-1])
    w = (jnp.arange(spec.capacity, dtype=params.dtype) < folds).astype(params.dtype)
    mean = jnp.sum(w * excess) / jnp.sum(w)
    var = jnp.sum(w * (excess - mean) ** 2) / jnp.sum(w)
    return jnp.where(var > 0, jnp.sqrt(jnp.where(var > 0, var, 1.0)), 0.0) / mean


# Compiled for compile time (`_traced.QUICK`): a fit calls it once, on small arrays.
@_traced.program(options=_traced.QUICK)
def _jacobians(theta, args, spec: _Spec):
    """At the solution, with respect to the flattened fit coordinates: the residuals `r` and
    their Jacobian `J`, the reported quantities (`REPORTED`) and their Jacobian `G`, and the
    Jacobians of the values whose amplitudes `k` and `f` are (`_jitter_values`) with the values
    and where they are active: `(r, J, reported, G, ((J_shifts, shifts, active),
    (J_turns, turns, active)))`."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def residuals(x):
        r = _residuals(unravel(x), args, spec)
        return r, r

    def report(x):
        params, draws, folds = _unpack(unravel(x), args, spec)
        out = _reported(params, draws, folds, spec)
        return out, out

    def jitter(x):   # the values, and (no derivative) the values and where they are active
        params, draws, folds = _unpack(unravel(x), args, spec)
        shifts, shifts_on, turns, turns_on = _jitter_values(params, draws, folds, spec)
        return (shifts, turns.ravel()), ((shifts, shifts_on), (turns.ravel(), turns_on.ravel()))

    J, r = jax.jacfwd(residuals, has_aux=True)(flat)
    G, reported = jax.jacfwd(report, has_aux=True)(flat)
    jac, values = jax.jacfwd(jitter, has_aux=True)(flat)
    return r, J, reported, G, tuple((j,) + v for j, v in zip(jac, values))


class _Covariance(NamedTuple):
    sigma2: float     # the noise variance of the data (cm²)
    cov: np.ndarray   # σ²·(JᵀJ)⁻¹ of the fit coordinates
    reported: dict    # the reported quantities (`REPORTED`) ...
    G: np.ndarray     # ... and their Jacobian
    values: tuple     # (spread, value, active) of the shifts and of the turns (numpy)
    r: np.ndarray     # the residuals at the solution ...
    J: np.ndarray     # ... and their Jacobian (`_jacobians`)


def _covariance(theta, args, spec: _Spec, rss: float, distinct: int | None) -> _Covariance:
    """The Gauss–Newton covariance at a solution (see `_stderr` for `σ²` and the rows that
    count as data), the reported quantities, and each jitter value's standard deviation."""
    r, J, reported, G, jitter = _jacobians(theta, args, spec=spec)
    r, J, G = (np.asarray(x) for x in (r, J, G))
    p = int(np.sum(np.any(J != 0, axis=0)))
    rows = _data_count(args, spec)
    if spec.loss == "chamfer":
        fwd = 2 * args["points"].shape[0]
        held = _point_rows(args)   # the rows of the target's data (a sparse one's padded)
        n = held if distinct is None else min(distinct, held)
        share = n / held
        sigma2 = float(np.sum(r[:fwd] ** 2)) / held * n / max(n - p, 1)
        info = share * J[:fwd].T @ J[:fwd] + J[rows:].T @ J[rows:]
    else:
        sigma2 = rss / max(rows - p, 1)
        info = J.T @ J
    cov = sigma2 * np.linalg.pinv(info, rcond=1e-12)
    values = tuple(
        (np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", np.asarray(jac), cov, np.asarray(jac)),
                            0.0)), np.asarray(v), np.asarray(on)) for jac, v, on in jitter)
    return _Covariance(sigma2, cov, dict(zip(REPORTED, np.asarray(reported).tolist())), G,
                       values, r, J)


def _stderr(theta, args, spec: _Spec, rss: float, distinct: int | None = None,
            covariance=None) -> dict:
    """Gauss–Newton standard errors of h, e1, fabric (if fitted), k, f and radius (closed)
    at the solution (the padded folds' latents have zero columns; the pseudo-inverse leaves
    them out): `σ²·(JᵀJ)⁻¹`, the prior's rows in `J`, carried to the reported quantities.

    Arc-length residuals: every data row counts, and `σ² = RSS/(rows − p)`. Nearest-point
    residuals: only the target's points are data. The rows from the model's samples back to
    the target measure the same noise again (they keep the model from running where the
    target is not), and each residual across its segment is one number, not two (counted as
    independent observations they make the standard errors too small: docs/design.md). So
    the forward rows alone give `σ² = RSS_fwd/(N − p)` and the information, `N` the
    target's `distinct` points (an unordered target padded with repeats counts each point
    once).

    `k` and `f` are root mean squares of fitted values `v` (`_jitter_values`), and noise in
    a value adds to its square on average (`E[v̂²] = v² + var v̂`): the amplitudes are biased
    upwards by the noise, by a second-order amount that the first-order error above leaves
    out. Their standard errors therefore add, in quadrature, the bias that the values'
    variances (from the same covariance) imply: `a − sqrt(max(a² − 3·mean(var v̂), 0))`,
    `a` the reported amplitude. The amplitude itself is reported as fitted: the linearised
    bias accounts for only part of the actual one, and subtracting it made `k` worse
    (docs/design.md). `covariance`: the `_covariance` of the same solution, where the caller
    has it."""
    c = covariance if covariance is not None else _covariance(theta, args, spec, rss, distinct)
    var = np.einsum("ij,jk,ik->i", c.G, c.cov, c.G)
    out = {name: float(np.sqrt(max(v, 0.0))) for name, v in zip(REPORTED, var)}
    for name, (spread, _, active) in zip(("k", "f"), c.values):
        noise = float(_amplitude(spread, active, xp=np))   # the amplitude of noise
        a = c.reported[name]
        bias = a - math.sqrt(max(a * a - noise * noise, 0.0))
        out[name] = math.hypot(out[name], bias)
    if not spec.fabric_free:
        out.pop("fabric")
    if not spec.closed:
        for name in CLOSED_ONLY:
            out.pop(name)
    return out


def polyline_distance(points, curve, closed: bool = False) -> np.ndarray:
    """The distance from each of `points` `(N, 2)` to the polyline `curve` `(M, 2)` (to its
    nearest segment; `closed`: with the segment back to the start), numpy.

    Large problems look only at the segments that can be nearest: a segment closer to a
    point than the point's nearest vertex (distance `d`) has both its ends within `d + L`
    (`L` the longest segment), which a KD-tree of the vertices finds; the result is exact."""
    points = points_array(points, "polyline_distance")
    curve = points_array(curve, "polyline_distance's curve", 2)
    if closed:
        curve = np.vstack([curve, curve[:1]])
    a, ab = curve[:-1], curve[1:] - curve[:-1]
    if len(points) * len(a) <= 200_000:
        return _segment_distance(points[:, None], a[None], ab[None]).min(axis=1)
    import scipy.spatial

    tree = scipy.spatial.cKDTree(curve)
    nearest, _ = tree.query(points)
    reach = nearest + np.sqrt(np.max(np.sum(ab * ab, -1))) * (1 + 1e-9) + 1e-12
    near = tree.query_ball_point(points, reach)
    counts = np.fromiter((len(v) for v in near), int, len(near))
    vert = np.concatenate([np.asarray(v, int) for v in near])
    owner = np.repeat(np.arange(len(points)), counts)
    # the segments that end at each vertex found: before it and after it
    seg = np.concatenate([vert - 1, vert])
    owner = np.concatenate([owner, owner])
    ok = (seg >= 0) & (seg < len(a))
    seg, owner = seg[ok], owner[ok]
    d = _segment_distance(points[owner], a[seg], ab[seg])
    out = np.full(len(points), np.inf)
    np.minimum.at(out, owner, d)
    return out


def _segment_distance(p, a, ab):
    """The distance from points `p` to the segments `a`..`a + ab` (broadcast)."""
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)
