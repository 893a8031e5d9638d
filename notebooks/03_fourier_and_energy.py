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
# # 3. Eq. 1 and eq. 2 against the modified Koch curve (section 2.2)
#
# Before building its own model, the paper reviews two older descriptions of a buckled
# section of cloth:
#
# * **eq. 1**, the buckling curve as a Fourier sine series over the chord,
#   `y = Σ_k a_k·sin(kπx/l)`, where `k` counts half-waves and `a_k` are their amplitudes;
# * **eq. 2**, the buckling energy `B(n)` of `n` folds, which is meant to say how many folds
#   a cloth of given stiffness makes.
#
# The paper then sets both aside. Sines alone, it says, did not represent well how
# self-weight and bending stiffness deform the folds (its ref. 6). Stiffness and weight
# predict the folds of the top edge to some extent, but lower down the deformation energy
# spreads in many directions, and the hem's shape cannot be determined from the set-up, so
# it turns to curves with a controlled random part: the modified Koch curve. This notebook
# puts eq. 1 and eq. 2 next to the Koch curves of notebook 1.
# How many sines does a Koch hem take, and what can no sum of sines do? What does eq. 2
# predict, in both of its readings, and how does that compare with the fold counts fitted
# to generated hems?
#
# **How the project reads the equations** (`docs/model.md`). The OCR prints `L` in eq. 1's sine,
# but over the chord `[0, l]` the sine must vanish at `x = l`, so the sines are read as
# `sin(kπx/l)`. For eq. 2 the OCR gives `B = (π²EI/L²)·(n² + βL²/(π⁴EI))`, which only grows
# with `n`. The classical strut on an elastic foundation it comes from is
# `B = (π²EI/L²)·(n² + βL⁴/(π⁴EI·n²))`, minimised at `n* = (L/π)·(β/EI)^(1/4)`. Both
# readings are shown in section 3.4.
#
# The tools used here, all in `fitkoch`:
#
# | function | what it does |
# |---|---|
# | `fk.sine_spectrum(points, K)` | `b_k = (2/l)·∫ y·sin(kπx/l) dx` along the curve, `k = 1..K` |
# | `fk.fourier_fit(points, K)` | least-squares fit of eq. 1 with `K` terms: amplitudes, rms |
# | `fk.fourier_rms(points, K)` | the rms of the fits with `1, 2, ..., K` terms, in one go |
# | `fk.overhang(points)` | the fraction of the curve's length on which it runs back (`Δx < 0`) |
# | `fk.buckling_energy`, `fk.preferred_folds` | eq. 2 in both readings, and `n*` |
# | `fk.preferred_ratio(n, L)` | eq. 2 read backwards: the `β/EI` whose `n*` is `n` |

# %%
# %matplotlib inline
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import fitkoch as fk

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

N, CHORD = 8, 100.0        # the hems of this notebook: 8 folds over 100 cm
POINTS = 2000              # samples per hem, evenly spaced by arc length
TERMS = 96                 # sines fitted, up to 12 per fold


def hem(fabric=150.0, h=0.5, e1=0.1, k=0.0, f=0.0, *, n=N, seed=0, draws=None, points=POINTS):
    """A free-mode hem sampled evenly by arc length (so that fits weigh it by length)."""
    p = fk.KochParams(n=n, chord=CHORD, fabric=fabric, h=h, e1=e1, k=k, f=f)
    key = None if draws is not None or (k == 0 and f == 0) else jax.random.key(seed)
    return fk.buckling_curve(p, key=key, draws=draws, points=points, arclength=True)


kk = np.arange(1, TERMS + 1)   # the sine index k of eq. 1
MARKS = ("o", "s", "^", "v")   # spectra are drawn as points: neighbouring b_k differ by decades

# %% [markdown]
# ## 3.1 The sine spectrum of a Koch hem
#
# `fk.sine_spectrum` projects a hem on the sines of eq. 1. For a curve that is the graph of a
# function `y(x)`, these projections are its Fourier sine coefficients, i.e. the amplitudes
# `a_k` that make eq. 1 reproduce it. The sine top edge of notebook 1 (`fk.sine_curve`, the
# one-term case `y = a·sin(nπx/l)`) has a single peak, at `k = n`:

# %%
top = fk.sine_curve(N, jnp.asarray(CHORD), jnp.asarray(150.0), POINTS)
b_top = np.asarray(fk.sine_spectrum(top, TERMS))
print(f"sine top edge, n = {N}, L = 150: peak at k = {int(np.argmax(abs(b_top))) + 1}, "
      f"b_n = {b_top[N - 1]:.4f} cm = a = {float(fk.sine_amplitude(N, CHORD, 150.0)):.4f} cm; "
      f"largest other |b_k| = {np.abs(np.delete(b_top, N - 1)).max():.1e} cm")

# %% [markdown]
# A regular Koch hem (no jitter, `k = f = 0`) with the same 8 folds and 150 cm of fabric
# has its peak at `k = n = 8` too, but the peak is not alone. Each fold is a rounded triangle
# rather than a half-sine, and the folds alternate sides, so the shape repeats with
# `y(x + l/n) = -y(x)`. That leaves the **odd multiples** `3n, 5n, ...` as harmonics. The
# even multiples, and the `k` that are not multiples of `n`, come only from the clamped
# ends of the B-spline, where the first and last folds differ from the others.
#
# Below, on a log scale: on the left `h` varies at `e1 = 0.1`, on the right `e1` varies at
# `h = 0.5`. A larger `h` makes the level-2 triangles taller, which gives flat-topped,
# steep-sided folds, nearer a square wave, and stronger harmonics. A larger `e1` takes back more of every displacement, so the folds are
# lower and every `b_k` shrinks.

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2), sharey=True, layout="constrained")
rows = []
for ax, (name, values) in zip(axes, (("h", (0.3, 0.5, 0.7, 0.9)), ("e1", (0.0, 0.3, 0.6)))):
    for v in values:
        kw = {"h": 0.5, "e1": 0.1} | {name: v}
        b = np.asarray(fk.sine_spectrum(hem(**kw).points, TERMS))
        ax.semilogy(kk, np.abs(b), MARKS[len(rows) % 4], ms=3, label=f"{name} = {v}")
        rows.append((kw["h"], kw["e1"], b))
    ax.semilogy(kk, np.abs(b_top), "k+", ms=6, label="sine top edge")
    for m in range(1, TERMS // N + 1):
        ax.axvline(m * N, color="0.85", lw=0.6, zorder=0)
    ax.set_xlabel("k (half-waves over the chord)")
    ax.set_title(f"regular Koch hem, n = {N}, L = 150: {name} varies")
    ax.legend(fontsize="small", ncol=2)
axes[0].set_ylabel("|b_k| (cm)")
axes[0].set_ylim(1e-5, 20)
plt.show()

print(" h    e1    b_n (cm)  b_3n/b_n  b_5n/b_n  share of Σb² at k = n")
for h, e1, b in rows:
    print(f"{h:.1f}  {e1:.1f}  {b[N - 1]:8.4f}  {b[3 * N - 1] / b[N - 1]:8.4f}  "
          f"{b[5 * N - 1] / b[N - 1]:8.4f}  {b[N - 1] ** 2 / np.sum(b**2):.5f}")

# %% [markdown]
# So a regular Koch hem is close to the one-term sine: 93 % (`h = 0.9`) to 99.9 %
# (`e1 = 0.6`) of its `Σ b_k²` is at `k = n`, and the third harmonic is 3–23 % of the
# fundamental. `b_3n` is positive throughout. A fold whose harmonics have that sign is
# fuller than a half-sine, with steeper walls and a broader crest, which tends towards a
# square wave. A peaked, triangular fold would give a negative `b_3n`. The level-2 triangles
# bulge outward on the legs of the first one, so they make the fold fuller, and the more so
# the larger `h`.
#
# **Jitter spreads the spectrum.** The fold-size jitter `k` (eqs. 10–11) makes folds of
# unequal width, and the turns `f` (eqs. 12–13) lean them. Both move power from `k = n` into
# its neighbours, the sidebands of a modulated wave. Below, one set of standard draws
# (key 0) is scaled from no jitter up to `k = 3 cm`, `f = 0.6 rad`, so that only the
# amplitudes change (notebook 1, section 1.3).

# %%
draws = hem(k=3.0, f=0.6, seed=0).draws
fig, ax = plt.subplots(figsize=(8, 3))
for i, w in enumerate((0.0, 0.5, 1.0)):
    b = np.asarray(fk.sine_spectrum(hem(k=3.0 * w, f=0.6 * w, draws=draws).points, TERMS))
    share = b[N - 1] ** 2 / np.sum(b**2)
    ax.semilogy(kk, np.abs(b), MARKS[i], ms=3,
                label=f"k = {3 * w:.1f}, f = {0.6 * w:.1f}: {100 * share:.1f} % of Σb² at k = n")
ax.set_xlabel("k")
ax.set_ylabel("|b_k| (cm)")
ax.set_ylim(1e-4, 20)
ax.set_title(f"jitter spreads the spectrum (n = {N}, L = 150, h = 0.5, e1 = 0.1, key 0)")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# ## 3.2 How many sines does a Koch hem take?
#
# `fk.fourier_fit(points, K)` fits eq. 1 with `K` terms to a hem's points by least squares,
# minimising the vertical residuals `y_i - Σ a_k·sin(kπx_i/l)`. The points are evenly spaced
# by arc length, so every centimetre of the curve counts alike. `fk.fourier_rms(points, K)`
# gives the rms residual of every fit with `1..K` terms at once (the fits are nested, so one
# QR factorisation serves them all).
#
# Six hems, with 8 folds over 100 cm each:
#
# * **regular** and **jittered** (`L = 150`, `h = 0.5`, `e1 = 0.2`, as in the test suite);
# * **steep**: more fabric and jitter (`L = 170`, `k = 3`, `f = 0.5`), with walls that are
#   nearly vertical but do not fold back;
# * three hems whose folds **fold back** over their own base: `L = 200` with `h = 0.7` and
#   little stiffness, `h = 0.9` with none, and `h = 0.7` with turns `f = 0.5`.
#
# A match is taken to be an rms of 0.1 cm, about the noise of the synthetic targets in
# `data_synthetic/`. A looser 0.5 cm is shown as well.

# %%
cases = {
    "regular": dict(fabric=150.0, h=0.5, e1=0.2),
    "jittered": dict(fabric=150.0, h=0.5, e1=0.2, k=2.5, f=0.35),
    "steep": dict(fabric=170.0, h=0.5, e1=0.1, k=3.0, f=0.5),
    "folds back, h 0.7": dict(fabric=200.0, h=0.7, e1=0.05),
    "folds back, h 0.9": dict(fabric=200.0, h=0.9, e1=0.0),
    "folds back, turned": dict(fabric=200.0, h=0.7, e1=0.0, k=2.0, f=0.5),
}
hems = {name: hem(**kw).points for name, kw in cases.items()}
rms = {name: np.asarray(fk.fourier_rms(p, TERMS)) for name, p in hems.items()}


def terms_needed(r, tol):
    """The fewest terms whose fit has rms < tol (None: not within TERMS)."""
    return int(np.argmax(r < tol)) + 1 if np.any(r < tol) else None


print(f"{'hem':20s} overhang  rms(K=n)  rms(K=4n)  rms(K={TERMS})  K for 0.5 cm  K for 0.1 cm")
for name, r in rms.items():
    print(f"{name:20s} {float(fk.overhang(hems[name])):8.3f}  {r[N - 1]:8.3f}  {r[4 * N - 1]:9.3f}  "
          f"{r[-1]:10.3f}  {str(terms_needed(r, 0.5)):>12s}  {str(terms_needed(r, 0.1)):>12s}")

fig, ax = plt.subplots(figsize=(8, 3.2))
for name, r in rms.items():
    ax.semilogy(kk, r, lw=1.2, ls="-" if float(fk.overhang(hems[name])) == 0 else "--", label=name)
for tol in (0.5, 0.1):
    ax.axhline(tol, color="0.5", lw=0.8, ls=":")
ax.set_xlabel("K (sines in the fit)")
ax.set_ylabel("rms residual (cm)")
ax.set_title("least-squares fits of eq. 1 to Koch hems (dashed: hems that fold back)")
ax.legend(fontsize="small", ncol=2)
plt.show()

# %% [markdown]
# The rms stays flat until `K = n`: fewer than `n` sines cannot make `n` half-waves. At `K = n`
# it drops. Folds that do not fold back then need a few multiples of `n`: the regular hem
# matches to 0.1 cm at `K = 3n = 24` (one fundamental and one harmonic), the jittered hem
# takes more than `4n`, and the steep hem, whose walls stand nearly upright, still misses
# 0.1 cm at `K = 12n`. A few sines describe a gently buckled cloth. A softly folded,
# irregular hem costs many, with one amplitude per term, none of which has a meaning the
# designer can steer. The Koch curve has five such knobs (`n`, `L`, `h`, `e1`, and the
# jitter `k`, `f`).
#
# For the hems that fold back, the rms **stalls** at 1.5–4 cm, and more sines lower it
# only slowly. This is not a question of terms: a sum of sines is a function `y(x)`, and
# it has one value at each `x`.
#
# ## 3.3 What the Koch model captures that a few sines do not: overhanging folds
#
# Below, the jittered hem with its fits of `n`, `2n` and `4n` sines, and a hem that folds back
# with the fit of all 96. Where the fold leans over its base, the curve passes the same `x`
# three times, and the sines can only run through the middle.

# %%
x_dense = jnp.linspace(0.0, CHORD, 1500)
fig, axes = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True, layout="constrained")
p = hems["jittered"]
axes[0].plot(*np.asarray(p).T, "k", lw=2.2, label="Koch hem (jittered)")
for terms in (N, 2 * N, 4 * N):
    fit = fk.fourier_fit(p, terms)
    axes[0].plot(x_dense, fk.fourier_curve(fit.amplitudes, fit.chord, x_dense), lw=1,
                 label=f"eq. 1, K = {terms}: rms {float(fit.rms):.2f} cm")
p = hems["folds back, h 0.9"]
fit = fk.fourier_fit(p, TERMS)
axes[1].plot(*np.asarray(p).T, "k", lw=2.2,
             label=f"Koch hem, h = 0.9, e1 = 0: overhang {float(fk.overhang(p)):.2f}")
axes[1].plot(x_dense, fk.fourier_curve(fit.amplitudes, fit.chord, x_dense), "C3", lw=1,
             label=f"eq. 1, K = {TERMS}: rms {float(fit.rms):.2f} cm")
for ax in axes:
    ax.set_aspect("equal")
    ax.set_ylabel("y (cm)")
    ax.legend(fontsize="small", loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2,
              frameon=False)
axes[1].set_xlabel("x (cm)")
plt.show()

# %% [markdown]
# **When does a Koch hem fold back?** In free mode each fold's B-spline is built on the
# crossings and three vertices, `(0, 0) → q₁ → p₁ → q₂ → (s, 0)`. The first leg runs back
# (the level-2 apex `q₁` lies behind the crossing) when `c·v > s/2`, where `v = (1 - e1)·v0`
# is the level-1 height and `c = (1 - e1)·h` the level-2 ratio. With `v0 = ½·sqrt(L_i² - s²)`
# and `L_i/s = L/l` this reads
#
# `(1 - e1)²·h·sqrt((L/l)² - 1) > 1`.
#
# A cubic B-spline's `x` changes direction no more often than its control polygon's does
# (it diminishes variation), so the smoothed hem folds back somewhat later than this line
# says. The maps below give the fraction of each regular hem's length that runs back
# (`fk.overhang`), over `h` and `e1`, for three amounts of fabric. The white line is the
# control-polygon condition above.

# %%
h_grid = np.linspace(0.3, 0.95, 14)
e1_grid = np.linspace(0.0, 0.5, 11)
H, E1 = (a.ravel() for a in np.meshgrid(h_grid, e1_grid, indexing="ij"))


@jax.jit
def overhang_map(fabric, h, e1):
    def one(h, e1):
        p = fk.KochParams(n=N, chord=CHORD, fabric=fabric, h=h, e1=e1)
        return fk.overhang(fk.generate_curve(p, points=1000).points)

    return jax.vmap(one)(h, e1)


fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True, layout="constrained")
for ax, ratio in zip(axes, (1.5, 2.0, 2.5)):
    ov = np.asarray(overhang_map(ratio * CHORD, jnp.asarray(H), jnp.asarray(E1)))
    im = ax.pcolormesh(h_grid, e1_grid, ov.reshape(len(h_grid), -1).T, vmin=0, vmax=0.4,
                       cmap="viridis", shading="nearest")
    e1_line = 1 - np.sqrt(1 / (h_grid * np.sqrt(ratio**2 - 1)))   # (1-e1)²·h·sqrt(r²-1) = 1
    ax.plot(h_grid, e1_line, "w-", lw=1.2)
    ax.set_ylim(e1_grid[0] - 0.025, e1_grid[-1] + 0.025)
    ax.set_xlabel("h")
    ax.set_title(f"L/l = {ratio}")
axes[0].set_ylabel("e1")
fig.colorbar(im, ax=axes, label="overhang (fraction of length)")
plt.show()

# %% [markdown]
# With `L/l = 1.5`, only `h` near 1 and no stiffness make a fold lean over. With twice the
# chord in fabric, any `h` above about 0.6 does at small `e1`. Stiff cloth (`e1` large) never
# folds back: the recovery takes back the level-1 and the level-2 heights alike. The turns
# `f` add overhang of their own by leaning whole folds (the "turned" hem of section 3.2).
# Eq. 1 has no way to produce these shapes, whereas the Koch model makes them from the same
# few knobs as its gentle folds.

# %% [markdown]
# ## 3.4 Eq. 2 in both readings
#
# `fk.buckling_energy(n, L, EI, beta, reading=...)` gives `B(n)` for `n` half-waves on the
# fabric length `L`, with `EI` the bending rigidity and `β` the self-weight (foundation)
# term. In the **classical** reading, bending (`n²`) and the foundation (`1/n²`) pull in
# opposite directions, and `B` has its minimum at `n* = (L/π)·(β/EI)^(1/4)`. The **OCR**
# reading has the same `n²` term and a constant in place of the `1/n²` one, so it grows with
# `n` and would always choose the fewest folds. Below, `L = 150 cm` and `EI = 1`, and the
# units only need to be consistent: `n*` depends on `β/EI` (cm⁻⁴) alone.
#
# The classical curves are scaled by their minimum; the dots mark the whole number of
# folds with the least energy (`fk.preferred_folds(..., integer=True)`).

# %%
L, EI = 150.0, 1.0
ns = np.linspace(1, 24, 400)
n_int = np.arange(1, 25)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2), layout="constrained")
for i, beta in enumerate((1e-5, 1e-4, 1e-3, 1e-2)):
    b = np.asarray(fk.buckling_energy(jnp.asarray(ns), L, EI, beta))
    star = float(fk.preferred_folds(L, EI, beta))
    best = int(fk.preferred_folds(L, EI, beta, integer=True))
    b_min = float(fk.buckling_energy(star, L, EI, beta))
    axes[0].plot(ns, b / b_min, color=f"C{i}", label=f"β = {beta:g}: n* = {star:.2f}")
    axes[0].plot(best, float(fk.buckling_energy(best, L, EI, beta)) / b_min, "o", color=f"C{i}")
    ocr = np.asarray(fk.buckling_energy(jnp.asarray(n_int), L, EI, beta, reading="ocr"))
    axes[1].semilogy(n_int, ocr, ".-", color=f"C{i}", label=f"β = {beta:g}")
axes[0].set_ylim(0.8, 4)
axes[0].set_title("classical: B(n) / B(n*), EI = 1, L = 150")
axes[1].set_title("as printed (OCR): B(n), EI = 1, L = 150")
for ax in axes:
    ax.set_xlabel("n (folds)")
    ax.legend(fontsize="small")
axes[0].set_ylabel("B / B(n*)")
axes[1].set_ylabel("B")
plt.show()

# %% [markdown]
# As printed, `B(n)` is lowest at `n = 1` for every `β`. The `β` term only shifts the curve
# up: it is `βL²/(π⁴EI)` times the prefactor, the same for all `n`. That reading cannot
# choose a fold count, which is why `docs/model.md` takes the classical one to predict `n`. The
# classical minimum is shallow. Near `n*`, one fold more or fewer costs a few per cent of
# `B`, which fits a cloth that makes 7 or 9 folds where 8 are "preferred".
#
# **`n*` over ranges of `EI` and `β`.** Since `n* = (L/π)·(β/EI)^(1/4)`, the lines of
# equal `n*` in the `(log EI, log β)` plane are parallel lines of slope 1. A thousand-fold
# change of both together leaves `n*` as it is, and a 16-fold rise of `β/EI` doubles it.
# For a given cloth, `n*` grows in proportion to the fabric length `L`.

# %%
EI_grid = np.logspace(-2, 1, 61)
beta_grid = np.logspace(-6, 0, 61)
EIg, Bg = np.meshgrid(EI_grid, beta_grid)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), layout="constrained")
star = np.asarray(fk.preferred_folds(L, jnp.asarray(EIg), jnp.asarray(Bg)))
cs = axes[0].contourf(EI_grid, beta_grid, star, levels=[0, 1, 2, 4, 8, 12, 16, 24, 32, 64],
                      cmap="viridis")
axes[0].contour(EI_grid, beta_grid, star, levels=[8], colors="w", linewidths=1.2)
axes[0].set_xscale("log")
axes[0].set_yscale("log")
axes[0].set_xlabel("EI")
axes[0].set_ylabel("β")
axes[0].set_title("classical n*, L = 150 (white: n* = 8)")
fig.colorbar(cs, ax=axes[0], label="n*")
ratio = np.logspace(-7, -1, 400)
for i, length in enumerate((100.0, 150.0, 200.0)):
    axes[1].semilogx(ratio, np.asarray(fk.preferred_folds(length, 1.0, jnp.asarray(ratio))),
                     color=f"C{i}", lw=0.8)
    axes[1].semilogx(ratio, np.asarray(fk.preferred_folds(length, 1.0, jnp.asarray(ratio),
                                                          integer=True)),
                     color=f"C{i}", drawstyle="steps-mid", label=f"L = {length:g}")
axes[1].set_xlabel("β/EI (cm⁻⁴)")
axes[1].set_ylabel("folds")
axes[1].set_ylim(0, 30)
axes[1].set_title("n* (thin) and the best whole n (steps)")
axes[1].legend(fontsize="small")
plt.show()

# %% [markdown]
# ## 3.5 Fold counts fitted on generated hems, next to eq. 2
#
# The Koch model takes the fold count `n` as an input, and eq. 2 predicts it from the
# material. To meet the two, we fit the Koch model to generated hems and read the fitted `n`
# through eq. 2 backwards. `fk.preferred_ratio(n, L) = (πn/L)⁴` is the stiffness ratio
# `β/EI` at which `n` folds are preferred.
#
# The fits use `fitkoch._fit.fit_hem` (the fitting module, still in progress), with the
# fabric length known and the fold count chosen by BIC over `n = 5..11`. There are three
# hems, with 6, 8 and 10 folds, each with jitter (`k` at 15 % of its limit, `f = 0.3`).
# They are noise-free and evenly sampled, so 128 samples are enough and the nearest-point
# polish that noisy targets need is skipped (`polish=False`). This cell is still the slow
# one of the notebook, because the batched fold search and each fold count's full fit are
# compiled on first use.

# %%
from fitkoch import _fit

targets = [(6, 140.0, 1), (8, 150.0, 2), (10, 165.0, 3)]   # (n, L, key)
print(" n    L      fitted n  rms (cm)  h     e1    β/EI at which eq. 2 prefers the fitted n")
for n, fabric, seed in targets:
    c = hem(fabric=fabric, h=0.5, e1=0.2, k=0.15 * CHORD / (2 * n), f=0.3, n=n, seed=seed,
            points=400)
    res = _fit.fit_hem(np.asarray(c.points), fabric=fabric, n_range=(5, 11), samples=128,
                       polish=False)
    ratio = float(fk.preferred_ratio(res.n, fabric))
    print(f"{n:2d}  {fabric:6.1f}  {res.n:8d}  {res.rms:8.2f}  {res.h:.2f}  {res.e1:.2f}"
          f"  {ratio:24.3e}")

# %% [markdown]
# The fits recover the fold counts of the generated hems. Read through eq. 2, 6 folds on
# 140 cm of fabric and 10 on 165 cm need stiffness ratios four times apart, because `β/EI`
# scales as `(n/L)⁴`. This is an inversion, not a test: the `β/EI` is chosen so that eq. 2
# prefers the fitted `n`, and eq. 2 then "predicts" that `n` by construction (an earlier
# version of this table printed that check). Eq. 2 thus turns a fitted fold count into one
# number about the material, and nothing links it to `h`, `e1`, `k` or `f`: they describe the
# folds' shape, which eq. 2 does not have. Section 3.6 meets eq. 2 with something it could
# get wrong.
#
# **Summary.** A regular Koch hem is nearly the one-term sine of eq. 1, with a peak at
# `k = n` and a few per cent of third harmonic. Jitter spreads its spectrum, and matching a
# jittered hem to 0.1 cm takes several multiples of `n` sines. When the cloth has plenty of
# fabric and little stiffness, the Koch folds lean over their bases. No sum of sines can
# follow that, and the rms of the fit stalls at centimetres. Eq. 2 as printed cannot choose
# a fold count. In its classical reading it prefers `n* = (L/π)(β/EI)^(1/4)`, and read
# backwards it gives the `β/EI` that the fitted fold counts of generated hems would imply.

# %% [markdown]
# ## 3.6 Eq. 1 and eq. 2 on real drape tests
#
# Real drape tests (`../shared/drape_real`: top views of 30 cm specimens on an 18 cm disc,
# where present; the images are not part of this project, so these cells print numbers only
# and their outputs are not compared).
#
# **Eq. 1.** A drape test's outline is closed: eq. 1 wrapped round the centre is a Fourier
# series of the radius in the angle, `r(θ) = a_0 + Σ_k (a_k cos kθ + b_k sin kθ)`
# (`fk.polar_fourier_fit`). Against the Koch fit (`fk.fit_image`, what `fitkoch fit IMAGE`
# runs), by the distance from the outline to each curve and by the IoU: a "few sines" series
# with one harmonic per node, one with a harmonic per fold, and one with as many free
# parameters as the Koch fit (`2K + 3` against the Koch fit's h, e1, fabric, size, phase,
# centre, the folds' widths and excess shares, and the apex turns where kept).
#
# **Eq. 2.** Eq. 2 prefers `n* = (L/π)(β/EI)^(1/4)` folds. Every specimen has the same `L`
# (its 94.2 cm circumference), so the fitted fold counts give the fabrics' `β/EI` up to one
# common factor. If the foundation term `β` grows with the cloth's weight (its areal
# density `w`, known for three of the fabrics), eq. 2 predicts the bending rigidity
# `EI ∝ w·(L/πn)⁴`. That is something eq. 2 could get wrong: the drape coefficient (DC,
# measured from the outline alone) is larger for stiffer cloth, so the fabrics' order by the
# predicted `EI` should be their order by DC.

# %%
# NBVAL_IGNORE_OUTPUT
import importlib.util
from pathlib import Path

# the whole-set benchmark's own measures (the Koch fit's parameter count, Fourier rms and IoU)
spec = importlib.util.spec_from_file_location("fourier_real", Path("../benchmarks/fourier_real.py"))
fourier_real = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fourier_real)

DRAPE_REAL = Path("../../shared/drape_real")
DENSITY = {1: 0.059, 3: 0.213, 5: 0.274}   # kg/m², ../shared/drape_real/README.md
real = {}
for fabric in DENSITY:
    for path in sorted(DRAPE_REAL.glob(f"fabric_0{fabric}/Fabric_{fabric}_Sample_[12]_Capture_1.jpg")):
        real[path.name] = (fabric, fk.fit_image(path, scale=0.137))
if not real:
    print(f"{DRAPE_REAL}: not found; section skipped")
else:
    print(f"{'image':32s} {'n':>3s} {'Koch':>14s}  {'K = n/2':>14s}  {'K = n':>14s}  "
          f"{'same p':>14s}   (rms cm / IoU)")
    for name, (fabric, fit) in real.items():
        n = fit.result.n
        p = fourier_real.koch_parameters(n, fit.result.turns_fitted)
        cells = [f"{fit.result.rms:.3f} / {fit.iou:.4f}"]
        for k in (n // 2, n, (p - 3) // 2):
            four = fourier_real.fourier_figures(fit.outline, k)
            cells.append(f"{four['rms']:.3f} / {four['iou']:.4f}")
        print(f"{name:32s} {n:3d} " + "  ".join(f"{c:>14s}" for c in cells))

# %%
# NBVAL_IGNORE_OUTPUT
if real:
    print(f"{'fabric':>6s} {'w kg/m²':>8s} {'n':>4s} {'DC':>6s} {'EI (eq. 2, relative)':>21s}")
    rows = []
    for fabric, w in DENSITY.items():
        fits = [fit for f, fit in real.values() if f == fabric]
        n = float(np.median([fit.result.n for fit in fits]))
        dc = float(np.mean([fit.metrics.drape_coefficient for fit in fits]))
        rows.append((fabric, w, n, dc, w * (94.25 / (np.pi * n)) ** 4))
    ei0 = rows[0][4]
    for fabric, w, n, dc, ei in rows:
        print(f"{fabric:6d} {w:8.3f} {n:4.0f} {dc:6.3f} {ei / ei0:21.2f}")
    by_ei = [r[0] for r in sorted(rows, key=lambda r: r[4])]
    by_dc = [r[0] for r in sorted(rows, key=lambda r: r[3])]
    print("order by eq. 2's EI:", by_ei, " by DC:", by_dc,
          "-> the same" if by_ei == by_dc else "-> they differ")

# %% [markdown]
# What this shows, with the whole set measured by `benchmarks/fourier_real.py` (240 images,
# `docs/benchmarks.md`): the paper is right that a few sines do not describe a real drape —
# one harmonic per node leaves centimetre-scale misfits (median rms 0.32 cm, IoU 0.960), a
# harmonic per fold still 0.06 cm (IoU 0.992), where the Koch fit comes within 0.02 cm (IoU
# 0.998). But given as many free parameters as the Koch fit uses (about 85), the Fourier
# series fits the outline a little more closely still (median 0.015 cm, better on 85 % of the
# images): the Koch model's merit is not that it fits more closely per parameter, but that its
# parameters are the folds' own (their count, height, second level, widths, excess shares).
# Eq. 2, read with `β ∝ w`: over the whole set (mean fitted fold counts 16.7, 23.4 and 15.4
# for fabrics 1, 3 and 5) it gives the wool (fabric 5) some six times the cotton's bending
# rigidity, in line with its far higher DC, but puts the viscose (fabric 3) within 10 % of
# the cotton, whose DC is 3.6 times the viscose's: their order then hangs on a fold or two,
# and it flips between the two samples above and the whole set. So eq. 2 with a weight-borne
# foundation tells the stiff fabric from the limp ones and not the limp ones apart; with three
# fabrics, an assumption about `β` and no measured `EI`, the data cannot decide whether its
# `(β/EI)^(1/4)` law is right.
