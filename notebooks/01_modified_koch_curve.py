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
# # 1. The modified Koch curve: one buckling curve (Figs. 2–5)
#
# Uda, Tsuruoka, Kimura and Miyake (Mie University), *A Formability Model of Hanging Cloth
# Objects*, do not simulate cloth. They build a hanging curtain or skirt from a stack of
# horizontal sections, the **buckling curves**. Each one is a wavy curve across the hanging
# line whose waves are the folds, and it is made by a **modified Koch curve**: an isosceles
# triangle is put on each fold's base and then subdivided over and over, with the triangles
# flattening at each level, so the fold rounds off. Then a **B-spline** smooths it. The
# second notebook stacks these curves into a surface.
#
# This notebook walks through section 3 of the paper, one figure at a time, using
# `fitkoch` for every step. The paper's text came to us through OCR, so some formulas are
# garbled. `docs/model.md` says how the project reads each one,
# and where that reading departs from the OCR the notebook says so.
#
# | symbol | meaning |
# |---|---|
# | `l` (`chord`) | span of the hanging line that the curve covers (cm) |
# | `L` (`fabric`) | fabric length along the curve, `L > l` (the cloth is gathered) |
# | `n` | number of folds (half-waves) |
# | `h` | elasticity coefficient, `0 < h < 1`: how fast the triangles flatten |
# | `e1` | bending-stiffness coefficient, `0 ≤ e1 < 1`: recovery `g = e1·v` (eq. 9) |
# | `k` | fold-size irregularity (cm): random shifts of the division points (eqs. 10–11) |
# | `f` | fold fluctuation (rad): random turns of the apexes (eqs. 12–13) |

# %%
# %matplotlib inline
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import shapely

import fitkoch as fk

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

# fold_polylines is a plain JAX function; compiled, it is much faster than op by op.
fold = jax.jit(fk.fold_polylines, static_argnames=("depth", "constrained"))
DEEP = 12


def koch_fold(params, depth):
    """Each fold's polyline after `depth` (<= 12) levels of fk.fold_polylines, regular draws.

    Each level keeps every vertex and inserts one between each pair, so the depth-d polyline
    is every 2^(12-d)-th vertex of the depth-12 one: one compiled call serves all depths."""
    pts, _ = fold(params, regular(params.n, DEEP), DEEP)
    return np.asarray(pts)[:, :: 2 ** (DEEP - depth)]


def plen(points):
    """Length of polylines, for reading off numbers (numpy; fk.polyline_length is the JAX
    version, which would compile once per array shape)."""
    d = np.diff(np.asarray(points), axis=-2)
    return np.sqrt((d**2).sum(-1)).sum(-1)


regular = fk.StandardDraws.zeros  # all-zero standard draws: no jitter (regular folds)


# %% [markdown]
# ## 1.1 One fold rounds off with depth (section 3.1, Fig. 2)
#
# Start from a segment `s` (the fold's base), take its midpoint `m`, and move a distance `v`
# along the perpendicular to reach the apex `p`, which gives an isosceles triangle. Next,
# each of the triangle's two legs becomes the base of a new, flatter triangle, and so on:
# that is the Koch construction, with a ratio `r` that **decays** at each level. Eqs. 3–4
# give the base and the displacement at level `j`, and eqs. 5–6 put the apex at
# `m ± v(j)·(cos α, sin α)`, where `α` is the direction of the perpendicular.
#
# **How the project reads it.** Eqs. 3–4 came through the OCR garbled (one has the square
# root of a square), so the project reads them from the geometry. Each new base is one
# leg of the previous triangle, and the displacement is `r(j)` times half that base. The
# OCR prints `r(j) = (j-1)·h`, which *grows* with `j`.
# The text says `r` decays with each division, so `docs/model.md` reads it as a power,
# **`r(j) = h^(j-1)`**. At level `j ≥ 2`, every segment of length `s` gets an apex
# displaced by `v(j) = (1 - e1)·h^(j-1)·s/2`, outward on the fold's side. Level 1 is the
# triangle whose legs are half the fold's fabric length (section 1.2 below). Each level
# doubles the number of segments.
#
# Below is one fold (`n = 1`) with base `l = 10` cm and fabric `L = 15` cm, subdivided
# to depths 1 to 5 by `fk.fold_polylines`.

# %%
one = fk.KochParams(n=1, chord=10.0, fabric=15.0, h=0.5, e1=0.0)
fig, ax = plt.subplots(figsize=(7, 3))
for depth in range(1, 6):
    pts = koch_fold(one, depth)[0]
    ax.plot(*pts.T, "-", marker="." if depth < 4 else None, lw=1.2,
            label=f"depth {depth}: {len(pts) - 1} segments")
ax.set_aspect("equal")
ax.set_title("one fold, h = 0.5, e1 = 0: the triangle rounds off")
ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.02, 0.5))
ax.set_xlabel("x (cm)")
ax.set_ylabel("y (cm)")
plt.show()

# %% [markdown]
# `h` sets how fast the new triangles flatten. A small `h` keeps the first triangle almost
# as it is, with slightly rounded corners, and `h = 0.5` gives a round fold. An `h` near 1
# keeps every level tall: the new triangles on the two legs are then nearly as high as
# they are wide, so the fold turns into a jagged Koch-snowflake-like curve, and at
# `h = 0.9` it crosses itself next to the apex. Smooth folds therefore need `h` up to about
# 0.5 when many levels are applied. Free folds (section 1.3) get only two levels, which is
# why they tolerate larger `h`. `e1` (bending stiffness, eq. 9) takes back the fraction
# `e1` of **every** displacement, the first one included, so a stiff cloth makes a lower,
# flatter fold. All curves below are at depth 5.

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), layout="constrained")
for h in (0.3, 0.5, 0.7, 0.9):
    pts = koch_fold(fk.KochParams(n=1, chord=10.0, fabric=15.0, h=h, e1=0.0), 5)
    axes[0].plot(*pts[0].T, label=f"h = {h}")
axes[0].set_title("e1 = 0, h varies")
for e1 in (0.0, 0.2, 0.5):
    pts = koch_fold(fk.KochParams(n=1, chord=10.0, fabric=15.0, h=0.5, e1=e1), 5)
    axes[1].plot(*pts[0].T, label=f"e1 = {e1}")
axes[1].set_title("h = 0.5, e1 varies")
for ax in axes:
    ax.set_aspect("equal")
    ax.legend(fontsize="small", loc="lower center", ncol=2)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
plt.show()

# %% [markdown]
# ### How long does the fold get?
#
# At level `j ≥ 2`, a segment of length `s` becomes two of length `(s/2)·sqrt(1 + c_j²)`,
# with `c_j = (1 - e1)·h^(j-1)`. The length therefore grows by a factor `sqrt(1 + c_j²)`
# per level. The factors go to 1 geometrically, so the fold's length **converges**: within
# a few levels for `h ≤ 0.5`, but only slowly (and to a much longer curve) for `h` near 1.
# For `h = 0.9`, below, the length is still growing at depth 12.
#
# The paper's stopping rule for a **constrained** fold (section 3.2) is to subdivide until
# the fold is as long as its fabric `L_i`. In `fitkoch`, this is
# `buckling_curve(params, mode="constrained")`, and its `.depth` reports how many levels
# each fold received (at most `max_depth`, 8 by default). The rule interacts with `e1`
# in three ways:
#
# * `e1 = 0`: level 1 is a triangle with legs `L_i/2`, so it is **already** exactly `L_i`
#   long. Subdivision stops at depth 1 and the constrained fold stays a plain triangle.
# * small `e1`: level 1 is a little short, so it is subdivided until it reaches `L_i`,
#   usually overshooting in one level (the rule is "at least `L_i`").
# * large `e1` with small `h`: the limit length is **below** `L_i`. The fold never reaches
#   its fabric length and stops at `max_depth`, short of it.

# %%
depths = np.arange(1, 13)
fig, ax = plt.subplots(figsize=(7, 3.2))
for h in (0.3, 0.5, 0.7, 0.9):
    p = fk.KochParams(n=1, chord=10.0, fabric=15.0, h=h, e1=0.2)
    lengths = [plen(koch_fold(p, d)[0]) for d in depths]
    ax.plot(depths, lengths, "o-", ms=3, label=f"h = {h}")
ax.axhline(15.0, color="k", ls="--", lw=1, label="fabric length $L_i$ = 15")
ax.set_xlabel("depth (levels)")
ax.set_ylabel("fold length (cm)")
ax.set_title("e1 = 0.2: fold length per depth")
ax.legend(fontsize="small")
plt.show()

# %%
print("constrained mode, one fold, l = 10, L_i = 15, max_depth = 8")
print(" h    e1    depth  length  reaches L_i")
for h in (0.3, 0.5, 0.7, 0.9):
    for e1 in (0.0, 0.05, 0.2, 0.5):
        c = fk.buckling_curve(fk.KochParams(n=1, chord=10.0, fabric=15.0, h=h, e1=e1),
                              mode="constrained")
        length = float(plen(c.control))
        print(f"{h:.1f}  {e1:.2f}  {int(c.depth[0]):5d}  {length:6.3f}  {length >= 15.0 - 1e-9}")

# %% [markdown]
# ## 1.2 Constrained folds: a regular top edge (section 3.2, Figs. 3–4)
#
# At the top of a curtain, the hooks fix the folds, so they are regular. With `n` folds,
# neighbouring crossings of the line `l` are `l/n` apart (eq. 7), and the curve between
# them, the fold, is `L/n` long. The first triangle takes the crossing interval as its base
# and **half the fold's length** as each leg. Its height is therefore
#
# `v0 = ½·sqrt(L_i² - s_i²)`, with `s_i = l/n` and `L_i = L/n`.
#
# The OCR's eq. 8 reads `v(0) = sqrt(L² - l²/n²)`, without the halves. That would be the
# height of a triangle whose legs are the whole fold length, and its polyline would be
# twice too long, so `docs/model.md` puts the halves back. Bending stiffness then takes back
# the recovery `g = e1·v` (eq. 9), which puts the apex `p1` at `(1 - e1)·v0`. Both legs
# `p1–i` and `p1–(i+1)` are subdivided next (Fig. 3), and this repeats until the fold is
# as long as `L_i`. Folds alternate sides: fold 1 bulges to `+y`, fold 2 to `-y`, and so on.
#
# The example: 4 folds on `l = 100` cm with `L = 150` cm of fabric, `h = 0.5`, `e1 = 0.1`.

# %%
top = fk.KochParams(n=4, chord=100.0, fabric=150.0, h=0.5, e1=0.1)
a, b = fk.division_points(top, jnp.zeros(top.n - 1))
print("crossings a_i = i·l/n :", np.round(np.asarray(a), 3))
print("fabric    b_i = i·L/n :", np.round(np.asarray(b), 3))
s_i, L_i = float(a[1] - a[0]), float(b[1] - b[0])
v0 = 0.5 * np.sqrt(L_i**2 - s_i**2)
apex = float(koch_fold(top, 1)[0, 1, 1])   # the level-1 apex of fold 1
print(f"s_i = {s_i:.3f}, L_i = {L_i:.3f}, v0 = ½·sqrt(L_i² - s_i²) = {v0:.4f}")
print(f"apex height from fold_polylines (level 1) = {apex:.4f} = (1 - e1)·v0 = {(1 - 0.1) * v0:.4f}")
print(f"recovery g = e1·v0 = {v0 - apex:.4f}")

# %%
c_top = fk.buckling_curve(top, mode="constrained")
print("levels per fold (.depth):", np.asarray(c_top.depth))
for d in range(1, 4):
    lens = plen(koch_fold(top, d))
    print(f"depth {d}: fold lengths {np.round(lens, 3)}  (L_i = {L_i:.1f})")

fig, ax = plt.subplots(figsize=(9, 2.8))
ax.axhline(0, color="0.6", lw=0.8)
for d, st in ((1, ":"), (2, "-")):
    pts = koch_fold(top, d)
    for i in range(top.n):
        ax.plot(*pts[i].T, st, marker="o", ms=3, color=f"C{d - 1}",
                label=f"depth {d}" if i == 0 else None)
ax.plot(np.asarray(a), np.zeros(5), "ks", ms=5, label="crossings $a_i$")
ax.set_aspect("equal")
ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.01, 0.5))
ax.set_title("regular top edge built from triangles (Figs. 3–4): depth 1, then depth 2")
ax.set_xlabel("x (cm)")
plt.show()

# %% [markdown]
# Here one level of subdivision is enough: after depth 2 each fold is about 4 % longer than
# `L_i = 37.5` cm, so the constrained rule stops.
#
# **The paper's own top edge (section 4)** is a sine. A regular fold is the one-term case
# of the buckling curve's Fourier series (eq. 1), `y = a·sin(nπx/l)`. The OCR writes `L` in
# the sine, but over the chord `[0, l]` the sine has to vanish at `x = l`, so it is read as
# `sin(nπx/l)`. The amplitude `a` is chosen so that the arc length equals `L`
# (`fk.sine_amplitude`), and `fk.sine_curve` samples that curve. The constrained Koch top
# edge and the sine have the same crossings, and their lengths agree to within 4 %; the
# triangles give sharper crests.

# %%
@jax.jit
def regular_sine(chord, fabric):
    amp = fk.sine_amplitude(4, chord, fabric)
    return amp, fk.sine_length(4, chord, amp), fk.sine_curve(4, chord, fabric, 400)


amp, sine_len, sine = regular_sine(100.0, 150.0)
print(f"sine amplitude a = {float(amp):.4f} cm; its arc length = {float(sine_len):.4f} cm")
print(f"constrained Koch polyline length = {float(plen(c_top.control)):.4f} cm")
ax = fk.plot_curves([c_top.points, sine], labels=["constrained Koch (depth 2)", "sine, arc length L"])
ax.figure.set_size_inches(9, 2.6)
ax.set_title("regular top edge: modified Koch vs sine")
plt.show()

# %% [markdown]
# ## 1.3 Free folds: jitter in the folds' size and direction (section 3.3)
#
# Lower down the cloth, the folds are only weakly constrained and turn irregular. The
# paper adds two kinds of randomness:
#
# * **fold size** (eqs. 10–11): the `i`-th division points of the chord and of the fabric,
#   `l(i) = i·l/n + k(i)` and `L(i) = i·L/n + k(i)`, are moved by the **same** random
#   shift. `fitkoch` draws `k(i) = k·ξ_i` with `ξ_i` uniform in `[-1, 1]` and keeps the two
#   end points fixed. Because the shift is the same on both, every fold keeps the same
#   excess fabric `L_i - s_i = (L - l)/n`, while its base and depth vary. `k` must stay
#   below `l/(2n)` so that the crossings stay in order.
# * **fold direction** (eqs. 12–13): each apex is turned away from the perpendicular by
#   `f_ij`, i.e. `p = m ± v·(cos(α + f_ij), sin(α + f_ij))`, and `fitkoch` draws
#   `f_ij = f·ξ_ij`.
#
# A free fold gets only **two** levels. After two levels each fold has 3 vertices between
# its two crossings, and these points go to the interference check (section 1.4) and then
# to the B-spline (section 1.5). `fk.buckling_curve(params, key=...)` does all of this.
# Here are four hems from four keys:

# %%
free = fk.KochParams(n=8, chord=100.0, fabric=170.0, h=0.5, e1=0.1, k=3.0, f=0.5)
hems = [fk.buckling_curve(free, key=jax.random.key(s), points=600) for s in range(4)]
ax = fk.plot_curves([c.points for c in hems], offset=22.0)
for s in range(4):
    ax.text(102, -22.0 * s, f"key {s}", va="center", fontsize="small")
ax.figure.set_size_inches(9, 4.6)
ax.set_title("free folds: n = 8, l = 100, L = 170, h = 0.5, e1 = 0.1, k = 3 cm, f = 0.5 rad")
ax.set_ylabel("y (cm), curves offset")
plt.show()

# %% [markdown]
# ### The random part: standard draws
#
# All the randomness of a curve lives in its **standard draws** (`fk.StandardDraws`), the
# numbers `ξ ∈ [-1, 1]`. `div` holds one per interior division point, shape `(n-1,)`.
# `turn` holds one per apex and level, shape `(n, 3)` for two levels: column 0 is the
# level-1 apex, columns 1–2 the two level-2 apexes. The amplitudes `k` and `f` scale them.
# A curve's draws are returned in `.draws`, and passing them back with `draws=` (without a
# key) reproduces the curve exactly.

# %%
c0 = hems[0]
print("div  :", np.round(np.asarray(c0.draws.div), 3))
print("turn :", np.asarray(c0.draws.turn).shape, np.round(np.asarray(c0.draws.turn[0]), 3), "...")
again = fk.buckling_curve(free, draws=c0.draws, points=600)
print("same curve from draws= :", bool(np.allclose(again.points, c0.points, atol=1e-12)))

# %% [markdown]
# Because the draws are standard, you can hold them fixed and change only the amplitudes.
# The same hem then goes smoothly from regular (`k = f = 0`) to irregular. This is how
# the cloth surfaces of notebook 2 make "regularity lost bit by bit from top to hem", and
# it is also what lets a fit treat the draws as latent parameters.

# %%
curves, labels = [], []
for w in (0.0, 0.5, 1.0):
    p = fk.KochParams(n=8, chord=100.0, fabric=170.0, h=0.5, e1=0.1, k=3.0 * w, f=0.5 * w)
    curves.append(fk.buckling_curve(p, draws=c0.draws, points=600).points)
    labels.append(f"k = {3.0 * w:.1f}, f = {0.5 * w:.2f}")
ax = fk.plot_curves(curves, offset=22.0)
for i, lab in enumerate(labels):
    ax.text(102, -22.0 * i, lab, va="center", fontsize="small")
ax.figure.set_size_inches(9, 3.6)
ax.set_title("the draws of key 0, with the jitter amplitudes scaled by 0, ½, 1")
ax.set_ylabel("y (cm), curves offset")
plt.show()

# %% [markdown]
# ## 1.4 The interference check (section 3.4)
#
# Random turns can make a fold lean over its neighbour. Folds alternate sides, so the ones
# that can collide are those **on the same side**, every other fold (`i` and `i + 2`). The
# paper tests the convex hull of each fold's **two crossings and three vertices** against
# its same-side neighbours' hulls, and regenerates the overlapping folds until none
# overlap. `fk.fold_interference(hulls, closed)` runs this test on the 5-point hulls that
# `fk.free_control_points` returns.
#
# To see it act, we use a large jitter: `n = 8`, `l = 100`, `L = 200`, `h = 0.9`,
# `e1 = 0`, `k = 5` cm, `f = 1.2` rad. We then look for the first key whose **first**
# draws (`fk.draw_standard(key=..., n=8)`, which are also the first try of
# `buckling_curve(params, key=...)`) give overlapping folds.

# %%
wild = fk.KochParams(n=8, chord=100.0, fabric=200.0, h=0.9, e1=0.0, k=5.0, f=1.2)


@jax.jit
def hull_check(draws):
    """Control points, 5-point hulls and the overlap flags for given draws."""
    ctrl, hulls = fk.free_control_points(wild, draws)
    return ctrl, hulls, fk.fold_interference(hulls, False)


def first_try_overlaps(seed):
    return hull_check(fk.draw_standard(key=jax.random.key(seed), n=8))[2]


bad = np.asarray(jax.jit(jax.vmap(first_try_overlaps))(jnp.arange(300)))
seed = int(np.argmax(bad.any(axis=1)))
print(f"{int(bad.any(axis=1).sum())} of 300 keys overlap on the first try; first: key {seed}")
print("overlapping folds (1 = yes):", bad[seed].astype(int))

# %%
first = fk.draw_standard(key=jax.random.key(seed), n=8)
fixed = fk.buckling_curve(wild, key=jax.random.key(seed), points=600)
print(f"buckling_curve: tries = {int(fixed.tries)}, ok = {bool(fixed.ok)}")
print("overlaps after regeneration:", np.asarray(hull_check(fixed.draws)[2]).astype(int))


def draw_hulls(ax, draws, title):
    ctrl, hulls, hit = (np.asarray(x) for x in hull_check(draws))
    for i, hp in enumerate(hulls):
        hull = shapely.MultiPoint(hp).convex_hull   # for drawing only
        ax.fill(*hull.exterior.xy, alpha=0.45 if hit[i] else 0.15,
                color="C3" if hit[i] else ("C0" if i % 2 == 0 else "C2"), lw=0)
    ax.plot(*ctrl.T, "k.-", lw=0.6, ms=3)
    ax.plot(*np.asarray(fk.bspline_curve(jnp.asarray(ctrl), 600, False)).T, "k", lw=1.4)
    ax.set_aspect("equal")
    ax.set_title(title)


fig, axes = plt.subplots(2, 1, figsize=(9, 4.4), sharex=True, layout="constrained")
draw_hulls(axes[0], first, f"key {seed}, first draws: overlapping same-side hulls in red")
draw_hulls(axes[1], fixed.draws, f"after regeneration ({int(fixed.tries)} redraw(s)): no overlap")
axes[1].set_xlabel("x (cm)")
plt.show()

# %% [markdown]
# The shaded patches are the 5-point hulls (blue: folds to `+y`, green: folds to `-y`, red:
# folds that overlap a same-side neighbour). `buckling_curve` redraws only the
# overlapping folds (their turns, and the shifts of their end points) with a key derived
# from the original one, so the result stays deterministic. It gives up with
# `fk.InterferenceError` after `max_tries` redraws.

# %% [markdown]
# ## 1.5 The B-spline (section 3.3, Fig. 5)
#
# A free curve is not the jagged polyline. The paper takes **all crossings with the line
# `l` and all vertices**, in order, as the control points of a B-spline. `fitkoch` uses a
# cubic with uniform knots: clamped for an open curve (the end knots repeat, so the spline
# starts and ends at the curve's two end crossings), periodic for a closed curve. An open
# curve with `n` folds has `4n + 1` control points (crossings plus 3 vertices per fold).
# The spline cuts the corners and no longer has exactly the length `L`. The paper calls the
# error slight and acceptable for its purpose. With these parameters the two-level polyline
# is about 1 % longer than `L`, and the spline about 7 % shorter.

# %%
ctrl = np.asarray(hems[1].control)   # the free mode's control points
spline = hems[1].points
print(f"control points: {ctrl.shape[0]} = 4n + 1 for n = {free.n}")
print(f"polyline length {float(plen(ctrl)):.2f} cm, "
      f"spline length {float(plen(spline)):.2f} cm, fabric L = 170 cm")
fig, ax = plt.subplots(figsize=(9, 2.8))
ax.plot(*ctrl.T, "o--", color="0.5", ms=3, lw=0.8, label="control polygon (vertices)")
ax.plot(*ctrl[::4].T, "ks", ms=4, label="crossings of the line l")
ax.plot(*np.asarray(spline).T, "C3", lw=1.6, label="clamped cubic B-spline")
ax.set_aspect("equal")
ax.legend(fontsize="small", ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.42))
ax.set_title("Fig. 5: B-spline on the crossings and vertices (key 1)")
ax.set_xlabel("x (cm)")
plt.show()

# %% [markdown]
# The clamped cubic basis on these `4n + 1 = 33` control points (`fk.clamped_knots`,
# `fk.bspline_basis`). There are four non-zero functions at every parameter, and the end
# functions equal 1 at the ends, which is why the spline passes through the end points.

# %%
u = np.linspace(0, 1, 400)
basis = fk.bspline_basis(u, fk.clamped_knots(33))
fig, ax = plt.subplots(figsize=(8, 2.2))
ax.plot(u, basis, lw=0.8)
ax.set_xlabel("spline parameter")
ax.set_title(f"clamped cubic B-spline basis: {basis.shape[1]} functions")
plt.show()

# %% [markdown]
# ### Closed curves: round a base circle
#
# A skirt section goes all the way round. `KochParams.round_circle(n, radius, fabric, ...)`
# makes a closed curve whose chord is the base circle's circumference `2πR`. `n` must be
# even so that the folds alternate all round. The control points are first built flat
# (`x` along the circle, `y` across it), then wrapped round the circle (`x → angle x/R`,
# `y → radius R + y`). The periodic B-spline is then built on them in the plane. A closed
# curve has `4n` control points (the end crossing is the start one).

# %%
ring = fk.KochParams.round_circle(n=12, radius=12.0, fabric=120.0, h=0.5, e1=0.1, k=0.8, f=0.4)
# generate_curve is buckling_curve's jit-compiled core without its Python-side checks (for a
# closed curve, buckling_curve also checks that no inward fold reaches the centre, which
# takes a few seconds op by op); here we read its `ok` flag ourselves.
cr = fk.generate_curve(ring, key=jax.random.key(7), points=800)
cctrl = np.asarray(cr.control)
print(f"closed curve: {cctrl.shape[0]} control points = 4n; ok = {bool(cr.ok)}, tries = {int(cr.tries)}")
th = np.linspace(0, 2 * np.pi, 200)
fig, ax = plt.subplots(figsize=(4.5, 4.5))
ax.plot(12 * np.cos(th), 12 * np.sin(th), color="0.7", lw=1, label="base circle R = 12")
ax.plot(*np.vstack([cctrl, cctrl[:1]]).T, "o--", color="0.5", ms=2.5, lw=0.7, label="control polygon")
ax.plot(*np.vstack([cr.points, cr.points[:1]]).T, "C3", lw=1.5, label="periodic cubic B-spline")
ax.set_aspect("equal")
ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.02, 0.5))
ax.set_title("closed buckling curve, n = 12 (key 7)")
plt.show()

# %% [markdown]
# **Summary.** One buckling curve is made in four steps: the division points (eqs. 7,
# 10–11), the modified Koch triangles (eqs. 3–9 and 12–13, reading `r(j) = h^(j-1)` and
# `v0` with the halves), the interference check, and the B-spline. The regular top edge is
# the sine of eq. 1 over the chord. Notebook 2 stacks such curves into curtains and skirts
# (Figs. 6–9).
