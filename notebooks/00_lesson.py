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
# # 0. A lesson: hanging cloth as a modified Koch curve
#
# *For teachers of fractal drape modelling (first-year students).*
#
# In the 1980s Uda, Tsuruoka, Kimura and Miyake (Mie University) wrote *A Formability Model
# of Hanging Cloth Objects*. Their idea was to **draw** hanging cloth, not simulate it.
# They cut the cloth into horizontal sections, and they draw each section as a wavy curve
# built from triangles, the **modified Koch curve**. Then they smooth the curve with a
# **B-spline**. The paper calls this a **fractal** technique. This lesson shows why that
# word fits the construction, and why the curve it makes is still smooth.
#
# The lesson has five parts:
#
# 1. the set-up: a cloth on a rail, and what each knob means;
# 2. the construction, step by step;
# 3. why it is a fractal, and why it is smooth;
# 4. live sliders;
# 5. exercises, with answers at the end.
#
# Every curve comes from the `fitkoch` library. The notebook adds only drawings, labels
# and a little analysis (box counting). Lengths are in cm and angles in radians.
# Notebooks 01–05 go deeper.

# %%
# %matplotlib inline
import jax

jax.config.update("jax_enable_x64", True)

import base64
import io
import json
import time

import ipywidgets as widgets
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import HTML, Image, display

import fitkoch as fk

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

# fk.fold_polylines is a plain JAX function; compiled (once per fold count and depth) it is fast.
fold = jax.jit(fk.fold_polylines, static_argnames=("depth", "constrained"))
DEEP = 10


def koch(params, depth, xi=0.0):
    """Each fold's polyline after `depth` (<= DEEP) levels of fk.fold_polylines, every apex
    turned by f·xi. A level keeps every vertex and inserts one between each pair, so the
    depth-d polyline is every 2^(DEEP-d)-th vertex of the depth-DEEP one: one compiled
    library call serves every depth."""
    draws = fk.StandardDraws(div=jnp.zeros(params.n - 1), turn=jnp.full((params.n, 2**DEEP - 1), xi))
    return np.asarray(fold(params, draws, DEEP)[0])[:, :: 2 ** (DEEP - depth)]


def plen(points):
    """The length of a polyline (N, 2), for reading off numbers."""
    d = np.diff(np.asarray(points), axis=-2)
    return np.sqrt((d**2).sum(-1)).sum(-1)


def joined(folds):
    """One polyline from fk.fold_polylines' folds (n, m, 2): each fold starts where the last ended."""
    folds = np.asarray(folds)
    return np.vstack([folds[0]] + [f[1:] for f in folds[1:]])


# %% [markdown]
# ## 1. The set-up (the paper's Fig. 1)
#
# A strip of cloth hangs from a straight rail. Laid flat, the cloth is `L` wide (the
# **fabric length**). On the rail it covers a shorter span `l` (the **chord**), so `L > l`.
# The extra `L − l` of cloth cannot stay straight: squeezed sideways, it **buckles**
# into folds, the way a ruler bows when you push its ends together. Seen from above, every
# horizontal section of the curtain is a wavy curve of length `L` across the span `l`.
# The paper calls it a **buckling curve**.
#
# Five knobs shape that curve:
#
# * `n`, the **fold count**: how many half-waves (folds) lie between the two ends. At the
#   top the hooks fix it.
# * `h`, the **elasticity**: how fast the finer bends die away. Each finer level of
#   triangles is flatter by the factor `h^(j−1)`, so a small `h` leaves each fold close to
#   its first triangle, peaked, and a large `h` pushes its sides out into a flat-topped,
#   steep-sided fold.
# * `e1`, the **bending stiffness**: stiff cloth springs back part of every bulge. The
#   recovery `g = e1·v` is taken off every displacement `v`, so stiff cloth makes
#   shallower folds, and a curve that holds less of the cloth. (The curtain of section 4
#   makes each section as long as its cloth, so there `e1` changes the folds' shape more
#   than their depth.)
# * `k`, the **fold-size jitter** (cm): each place where the cloth crosses the rail line
#   moves by up to `k`, so the folds come out of different widths.
# * `f`, the **fold-angle jitter** (rad): each fold's tip leans by up to `f` away from
#   straight out, so the folds tilt.
#
# The sketch below shows the cloth laid flat, then hung. The two curves are the library's:
# the top edge of `fk.curtain`, a regular sine as long as the cloth (`fk.sine_curve`), and
# `fk.buckling_curve` with a random key for the hem. The hem comes out a little shorter
# than the cloth: the paper's free curve takes back part of every fold (`e1`) and its
# spline cuts the corners, an error the paper accepts (its section 3.3).

# %%
CHORD, FABRIC = 100.0, 150.0
hem_p = fk.KochParams(n=8, chord=CHORD, fabric=FABRIC, h=0.5, e1=0.1, k=2.0, f=0.4)
top_edge = np.asarray(fk.sine_curve(8, CHORD, FABRIC, 400))
hem = fk.buckling_curve(hem_p, key=jax.random.key(2), points=400)

fig, axes = plt.subplots(2, 1, figsize=(9, 5.2), layout="constrained",
                         gridspec_kw={"height_ratios": [1, 3]})
ax = axes[0]
ax.add_patch(plt.Rectangle((-25, 0), FABRIC, 4, color="#d8c8b0"))
ax.annotate("", (-25, -2), (FABRIC - 25, -2), arrowprops=dict(arrowstyle="<->"))
ax.text(FABRIC / 2 - 25, -6, f"the cloth laid flat: width L = {FABRIC:.0f} cm", ha="center", va="top")
ax.set_xlim(-30, 130)
ax.set_ylim(-12, 6)
ax.set_axis_off()

ax = axes[1]
ax.plot([0, CHORD], [0, 0], color="k", lw=4, solid_capstyle="butt", label="rail (seen from above)")
ax.plot(*top_edge.T, color="C0", lw=1.5, label="top edge: regular folds")
ax.plot(*(np.asarray(hem.points) - [0, 30]).T, color="C3", lw=1.5, label="hem (shifted down): irregular folds")
ax.plot(np.linspace(0, CHORD, 9), np.zeros(9), "wo", ms=4, mec="k", label="hooks")
ax.annotate("", (0, 14), (CHORD, 14), arrowprops=dict(arrowstyle="<->"))
ax.text(CHORD / 2, 15, f"chord l = {CHORD:.0f} cm", ha="center", va="bottom")
ax.text(CHORD + 3, -4, f"cloth along it:\n{fk.polyline_length(top_edge):.0f} cm = L", va="center",
        fontsize="small")
ax.text(CHORD + 3, -30, f"{fk.polyline_length(hem.points):.0f} cm", va="center",
        fontsize="small")
ax.set_aspect("equal")
ax.set_xlim(-30, 130)
ax.set_ylim(-42, 22)
ax.set_xlabel("x along the rail (cm)")
ax.set_ylabel("y, out from the wall (cm)")
ax.legend(fontsize="small", loc="upper center", ncol=4, bbox_to_anchor=(0.5, -0.2))
plt.show()

# %% [markdown]
# ## 2. The construction, labelled (Figs. 3–4)
#
# ### One fold is a triangle
#
# Take one fold. Its **base** `s` runs between two neighbouring crossings of the rail
# line, and its fabric `L_i` must fit over that base. Put an isosceles triangle on the
# base, each leg `L_i/2` long. The two legs together then hold exactly the fabric `L_i`.
# The apex stands at height `v = ½·√(L_i² − s²)` above the base's **midpoint** `m`.
#
# Stiff cloth pushes back. The **recovery** `g = e1·v` lowers the apex to `(1 − e1)·v`.
# With random jitter, the apex also **turns** by the angle `f·ξ` away from the
# perpendicular, where `ξ` is a random number in `[−1, 1]`.
#
# All three apexes below come from `fk.fold_polylines` at depth 1: one fold of base 10 cm
# and fabric 15 cm. The labels are added by hand.

# %%
def one_fold(e1=0.0, f=0.0, xi=0.0, depth=1, h=0.5, chord=10.0, fabric=15.0):
    """The library's polyline of one fold (n = 1), every apex turned by f·xi."""
    return koch(fk.KochParams(n=1, chord=chord, fabric=fabric, h=h, e1=e1, f=f), depth, xi)[0]


full = one_fold()                    # e1 = 0: legs exactly L_i/2
stiff = one_fold(e1=0.3)             # recovery g = 0.3·v
turned = one_fold(e1=0.3, f=0.5, xi=0.8)
m = (full[0] + full[-1]) / 2
v = full[1, 1] - m[1]

fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
for ax in axes:
    ax.plot([-1, 11], [0, 0], color="0.7", lw=0.8)
    ax.plot(*full[[0, -1]].T, "ks", ms=5)
    ax.plot(*m, "ko", ms=4)
    ax.annotate("m", m, (m[0] + 0.3, -0.7))
    ax.annotate("", (0, -1.3), (10, -1.3), arrowprops=dict(arrowstyle="<->"))
    ax.text(5, -1.5, "base s = 10", ha="center", va="top")
    ax.set_aspect("equal")
    ax.set_ylim(-2.8, 6.6)
    ax.set_axis_off()

ax = axes[0]
ax.plot(*full.T, "--", color="0.5", label="e1 = 0: legs L_i/2, apex height v")
ax.plot(*stiff.T, "C0-", lw=1.8, label="e1 = 0.3: apex lowered to (1 − e1)·v")
ax.plot([m[0], m[0]], [0, v], ":", color="0.4")
ax.text(m[0] - 0.2, v / 2, "v = ½√(L_i² − s²)", ha="right", fontsize="small")
ax.annotate("", stiff[1], full[1], arrowprops=dict(arrowstyle="->", color="C3", lw=1.5))
ax.text(full[1, 0] + 0.3, (full[1, 1] + stiff[1, 1]) / 2, "g = e1·v", color="C3")
ax.text(2.3, 3.6, "leg L_i/2", rotation=47, fontsize="small", color="0.4")
ax.set_title("height and recovery")
ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.02))

ax = axes[1]
ax.plot(*stiff.T, "--", color="0.5", label="no turn")
ax.plot(*turned.T, "C2-", lw=1.8, label="apex turned by f·ξ (f = 0.5, ξ = 0.8)")
ax.plot([m[0], m[0]], [0, stiff[1, 1]], ":", color="0.4")
ax.plot([m[0], turned[1, 0]], [0, turned[1, 1]], ":", color="C2")
r, a0, a1 = 1.8, np.pi / 2, np.arctan2(turned[1, 1], turned[1, 0] - m[0])
arc = np.linspace(min(a0, a1), max(a0, a1), 20)
ax.plot(m[0] + r * np.cos(arc), r * np.sin(arc), "C2", lw=1)
ax.text(m[0] - 0.9, r + 0.2, "f·ξ", color="C2")
ax.set_title("the turned apex")
ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.02))
plt.show()

# %% [markdown]
# ### Levels 1, 2, 3
#
# Now repeat the step. Each **leg** of the triangle becomes the base of a new, smaller
# triangle, bulging outward, and then each of those legs in turn. At level `j` an apex
# stands at `(1 − e1)·h^(j−1)·s/2` above its segment of length `s`. Because `h < 1`, every
# level is **flatter** than the one before, and the fold rounds off. Neighbouring folds
# bulge to opposite sides. The panels below show two folds at levels 1, 2 and 3, from
# `fk.fold_polylines(params, draws, depth)`; the dashed line is the level before.

# %%
two = fk.KochParams(n=2, chord=20.0, fabric=30.0, h=0.5, e1=0.1)
fig, axes = plt.subplots(1, 3, figsize=(11, 2.6), layout="constrained", sharey=True)
for depth, ax in zip((1, 2, 3), axes):
    now = joined(koch(two, depth))
    if depth > 1:
        before = joined(koch(two, depth - 1))
        ax.plot(*before.T, "--", color="0.6", lw=1)
        ax.plot(*now[1::2].T, "o", color="C3", ms=4, label="new apexes")
        ax.legend(fontsize="small", loc="lower left")
    ax.plot(*now.T, "C0-", lw=1.5)
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    ax.set_aspect("equal")
    ax.set_title(f"level {depth}: {len(now) - 1} segments")
    ax.set_xlabel("x (cm)")
plt.show()

# %% [markdown]
# ### The constrained rule: stop when the fold is long enough
#
# Near the rail the folds are regular, and the paper says how deep to go: keep
# subdividing **until the fold is as long as its fabric** `L_i`. Every level makes the
# fold a little longer. With `e1 > 0` level 1 is too short, because the recovery lowered
# its apex, so more levels are needed. In the library this is
# `fk.fold_polylines(..., constrained=True)`, which skips the levels after the one that
# reached `L_i`. Here is a fold of base 10 cm, fabric 15 cm, `h = 0.6` and `e1 = 0.2`, one
# level per frame, and last what the constrained rule returns when asked for 5 levels.

# %%
stop_p = fk.KochParams(n=1, chord=10.0, fabric=15.0, h=0.6, e1=0.2)
ruled, gates = fold(stop_p, fk.StandardDraws.zeros(1, 5), 5, constrained=True)
used = int(np.asarray(gates[0]).sum())
fig, axes = plt.subplots(1, 5, figsize=(11, 2.3), layout="constrained", sharey=True)
for depth, ax in zip(range(1, 5), axes):
    pts = koch(stop_p, depth)[0]
    long_enough = plen(pts) >= 15.0
    ax.plot(*pts.T, "C2-" if long_enough else "C0-", lw=1.6)
    ax.set_title(f"level {depth}: {plen(pts):.1f} of 15 cm\n"
                 + ("long enough: stop" if long_enough else "too short: go on"), fontsize="small")
axes[4].plot(*np.asarray(ruled[0]).T, "C2-", lw=1.6)
axes[4].set_title(f"constrained=True, 5 asked:\n{used} levels used", fontsize="small")
for ax in axes:
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    ax.set_aspect("equal")
plt.show()
assert used == 3

# %% [markdown]
# ## 3. Why it is a fractal, and why it is smooth
#
# The **classic Koch curve** replaces every segment with four segments, each 1/3 as long,
# with a spike in the middle. The ratio 1/3 never changes, so every level adds spikes at
# a new, smaller scale: the curve has corners at every scale, its length grows by 4/3
# each level (to infinity), and its box-counting **dimension** is
# `log 4 / log 3 ≈ 1.26`. It is a true fractal: "more than a line, less than an area".
#
# The **modified** Koch curve uses the same recursive rule, which is why the paper calls
# it a fractal technique. But its apex ratio **decays** as `h^(j−1)`. The classic curve
# cannot be made with `fk.fold_polylines` (its rule keeps a fixed ratio and four pieces
# per segment), so the lines below build it in plain numpy, **for comparison only**. The
# modified curves come from the library.

# %%
def classic_koch(depth, chord=10.0):
    """The CLASSIC Koch curve (ratio 1/3), for comparison only; not the paper's model."""
    pts = np.array([[0.0, 0.0], [chord, 0.0]])
    turn60 = np.array([[0.5, -np.sqrt(3) / 2], [np.sqrt(3) / 2, 0.5]])
    for _ in range(depth):
        p, q = pts[:-1], pts[1:]
        a, b = p + (q - p) / 3, p + 2 * (q - p) / 3
        pts = np.vstack([np.stack([p, a, a + (b - a) @ turn60.T, b], axis=1).reshape(-1, 2), pts[-1:]])
    return pts


HS = (0.3, 0.5, 0.7, 0.9)


def modified(h, depth):
    """One modified Koch fold (base 10 cm, fabric 15 cm, e1 = 0) after `depth` levels."""
    return koch(fk.KochParams(n=1, chord=10.0, fabric=15.0, h=h, e1=0.0), depth)[0]


fig, axes = plt.subplots(1, 3, figsize=(11, 2.8), layout="constrained")
for d in (1, 2, 4):
    axes[0].plot(*(classic_koch(d) - [0, 3.5 * (d - 1)]).T, lw=1, label=f"level {d}")
axes[0].set_title("classic Koch curve (ratio 1/3): spikes at every scale")
for d in (1, 2, 6):
    axes[1].plot(*modified(0.5, d).T, lw=1, label=f"level {d}")
axes[1].set_title("modified Koch fold, h = 0.5: rounds off")
for d in (1, 2, 6):
    axes[2].plot(*modified(0.9, d).T, lw=1, label=f"level {d}")
axes[2].set_title("modified Koch fold, h = 0.9: jagged for longer")
for ax in axes:
    ax.set_aspect("equal")
    ax.legend(fontsize="small", loc="upper center", ncol=3, bbox_to_anchor=(0.5, 0.02))
    ax.set_axis_off()
plt.show()

# %% [markdown]
# **Two measurements per level.** The **length** of the curve, and a **box-counting
# dimension**: cover the curve with a grid of boxes of side `ε` and count the boxes `N(ε)`
# it touches. For a smooth line, halving `ε` doubles `N` (dimension 1). For the classic
# Koch curve, dividing `ε` by 3 multiplies `N` by 4 (dimension `log 4/log 3`). The estimate
# is the slope of `log N` against `log(1/ε)`, over box sizes from an eighth of the span
# down to the curve's mean segment length. It needs a few such sizes, so it only appears
# once the segments are small (from level 4 for the classic curve, later for the long
# curves of large `h`). The counting below is analysis code, not model code.

# %%
def box_count(points, eps, shifts=8):
    """Boxes of side eps touched by the polyline, averaged over a few grid offsets."""
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt((np.diff(points, axis=0) ** 2).sum(1)))])
    t = np.arange(0.0, cum[-1], eps / 4)     # points every eps/4 along the curve
    dense = np.column_stack([np.interp(t, cum, points[:, 0]), np.interp(t, cum, points[:, 1])])
    offsets = np.random.default_rng(0).random((shifts, 2))
    return np.mean([len(np.unique(np.floor(dense / eps + o).astype(np.int64), axis=0)) for o in offsets])


def box_dimension(points, finest, span=10.0):
    eps = span * 2.0 ** -np.arange(3, 30)
    eps = eps[eps >= finest]
    if len(eps) < 3:
        return np.nan                          # too coarse to measure
    counts = [box_count(points, e) for e in eps]
    return -np.polyfit(np.log(eps), np.log(counts), 1)[0]


levels = np.arange(1, DEEP + 1)
classic_levels = np.arange(1, 8)
classic = [classic_koch(d) for d in classic_levels]
classic_len = [plen(c) for c in classic]
classic_dim = [box_dimension(c, 10.0 * 3.0**-d) for c, d in zip(classic, classic_levels)]
mod_len = {h: [plen(modified(h, d)) for d in levels] for h in HS}
mod_dim = {h: [box_dimension(modified(h, d), plen(modified(h, d)) / 2**d) for d in levels] for h in HS}

fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), layout="constrained")
axes[0].semilogy(classic_levels, classic_len, "ks-", ms=3, label="classic Koch (×4/3 per level)")
axes[1].plot(classic_levels, classic_dim, "ks-", ms=3, label="classic Koch")
axes[1].axhline(np.log(4) / np.log(3), color="k", ls="--", lw=0.8)
axes[1].text(7.5, np.log(4) / np.log(3) - 0.02, "log 4 / log 3 ≈ 1.26", fontsize="small")
for i, h in enumerate(HS):
    axes[0].semilogy(levels, mod_len[h], "o-", ms=3, color=f"C{i}", label=f"modified, h = {h}")
    axes[1].plot(levels, mod_dim[h], "o-", ms=3, color=f"C{i}", label=f"modified, h = {h}")
axes[1].axhline(1.0, color="0.5", ls=":", lw=0.8)
axes[0].set_title("length of the curve (span 10 cm)")
axes[1].set_title("box-counting dimension estimate")
for ax in axes:
    ax.set_xlabel("level (depth)")
    ax.legend(fontsize="small")
axes[0].set_ylabel("length (cm, log scale)")
axes[1].set_ylabel("dimension")
plt.show()

assert classic_dim[-1] > 1.18 and classic_len[-1] > 70          # growing without end
assert all(abs(mod_dim[h][-1] - 1.0) < 0.05 for h in (0.3, 0.5, 0.7))
assert abs(mod_len[0.5][-1] - mod_len[0.5][-2]) < 1e-3            # converged
grows = np.diff(mod_len[0.9])
assert 3.5 < grows[-1] < 5.5 and np.all(np.diff(grows[4:]) < 0)   # h = 0.9: slowing, not done
assert 1.05 < mod_dim[0.9][-1] < 1.15

# %% [markdown]
# **Reading the plots.** The classic curve's length keeps growing by 4/3 per level, and
# its dimension estimate climbs towards 1.26. The modified curves' lengths **level off**
# within a few levels for `h ≤ 0.7`, and their dimension estimates settle at **1**, the
# dimension of an ordinary smooth line. For `h = 0.9` ten levels are too few to see the
# end: the length still grows (by 4.4 cm at level 10, by less at every level since level
# 5) and the estimate still reads about 1.1. The argument below holds for it too, only
# slowly.
#
# **Why, in plain words.** At level `j` the new bumps are `(1 − e1)·h^(j−1)` times half
# their segment, and the segments themselves halve (roughly) at every level. So the
# bumps shrink **geometrically**, and their sum stays finite, like `1 + ½ + ¼ + …`. The
# angle at each new corner also shrinks geometrically, so in the limit there are no
# corners left. The limit is a **smooth curve of finite length**: a fractal
# construction whose result, looked at closely enough, is a plain line. `h` only decides
# how close you must look (for `h = 0.9`, very close).
#
# That is why the paper can stop after **two levels** and hand the points to a cubic
# **B-spline**: the levels left out would only add bumps too small to matter, and a
# spline is a smooth curve too. Two levels give the shape; the spline gives the
# smoothness.

# %% [markdown]
# ## 4. Live sliders
#
# Move a slider and the hem redraws: the Koch polyline at the chosen depth (grey) and the
# paper's free curve (red), the B-spline through the crossings and the level-1 and level-2
# vertices (dots). Both share the same random draws (`seed`). The toggle adds the whole
# curtain, the Bézier loft of `fk.curtain`, drawn in 3-D: a regular top edge at the rail
# and jitter growing towards the hem. `k` is capped at `0.45·l/n` so that the crossings
# stay in order.
#
# The cell draws the figure for the default values once at its end, so a static copy of
# this page (or a run without a live kernel) shows it too. These sliders need a live
# Jupyter kernel; the three under *Sliders without a kernel*, below, do not.

# %%
DEFAULTS = dict(n=8, h=0.5, e1=0.2, k=2.0, f=0.3, depth=4, seed=0, curtain=False)
HEM_STYLE = {   # the hem panel's curves: (matplotlib style, legend label)
    "target": (dict(ls="", marker=".", color="C0", ms=2.5), "target hem"),
    "koch": (dict(color="0.55", lw=0.9), "Koch polyline at the chosen depth"),
    "control": (dict(ls="", marker=".", color="k", ms=3), "spline control points"),
    "spline": (dict(color="C3", lw=1.6), "B-spline (the paper's free curve)"),
}


def layout(fig, curtain, target):
    """Set the figure up once per layout; later redraws only change the curves' data."""
    fig.clear()
    fig.set_size_inches(9, 6.6 if curtain else 2.2)
    ax = fig.add_axes([0.06, 0.76, 0.92, 0.17] if curtain else [0.06, 0.25, 0.92, 0.6])
    fig.lesson = dict(curtain=curtain, ax=ax,
                      lines={name: ax.plot([], [], label=label, **style)[0]
                             for name, (style, label) in HEM_STYLE.items()})
    shown = [line for name, line in fig.lesson["lines"].items() if name != "target" or target is not None]
    ax.legend(handles=shown, fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=4)
    ax.set_aspect("equal")
    if curtain:
        fig.lesson["ax3"] = fig.add_axes([0.05, 0.0, 0.9, 0.68], projection="3d")


def draw(fig, n, h, e1, k, f, depth, seed, curtain, chord=CHORD, fabric=FABRIC, target=None):
    """Redraw `fig` for these knobs; every curve comes from the library."""
    if getattr(fig, "lesson", {}).get("curtain") != curtain:
        layout(fig, curtain, target)
    ax, lines = fig.lesson["ax"], fig.lesson["lines"]
    k = min(k, 0.45 * chord / n)
    p = fk.KochParams(n=n, chord=chord, fabric=fabric, h=h, e1=e1, k=k, f=f)
    key = jax.random.key(seed)
    title = f"n = {n}, h = {h:.2f}, e1 = {e1:.2f}, k = {k:.2f} cm, f = {f:.2f} rad, depth {depth}, seed {seed}"
    data = dict.fromkeys(HEM_STYLE, np.zeros((0, 2)))
    try:
        free = fk.buckling_curve(p, key=key, points=400)
        # the free curve's own draws, with more random turns for the levels past two
        extra = fk.draw_standard(key=key, n=n, depth=max(depth, 2))
        draws = fk.StandardDraws(div=free.draws.div,
                                 turn=jnp.concatenate([free.draws.turn, extra.turn[:, 3:]], axis=1))
        data.update(koch=joined(fold(p, draws, depth)[0]), control=np.asarray(free.control),
                    spline=np.asarray(free.points))
    except (fk.InterferenceError, fk.ParameterError) as err:
        title += f"\nno curve: {err}"
    if target is not None:
        data["target"] = np.asarray(target)
    for name, line in lines.items():
        line.set_data(*data[name].T)
    ax.relim()
    ax.autoscale_view()
    ax.set_title(title, fontsize="small")
    if curtain:
        draw_curtain(fig.lesson["ax3"], p, key)
    return fig


def draw_curtain(ax3, p, key):
    """The curtain of fk.curtain for these knobs, as lines in 3-D."""
    ax3.clear()
    try:
        mesh = fk.curtain(fk.CurtainParams(n=p.n, width=p.chord, drop=p.chord, fabric=p.fabric, h=p.h,
                                           e1=p.e1, k=p.k, f=p.f, curves=7, rows=30, cols=120), key=key)
    except (fk.InterferenceError, fk.ParameterError) as err:
        ax3.set_title(f"no curtain: {err}", fontsize="small")
        return
    S = np.asarray(mesh.vertices).reshape(*mesh.shape, 3)
    for i in range(0, S.shape[1], 3):
        ax3.plot(S[:, i, 0], S[:, i, 1], S[:, i, 2], color="0.6", lw=0.5)
    Q = np.asarray(mesh.curves)
    for i, q in enumerate(Q):
        ax3.plot(q[:, 0], q[:, 1], q[:, 2], color=plt.cm.viridis(i / (len(Q) - 1)), lw=1.2)
    ax3.set_box_aspect((p.chord, 0.4 * p.chord, p.chord), zoom=0.95)
    ax3.view_init(elev=20, azim=-65)
    ax3.set_xlabel("x (cm)")
    ax3.set_zlabel("z (cm)")
    ax3.set_yticks([])
    ax3.set_title("fk.curtain: the sections (coloured, rail to hem) and the lofted surface (grey)",
                  fontsize="small")


def png(fig):
    """The figure as a PNG image, as the notebook shows it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return Image(buf.getvalue())


def explorer(chord=CHORD, fabric=FABRIC, target=None, **start):
    """Sliders for the knobs, and a figure that redraws in place (through a display handle)."""
    values = {**DEFAULTS, **start}
    controls = dict(
        n=widgets.IntSlider(values["n"], min=2, max=16, description="n (folds)"),
        h=widgets.FloatSlider(values["h"], min=0.05, max=0.95, step=0.05, description="h"),
        e1=widgets.FloatSlider(values["e1"], min=0.0, max=0.9, step=0.05, description="e1"),
        k=widgets.FloatSlider(values["k"], min=0.0, max=4.0, step=0.1, description="k (cm)"),
        f=widgets.FloatSlider(values["f"], min=0.0, max=1.5, step=0.05, description="f (rad)"),
        depth=widgets.IntSlider(values["depth"], min=1, max=8, description="depth"),
        seed=widgets.IntSlider(values["seed"], min=0, max=50, description="seed"),
        curtain=widgets.ToggleButton(values["curtain"], description="show curtain"),
    )
    for w in controls.values():
        if isinstance(w, (widgets.IntSlider, widgets.FloatSlider)):
            w.continuous_update = False       # redraw when the slider is let go
    fig = plt.figure()
    plt.close(fig)                            # shown through the display handle only

    def picture():
        knobs = {name: w.value for name, w in controls.items()}
        return png(draw(fig, **knobs, chord=chord, fabric=fabric, target=target))

    for w in controls.values():
        w.observe(lambda _: handle.update(picture()), names="value")
    names = list(controls)
    display(widgets.VBox([widgets.HBox([controls[x] for x in names[i:i + 3]]) for i in (0, 3, 6)]))
    # drawn once for the start values, whether or not a live kernel is there to move the sliders
    handle = display(picture(), display_id=True)


# %%
# NBVAL_IGNORE_OUTPUT
explorer()

# %% [markdown]
# **How fast is a redraw?** The design loop only works if a redraw feels instant. The
# cell below times one full redraw (the library's curves plus matplotlib rendering the
# figure to PNG, as the notebook does when a slider moves), after a first call. The first
# call for a new `n` or `depth` compiles the library's code, which takes a second or two;
# every later call reuses it. Measured on a 2-core CPU: one hem redraw takes about
# **0.07 s** (goal: under 0.1 s), and one redraw with the curtain about **0.2 s** (goal:
# under 1 s). While another job kept both cores busy the same redraws took about 0.12 s
# and 0.4 s. The library's part is a few milliseconds; the rest is matplotlib drawing
# the picture. The figure below is the curtain view for the default knobs.

# %%
# NBVAL_IGNORE_OUTPUT
hem_fig, curtain_fig = plt.figure(), plt.figure()
plt.close(hem_fig)
plt.close(curtain_fig)


def timed_redraw(fig, **changes):
    """Seconds for one redraw as a slider move makes it: the curves, then the PNG."""
    start = time.perf_counter()
    png(draw(fig, **{**DEFAULTS, **changes}))
    return time.perf_counter() - start


timed_redraw(hem_fig, seed=1)
timed_redraw(curtain_fig, seed=1, curtain=True)     # first calls: compile, set the figures up
curve_s = float(np.median([timed_redraw(hem_fig, seed=s) for s in range(2, 7)]))
curtain_s = float(np.median([timed_redraw(curtain_fig, seed=s, curtain=True) for s in range(2, 5)]))
print(f"one hem redraw:     {curve_s:.3f} s (median of 5)")
print(f"one curtain redraw: {curtain_s:.3f} s (median of 3)")
assert curve_s < 0.5 and curtain_s < 3.0            # generous: the CPU may be shared
display(png(draw(curtain_fig, **{**DEFAULTS, "curtain": True})))

# %% [markdown]
# ### Sliders without a kernel
#
# The sliders above need a running Python kernel. The three below do not: every picture
# behind them was drawn in advance by the same `draw` function (the library's curves,
# matplotlib's rendering) and is kept in this cell's output, so they also work on the
# project's website (`./dev site`) and in a notebook viewer. Each slider moves one knob
# from the default values (`n = 8`, `h = 0.5`, `e1 = 0.2`, `k = 2`, `f = 0.3`, depth 4,
# seed 0) and leaves the others there; a few lines of JavaScript only swap which
# picture is shown. Compare: `n` adds folds, `h` keeps the finer bends (a more jagged
# polyline; peaked folds at a small `h`, flat-topped ones at a large `h`), `e1` makes the
# folds shallower (and the curve shorter: it holds less of the cloth).

# %%
# NBVAL_IGNORE_OUTPUT
SWEEPS = {   # knob: (label, the values its slider steps through; the default is one of them)
    "n": ("n (folds)", [4, 5, 6, 7, 8, 9, 10, 11, 12]),
    "h": ("h (elasticity)", [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]),
    "e1": ("e1 (bending stiffness)", [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]),
}
sweep_fig = plt.figure()
plt.close(sweep_fig)


def frame(**change):
    """One precomputed picture: the hem panel for the defaults with `change`, as a PNG data URL."""
    buf = io.BytesIO()
    draw(sweep_fig, **{**DEFAULTS, **change}).savefig(buf, format="png", dpi=64)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


frames = {knob: [frame(**{knob: v}) for v in values] for knob, (_, values) in SWEEPS.items()}

rows = []
for knob, (label, values) in SWEEPS.items():
    start = values.index(DEFAULTS[knob])
    rows.append(
        f'<p><label>{label}: <input type="range" data-knob="{knob}" min="0" max="{len(values) - 1}" '
        f'step="1" value="{start}" style="width: 22em; vertical-align: middle"> '
        f'<output data-knob="{knob}">{values[start]}</output></label><br>'
        f'<img data-knob="{knob}" src="{frames[knob][start]}" alt="the hem for {knob} = {values[start]}" '
        f'style="max-width: 100%"></p>')
script = """<script>
(function () {
  // only swaps pictures: every frame was drawn by the library in the notebook
  var box = document.getElementById("fk-sweeps");
  var data = JSON.parse(box.querySelector("script[type='application/json']").textContent);
  box.querySelectorAll("input[type=range]").forEach(function (slider) {
    var knob = slider.dataset.knob;
    var img = box.querySelector("img[data-knob='" + knob + "']");
    var out = box.querySelector("output[data-knob='" + knob + "']");
    slider.addEventListener("input", function () {
      img.src = data.frames[knob][slider.value];
      out.textContent = data.values[knob][slider.value];
      img.alt = "the hem for " + knob + " = " + out.textContent;
    });
  });
})();
</script>"""
payload = json.dumps({"frames": frames, "values": {knob: values for knob, (_, values) in SWEEPS.items()}})
page = (f'<div id="fk-sweeps">{"".join(rows)}'
        f'<script type="application/json">{payload}</script>{script}</div>')

sizes = [len(f) for fs in frames.values() for f in fs]
print(f"{len(sizes)} frames, {sum(sizes) / 1e6:.2f} MB as data URLs")
assert all(len(frames[knob]) == len(values) for knob, (_, values) in SWEEPS.items())
assert all(len(set(fs)) == len(fs) for fs in frames.values())     # every step shows a different hem
assert sum(sizes) < 1.2e6                                          # the kept output stays small
display(HTML(page))


# %% [markdown]
# ## 5. Exercises
#
# Answers are at the end of the notebook. Try first.
#
# 1. **A semicircular fold.** Using one fold of base `s = 10` cm (`fk.KochParams(n=1,
#    chord=10, ...)` and `fk.fold_polylines` at depth 6), choose `fabric`, `h` and `e1`
#    so that the fold is as close as you can get to a half circle. *Hint:* for a half
#    circle of radius `R = s/2`, the level-1 apex is at height `R`. At level 2 each new
#    apex must sit `R·(1 − 1/√2)` above the middle of a leg of length `R·√2`. What does
#    that say about `(1 − e1)·h`?
# 2. **When do two levels look like the limit?** For one fold (base 10 cm, fabric 15 cm,
#    `e1 = 0`), measure the largest gap between the level-2 polyline and the level-10
#    one (`fk.polyline_distance`). For which `h` is it under 5 % of the base? Is the
#    B-spline through the level-2 points (`fk.bspline_curve`) any closer?
# 3. **Fit a hem by hand, then by machine.** The hem
#    `data_synthetic/hems/open_n08_low_noise010_even.csv` was made by the model, with
#    fabric `L = 240.6` cm (`data_synthetic/manifest.json`). The cell below puts it on the
#    x axis and opens the sliders over it. Count the folds, then match their depth and
#    tilt by hand, and write your numbers down. (The random draws differ, so no seed
#    will match it exactly; aim for the look.) Then fit it with `fk.fit_hem` and compare
#    your numbers, the fit's and the truth in the manifest.
# 4. **Predict the fold count.** Eq. 2 of the paper is a buckling energy. Its minimum is
#    at `n* = (L/π)·(β/EI)^(1/4)` (`fk.preferred_folds`), with `EI` the bending rigidity
#    and `β` the self-weight term. For `L = 150` cm, `EI = 1` and `β = 0.0008`, how many
#    folds does the cloth prefer? How many if the cloth is 4 times stiffer? Draw both
#    hems with `fk.buckling_curve`.

# %%
# NBVAL_IGNORE_OUTPUT
HEM = "open_n08_low_noise010_even.csv"
truth = next(e for e in json.load(open("../data_synthetic/manifest.json"))["files"] if e["file"] == HEM)
raw = np.loadtxt(f"../data_synthetic/hems/{HEM}", delimiter=",", skiprows=1)
# move the first point to the origin and turn the hem so that its last point is on the x axis
along = raw[-1] - raw[0]
c, s = along / np.linalg.norm(along)
turn_back = np.array([[c, -s], [s, c]])
target = (raw - raw[0]) @ turn_back
hem_chord = round(float(np.linalg.norm(along)), 1)
explorer(chord=hem_chord, fabric=truth["fabric"], target=target, n=6, h=0.5, e1=0.3, k=1.0, f=0.2, depth=2)

# %% [markdown]
# ## Answers
#
# **1. A semicircular fold.** Level 1: the apex must stand at `R = s/2`, so
# `(1 − e1)·½·√(L_i² − s²) = s/2`, that is `L_i = s·√(1 + 1/(1 − e1)²)`. With `e1 = 0`
# this is `L_i = √2·s`, the triangle with a right angle at the top. Level 2: the new apex
# must sit `R·(1 − 1/√2)` above a segment of length `R·√2`, so
# `(1 − e1)·h = √2 − 1 ≈ 0.41`. Level 3 asks for `(1 − e1)·h² = tan(π/16) ≈ 0.20`. No
# single `h` meets every level exactly, since a circle needs ratios that halve only in
# the limit. A small search, with the fabric set by the level-1 rule for each `e1`, finds
# the best pair:

# %%
# NBVAL_IGNORE_OUTPUT
S_BASE, R = 10.0, 5.0


def semicircle_error(h, e1):
    fabric = S_BASE * np.sqrt(1 + 1 / (1 - e1) ** 2)
    pts = one_fold(e1=e1, h=h, depth=6, chord=S_BASE, fabric=fabric)
    return np.abs(np.hypot(pts[:, 0] - R, pts[:, 1]) - R).max() / R    # worst radial error


grid = [(h, e1) for h in np.arange(0.30, 0.61, 0.02) for e1 in np.arange(0.0, 0.31, 0.02)]
errors = [semicircle_error(h, e1) for h, e1 in grid]
best_h, best_e1 = grid[int(np.argmin(errors))]
best_fabric = S_BASE * np.sqrt(1 + 1 / (1 - best_e1) ** 2)
print(f"best on the grid: h = {best_h:.2f}, e1 = {best_e1:.2f}, fabric = {best_fabric:.2f} cm "
      f"(half circle: {np.pi * R:.2f}); worst radial error {100 * min(errors):.1f} % of R")
print(f"e1 = 0, h = 0.45 (fabric √2·s): worst radial error {100 * semicircle_error(0.45, 0.0):.1f} % of R")
assert min(errors) < 0.03 and 0.35 < best_h < 0.6

th = np.linspace(0, np.pi, 100)
fig, ax = plt.subplots(figsize=(5, 2.8))
ax.plot(R + R * np.cos(th), R * np.sin(th), "k--", lw=1, label="half circle")
ax.plot(*one_fold(e1=best_e1, h=best_h, depth=6, chord=S_BASE, fabric=best_fabric).T, "C3",
        label=f"Koch fold, h = {best_h:.2f}, e1 = {best_e1:.2f}")
ax.set_aspect("equal")
ax.legend(fontsize="small", loc="lower center")
plt.show()

# %% [markdown]
# The fabric comes out a little shorter than the half circle's `π·R`. At depth 6 the
# polyline still cuts the circle's corners, and the constant `h` overshoots the finest
# levels slightly.
#
# **2. When do two levels look like the limit?** The gap is mostly the level-3 bumps,
# about `h²·(s/4)/2` high, so it shrinks like `h²` as `h` goes down:

# %%
# NBVAL_IGNORE_OUTPUT
h_grid = np.arange(0.05, 0.951, 0.05)
gap_poly, gap_spline = [], []
for h in h_grid:
    level2, limit = modified(h, 2), modified(h, DEEP)
    gap_poly.append(fk.polyline_distance(limit, level2).max() / 10.0)
    spline = np.asarray(fk.bspline_curve(jnp.asarray(level2), 400, False))
    gap_spline.append(fk.polyline_distance(limit, spline).max() / 10.0)
ok_poly = h_grid[np.asarray(gap_poly) < 0.05].max()
print(f"level-2 polyline within 5 % of the base for h up to {ok_poly:.2f}")
print(f"B-spline on the level-2 points: closest to the limit at h = {h_grid[np.argmin(gap_spline)]:.2f}, "
      f"{100 * min(gap_spline):.0f} % of the base away")
assert 0.3 < ok_poly < 0.6 and min(gap_spline) > min(gap_poly)

fig, ax = plt.subplots(figsize=(6, 2.8))
ax.plot(h_grid, 100 * np.asarray(gap_poly), "o-", ms=3, label="level-2 polyline")
ax.plot(h_grid, 100 * np.asarray(gap_spline), "s-", ms=3, label="B-spline on the level-2 points")
ax.axhline(5.0, color="k", ls="--", lw=0.8)
ax.set_xlabel("h")
ax.set_ylabel("largest gap to level 10 (% of base)")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# The level-2 polyline is within 5 % of the limit for `h` up to about 0.45, close to the
# `h ≈ 0.5` of a round fold; above that the left-out levels matter more and more. The
# B-spline is **not** closer: it cuts the corners of its control polygon and runs inside
# it, while the limit bulges outside it. It comes closest (about 8 % of the base) near
# `h ≈ 0.45`. The paper accepts that loss: it wanted a smooth curve, fast, not the exact
# limit.
#
# **3. Fitting the hem.** A hand fit gets the fold count (8, count the crests on both
# sides) and the look of the folds about right. The machine fits the same model, random
# draws included, and so can recover every knob:

# %%
# NBVAL_IGNORE_OUTPUT
fit = fk.fit_hem(raw, fabric=truth["fabric"])
print(f"{'':8s}{'n':>4s}{'h':>8s}{'e1':>8s}{'k (cm)':>9s}{'f (rad)':>9s}")
print(f"{'truth':8s}{truth['n']:4d}{truth['h']:8.3f}{truth['e1']:8.3f}{truth['k']:9.3f}{truth['f']:9.3f}")
print(f"{'fit':8s}{fit.n:4d}{fit.h:8.3f}{fit.e1:8.3f}{fit.k:9.3f}{fit.f:9.3f}")
print(f"rms distance to the target {fit.rms:.3f} cm; warnings: {list(fit.warnings) or 'none'}")
assert fit.n == truth["n"] and abs(fit.h - truth["h"]) < 0.05 and abs(fit.e1 - truth["e1"]) < 0.05
assert fit.rms < 0.2

# fit.curve is in the target's own coordinates: turned like the target in the sliders' cell
ax = fk.plot_curves([target, (np.asarray(fit.curve) - raw[0]) @ turn_back],
                    labels=["target", f"fit (n = {fit.n})"])
ax.figure.set_size_inches(8, 3)
plt.show()

# %% [markdown]
# The fit finds `n = 8` and `h`, `e1` close to the truth. `k` and `f` are less sure: a
# fold that is a little wider or a tip that leans a little trades against the noise of
# the tracing (0.1 cm here). The fit also chose `n` itself, by comparing fold counts with
# an information criterion (`fit.criterion`). A good hand fit lands within a fold or two
# of that and gets `e1` and `h` roughly right. What the sliders cannot do is choose the
# random draws, which the fit does by treating them as unknowns too.
#
# **4. Predicting the fold count.** `n*` grows with the fabric length and with
# `(β/EI)^(1/4)`. A stiffer cloth (larger `EI`) makes fewer, wider folds, and 4 times
# stiffer divides `n*` by `4^(1/4) = √2`:

# %%
L_fab, BETA = 150.0, 8e-4
counts = {}
for EI in (1.0, 4.0):
    star = float(fk.preferred_folds(L_fab, EI, BETA))
    counts[EI] = int(fk.preferred_folds(L_fab, EI, BETA, integer=True))
    print(f"EI = {EI:.0f}:  n* = {star:.2f}  ->  {counts[EI]} folds")

curves = [fk.buckling_curve(fk.KochParams(n=counts[EI], chord=100.0, fabric=L_fab, h=0.5, e1=0.2,
                                          k=2.0, f=0.3), key=jax.random.key(0), points=400).points
          for EI in (1.0, 4.0)]
ax = fk.plot_curves(curves, labels=[f"EI = {EI:.0f}: {counts[EI]} folds" for EI in (1.0, 4.0)], offset=25.0)
ax.figure.set_size_inches(8, 3)
ax.set_title("the preferred fold counts of eq. 2, drawn as hems")
plt.show()

# %% [markdown]
# `n* ≈ 8.03` gives 8 folds, and the 4 times stiffer cloth gives `n* ≈ 5.68`, so 6
# folds (`integer=True` picks whichever neighbouring whole number has the lower energy,
# not simply the nearest). Going the other way,
# `fk.preferred_ratio(n, L)` gives the `β/EI` at which a fitted fold count would be the
# preferred one: a way to read a material property off a hem (notebook 03).
