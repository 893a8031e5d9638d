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
# # 6. Uncertainty: the posterior of a fit
#
# Notebook 4 fitted hems by least squares and gave Gauss–Newton standard errors. This one
# samples the posterior of a fit instead: `fk.posterior(fit)` runs NUTS chains (BlackJAX)
# from the least-squares solution, on the same model and likelihood, and returns medians,
# 90 % intervals, upper limits for jitter that the data do not see, the fold count's
# probabilities, and split R-hat and effective sample sizes to say whether the chains mixed.
#
# Sections: posteriors against the truth on two synthetic hems (6.1), how often the
# intervals hold the truth, as measured by `benchmarks/posterior.py` (6.2), the ridge of
# `h`, `e1` and the fabric length when the fabric is not given (6.3), the fold count's
# probabilities (6.4), and a real drape test, where the data are present (6.5).
#
# This notebook runs under `nbval` on a small CPU machine, so it samples few draws (300 over
# 3 chains, 100 warm-up steps each) on 6-fold hems. The numbers that come from sampling are
# printed at 2 significant digits, or their cells are not compared and check with `assert`s.

# %%
# Parameters
DRAPE_REAL = "../../shared/drape_real"   # real drape tests (fabric_NN/*.jpg); skipped if absent
DRAPE_IMAGE = "fabric_01/Fabric_1_Sample_1_Capture_1.jpg"   # the drape sampled in 6.5
DRAPE_SCALE = 0.137                      # cm per pixel of those images

# %%
# %matplotlib inline
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt
import numpy as np

import fitkoch as fk

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "data_synthetic").is_dir())
DATA = ROOT / "data_synthetic"
MANIFEST = {e["file"]: e for e in json.loads((DATA / "manifest.json").read_text())["files"]}
SAMPLING = dict(draws=300, chains=3, warmup=100, seed=0)


def read(name):
    return fk.read_curve(DATA / "hems" / name)


def realised(e):
    """The jitter a target really has, as the fit reports it (notebook 4): sqrt(3)·rms of
    its shifts k·ξ and turns f·ξ."""
    div, turn = (np.asarray(e["standard_draws"][key]) for key in ("div", "turn"))
    return (float(np.sqrt(3 * np.mean((e["k"] * div) ** 2))),
            float(np.sqrt(3 * np.mean((e["f"] * turn) ** 2))))


def g2(x):
    """A sampled number at 2 significant digits (its last digits depend on the CPU)."""
    return f"{float(f'{x:.2g}'):g}"


# %% [markdown]
# ## 6.1 Posteriors against the truth
#
# Two 6-fold hems of `data_synthetic/`, their fabric lengths given: one with low jitter
# and 0.05 cm of noise, one with high jitter and no noise. The truth for `k` and `f` is the
# jitter each hem really has (as in notebook 4). They are fitted with `prior="fitted"` (the
# latents' scales `k` and `f` estimated with the fit), under which the posterior's intervals
# are calibrated (section 6.2); the posterior of a fit under the fits' default fixed prior
# warns `prior`, and `fitkoch fit --posterior` fits with the fitted prior unless told.

# %%
HEMS = ["open_n06_low_noise005_even_rev.csv", "open_n06_high_noise000_even.csv"]
fits, posts = {}, {}
for name in HEMS:
    fits[name] = fk.fit_hem(read(name), fabric=MANIFEST[name]["fabric"], prior="fitted")
    posts[name] = fk.posterior(fits[name], **SAMPLING)

# %% [markdown]
# The medians and 90 % intervals beside the truth (2 significant digits; the interval of a
# jitter-free hem's intervals are narrower than that, so they print as one number).

# %%
# NBVAL_IGNORE_OUTPUT
# (sampled digits: even at 2 significant digits an end may round either way on another
# CPU; the next cell checks the numbers with tolerances)
for name in HEMS:
    e, p = MANIFEST[name], posts[name]
    k_real, f_real = realised(e)
    truth = dict(h=e["h"], e1=e["e1"], k=k_real, f=f_real)
    print(name.removesuffix(".csv"), f"(n = {fits[name].n})")
    for q, t in truth.items():
        s = p.summary[q]
        kind = " (upper limit)" if q in p.upper_limits else ""
        print(f"  {q:3s} truth {g2(t):>6s}   median {g2(s['median']):>6s}   "
              f"90 % [{g2(s['lo'])}, {g2(s['hi'])}]{kind}")

# %% [markdown]
# On the noise-free hem every interval is tight about the truth. On the noisy one `h` and
# `e1` are held, but the amplitudes `k` and `f` sit above the truth: noise in the points
# adds to the fitted shifts and turns, the upward bias that `docs/benchmarks.md` reports
# for jittered hems (e.g. truth 0.385, interval 0.46–0.68).
#
# What the cell above does not compare, the next one checks: every median within 0.02
# of the truth in `h` and `e1`, and the chains mixed (split R-hat below 1.2) for the four
# quantities on both hems.

# %%
for name in HEMS:
    e, p = MANIFEST[name], posts[name]
    assert abs(p.summary["h"]["median"] - e["h"]) < 0.02, name
    assert abs(p.summary["e1"]["median"] - e["e1"]) < 0.02, name
    assert all(p.rhat[q] < 1.2 for q in ("h", "e1", "k", "f")), (name, p.rhat)
print("medians within 0.02 of the truth in h and e1; R-hat < 1.2")

# %% [markdown]
# The draws of `h` against `e1` on the noisy hem, the truth marked. With the fabric length
# given, their cloud is small: about 0.02 across in `h` and 0.01 in `e1`.

# %%
p = posts[HEMS[0]]
fig, ax = plt.subplots(figsize=(4.2, 3.6), layout="constrained")
for c in range(p.draws["h"].shape[0]):
    ax.plot(p.draws["h"][c], p.draws["e1"][c], ".", ms=2, alpha=0.6, label=f"chain {c + 1}")
ax.plot(MANIFEST[HEMS[0]]["h"], MANIFEST[HEMS[0]]["e1"], "k*", ms=10, label="truth")
ax.set_xlabel("h")
ax.set_ylabel("e1")
ax.set_title(HEMS[0].removesuffix(".csv"), fontsize="small")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# ## 6.2 Coverage: how often the 90 % intervals hold the truth
#
# One hem says little about calibration. `benchmarks/posterior.py` fits many synthetic hems
# with known truth and counts how often each 90 % interval holds it; it takes about half an
# hour on two cores, so it is not run here. Its result, quoted from `docs/benchmarks.md`
# (section "2026-12-23 (evening): the posterior calibrated on 100 hems",
# `benchmarks/posterior.py --hems 100 --draws 1000 --prior fitted`; open and closed hems,
# 6–16 folds, noise 0.05–0.3 cm, a third each jitter-free, low and high jitter, some cut or
# with stray points):
#
# | 100 hems | h | e1 | k | f |
# |---|---:|---:|---:|---:|
# | posterior (de60e65: held turns sampled, the fit's own likelihood) | **91 %** | **95 %** | **91 %** | **89 %** |
# | posterior before (3bfe3a5: held turns at 0, `f` bounded by a second run) | 87 % | 87 % | 79 % | 87 % |
# | Gauss–Newton `± 1.645·stderr`, held turns `0 ± 0` (2026-12-23) | 95 % | 93 % | 92 % | 63 % |
# | Gauss–Newton, held turns `[0, f_upper]` (2026-12-24, `--fits-only`) | 95 % | 96 % | 94 % | 95 % |
#
# The last row is the same 100 hems fitted again a day later (`benchmarks/posterior.py
# --fits-only`: the fits alone, no chains; section "2026-12-24 (third session)"), after the
# fits stopped reporting held turns as `f = 0 ± 0` and gave them a 90 % bound `f_upper`
# instead (the turns' scale that the data allow, linearised at the fit with the turns free).
#
# With 100 hems a coverage is known to about ±3 points (binomial), so all four posterior
# figures are within the 85–95 % a calibrated 90 % interval should give. They are the
# fitted prior's. Under the fits' default fixed prior (weight 0.05) the first 40 of the
# same hems gave `h` 90 %, `e1` 90 %, `k` 88 % and `f` **70 %** (against 85, 92.5, 92.5 and
# 92.5 % fitted on those 40; `--prior 0.05`, docs/benchmarks.md "eleventh session"): a
# fixed scale holds the jittered hems' turns too tight. The same numbers as bars, typed
# into the cell below from those tables.

# %%
QUANTITIES = ["h", "e1", "k", "f"]
COVERAGE = {   # docs/benchmarks.md, 2026-12-23 (percent of hems whose interval holds the truth)
    "posterior (de60e65)": [91, 95, 91, 89],
    "posterior before (3bfe3a5)": [87, 87, 79, 87],
    "Gauss–Newton, held f = 0 ± 0": [95, 93, 92, 63],
    "Gauss–Newton, held f in [0, f_upper]": [95, 96, 94, 95],
    "posterior, fits' fixed prior 0.05 (first 40)": [90, 90, 88, 70],
}
fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
width = 0.8 / len(COVERAGE)
for i, (label, values) in enumerate(COVERAGE.items()):
    ax.bar(np.arange(4) + (i - (len(COVERAGE) - 1) / 2) * width, values, width, label=label)
ax.axhspan(85, 95, color="0.85", zorder=0, label="85–95 % (calibrated, 100 hems)")
ax.set_xticks(range(4), QUANTITIES)
ax.set_ylabel("coverage of the 90 % interval (%)")
ax.set_ylim(0, 105)
ax.legend(fontsize="small", ncol=2, loc="lower left")
plt.show()

# %% [markdown]
# Two changes brought every quantity into the band (first 40 hems, `--turns held` to take
# them apart). The likelihood now counts the nearest-point residuals both ways, as the fit's
# own objective does (with only the target's points to the model, the model could run where
# the target has no points): `h` 78 -> 85 %. And turns that the fit's criterion held at zero
# are sampled at the scale the data allow, instead of being held at exactly 0: `e1` 83 ->
# 93 %, `k` 85 -> 93 % (on the 15 jittered hems whose turns were held, `e1` 73 -> 100 %, `k`
# 67 -> 87 %), and `f` gets a real bound `[0, U]` from the same chains (median `U` 0.18 rad
# where the turns are held, against 0.90 rad before). Gauss–Newton's intervals cover `h`,
# `e1` and `k` as well here. Its `f` covered 63 % while a held fit said `f = 0 ± 0`; with
# the bound `[0, f_upper]` it covers 95 %, at no chain's cost (median bound 0.24 rad where
# the turns are held). What the posterior adds is its joint draws: the ridge below.

# %% [markdown]
# ## 6.3 The ridge of h, e1 and the fabric length
#
# Notebook 4 (section 4.5) showed that without the fabric length the fit cannot tell `h`,
# `e1` and the fabric apart: a longer fabric with a different `h` and `e1` makes nearly the
# same hem. The posterior shows the same thing as a ridge. The low-jitter hem again, its
# fabric length now free:

# %%
free_fit = fk.fit_hem(read(HEMS[0]))   # (the ridge, not calibration: the default prior)
free = fk.posterior(free_fit, **SAMPLING)
print("identified:", ", ".join(free.identified))

# %% [markdown]
# The draws of `h` against `e1`, coloured by the fabric length: they lie along a line, and
# the fabric changes along it. The chains spread along the ridge slowly, so this short run
# has not mixed in `h`, `e1` and the fabric (its warnings say so).

# %%
fig, ax = plt.subplots(figsize=(4.8, 3.6), layout="constrained")
sc = ax.scatter(free.draws["h"].ravel(), free.draws["e1"].ravel(),
                c=free.draws["fabric"].ravel(), s=3, cmap="viridis")
fig.colorbar(sc, ax=ax, label="fabric length (cm)")
ax.set_xlabel("h")
ax.set_ylabel("e1")
ax.set_title("fabric free: the h–e1–fabric ridge", fontsize="small")
plt.show()

# %% [markdown]
# The combinations that the data do determine: the fold height (cm) and `(1 − e1)·h`
# (`second_level`). Their intervals are narrow, relative to their medians narrower than
# those of `h`, `e1` and the fabric. The fabric's interval is only as wide as the chains
# wandered along the ridge: they have not mixed (the warnings say so), and the hem allows
# about 224–384 cm (notebook 4, section 4.5). What the draws do show whatever the mixing
# is the ridge itself: `h`, `e1` and the fabric move together.

# %%
# NBVAL_IGNORE_OUTPUT
# (sampled digits; the assertion below checks what matters)
def relative_width(p, q):
    s = p.summary[q]
    return (s["hi"] - s["lo"]) / abs(s["median"])


for q in ("h", "e1", "fabric", "fold_height", "second_level"):
    s = free.summary[q]
    print(f"{q:13s} median {g2(s['median']):>7s}   90 % [{g2(s['lo'])}, {g2(s['hi'])}]   "
          f"width/median {relative_width(free, q):.2f}")
for a, b in (("h", "e1"), ("fabric", "e1"), ("fabric", "h")):
    r_ab = np.corrcoef(free.draws[a].ravel(), free.draws[b].ravel())[0, 1]
    print(f"correlation of {a} and {b} over the draws: {r_ab:.2f}")
print("warnings:", *free.warnings, sep="\n  ")

# %%
assert {"fold_height", "second_level"} <= set(free.identified)
assert not {"h", "e1", "fabric"} & set(free.identified)
assert max(relative_width(free, q) for q in ("fold_height", "second_level")) < 0.05
assert min(relative_width(free, q) for q in ("h", "e1")) > 0.05
ridge = [abs(np.corrcoef(free.draws[a].ravel(), free.draws[b].ravel())[0, 1])
         for a, b in (("h", "e1"), ("fabric", "e1"), ("fabric", "h"))]
assert min(ridge) > 0.8
print("fold height and (1 − e1)·h: relative widths under 5 %; h, e1: over 5 %; "
      "h, e1 and the fabric move together (correlations over 0.8)")

# %% [markdown]
# ## 6.4 The fold count's probabilities
#
# The fold count is an integer, so it is not sampled: its probabilities come from the
# search's criterion, `exp(−BIC/2)` normalised (`fk.fold_probabilities`). On a clean
# synthetic hem they are decisive — the other counts are hundreds of orders of magnitude
# less probable — so the bars are drawn on a logarithmic axis, as log10 of the probability.

# %%
probs = posts[HEMS[0]].n_probabilities
ns = sorted(probs)
logp = [max(np.log10(probs[m]), -400) if probs[m] > 0 else -400 for m in ns]
fig, ax = plt.subplots(figsize=(6, 2.8), layout="constrained")
ax.bar(ns, logp, color=["C3" if m == fits[HEMS[0]].n else "C0" for m in ns])
ax.set_xlabel("fold count n")
ax.set_ylabel("log10 probability")
ax.set_title(f"{HEMS[0].removesuffix('.csv')}: P(n = {fits[HEMS[0]].n}) = "
             f"{probs[fits[HEMS[0]].n]:.2f}", fontsize="small")
plt.show()

# %% [markdown]
# ## 6.5 A real drape test
#
# Where the real drape tests are present (`DRAPE_REAL`), one photograph is fitted
# (`fk.fit_image`, as in notebook 5) and its posterior sampled, even shorter. Only numbers
# and the outline are shown, not the image; the cells' outputs exist only where the data
# do, and nbval does not compare them.
#
# Two things to say plainly. A real drape's chains do not mix: from one start they drift
# apart into different latent configurations (split R-hat well above 1.05: 1.1–3.0 over 45
# samples in `docs/benchmarks.md`, measured before the held turns were sampled; on this
# drape, after, still up to about 2), so its intervals pool what the chains visited near
# the mode, not the whole posterior. And they do not describe the cloth: a second drape of
# the same specimen falls inside the first one's 90 % fold-height interval in only 19 % of
# 31 pairs (Gauss–Newton 61 %; `docs/benchmarks.md`, "the posterior on repeated drapes",
# the posterior of before).

# %%
# NBVAL_IGNORE_OUTPUT
image = Path(DRAPE_REAL) / DRAPE_IMAGE
if image.is_file():
    drape = fk.fit_image(image, scale=DRAPE_SCALE, prior="fitted")
    real = fk.posterior(drape.result, draws=100, chains=2, warmup=50, seed=0)
    print(f"{image.name}: n = {drape.result.n}")
    for q in ("fold_height", "second_level", "k", "f", "excess_cv", "radius"):
        s = real.summary[q]
        print(f"  {q:13s} median {g2(s['median']):>7s}   90 % [{g2(s['lo'])}, {g2(s['hi'])}]"
              f"   R-hat {real.rhat[q]:.2f}")
    print("warnings:", *real.warnings, sep="\n  ")
    fig, ax = plt.subplots(figsize=(4, 4), layout="constrained")
    ax.plot(*np.asarray(drape.result.curve).T, "C3", lw=1)
    ax.set_aspect("equal")
    ax.set_title(f"fitted outline, n = {drape.result.n} (cm)", fontsize="small")
    plt.show()
else:
    print(f"{image}: not found; section skipped")

# %% [markdown]
# Summary: on synthetic hems the posterior's medians sit on the truth and its 90 % intervals
# hold it in 89–95 % of 100 hems (`h`, `e1`, `k`, `f`); without the fabric length only the fold
# height and `(1 − e1)·h` are measured; the fold count is chosen by the criterion, not
# sampled; and on real drapes the chains do not mix and the intervals describe one drape's
# outline, not the cloth.
