"""The fits: `fit_hem` and `fit_closed`, from the points to a `FitResult` with its warnings:
the target prepared, the fold count searched (or given), the staged fit, and (robust fits)
the points far off the fitted curve left out and the fit made again; the node rule of
drape tests.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from .._params import ParameterError
from .batch import CHUNK, STATIONARY, _require_x64
from .options import SOLVER_NAMES, FitOptions, _checked
from .problems import _take
from .report import FitResult, polyline_distance
from .residuals import FIXED_PRIOR
from .search import DECISIVE, _check_decisive, _check_n, _fold_search
from .staged import FIT_CAPACITY, _fit_fixed, _plan
from .targets import (SAMPLES, ClosedTarget, HemTarget, _checked_points, dense_thinned,
                      prepare_closed_target, prepare_target)

__all__ = ["fit_hem", "fit_closed"]

PRIOR_START = FIXED_PRIOR   # the fixed weight that starts a fitted prior
OUTLIER_SIGMAS = 5.0    # a point off the fitted curve by this many robust sigmas ...
OUTLIER_FLOOR = 0.01    # ... and by this fraction of the chord (open) or circumference
COUNT_RULES = ("bic", "nodes")   # the rules of `fit_closed(count=...)`
NODE_TRIES = 3   # full fits tried by the node rule (the target's own count first)


def fit_hem(points, *, n: int | None = None, fabric=None, n_range=(2, 24),
            loss: str = "arclength", prior: float | str = 0.05, max_steps: int = 200,
            samples: int = SAMPLES, ordered: bool | None = None, polish: bool = True,
            solver: str = "lm", settle=(CHUNK, STATIONARY),
            decisive: float | None = DECISIVE, whole: bool = False,
            robust: bool = True, options: FitOptions | None = None) -> FitResult:
    """Fit the free modified Koch curve to an open hem, or to a piece of one.

    **Arguments:**

    - `points`: `(N, 2)` target points (any position, rotation, spacing; either direction,
      with the same fit: `prepare_target`), a point file's name (`read_curve`: CSV, .npy,
      .npz), or a `HemTarget`.
    - `n`: the fold count; `None` chooses it by `fold_search` over `n_range`.
    - `fabric`: the fabric length, if known (cm); `None` fits it. A fabric given is taken as
      exact: an error in it goes into `h` and `e1`, along the ridge of equal fits that a
      free fabric shows (given 165 cm for a hem of 150: `h` 0.59 ± 0.01, `e1` 0.32 ± 0.004
      for 0.50 and 0.20, the rms unchanged and no warning, for the hem alone cannot tell),
      and the standard errors do not include it. Where the fabric is not known to a few
      per cent, leave it free and read `fold_height` and `second_level`.
    - `loss`: `"arclength"` (ordered points, arc-length residuals) or `"chamfer"`
      (nearest-point residuals both ways, for unordered points).
    - `prior`: weight of the Gaussian prior on the latent shifts and turns (a full-range shift
      costs as much as a residual of `prior` cm); or `"fitted"`: the prior's scales are the
      amplitudes `k` and `f` themselves, estimated with the fit (empirical Bayes, EM rounds
      after the fit with weight `PRIOR_START`; see `_refit_fitted_prior`).
    - `polish`: after arc-length residuals, refine with nearest-point residuals (robust to
      noise and uneven sampling).
    - `solver`: `"lm"` (optimistix Levenberg–Marquardt), `"dogleg"` or `"bfgs"`.
    - `settle`: `(steps, fraction)`: a nearest-point fit runs in rounds of `steps` and has
      converged when a round lowers its cost by less than `fraction` (default `(50, 1e-3)`).
    - `max_steps`: the final fits' step limit (default 200), counted in whole rounds of
      `settle`'s steps (at least one round).
    - `samples`: the arc-length samples of the target (and `DENSE` times as many of the
      model) in the final fits (default `SAMPLES`, 128; at least `MIN_SAMPLES`).
    - `decisive`: the fold search's early stop (`fold_search`): it ends once a count's BIC
      is lower than every other fitted count's by this much (default `DECISIVE`, 20) with
      both its neighbours fitted; `None` fits every count of `n_range`. `criterion` holds
      the counts fitted.
    - `whole`: the target is the whole hem, its end points the hem's ends (held, as the
      chord's ends). By default (`False`) the target may be a piece of the hem, as a
      tracing that starts a little inside the ends or a cropped photo is: the whole hem's
      span, turn and place are fitted with it (nearest-point residuals throughout, only
      the part of the model between the target's ends matched back to it).
    - `robust`: leave out stray points (`prepare_target`) and, after the fit, the points
      that lie far off the fitted curve (`_residual_outliers`), and fit again without them;
      `outliers` names them. `False`: every point counts.
    - `options`: how the solves compute (`FitOptions`: the residuals' form, the
      Levenberg–Marquardt step and trust region, the tolerances); `None`: the defaults.

    Gaps in an ordered target (a stretch hidden) are found by `prepare_target` and carry
    no residual. A target of more than `MAX_POINTS` (2000) points is thinned to them first
    (`dense_thinned`: the fit resamples it to `samples` anyway; 100 000 points took 119 s
    and 21 GB); `outliers` are indices into the points given. **Returns:** a `FitResult`,
    with its `warnings` (`fitkoch._diagnose`)."""
    _require_x64("fit_hem")
    fabric = _check_fabric(fabric, "fit_hem")
    _check_decisive(decisive)
    max_steps, samples, settle = _check_steps(max_steps, samples, settle)
    if loss not in ("arclength", "chamfer"):
        raise ParameterError(f"loss = {loss!r}; valid losses: arclength, chamfer")
    _check_solver(solver)
    prior, fitted = _check_prior(prior)
    opts = dict(n=n, fabric=fabric, n_range=n_range, loss=loss, prior=prior, fitted=fitted,
                max_steps=max_steps, samples=samples, polish=polish, solver=solver,
                settle=settle, decisive=decisive, whole=bool(whole),
                options=_checked(options))
    if isinstance(points, HemTarget):
        return _fit_hem_target(points, **opts)
    raw, kept = dense_thinned(_checked_points(points, 4, "a hem target", ordered)[0])
    result = _robust(raw, functools.partial(prepare_target, raw, ordered=ordered,
                                            samples=samples),
                     functools.partial(_fit_hem_target, **opts), robust=robust, closed=False)
    return _indices_as_given(result, kept)


def _check_fabric(fabric, what: str) -> float | None:
    """A given fabric length as a float (a number, a numpy scalar, a 0-d array), or None (to
    fit it); a one-line error naming it where it is neither: `fabric="150"` had been taken
    as 150, `[150.0]` had been `float()`'s TypeError, a traced one JAX's own error."""
    if fabric is None:
        return None
    import jax

    if isinstance(fabric, jax.core.Tracer):
        raise TypeError(f"{what} cannot be traced (jit, vmap, grad): its fits run in Python "
                        "between the solves; give the fabric as a number")
    if isinstance(fabric, (str, bytes, bool, np.bool_)) or np.ndim(fabric) != 0 or (
            np.asarray(fabric).dtype.kind not in "iuf"):
        raise ParameterError(f"fabric = {fabric!r} must be a number (cm), or None to fit it")
    return float(fabric)


def _fit_hem_target(target: HemTarget, *, n, fabric, n_range, loss, prior, fitted,
                    max_steps, samples, polish, solver, settle, decisive, whole,
                    options) -> FitResult:
    """`fit_hem` on a prepared target."""
    if loss == "arclength" and not target.ordered:
        loss = "chamfer"
    if fabric is not None and not math.isfinite(float(fabric)):
        raise ParameterError(f"fabric = {float(fabric):g} must be finite")
    if fabric is not None and not float(fabric) > float(target.chord):
        raise ParameterError(f"fabric = {float(fabric):g} must exceed the target's chord "
                             f"{float(target.chord):g}")
    criterion, seed = {}, None
    if n is None:
        def following(ns, grid):
            # Free ends: the search fits the classes up to FIT_CAPACITY at least, and where it
            # stops there, the fit at its count has that capacity: its programs are compiled
            # with the first classes'. Only shapes shape a program: a grid start stands in.
            small = [m for m in ns if m <= FIT_CAPACITY]
            if not small:
                return []
            return _plan(target, max(small), fabric, _take(grid.thetas, 0),
                         float(grid.signs[0]), loss=loss, prior=prior, samples=samples,
                         polish=polish, solver=solver, settle=settle, ends_free=not whole,
                         options=options).calls

        n, table, solved = _fold_search(target, fabric=fabric, n_range=n_range, loss=loss,
                                        prior=prior, solver=solver, decisive=decisive,
                                        ends_free=not whole, options=options,
                                        also=None if whole else following)
        seed = solved[n]
        criterion = {m: round(v["bic"], 3) for m, v in table.items()}
    n = _check_n(n, closed=False)
    return _fit_fixed(target, n, fabric, loss=loss, prior=prior, max_steps=max_steps,
                      samples=samples, polish=polish, seed=seed, solver=solver,
                      criterion=criterion, settle=settle, fitted_prior=fitted,
                      ends_free=not whole, options=options)


def fit_closed(points, *, n: int | None = None, fabric=None, n_range=(4, 24),
               prior: float | str = 0.05, max_steps: int = 200, samples: int = SAMPLES,
               ordered: bool | None = None, solver: str = "lm",
               settle=(CHUNK, STATIONARY), count: str = "bic",
               robust: bool = True, options: FitOptions | None = None) -> FitResult:
    """Fit the closed free modified Koch curve (round a base circle) to a closed hem.

    The base circle's radius, the centre and the phase are fitted with `h`, `e1` (and the
    fabric length when not given) and the latent shifts and turns; residuals are nearest-point
    (chamfer) both ways, and the outline is taken counter-clockwise from its rightmost point
    (`prepare_closed_target`), so neither the starting point nor the direction of the
    target's points changes the fit. The fold count `n` (even; `n/2` outward nodes) is
    given, or chosen by `fold_search` over the even counts of `n_range`. `settle`, `prior`,
    `options`: as in `fit_hem`.

    `count` (when `n` is searched): `"bic"`, the search's BIC choice; or `"nodes"`, for drape
    tests, where a fold of the model is meant to be a node: the candidates are fitted in full
    (up to `NODE_TRIES` of them), first the count of the target's own nodes (`n/2` the
    target's node count by the drape-test rule, `drape_metrics`: a node rises above its
    troughs by a fifth of the largest rise), then the others in BIC order, and the first
    whose fitted curve has `n/2` nodes by that rule is taken; if none has, the BIC choice.
    BIC alone, on real drapes, often buys a narrow extra fold on a node's shoulder, which fits
    the outline better but is no node (`node_check` records each tried count's nodes). This
    rule is fitkoch's, not the paper's. `robust`, `max_steps`, `samples`: as in `fit_hem`
    (stray points and points far off the fit left out); a dense target is thinned as
    there."""
    _require_x64("fit_closed")
    fabric = _check_fabric(fabric, "fit_closed")
    max_steps, samples, settle = _check_steps(max_steps, samples, settle)
    _check_solver(solver)
    prior, fitted = _check_prior(prior)
    if count not in COUNT_RULES:
        raise ParameterError(f"count = {count!r}; valid rules: {', '.join(COUNT_RULES)}")
    opts = dict(n=n, fabric=fabric, n_range=n_range, prior=prior, fitted=fitted,
                max_steps=max_steps, samples=samples, solver=solver, settle=settle,
                count=count, options=_checked(options))
    if isinstance(points, ClosedTarget):
        return _fit_closed_target(points, **opts)
    raw, kept = dense_thinned(_checked_points(points, 8, "a closed hem target", ordered)[0])
    result = _robust(raw, functools.partial(prepare_closed_target, raw, ordered=ordered,
                                            samples=samples),
                     functools.partial(_fit_closed_target, **opts), robust=robust, closed=True)
    return _indices_as_given(result, kept)


def _fit_closed_target(target: ClosedTarget, *, n, fabric, n_range, prior, fitted, max_steps,
                       samples, solver, settle, count, options) -> FitResult:
    """`fit_closed` on a prepared target."""
    if fabric is not None and not (math.isfinite(float(fabric)) and float(fabric) > 0):
        raise ParameterError(f"fabric = {float(fabric):g} must be finite and > 0")
    fit_at = functools.partial(_fit_fixed, target, fabric=fabric, loss="chamfer", prior=prior,
                               max_steps=max_steps, samples=samples, polish=False,
                               solver=solver, settle=settle, fitted_prior=fitted,
                               options=options)
    if n is not None:
        return fit_at(_check_n(n, closed=True), seed=None, criterion={})

    own = _own_count(target) if count == "nodes" else None

    def following(ns, grid):
        # The node rule's first try: the target's own count where the range holds it (a
        # drape test's range is centred on it), else the middle count of the range. That
        # fit's programs are compiled with the search's. Only shapes shape a program, so a
        # grid start stands in for its seed.
        plan = _plan(target, own if own in ns else ns[len(ns) // 2], fabric,
                     _take(grid.thetas, 0), float(grid.signs[0]), loss="chamfer",
                     prior=prior, samples=samples,
                     polish=False, solver=solver, settle=settle, ends_free=False,
                     options=options)
        return plan.calls

    n, table, solved = _fold_search(target, fabric=fabric, n_range=n_range, loss="chamfer",
                                    prior=prior, solver=solver, options=options,
                                    also=following if count == "nodes" else None)
    criterion = {m: round(v["bic"], 3) for m, v in table.items()}
    if count == "bic":
        return fit_at(n, seed=solved[n], criterion=criterion)
    order = sorted(table, key=lambda m: table[m]["bic"])
    if own in table:   # the target's own count first, then the others in BIC order
        order = [own] + [m for m in order if m != own]
    order = order[:NODE_TRIES]
    return _first_with_its_nodes(
        order, lambda m: fit_at(m, seed=solved[m], criterion=criterion), _curve_nodes,
        fallback=n)


def _check_prior(prior) -> tuple[float, bool]:
    """`(weight, fitted)` of a `prior` argument: a weight >= 0, or `"fitted"`."""
    if isinstance(prior, str) and prior == "fitted":
        return PRIOR_START, True
    try:   # a weight, not its text
        weight = math.nan if isinstance(prior, str) else float(prior)
    except (TypeError, ValueError):
        weight = math.nan
    if not (math.isfinite(weight) and weight >= 0):
        raise ParameterError(f"prior = {prior!r}; give a weight >= 0 or 'fitted'")
    return weight, False


MIN_SAMPLES = 16   # `samples` below this cannot carry a hem's folds


def _check_steps(max_steps, samples, settle):
    """`(max_steps, samples, settle)` checked: whole numbers >= 1 (`samples` >= MIN_SAMPLES),
    `settle` a pair `(steps >= 1, fraction >= 0)`."""
    def whole(value, name, least):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise ParameterError(f"{name} = {value!r}; give a whole number >= {least}")
        return int(value)

    max_steps = whole(max_steps, "max_steps", 1)
    samples = whole(samples, "samples", MIN_SAMPLES)
    try:
        steps, fraction = settle
        steps = whole(steps, "settle's steps", 1)
        fraction = float(fraction)
    except (TypeError, ValueError, ParameterError):
        fraction = math.nan
    if isinstance(settle, str) or not (math.isfinite(fraction) and fraction >= 0):
        raise ParameterError(f"settle = {settle!r}; give (steps >= 1, fraction >= 0)")
    return max_steps, samples, (steps, fraction)


def _check_solver(solver: str):
    """`solver` names one of `SOLVER_NAMES` (`lm.SOLVERS`)."""
    if solver not in SOLVER_NAMES:
        raise ParameterError(f"solver = {solver!r}; valid solvers: {', '.join(SOLVER_NAMES)}")


def _robust(raw: np.ndarray, prepare, fit, *, robust: bool, closed: bool) -> FitResult:
    """`fit` of the target that `prepare(drop=...)` makes of the points `raw`: its stray
    points left out (unless not `robust`), and where `robust`, the points far off that fit
    (`_residual_outliers`) too, and the fit made once more. **Returns:** the result with its
    outliers and warnings (`_finished`)."""
    target = prepare(drop=None if robust else False)
    result = fit(target)
    if robust:
        far = _residual_outliers(result, raw, target.dropped, closed=closed)
        if far.size:
            target = prepare(drop=np.union1d(far, np.asarray(target.dropped, int)))
            result = fit(target)
    gaps = (target.gap_shares if closed
            else target.gap_lengths / max(float(result.chord), 1e-300))
    return _finished(result, raw, target.dropped, closed=closed, ordered=target.ordered,
                     order=target.order, gaps=gaps)


def _indices_as_given(result: FitResult, kept) -> FitResult:
    """A fit of thinned points (`dense_thinned`; `kept`: the indices kept, `None`: all) with
    its outliers as indices into the points given."""
    if kept is None:
        return result
    return dataclasses.replace(result, outliers=tuple(int(kept[i]) for i in result.outliers))


def _residual_outliers(result: FitResult, raw: np.ndarray, dropped, closed: bool):
    """The points (indices into `raw`, not among `dropped`) that lie far off the fitted
    curve: further than `OUTLIER_SIGMAS` robust standard deviations (`1.4826·median` of
    the distances) and `OUTLIER_FLOOR` of the curve's size. One round of a hard-redescending
    (Tukey-like: zero weight beyond the cut) reweighting; the floor keeps a misfit stretch
    of the curve, which is not an outlier but a warning (`misfit`), from being cut away."""
    keep = np.setdiff1d(np.arange(len(raw)), np.asarray(dropped, int))
    d = polyline_distance(raw[keep], np.asarray(result.curve), closed=closed)
    sigma = 1.4826 * float(np.median(d))
    size = 2 * math.pi * result.radius if closed else result.chord
    far = d > max(OUTLIER_SIGMAS * sigma, OUTLIER_FLOOR * size)
    return keep[far]


def _finished(result: FitResult, raw: np.ndarray, dropped, closed: bool,
              ordered: bool, order=None, gaps=None) -> FitResult:
    """A fit's result with its outliers and warnings (`ordered`: as the fit took `raw`;
    `order`: the target's order of `raw` along the hem, where it put a tracing's strokes
    in order, so that the warnings see the points as the fit did; `gaps`: for the `gaps`
    warning, a closed target's `gap_shares`, an open one's gap lengths over the chord)."""
    from .._diagnose import fit_warnings

    result = dataclasses.replace(result, outliers=tuple(int(i) for i in dropped))
    seen, out = raw, result.outliers
    if order is not None:
        seen, out = raw[order], tuple(int(i) for i in np.argsort(order)[list(out)])
    return dataclasses.replace(result, warnings=tuple(
        fit_warnings(result, seen, closed=closed, outliers=out, ordered=ordered, gaps=gaps)))


def _curve_nodes(result: FitResult) -> int:
    """The drape-test node count of a closed fit's curve (`drape_metrics`)."""
    from .._image import drape_metrics

    return drape_metrics(np.asarray(result.curve)[:-1]).nodes


def _own_count(target: ClosedTarget) -> int | None:
    """The fold count of a closed target's own nodes (twice its drape-test node count), or
    None where it has too few points to count them."""
    from .._image import _nodes_of

    nodes = _nodes_of(np.asarray(target.points), ordered=target.ordered)
    return None if nodes is None else 2 * nodes


def _first_with_its_nodes(order, fit, nodes_of, fallback=None) -> FitResult:
    """The node rule of `fit_closed`: fit the counts of `order` in turn, and return the first
    fit whose curve has `n/2` nodes (`nodes_of`), else the fit of `fallback` (a count of
    `order`; `None`: the first); either with `node_check`, the node count of every fit
    made."""
    fits, check = {}, {}
    for m in order:
        r = fits[m] = fit(m)
        check[m] = nodes_of(r)
        if check[m] == m // 2:
            break
    else:
        r = fits[order[0] if fallback not in fits else fallback]
    return dataclasses.replace(r, node_check=check)
