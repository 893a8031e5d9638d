# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 4. Fitting hem curves: what the model's parameters say about a measured hem
#
# Notebooks 1–3 ran the modified Koch model forwards, from parameters to curves. This one
# runs it backwards. Given the points of a hem, which fold count `n`, elasticity `h`,
# bending stiffness `e1` and jitter `k`, `f` made it? The targets are the synthetic hems of
# `data_synthetic/`, whose true parameters are in `manifest.json`: rotated, shifted,
# unevenly sampled, some in reverse order, with Gaussian noise of 0–0.3 cm.
#
# The fit, `fk.fit_hem` (open hems) and `fk.fit_closed` (closed hems round a base circle),
# uses the generator itself, inside optimistix's Levenberg–Marquardt solver:
#
# 1. `fk.prepare_target` puts an open hem's ends at `(0, 0)` and `(chord, 0)` and resamples
#    it evenly by arc length (a closed one is centred instead);
# 2. `fk.fold_search` fits the candidate fold counts together (one batched solve per class
#    of counts, the apex turns held at zero) and picks `n` by BIC; within `fit_hem` it stops
#    after the class where one count beats every other fitted count's BIC by 20 and both its
#    neighbours have been fitted (`decisive`; `fk.fold_search` alone fits every count);
# 3. at that `n`, the fit frees the random part too: the target's standard draws (the shifts
#    `k·ξ` and turns `f·ξ` of notebook 1) are latent parameters with a Gaussian prior;
# 4. the arc-length residuals are polished with nearest-point residuals, and BIC decides
#    whether the apex turns stand above the noise;
# 5. Gauss–Newton standard errors come from the Jacobian at the solution.
#
# Sections: the recovery of the parameters (4.1), the standard errors against the actual
# errors (4.2), the loss landscape over `(h, e1)` (4.3), the integer fold search against a
# relaxed, real fold count (4.4), what stays identified when the fabric length is not
# given (4.5), the temperature that makes the constrained mode differentiable (4.6), and the
# prior whose scales are the fitted `k` and `f` (4.7); tracings with cut ends, gaps and
# stray points (4.8), and with a few points a fold (4.9).
#
# Fitting is the expensive part of `fitkoch`, and this notebook runs under `nbval` on a
# small CPU machine, so it fits a subset of the 24 targets.
# `.venv/bin/python data_synthetic/evaluate.py --search` fits them all.

# %%
# %matplotlib inline
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import fitkoch as fk
from fitkoch import _fit

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "data_synthetic").is_dir())
DATA = ROOT / "data_synthetic"
MANIFEST = {e["file"]: e for e in json.loads((DATA / "manifest.json").read_text())["files"]}


def read(name):
    return fk.read_curve(DATA / "hems" / name)


def realised(e):
    """The jitter a target really has, as the fit reports it: sqrt(3)·rms of its shifts
    k·ξ and turns f·ξ (its standard draws), the uniform-equivalent amplitudes."""
    div, turn = (np.asarray(e["standard_draws"][key]) for key in ("div", "turn"))
    return (float(np.sqrt(3 * np.mean((e["k"] * div) ** 2))),
            float(np.sqrt(3 * np.mean((e["f"] * turn) ** 2))))


def short(name):
    return name.removesuffix(".csv")


# %% [markdown]
# ## 4.1 Recovery: the fold count searched, the fabric length given
#
# The subset: the eight open targets with up to 8 folds (fits of up to 8 folds share one
# compiled problem, and compilation is what costs most here) and two closed ones. They
# cover both jitter levels, noise 0–0.3 cm, even and uneven sampling and reversed order.
# Each target is fitted as in the acceptance test (`tests/test_recovery.py`): its
# fabric length given, its fold count searched over `n = 2..24` (even `n = 4..24` for a
# closed hem), every other setting at its default.

# %%
OPEN = sorted(name for name, e in MANIFEST.items() if not e["closed"] and e["n"] <= 8)
CLOSED = ["closed_n12_low_noise000_even.csv", "closed_n14_low_noise005_uneven.csv"]

fits = {}
for name in OPEN + CLOSED:
    e = MANIFEST[name]
    fit = fk.fit_closed if e["closed"] else fk.fit_hem
    fits[name] = fit(read(name), fabric=e["fabric"])

# %% [markdown]
# The fitted curves (red) on their targets (grey points), in the targets' own coordinates:
# the noisiest target (0.3 cm, unevenly sampled), the 8-fold hem with high jitter, and a
# closed hem.

# %%
shown = ["open_n06_low_noise030_uneven.csv", "open_n08_high_noise020_uneven.csv", CLOSED[1]]
fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), layout="constrained",
                         gridspec_kw={"width_ratios": [1.4, 1.4, 1]})
for ax, name in zip(axes, shown):
    pts, r = read(name), fits[name]
    ax.plot(*pts.T, ".", color="0.55", ms=2, label="target")
    ax.plot(*np.asarray(r.curve).T, "C3", lw=1.1, label=f"fit, n = {r.n}")
    ax.set_aspect("equal")
    ax.set_title(short(name), fontsize="small")
    ax.legend(fontsize="small", loc="best")
plt.show()

# %% [markdown]
# The recovery table. The truth for `k` and `f` is the jitter the target really has (the
# `sqrt(3)·rms` of its own shifts and turns, as the fit reports them), not the amplitude it
# was drawn with. The targets are: the fold count exact and `|Δh|, |Δe1| ≤ 0.05` on
# the low-jitter targets, and an rms distance from the target's points to the fitted curve
# of at most `1.5·noise + 0.05` cm on all.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
def status(r):
    return "converged" if r.converged else f"{r.steps} steps"


print(f"{'target':38s} {'n':>5s}  {'h fit (true)':>14s}  {'e1 fit (true)':>14s}  "
      f"{'|Δh|':>5s} {'|Δe1|':>5s}  {'rms (limit) cm':>14s}  {'k fit/real':>10s}  "
      f"{'f fit/real':>10s}  turns  solver")
for name, r in fits.items():
    e = MANIFEST[name]
    k_real, f_real = realised(e)
    limit = 1.5 * e["noise"] + 0.05
    print(f"{short(name):38s} {r.n:2d}/{e['n']:<2d}  {r.h:.3f} ({e['h']:.3f})  "
          f"{r.e1:.3f} ({e['e1']:.3f})  {abs(r.h - e['h']):.3f} {abs(r.e1 - e['e1']):.3f}  "
          f"{r.rms:.3f} ({limit:.3f})   {r.k:4.2f}/{k_real:4.2f}   {r.f:4.2f}/{f_real:4.2f}  "
          f"{'yes' if r.turns_fitted else 'no ':5s}  {status(r)}")
assert all(r.n == MANIFEST[name]["n"] for name, r in fits.items())

# %% [markdown]
# Against the acceptance targets, per target:

# %%
missed = {}
for name, r in fits.items():
    e = MANIFEST[name]
    checks = {"n": r.n == e["n"], "rms": r.rms <= 1.5 * e["noise"] + 0.05}
    if e["jitter"] == "low":
        checks["h, e1"] = abs(r.h - e["h"]) <= 0.05 and abs(r.e1 - e["e1"]) <= 0.05
    failed = [c for c, ok in checks.items() if not ok]
    if failed:
        missed[name] = failed
    print(f"{short(name):38s} {e['jitter']:4s}  {'ok' if not failed else 'MISS: ' + ', '.join(failed)}")
print(f"{len(fits) - len(missed)} of {len(fits)} targets meet every check")

# %% [markdown]
# The fold count is exact on every target, `h` and `e1` of the low-jitter hems are within
# about 0.02 of the truth, and the rms distance is well inside the noise allowance (for
# the noise-free targets, a few thousandths of a cm). The realised jitter `k` is recovered
# closely. The turns `f` less so: a turn of a few hundredths of a radian hardly moves a
# point more than the noise does, so the fit keeps the turns only where BIC says that they
# stand above the noise (on the 0.3 cm-noise hem it drops them and reports `f = 0`), and
# where it keeps them they also absorb some noise. High jitter costs accuracy in `h` and
# `e1` (the 8-fold high-jitter hem is off by some 0.08 in `h`): fitted shifts and turns
# can take over part of what `h` does to the folds' shape, and the issue sets no bound on
# `h`, `e1` there. The last column is the solver's status: every fit here met its
# tolerance. (Before the nearest-point residuals were taken across their segments, the
# point-to-point form made Levenberg–Marquardt creep along the curve, and half of these
# fits stopped at the 200-step limit. And before the model's samples were matched to the
# target's outline at four times the density of its points, they were matched to the
# polyline of the points, which cuts the corner at each narrow fold's tip; the fits bent
# their folds to it, and the noise-free hems fitted only to 0.006–0.026 cm.)

# %% [markdown]
# ## 4.2 Standard errors against the actual errors
#
# `FitResult.stderr` holds Gauss–Newton standard errors: the residual variance times the
# diagonal of `(JᵀJ)⁻¹`, carried to `h`, `e1`, `k` and `f` through their Jacobians. If the
# residuals were independent Gaussian noise about the right model, the actual error would
# be of the order of the standard error (within 2σ about 95 % of the time). Here the truth
# is known, so this can be checked. Each point below is one parameter of one fit that met
# the checks of 4.1 (a failed fit's standard errors say nothing); on the solid line the
# error equals its standard error, on the dashed one it is 10 times it. Fits whose turns
# were not kept report `f = 0` with no standard error (NaN; `f_upper` bounds it), and are
# left out of the right panel.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
SYMBOLS = {"h": "o", "e1": "s", "k": "^", "f": "v"}
ratios = {p: [] for p in SYMBOLS}
fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
for name, r in fits.items():
    if name in missed:
        continue
    e = MANIFEST[name]
    truth = dict(zip(("k", "f"), realised(e)), h=e["h"], e1=e["e1"])
    for p, mark in SYMBOLS.items():
        se, err = r.stderr[p], abs(getattr(r, p) - truth[p])
        if not se > 0:   # f where the turns were held: no standard error (`f_upper`)
            continue
        ratios[p].append(err / se)
        ax = axes[0] if p in ("h", "e1") else axes[1]
        ax.loglog(se, max(err, 1e-6), mark, color="C0" if e["jitter"] == "low" else "C3",
                  mfc="none" if e["closed"] else None, ms=6)
for ax, ps in zip(axes, (("h", "e1"), ("k", "f"))):
    lo, hi = 1e-6, 1.0
    ax.plot([lo, hi], [lo, hi], color="0.6", lw=1)
    ax.plot([lo, hi], [10 * lo, 10 * hi], color="0.75", lw=1, ls="--")
    for p in ps:
        ax.plot([], [], SYMBOLS[p], color="k", mfc="none", label=p)
    ax.plot([], [], "s", color="C0", label="low jitter")
    ax.plot([], [], "s", color="C3", label="high jitter")
    ax.set_xlabel("Gauss–Newton standard error")
    ax.set_ylabel("|fitted − true|")
    ax.set_xlim(1e-5, 1)
    ax.set_ylim(1e-6, 1)
    ax.legend(fontsize="small", loc="upper left")
axes[0].set_title("h and e1 (open symbols: closed hems)")
axes[1].set_title("k (cm) and f (rad), against the realised jitter")
plt.show()

print("actual error / standard error, over the fits that met the checks:")
for p, v in ratios.items():
    v = np.asarray(v)
    print(f"  {p:2s}: median {np.median(v):5.1f}, largest {v.max():6.1f}, "
          f"within 2σ on {int(np.sum(v <= 2))} of {v.size} fits")
assert np.median(ratios["h"]) < 2 and np.median(ratios["e1"]) < 2
assert np.median(ratios["k"]) < 3 and np.median(ratios["f"]) < 3

# %% [markdown]
# **For `h` and `e1` the standard errors are about right**: the median error is 0.3–0.9 of
# its standard error (0.67 for Gaussian errors of the right size), and 15 of these 20
# errors are within 2σ. The misses are on the noise-free targets: with no noise to average
# over, what is left is the misfit of a model that is not quite the generator (the fitted
# spline is sampled differently, and the prior pulls the latents towards zero), which no
# noise-based standard error describes. **The jitter amplitudes are less well served.**
# `k` is about right in the median. `f` is biased upwards: the turns absorb some noise (see
# 4.1's table: the noisy hems' `f` is too large, the noise-free ones' right). The
# amplitudes are root mean squares of fitted values, and noise in a value adds to its
# square on average (`E[v̂²] = v² + var v̂`), a second-order bias that a first-order
# (delta-method) error leaves out. So the standard errors of `k` and `f` add the bias that
# the values' own variances imply, in quadrature (`_stderr`). With it `f`'s median ratio is
# 1.1 and 9 of 10 errors are within 2σ (when it was added: 1.4 and 7 of 9, against 2.3 and
# 3 of 9 without it). What remains is
# the 8-fold high-jitter hem, where `f` trades against `h` (its `h` is 0.08 off): no
# linearised error describes that. `tests/test_fit.py` checks the result over 12 noise
# draws of one hem: the root mean square error of `f` is 2.2 times its median standard error
# there (3.3 without the bias term); those of `k`, `h` and `e1` 1.4, 1.4 and 1.6 times.
#
# How the residuals are counted decides this. A nearest-point fit has residuals both ways:
# from each target point to the model, and from the model's samples back to the target. Only
# the first are data; the second measure the same noise again (they keep the model from
# running where the target is not). And a residual across its segment is one number, though
# it is stored as a vector. Counted as independent observations, both made the standard
# errors two to four times too small (medians of 2 to 6 here, up to 30 on single fits);
# `fitkoch` now takes `σ²` and the information from the target's points alone (and a
# padded unordered target's repeats once). `tests/test_fit.py` checks the result against
# the spread of fits over 12 noise draws of one hem.

# %% [markdown]
# ## 4.3 The loss landscape over h and e1
#
# `fk.loss_landscape(target, n, h=..., e1=...)` evaluates the cost, the sum of squared
# arc-length residuals, on a grid of `h` and `e1` with **regular** folds (the latent shifts
# and turns at zero), in one batched call. It is the surface from which the fit starts:
# `fold_search` costs the nine grid points `h ∈ {0.3, 0.5, 0.7}` × `e1 ∈ {0.08, 0.2, 0.4}`
# (`_fit.GRID`, white crosses) with both orientations of fold 1, and starts its solves from
# the best. Here the target is the 8-fold hem with low jitter and 0.1 cm of noise.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
LAND = "open_n08_low_noise010_even.csv"
e_land = MANIFEST[LAND]
target = fk.prepare_target(read(LAND))
H = np.linspace(0.2, 0.9, 25)
E1 = np.linspace(0.01, 0.6, 25)
cost, sign = fk.loss_landscape(target, e_land["n"], h=H, e1=E1, fabric=e_land["fabric"])
i, j = np.unravel_index(np.argmin(cost), cost.shape)
r_land = fits[LAND]

fig, ax = plt.subplots(figsize=(6.4, 4.6), layout="constrained")
im = ax.contourf(E1, H, np.log10(cost), levels=24, cmap="viridis")
ax.contour(E1, H, np.log10(cost), levels=24, colors="k", linewidths=0.3)
fig.colorbar(im, ax=ax, label="log10 cost (cm²)")
ax.plot(*np.array(_fit.GRID)[:, ::-1].T, "wx", ms=7, mew=1.5, label="starting grid")
ax.plot(E1[j], H[i], "o", mfc="none", mec="w", ms=9, label="grid minimum")
ax.plot(e_land["e1"], e_land["h"], "*", color="C1", ms=13, label="truth")
ax.plot(r_land.e1, r_land.h, "+", color="C3", ms=12, mew=2, label="fit (latents free)")
ax.set_xlabel("e1")
ax.set_ylabel("h")
ax.set_title(f"{short(LAND)}: cost with regular folds")
ax.legend(fontsize="small", loc="upper right")
plt.show()
print(f"grid minimum h = {H[i]:.3f}, e1 = {E1[j]:.3f}; truth h = {e_land['h']:.3f}, "
      f"e1 = {e_land['e1']:.3f}; fit h = {r_land.h:.3f}, e1 = {r_land.e1:.3f}")
print(f"cost at the grid minimum {cost[i, j]:.1f} cm²; ratio of the largest to the smallest "
      f"cost on the grid {cost.max() / cost.min():.0f}")
assert abs(H[i] - e_land["h"]) < 0.06 and abs(E1[j] - e_land["e1"]) < 0.06
assert abs(r_land.h - e_land["h"]) < 0.03 and abs(r_land.e1 - e_land["e1"]) < 0.03

# %% [markdown]
# The landscape is one smooth basin with a long, gently curved valley. Along the valley,
# a larger `h` goes with a larger `e1`: `e1` lowers every fold by the factor `1 - e1`, and
# `h` puts the level-2 bulges back, so the valley keeps the folds' shape roughly the same
# (section 4.5 makes this exact). Across the valley the cost rises steeply, by the factor
# printed above within the grid. The minimum of the regular-fold cost is close to the
# truth but not on it, since this target's folds are slightly irregular; the fit, which
# frees the latent shifts and turns, moves on from there. The starting grid is coarse, but
# its best points lie in the basin, which is all the local solver needs.

# %% [markdown]
# ## 4.4 The integer fold search against a relaxed fold count
#
# `fold_search` treats `n` as what it is, an integer: it fits every candidate and compares
# them by BIC, which charges each fold for its parameters. `fk.relaxed_fold_search`
# instead makes `n` a real number, fitted with the other parameters: the last fold grows
# continuously from nothing and the spline's knots move with the count, so the residuals
# are continuous in `n`. It first solves without a price on the folds, takes the residual
# variance `σ²` of that solve, and then solves again with each fold priced at
# `σ²·log N`, as BIC prices a parameter. Both solves start from three counts (20 %, 50 %
# and 80 % of the range) and keep the best.
#
# Two targets: the integer search's BIC per candidate (`fk.fold_search`, every count of
# `n = 2..24`; the fits of 4.1 stopped their searches once the count was decisive, after
# `n = 8` on the 6-fold hem and `n = 16` on the 8-fold one, with the same choice),
# and the relaxed count over `n = 2..12` (dashed; the relaxed search pads every fold up to
# the top of its range, so its cost grows with it).

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
RELAXED = ["open_n06_low_noise005_even_rev.csv", "open_n08_low_noise010_even.csv"]
RANGE = (2, 12)
relaxed = {name: fk.relaxed_fold_search(fk.prepare_target(read(name)),
                                        fabric=MANIFEST[name]["fabric"], n_range=RANGE)
           for name in RELAXED}

fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
searched = {name: fk.fold_search(fk.prepare_target(read(name)), fabric=MANIFEST[name]["fabric"])
            for name in RELAXED}
for c, (name, rel) in enumerate(relaxed.items()):
    n_best, crit, _ = searched[name]
    ns = np.array(sorted(crit))
    bic = np.array([crit[m]["bic"] for m in ns])
    ax.semilogy(ns, bic - bic.min() + 1, "o-", color=f"C{c}", ms=3,
                label=f"{short(name)} (true n = {MANIFEST[name]['n']})")
    ax.axvline(rel["n"], color=f"C{c}", ls="--", lw=1.2)
ax.axvspan(*RANGE, color="0.92", zorder=0, label="relaxed search range")
ax.set_xlabel("fold count n")
ax.set_ylabel("BIC − min BIC + 1")
ax.set_xticks(range(2, 25, 2))
ax.legend(fontsize="small")
ax.set_title("integer search (BIC per candidate) and the relaxed count (dashed)")
plt.show()

starts = [RANGE[0] + (RANGE[1] - RANGE[0]) * s for s in (0.2, 0.5, 0.8)]
print(f"starting counts: {', '.join(f'{v:g}' for v in starts)}")
print(f"{'target':32s} true  integer  relaxed n  rounded  unpriced n  price/fold  RSS (cm²)")
for name, rel in relaxed.items():
    print(f"{short(name):32s} {MANIFEST[name]['n']:4d}  {fits[name].n:7d}  {rel['n']:9.3f}  "
          f"{rel['rounded']:7d}  {rel['unpriced']:10.3f}  {rel['penalty']:10.2f}  "
          f"{rel['rss']:9.2f}")
for name, rel in relaxed.items():
    assert fits[name].n == MANIFEST[name]["n"] and abs(rel["n"] - MANIFEST[name]["n"]) < 1.5

# %% [markdown]
# The integer search finds the true count on both, with a sharp minimum: too few folds
# cannot follow the hem at all, and too many pay for parameters that add nothing. The
# relaxed count is not as reliable. On the 6-fold hem it lands at 5.98, with a residual sum
# of squares of a few cm², as the integer fit at the true count does; on the 8-fold hem it
# lands a fold too high (9.31) with about 1500 cm²: the solve stops in a valley that is not
# the true count's. Where it stops depends on the solver's path, and small changes move it:
# before fitkoch took every tracing in one direction (a hem traced towards −x is reversed),
# the same searches ended at 7.04 (with 3000 cm²) and at 8.37 (170 cm², between counts);
# before the solver's trust region was made to grow faster (`fitkoch._fit.LM_TRUST`), the
# 8-fold one ended at 9.25.
#
# A real-valued `n` has a harder problem than `h` or `e1`: going
# from `n` to `n + 1` folds moves every crossing, not just the last one, so the residual
# is continuous in `n` but far from convex in it, and a local solver from three starts can
# stop in the valley of a wrong count. The integer search, which fits every count, is the
# one to use for choosing `n`. The relaxation is what makes the model's curve a
# differentiable function of `n`, for gradients through a larger pipeline.

# %% [markdown]
# ## 4.5 The fabric length free: what stays identified
#
# So far the fabric length `L` was given. Fitted with `fabric=None` as well, it cannot be
# told apart from `e1` and `h`. In the free mode (notebook 1) a fold's shape comes from
# two numbers:
#
# * the height of the level-1 apex, `(1 - e1)·v0` with `v0 = ½·sqrt(L_i² - s_i²)`: more
#   fabric makes `v0` larger, a larger `e1` takes it back;
# * the level-2 displacements, `(1 - e1)·h^(j-1)·s/2` at `j = 2`: they depend on the
#   product `(1 - e1)·h` only.
#
# For regular folds (`L_i = L/n` and `s_i = l/n` the same for every fold) the curve is
# therefore the same along a whole line of `(L, e1, h)` that keeps
# `A = (1 - e1)·½·sqrt(L² - l²)/n` (cm) and `c = (1 - e1)·h` fixed. The line runs from
# `e1 = 0` (the least fabric, `L_min = sqrt(l² + (2nA)²)`) to `h = 1` (the most,
# `L_max = sqrt(l² + (2nA/c)²)`). Jitter in the fold sizes breaks the tie only weakly:
# every fold keeps the same excess `L_i - s_i = (L - l)/n`, so the heights of wider and
# narrower folds scale slightly differently with `L`.
#
# First the landscape again, on the same target and grid as in 4.3, but at five fabric
# lengths from −10 % to +20 % of the truth. The dashed curve is the line of constant
# `A` and `c` through the true parameters.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
l, n_l = float(target.chord), e_land["n"]


def invariants(L, e1, h, chord, n):
    """The two numbers that the free-mode hem of regular folds depends on: the level-1 apex
    height A (cm) and the level-2 coefficient c = (1 - e1)·h."""
    return (1 - e1) * 0.5 * np.sqrt(L**2 - chord**2) / n, (1 - e1) * h


def along(A, c, L, chord, n):
    """The (e1, h) that keep A and c at the fabric length L (NaN outside 0 <= e1, h < 1)."""
    e1 = 1 - 2 * n * A / np.sqrt(L**2 - chord**2)
    h = c / (1 - e1)
    ok = (e1 >= 0) & (h < 1)
    return np.where(ok, e1, np.nan), np.where(ok, h, np.nan)


A0, c0 = invariants(e_land["fabric"], e_land["e1"], e_land["h"], l, n_l)
scales = (0.9, 0.95, 1.0, 1.1, 1.2)
fig, ax = plt.subplots(figsize=(6.4, 4.6), layout="constrained")
ax.contourf(E1, H, np.log10(cost), levels=24, cmap="Greys_r", alpha=0.5)
best = []
for c, s in enumerate(scales):
    cs, _ = fk.loss_landscape(target, n_l, h=H, e1=E1, fabric=s * e_land["fabric"], sign=sign)
    bi, bj = np.unravel_index(np.argmin(cs), cs.shape)
    best.append((s, cs[bi, bj], H[bi], E1[bj]))
    ax.contour(E1, H, cs, levels=[1.5 * cs.min()], colors=[f"C{c}"], linewidths=1.2)
    ax.plot(E1[bj], H[bi], "o", color=f"C{c}", ms=6, label=f"L = {s:.2f}·L_true")
Ls = np.linspace(0.85, 1.2, 200) * e_land["fabric"]
ax.plot(*along(A0, c0, Ls, l, n_l), "k--", lw=1.2, label="constant A and c")
ax.plot(e_land["e1"], e_land["h"], "*", color="C1", ms=13)
ax.set_xlabel("e1")
ax.set_ylabel("h")
ax.set_xlim(E1[0], E1[-1])
ax.set_ylim(H[0], H[-1])
ax.set_title("grid minimum and the contour at 1.5× it, per fabric length")
ax.legend(fontsize="small", loc="upper right")
plt.show()
L_lo = np.sqrt(l**2 + (2 * n_l * A0) ** 2)   # the least fabric for these folds (e1 = 0)
print(f"A = {A0:.3f} cm, c = {c0:.3f}: the least fabric that makes these folds is "
      f"{L_lo:.1f} cm = {L_lo / e_land['fabric']:.3f}·L_true")
print(" L / L_true   minimum cost (cm²)   at h     e1")
for s, cmin, hb, eb in best:
    print(f"  {s:5.2f}       {cmin:10.2f}         {hb:.3f}  {eb:.3f}")
costs = np.array([b[1] for b in best])
assert costs.max() < 1.25 * costs.min()   # about as good a minimum at every fabric length

# %% [markdown]
# From 0.95 to 1.2 times the true fabric length, every length has its own basin with the
# same minimum cost (to the grid's resolution), and the minima line up along the dashed
# line: 20 % more fabric is simply absorbed by a larger `e1` and `h`. Only at 0.9 does the
# minimum rise. That is below the least fabric that can make folds this high at all (at
# `e1 = 0`), so the basin is cut off by the edge `e1 = 0`.
#
# The cost along that line, and the cost when only `L` changes and `h`, `e1` stay at the
# truth, both with regular folds (one `(h, e1)` point per fabric length):

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
Lgrid = np.linspace(0.95, 1.2, 26) * e_land["fabric"]
e1_line, h_line = along(A0, c0, Lgrid, l, n_l)
on_line, held = [], []
for L, e1v, hv in zip(Lgrid, e1_line, h_line):
    on_line.append(float(fk.loss_landscape(target, n_l, h=[hv], e1=[e1v], fabric=L,
                                           sign=sign)[0][0, 0]))
    held.append(float(fk.loss_landscape(target, n_l, h=[e_land["h"]], e1=[e_land["e1"]],
                                        fabric=L, sign=sign)[0][0, 0]))
fig, ax = plt.subplots(figsize=(7, 3), layout="constrained")
ax.semilogy(Lgrid / e_land["fabric"], held, "o-", ms=3, label="h, e1 held at the truth")
ax.semilogy(Lgrid / e_land["fabric"], on_line, "s-", ms=3, label="h, e1 along constant A and c")
ax.set_xlabel("L / L_true")
ax.set_ylabel("cost (cm²), regular folds")
ax.legend(fontsize="small")
ax.set_title(f"{short(LAND)}: the fabric length alone is sharp, with e1 and h it is flat")
plt.show()
print(f"along the line: cost from {min(on_line):.3f} to {max(on_line):.3f} cm²; "
      f"with h, e1 held: from {min(held):.2f} to {max(held):.2f} cm²")
assert max(on_line) < 1.01 * min(on_line) and max(held) > 5 * min(held)

# %% [markdown]
# Along the line the cost does not change at all: with regular folds the model's curve *is*
# the same curve there. Holding `h` and `e1` and changing `L` alone changes it tenfold
# within ±20 %, which is why the fits with the fabric length given (4.1) pin it down.

# %% [markdown]
# Now the full fit, `fit_hem(points, n=..., fabric=None)`, with the latent shifts and turns
# free, on two 6-fold targets: one with low jitter and 0.05 cm of noise, and one with high
# jitter and no noise, whose fold widths differ by up to ±30 %, where the tie is broken
# most. The fold count is given, to keep the run short. Next to the raw parameters are
# `A`, `c`, and the range of fabric lengths (with those of `e1` and `h`) that keep the
# fitted `A` and `c`.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
FREE = ["open_n06_low_noise005_even_rev.csv", "open_n06_high_noise000_even.csv"]
free = {name: fk.fit_hem(read(name), n=MANIFEST[name]["n"], fabric=None) for name in FREE}

for name, r in free.items():
    e = MANIFEST[name]
    A_t, c_t = invariants(e["fabric"], e["e1"], e["h"], r.chord, e["n"])
    A_f, c_f = invariants(r.fabric, r.e1, r.h, r.chord, r.n)
    L_min = np.sqrt(r.chord**2 + (2 * r.n * A_f) ** 2)
    L_max = np.sqrt(r.chord**2 + (2 * r.n * A_f / c_f) ** 2)
    se = r.stderr
    k_real, f_real = realised(e)
    print(f"{short(name)}  (rms {r.rms:.3f} cm, {status(r)})")
    print(f"  {'':12s} {'fit ± stderr':>20s} {'truth':>9s} {'|error|':>8s} {'error/stderr':>12s}")
    for p, fit_v, true_v in (("fabric (cm)", r.fabric, e["fabric"]), ("h", r.h, e["h"]),
                             ("e1", r.e1, e["e1"]), ("k (cm)", r.k, k_real), ("f", r.f, f_real)):
        sv = se[p.split()[0]]
        print(f"  {p:12s} {fit_v:10.3f} ± {sv:7.3f} {true_v:9.3f} {abs(fit_v - true_v):8.3f} "
              f"{abs(fit_v - true_v) / sv if sv > 0 else np.inf:12.1f}")
    print(f"  {'A (cm)':12s} {A_f:10.3f} {'':9s} {A_t:9.3f} {abs(A_f - A_t):8.3f}")
    print(f"  {'c=(1-e1)h':12s} {c_f:10.3f} {'':9s} {c_t:9.3f} {abs(c_f - c_t):8.3f}")
    print(f"  the same A and c: fabric {L_min:.1f} to {L_max:.1f} cm, e1 0 to {1 - c_f:.2f}, "
          f"h {c_f:.2f} to 1")
    assert abs(A_f - A_t) < 0.05 * A_t and abs(c_f - c_t) < 0.05

# %% [markdown]
# With the fabric length free:
#
# * **identified**: the fold count (given here, but found by the search as before), the
#   jitter `k` and `f`, and the two combinations `A`, the folds' height (to a few
#   hundredths of a cm), and `c = (1 - e1)·h` (to a few thousandths). These are what the hem
#   itself shows.
# * **not identified, on the low-jitter hem**: `L`, `e1` and `h` one by one. The fit stops
#   somewhere along the line of constant `A` and `c`, here close to the truth (2 % too
#   little fabric, `h` and `e1` off by 0.01 and 0.02), but any point of the line fits about
#   as well, and the fit's point is set by where it started and by the prior. All that the hem
#   says about them is the range printed above, which holds the truth: a lower bound on
#   `L` (at `e1 = 0`) and an upper bound (at `h = 1`) far above any real cloth.
# * **weakly identified, on the high-jitter hem**: there the unequal folds tell the fabric
#   length to about half a cm, and `h`, `e1` to a few thousandths (this hem has no
#   noise). That hangs on the jitter, which a real hem may or may not have, and on the
#   model's rule that every fold has the same excess fabric `(L - l)/n`.
# * **the standard errors show it only in part.** On the high-jitter hem they cover the
#   errors (the last column). On the low-jitter hem they
#   cover this fit's errors, but they suggest `L` to ±70 cm when the data allow anything
#   from about 225 to 390 cm: the degenerate direction is nearly flat but not exactly (the
#   fold widths differ a little, and the prior on the latent draws has a preferred point),
#   and a local curvature says nothing about how far a flat valley runs.
#
# So, for a real hem whose fabric length is unknown, report `n`, `k`, `f`, `A` and `c`,
# and the range of `L`, `e1`, `h` they allow, not the fitted `L`, `e1`, `h` with their
# standard errors. To pin `L` down, measure it (a tape along the hem) and pass it as
# `fabric`.

# %% [markdown]
# ## 4.6 What the temperature does
#
# The fits above use the free mode, whose two levels and B-spline are smooth in every
# parameter. The **constrained** mode (notebook 1, section 1.2) is not: it subdivides a
# fold until the fold is as long as its fabric `L_i`, so the number of levels jumps when
# a parameter crosses a threshold, and so does the curve. For fitting, `fitkoch` relaxes
# that rule with a **temperature** `tau`: the gate of level `j` is
# `sigmoid((L_i - length)/(tau·L_i))`, the fold's relative shortfall over `tau`, instead of
# a step. At `tau → 0` it is the exact rule; at a higher `tau` each level is applied
# partly, in proportion to how short the fold still is. `generate_curve(...,
# mode="constrained", tau=...)` and `fold_polylines(..., constrained=True, tau=...)` take it.
#
# The example of `tests/test_relax.py`: 6 folds on 100 cm, `L = 150` cm, `h = 0.6`,
# `e1 = 0.1`, `k = 2` cm, `f = 0.2` rad, at most 6 levels, key 4.

# %%
relax = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.6, e1=0.1, k=2.0, f=0.2)
key = jax.random.key(4)


@jax.jit
def constrained(tau):
    return fk.generate_curve(relax, key=key, mode="constrained", points=300, max_depth=6,
                             tau=tau).points


exact_c = fk.generate_curve(relax, key=key, mode="constrained", points=300, max_depth=6)
print("levels per fold (exact rule):", np.asarray(exact_c.depth))
taus = np.logspace(-4, 0, 17)
err = [float(jnp.max(jnp.linalg.norm(constrained(jnp.asarray(t)) - exact_c.points, axis=-1)))
       for t in taus]

fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), layout="constrained",
                         gridspec_kw={"width_ratios": [1.3, 1]})
axes[0].plot(*np.asarray(exact_c.points).T, "k", lw=2.2, label="exact rule")
for c, t in enumerate((0.03, 0.1, 0.3, 1.0)):
    axes[0].plot(*np.asarray(constrained(jnp.asarray(t))).T, color=f"C{c}", lw=1,
                 label=f"tau = {t}")
axes[0].set_aspect("equal")
axes[0].set_xlim(0, 36)
axes[0].legend(fontsize="small", loc="center left", bbox_to_anchor=(1.02, 0.5))
axes[0].set_title("the first two folds: exact rule and relaxed gates")
axes[1].loglog(taus, np.maximum(err, 1e-16), "o-", ms=3)
axes[1].set_xlabel("tau")
axes[1].set_ylabel("max distance to the exact curve (cm)")
axes[1].set_title("the relaxation error")
plt.show()
for t, d in zip(taus[::2], err[::2]):
    # below 1e-12 cm the distance is rounding, which differs between CPUs
    print(f"tau = {t:8.1e}: max distance " + ("below 1e-12 cm" if d < 1e-12 else f"{d:.2e} cm"))

# %% [markdown]
# Up to `tau = 10⁻³` the relaxed curve is the exact one to rounding. From `tau ≈ 0.01` the
# gates that decide whether a fold gets another level open partly, and by `tau = 1` the hem
# differs from the exact one by about 2 cm. The temperature trades fidelity to the exact
# rule for smoothness.
#
# What smoothness buys: the hem's total length as a function of `e1`. With the exact rule
# it jumps wherever a fold gains or loses a level (the derivative that `jax.grad` returns
# there is the slope between the jumps, and says nothing about them). With `tau > 0` it is
# one smooth curve, and its gradient is the true derivative, which central differences
# confirm.

# %%
draws_c = exact_c.draws


def hem_length(e1, tau):
    p = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.6, e1=e1, k=2.0, f=0.2)
    pts, _ = fk.fold_polylines(p, draws_c, 6, constrained=True, tau=tau)
    d = jnp.diff(pts, axis=-2)
    return jnp.sum(jnp.sqrt(jnp.sum(d * d, axis=-1)))


e1s = jnp.linspace(0.02, 0.5, 241)
exact_sweep = jax.jit(jax.vmap(lambda v: hem_length(v, None)))
relaxed_sweep = jax.jit(jax.vmap(hem_length, in_axes=(0, None)))   # one compile for every tau
sweep = {None: np.asarray(exact_sweep(e1s))}
sweep |= {t: np.asarray(relaxed_sweep(e1s, jnp.asarray(t))) for t in (0.01, 0.03, 0.1)}
fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
for c, (t, Lv) in enumerate(sweep.items()):
    ax.plot(e1s, Lv, color="k" if t is None else f"C{c - 1}", lw=1.6 if t is None else 1,
            label="exact rule" if t is None else f"tau = {t}")
ax.axhline(150.0, color="0.6", ls=":", lw=1, label="fabric L = 150 cm")
ax.set_xlabel("e1")
ax.set_ylabel("length of the hem's polyline (cm)")
ax.legend(fontsize="small")
ax.set_title("hem length against e1: jumps with the exact rule, smooth when relaxed")
plt.show()

grad = jax.jit(jax.grad(hem_length))
at, eps = 0.2, 1e-6
for t in (0.01, 0.03, 0.1):
    tau = jnp.asarray(t)
    hi, lo = np.asarray(relaxed_sweep(jnp.array([at + eps, at - eps]), tau))
    print(f"tau = {t}: d length / d e1 at e1 = {at}: jax.grad {float(grad(jnp.asarray(at), tau)):9.4f}, "
          f"central difference {(hi - lo) / (2 * eps):9.4f} cm")
print(f"largest change of the length between neighbouring e1 (Δe1 = {float(e1s[1] - e1s[0]):.4f}): "
      f"exact rule {np.abs(np.diff(sweep[None])).max():.2f} cm, "
      f"tau = 0.03 {np.abs(np.diff(sweep[0.03])).max():.2f} cm")

# %% [markdown]
# ## 4.7 A prior whose scales are k and f
#
# The latent shifts and turns have a Gaussian prior. By default its weight is fixed
# (`prior=0.05`: a full-range shift costs as much as a residual of 0.05 cm), whatever the
# jitter and the noise. With `prior="fitted"` the prior's scales are the amplitudes `k` and
# `f` themselves, estimated with the fit (empirical Bayes): after the staged fit, rounds of
# EM set each weight to `σ·√3·s/a` (`σ` the fit's noise, `s` the latent's unit, `a` the
# amplitude from the fitted values and their Gauss–Newton variances,
# `a² = 3·mean(v̂² + var v̂)`) and solve again, until the weights settle.
#
# One 8-fold hem under 12 draws of 0.1 cm noise, fitted both ways at its fold count and
# fabric: the errors about the truth (for `k` and `f`, about the amplitudes of the draws the
# hem was made with).

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
p_nd = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.6, e1=0.2, k=1.5, f=0.15)
clean_nd = fk.buckling_curve(p_nd, key=jax.random.key(3), points=300)
truth_nd = {"h": 0.6, "e1": 0.2,
            "k": float(np.sqrt(3 * np.mean((1.5 * np.asarray(clean_nd.draws.div)) ** 2))),
            "f": float(np.sqrt(3 * np.mean((0.15 * np.asarray(clean_nd.draws.turn)) ** 2)))}
rng_nd = np.random.default_rng(11)
noisy_nd = [np.asarray(clean_nd.points) + rng_nd.normal(scale=0.1, size=(300, 2))
            for _ in range(12)]
by_prior = {label: [fk.fit_hem(q, n=8, fabric=150.0, prior=prior) for q in noisy_nd]
            for label, prior in (("fixed 0.05", 0.05), ("fitted", "fitted"))}

print(f"{'prior':11s} {'':4s} " + "  ".join(f"{name:>21s}" for name in truth_nd))
print(f"{'':11s} {'':4s} " + "  ".join(f"{'mean':>7s} {'rmse':>6s} {'se':>6s}"
                                        for _ in truth_nd))
for label, fits_nd in by_prior.items():
    cells = []
    for name, tv in truth_nd.items():
        v = np.array([getattr(r, name) for r in fits_nd])
        # (nanmedian: `f` has no standard error where a fit held the turns)
        se = np.nanmedian([r.stderr[name] for r in fits_nd])
        cells.append(f"{v.mean():7.3f} {np.sqrt(np.mean((v - tv) ** 2)):6.3f} {se:6.3f}")
    print(f"{label:11s} {'':4s} " + "  ".join(cells))
print(f"{'truth':11s} {'':4s} " + "  ".join(f"{tv:7.3f} {'':6s} {'':6s}"
                                             for tv in truth_nd.values()))
print("mean steps:", {label: round(float(np.mean([r.steps for r in f])), 1)
                      for label, f in by_prior.items()})
rmse = {label: {name: float(np.sqrt(np.mean([(getattr(r, name) - tv) ** 2 for r in f])))
                for name, tv in truth_nd.items()} for label, f in by_prior.items()}
# the fitted prior: smaller errors of h, e1 and f than the fixed weight, at more steps
assert all(rmse["fitted"][p] < rmse["fixed 0.05"][p] for p in ("h", "e1", "f"))
assert np.mean([r.steps for r in by_prior["fitted"]]) > np.mean(
    [r.steps for r in by_prior["fixed 0.05"]])

# %% [markdown]
# The fitted prior shrinks the turns that the data hardly see towards zero, and with them
# the part of the noise they absorbed: the errors of `h` and `e1` fall by about a third and
# a half, and `f` comes closer to the truth. It does not remove `f`'s upward bias: the turns
# that the data do see still take up noise, more than their linearised variances say. The
# price is time: the EM rounds about double a fit at a given count. On the 24 synthetic
# targets both priors pass every acceptance check (`data_synthetic/evaluate.py --search
# --prior fitted`); on the real drape set both meet its targets. The fixed weight stays the
# default: the fitted prior doubles a fit at a given count and makes some closed targets
# worse (README). The command line's 100 hems took 22.6 s with it against 18.9-20.0 s
# (cold caches, on one host; its budget is 30 s).

# %% [markdown]
# ## 4.8 Tracings as people make them: cut ends, gaps, stray points
#
# A tracing starts a little inside the hem's ends, misses a stretch hidden by a hand, or
# picks up a speck. `data_synthetic/defects/` holds jitter-free and jittered hems with such
# defects and known truth. By default `fit_hem` treats the target as a piece of its hem (the
# whole hem's span, turn and place are fitted), leaves out stray points before the fit and
# points far off the fit after it, and gives a gap no residual; `whole=True` holds the
# target's end points as the hem's ends, as fitkoch used to. Each fit carries `warnings`:
# a row with any is not to be read as a measurement of the cloth. Below, three defective
# tracings fitted both ways: the fit on the target (the outliers circled), and the signed
# residuals along the fitted curve (`fk.residuals_along`).

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
DEFECTS = {e["file"]: e for e in
           json.loads((DATA / "defects" / "manifest.json").read_text())["files"]}
SHOWN = ["open_n08_free_noise005_cut-both.csv", "open_n10_free_noise000_gap.csv",
         "open_n12_free_noise005_stray.csv"]
fig, axes = plt.subplots(2, 3, figsize=(13, 5.6), layout="constrained",
                         gridspec_kw={"height_ratios": [1.6, 1]})
for col, name in enumerate(SHOWN):
    e = DEFECTS[name]
    pts = fk.read_curve(DATA / "defects" / name)
    ways = {"piece (default)": fk.fit_hem(pts, fabric=e["fabric"]),
            "whole=True": fk.fit_hem(pts, fabric=e["fabric"], whole=True)}
    ax = axes[0, col]
    ax.plot(*pts.T, ".", color="0.6", ms=2, label="target")
    for c, (label, r) in enumerate(ways.items()):
        ax.plot(*np.asarray(r.curve).T, color=f"C{3 * c}", lw=1, label=f"{label}: n = {r.n}")
        res = fk.residuals_along(r, np.delete(pts, r.outliers, axis=0))
        axes[1, col].plot(res.position[res.order], res.residual[res.order], color=f"C{3 * c}",
                          lw=0.8, label=label)
    out = np.asarray(ways["piece (default)"].outliers, int)
    ax.plot(*pts[out].T, "o", mfc="none", mec="C1", ms=7, label=f"outliers ({out.size})")
    ax.set_aspect("equal")
    ax.set_title(name.removesuffix(".csv"), fontsize="small")
    ax.legend(fontsize="x-small", loc="best")
    axes[1, col].set_xlabel("position along the fitted curve (cm)")
    axes[1, col].set_ylabel("signed residual (cm)")
    print(f"{name}  truth: n = {e['n']}, h = {e['h']:.3f}, e1 = {e['e1']:.3f}, k = f = 0")
    for label, r in ways.items():
        codes = sorted({w.split(':')[0] for w in r.warnings}) or ["none"]
        print(f"  {label:16s} n = {r.n:2d}  h = {r.h:.3f}  e1 = {r.e1:.3f}  k = {r.k:.2f}  "
              f"f = {r.f:.2f}  rms = {r.rms:.3f}  warnings: {', '.join(codes)}")
        if label.startswith("piece"):   # the default fit measures the cloth
            assert r.n == e["n"] and abs(r.h - e["h"]) <= 0.05 and abs(r.e1 - e["e1"]) <= 0.05
            assert r.f <= 0.15 and all(w.startswith("outliers") for w in r.warnings)
        else:                            # held ends: right, or it says it is not
            assert r.warnings or (r.n == e["n"] and abs(r.h - e["h"]) <= 0.05)
plt.show()

# %% [markdown]
# On the cut hem the held ends force the model's ends onto points part-way up a fold: the
# fit bends its turns and `h` to get there, and its warnings say so. With the ends free the
# same points give the truth back. On the whole defects set (`python
# data_synthetic/evaluate_defects.py`) every miss carries a warning (the figures are in the
# closing notes and `docs/benchmarks.md`).

# %% [markdown]
# ## 4.9 A hem clicked with a few points a fold
#
# A hem traced by hand has some 50–150 points, not 400. A target with fewer points than the
# fit's 128 samples is fitted at its own points: resampled along its polyline, the straight
# chords between clicks would cut each fold's crest by more than the noise, and the fit
# would follow them (apex turns at the clicks' corners, `h` too low). Below 6 points a fold
# the row warns `sparse`: the clicks cannot draw a fold's shape. One jitter-free hem of the
# defects set, thinned evenly to 8 and to 4 points a fold:

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions check what is
# meaningful, with tolerances)
name = "open_n10_free_noise010_none.csv"
e = DEFECTS[name]
pts = fk.read_curve(DATA / "defects" / name)
fig, axes = plt.subplots(2, 2, figsize=(12, 5.2), layout="constrained",
                         gridspec_kw={"height_ratios": [1.6, 1]})
print(f"{name}  truth: n = {e['n']}, h = {e['h']:.3f}, e1 = {e['e1']:.3f}, k = f = 0")
for col, per_fold in enumerate((8, 4)):
    clicks = pts[np.round(np.linspace(0, len(pts) - 1, per_fold * e["n"])).astype(int)]
    r = fk.fit_hem(clicks, fabric=e["fabric"])
    ax = axes[0, col]
    ax.plot(*clicks.T, "o", mfc="none", mec="0.3", ms=4, label=f"{len(clicks)} clicks")
    ax.plot(*np.asarray(r.curve).T, color="C3", lw=1, label=f"fit: n = {r.n}")
    ax.set_aspect("equal")
    ax.set_title(f"{per_fold} points a fold", fontsize="small")
    ax.legend(fontsize="x-small", loc="best")
    res = fk.residuals_along(r, clicks)
    axes[1, col].plot(res.position[res.order], res.residual[res.order], ".-", lw=0.8)
    axes[1, col].set_xlabel("position along the fitted curve (cm)")
    axes[1, col].set_ylabel("signed residual (cm)")
    codes = sorted({w.split(':')[0] for w in r.warnings}) or ["none"]
    print(f"  {per_fold} a fold: n = {r.n:2d}  h = {r.h:.3f} ± {r.stderr['h']:.3f}  "
          f"e1 = {r.e1:.3f}  k = {r.k:.2f}  f = {r.f:.2f}  warnings: {', '.join(codes)}")
    assert r.n == e["n"]
    if per_fold == 8:   # measures the cloth, no warning
        assert abs(r.h - e["h"]) <= 0.05 and abs(r.e1 - e["e1"]) <= 0.05
        assert r.f <= 0.15 and not r.warnings
    else:               # says that it cannot
        assert any(w.startswith("sparse:") for w in r.warnings)
plt.show()

# %% [markdown]
# At 8 points a fold the clicks give the cloth back, the turns held at zero. At 4 the fold
# count is still right, but the shape is not drawn: the row says so. The defects set
# thinned to 4, 5, 6 and 8 points a fold (`python data_synthetic/evaluate_defects.py
# --per-fold 6`) misses 0, 0, 2 and 1 of its 40 hems without a warning (docs/benchmarks.md).

# %% [markdown]
# **Summary.**
#
# * With the fabric length given and the fold count searched, the fits recover `n`
#   exactly, `h` and `e1` of the low-jitter hems to about 0.02, and residuals within the
#   noise allowance, on every target of the subset (4.1). High jitter leaves `h` and `e1`
#   less well determined.
# * The Gauss–Newton standard errors of `h` and `e1` are about the size of the actual
#   errors. The jitter amplitudes are biased upwards by noise; their standard errors
#   include the part of that bias the fit's covariance implies, which covers most fits but
#   not one where the turns trade against `h` (4.2).
# * The cost over `(h, e1)` is one smooth basin, with a valley that trades `h` against
#   `e1`, and the starting grid lies in it (4.3).
# * The integer BIC search is the way to choose `n`. The relaxed count can land a fold off
#   (9.31 for 8) with a residual far above the integer fit's, and where it lands moves with
#   the solver's path: a real-valued `n` has many local minima (4.4).
# * With the fabric length free, the hem determines `n`, `k`, `f`, the fold height `A` and
#   `c = (1 - e1)·h`; `L`, `e1` and `h` form a one-parameter family, exactly so for regular
#   folds and nearly so for low jitter. Report the range they allow, not the fitted values
#   and their standard errors (4.5).
# * The temperature `tau` turns the constrained mode's jumps into a smooth function with a
#   true gradient, and is exact as `tau → 0` (4.6).
# * A prior whose scales are the fitted `k` and `f` (`prior="fitted"`) recovers `h`, `e1` and
#   `f` better under noise, at about twice the time of a fit; `f` keeps part of its upward
#   bias (4.7).
# * Tracings as people make them measure the cloth with the target's ends free: cut ends,
#   gaps and stray points (4.8). Held ends go wrong on a cut hem, and say so. A hem clicked
#   with 8 points a fold measures the cloth too; below 6 a fold the row warns `sparse`
#   (4.9).
