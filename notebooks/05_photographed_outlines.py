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
# # 5. Photographed outlines: from an image to a fitted hem, drape metrics, batches
#
# A drape test (Cusick) lays a circular specimen, 30 cm across, over an 18 cm support disc
# and photographs its shadow from above; the hem seen from above is a closed curve with a
# handful of *nodes* (outward folds). A traced hem line is the open case: a dark line drawn
# over a photograph of a curtain or a skirt. This notebook takes both from image to model:
#
# 1. `fk.image_outline` — grey levels, Otsu's threshold, morphological clean-up, the largest
#    component (checked: no object, cut by the border, two comparable objects), then a
#    sub-pixel boundary (`skimage.measure.find_contours`) for a silhouette, or the skeleton's
#    longest path for a line;
# 2. `fk.fit_closed` / `fk.fit_hem` — the fits of notebook 4, with the fabric length free
#    unless it is known (a projected hem is shorter than the specimen's edge);
# 3. `fk.drape_metrics` — what a drape test measures, from the outline itself: the node
#    count, angles, amplitudes, the evenness of their spacing and the drape coefficient;
# 4. `fitkoch fit DIR/*.png --summary results.csv` — batches.
#
# Sections 5.1–5.5 run on the synthetic images of `data_synthetic/images` (drawn from
# generated hems with known truth; some rendered with pyvista from above with shading,
# noise and blur). Section 5.6 runs on real drape tests where the folder named in the next
# cell exists; those images have no licence, so nothing of them is kept in this notebook
# but numbers.

# %%
# Parameters
DRAPE_REAL = "../../shared/drape_real"   # real drape tests (fabric_NN/*.jpg); skipped if absent
DRAPE_SAMPLES = (1, 2)                   # its samples fitted here (captures 1 and 2 of each)
DRAPE_SCALE = 0.137                      # cm per pixel of those images

# %%
# %matplotlib inline
import contextlib
import csv
import io
import json
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt
import numpy as np

import fitkoch as fk
from fitkoch._cli import main as fitkoch_cli
from fitkoch._image import radius_profile

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})

ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "data_synthetic").is_dir())
IMAGES = ROOT / "data_synthetic" / "images"
MANIFEST = json.loads((IMAGES / "manifest.json").read_text())
TRUTH = {e["file"]: e for e in MANIFEST["files"]}


def truth_curve(name):
    return fk.read_curve(IMAGES / "truth" / (Path(name).stem + ".csv"))


# %% [markdown]
# ## 5.1 From an image to an outline
#
# A shaded render: the draped surface (a loft from the disc's edge down to a generated hem
# of 14 folds, 7 nodes) seen from above by pyvista with its lights on, then noise and blur.
# The cloth is not one grey, so the threshold matters; Otsu's splits the histogram between
# the cloth and the white background. The boundary is the iso-line of the grey levels at
# that threshold, so it falls between pixels.

# %%
SHADED = "silhouette_pyvista_n14_low_noise5_blur10.png"
LINE = "line_n08_low_noise6_blur10.png"
shaded = fk.read_image(IMAGES / SHADED)
outline = fk.image_outline(IMAGES / SHADED)
line_image = fk.read_image(IMAGES / LINE)
line = fk.image_outline(IMAGES / LINE)

fig, axes = plt.subplots(1, 3, figsize=(12, 4.2), layout="constrained")
axes[0].imshow(shaded, cmap="gray", vmin=0, vmax=1)
axes[0].set_title(f"{SHADED}\n(threshold {outline.threshold:.3f})", fontsize="small")
axes[1].imshow(shaded, cmap="gray", vmin=0, vmax=1)
axes[1].plot(*np.vstack([outline.points, outline.points[:1]]).T, "C0", lw=1, label="outline")
axes[1].plot(*truth_curve(SHADED).T, "C3--", lw=0.8, label="true hem")
axes[1].set_xlim(150, 230)
axes[1].set_ylim(120, 40)
axes[1].set_title("a close-up: outline and truth", fontsize="small")
axes[1].legend(fontsize="small")
axes[2].imshow(line_image, cmap="gray", vmin=0, vmax=1)
axes[2].plot(*line.points.T, "C1", lw=0.8, label="traced path")
axes[2].set_title(f"{LINE}: {line.kind}, {len(line.points)} pixels in order", fontsize="small")
axes[2].legend(fontsize="small")
for ax in axes:
    ax.set_axis_off()
plt.show()

# %% [markdown]
# How far each outline lies from the hem it was drawn from (pixels), for every good image
# of the set. Silhouettes stay within a fifth of a pixel through noise, blur, JPEG and
# shading; a traced line is a skeleton of whole pixels, so it lies about a quarter of a pixel
# off on average.

# %%
print(f"{'image':46s} {'kind':10s} {'median px':>9s} {'max px':>7s}  nodes (truth)")
for name, e in TRUTH.items():
    o = fk.image_outline(IMAGES / name)
    d = fk.polyline_distance(o.points, truth_curve(name), closed=o.closed)
    nodes = fk.drape_metrics(o.points).nodes if o.closed else "-"
    print(f"{name:46s} {o.kind:10s} {np.median(d):9.3f} {d.max():7.3f}  {nodes} ({e['nodes']})")

# %% [markdown]
# ## 5.2 When there is no outline to fit
#
# An image that cannot give one outline is an error that says why, not a fit of something
# else: the command line prints it on the image's own line (and the others still run).

# %%
for e in MANIFEST["bad"]:
    try:
        fk.image_outline(IMAGES / e["file"])
        print(f"{e['file']:24s} no error?!")
    except fk.ImageError as err:
        print(f"{e['file']:24s} {str(err).split(': ', 1)[1]}")

# %% [markdown]
# ## 5.3 The fit, with and without the fabric length
#
# The shaded render fitted twice: with the fabric length free (as for a photograph, where
# the specimen's edge is not the projected hem's length) and with it given (94.25 cm, the
# circumference of a 30 cm specimen). With the fabric free, the fabric length, `e1` and `h`
# trade off (notebook 4, section 4.5); the fit says so (`unidentified`) and reports what stays
# identified: the fold height `(1 − e1)·½·sqrt(L² − l²)/n` and the level-2 ratio `(1 − e1)·h`.

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
e = TRUTH[SHADED]
s = e["scale_cm_per_px"]
m = fk.drape_metrics(outline.points, scale=s)
search = fk.image_fold_range(m.nodes)
free = fk.fit_closed(outline.points * s, ordered=True, n_range=search)
given = fk.fit_closed(outline.points * s, ordered=True, n_range=search, fabric=e["fabric"])
base = 2 * np.pi * e["radius"]
true_height = (1 - e["e1"]) * 0.5 * np.sqrt(e["fabric"] ** 2 - base**2) / e["n"]

print(f"{'':14s} {'n':>3s} {'h':>6s} {'e1':>6s} {'fabric':>7s} {'fold height':>11s} "
      f"{'(1-e1)h':>8s} {'k':>5s} {'f':>5s} {'rms cm':>7s} {'IoU':>6s}  unidentified")
print(f"{'truth':14s} {e['n']:3d} {e['h']:6.3f} {e['e1']:6.3f} {e['fabric']:7.2f} "
      f"{true_height:11.3f} {(1 - e['e1']) * e['h']:8.3f}")
for label, r in (("fabric free", free), ("fabric given", given)):
    iou = fk.outline_iou(np.asarray(r.curve) / s, outline.mask)
    print(f"{label:14s} {r.n:3d} {r.h:6.3f} {r.e1:6.3f} {r.fabric:7.2f} {r.fold_height:11.3f} "
          f"{r.second_level:8.3f} {r.k:5.2f} {r.f:5.2f} {r.rms:7.3f} {iou:6.4f}  "
          f"{', '.join(r.unidentified) or '-'}")
    assert r.n == e["n"] and iou > 0.99 and abs(r.fold_height - true_height) < 0.1
assert abs(given.h - e["h"]) < 0.05 and abs(given.e1 - e["e1"]) < 0.05

# %%
fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
ax.imshow(shaded, cmap="gray", vmin=0, vmax=1)
ax.plot(*np.asarray(free.curve).T / s, "C3--", lw=1.2, label=f"fit, fabric free (n = {free.n})")
ax.plot(*np.vstack([outline.points, outline.points[:1]]).T, "C0", lw=0.8, label="outline")
ax.legend(fontsize="small", loc="lower right")
ax.set_axis_off()
plt.show()

# %% [markdown]
# ## 5.4 Drape metrics from the outline
#
# The radius about the outline's centroid, angle by angle (the largest radius in each
# degree: the shadow's edge). Nodes are its peaks that rise above both neighbouring troughs
# by at least a fifth of the largest such rise and by 1 % of the mean radius; a node's
# amplitude is its radius less the mean of its two troughs; the evenness of the nodes is
# the coefficient of variation of the angles between neighbours (0: even). The drape
# coefficient needs the scale: `DC = (A_shadow − A_disc) / (A_specimen − A_disc)`.

# %%
ang, prof, _ = radius_profile(outline.points)
fig, ax = plt.subplots(figsize=(9, 3), layout="constrained")
ax.plot(np.degrees(ang), prof * s, "C0", lw=1)
peaks = np.searchsorted(np.degrees(ang), m.node_angles)
ax.plot(m.node_angles, prof[np.minimum(peaks, prof.size - 1)] * s, "C3v", ms=6, label="nodes")
ax.set_xlabel("angle (degrees, counter-clockwise as displayed)")
ax.set_ylabel("radius (cm)")
ax.legend(fontsize="small")
plt.show()
truth_m = fk.drape_metrics(truth_curve(SHADED), scale=s)
print(f"outline: {m.nodes} nodes, spacing CV {m.node_spacing_cv:.3f}, mean amplitude "
      f"{np.mean(m.node_amplitudes):.2f} cm, DC {m.drape_coefficient:.3f}")
print(f"truth:   {truth_m.nodes} nodes, spacing CV {truth_m.node_spacing_cv:.3f}, mean amplitude "
      f"{np.mean(truth_m.node_amplitudes):.2f} cm, DC {truth_m.drape_coefficient:.3f}")

# %% [markdown]
# ## 5.5 A batch through the command line
#
# `fitkoch fit DIR/*.png --scale S --summary results.csv` fits the images side by side in
# worker processes, one per CPU (`--jobs`; within a worker, compiled code is shared between
# images of similar size), and writes a table: one row per
# image and one per folder with the means. Here four synthetic silhouettes (the time column
# is left out of the print, since it differs from run to run).

# %%
# NBVAL_IGNORE_OUTPUT
# (fitted digits differ between CPUs in the last places; the assertions at the end
# check what is meaningful, with tolerances)
batch = ["silhouette_raster_n10_low_clean.png", "silhouette_raster_n12_high_noise6_blur10.jpg",
         "silhouette_raster_n16_low_noise8_blur15.png", SHADED]
with tempfile.TemporaryDirectory() as tmp:
    summary = Path(tmp) / "results.csv"
    with contextlib.redirect_stdout(io.StringIO()):   # its per-image lines carry timings
        status = fitkoch_cli(["fit", *(str(IMAGES / b) for b in batch), "--scale", str(s),
                              "--json", "--summary", str(summary)])
    with open(summary) as fh:
        table = list(csv.DictReader(fh))
print("exit status", status)
cols = ["nodes", "outline_nodes", "iou", "drape_coefficient", "node_spacing_cv", "rms"]
print(f"{'row':12s} {'image':44s} " + " ".join(f"{c[:14]:>14s}" for c in cols) + "  truth nodes")
for row in table:
    name = Path(row["file"]).name
    print(f"{row['row']:12s} {name:44s} "
          + " ".join(f"{float(row[c]):14.3f}" if row[c] else f"{'':14s}" for c in cols)
          + f"  {TRUTH[name]['nodes'] if name in TRUTH else ''}")
targets = [row for row in table if row["row"] == "target"]
assert status == 0 and len(targets) == len(batch)
assert all(int(float(row["nodes"])) == TRUTH[Path(row["file"]).name]["nodes"] for row in targets)
assert all(float(row["iou"]) > 0.99 for row in targets)

# %% [markdown]
# ## 5.6 Real drape tests
#
# Where the folder of the parameters cell exists (five fabrics, 12 samples × 4 captures,
# 256 × 256 px at about 0.137 cm per pixel), captures 1 and 2 (the same face draped twice) of
# the samples `DRAPE_SAMPLES` of each fabric are fitted with the fabric length free, and
# the fabrics are compared: what the outline says (nodes, DC) and
# what the model says (the identified fold height and `(1 − e1)·h`, the jitter `k` and `f`).
# Nothing of the images is kept here: the outputs of these cells are numbers and are not
# compared by nbval (they exist only where the data does). `benchmarks/drape_real.py`
# fits all 240 through the command line.

# %%
# NBVAL_IGNORE_OUTPUT
real = Path(DRAPE_REAL)
images = sorted(p for p in real.glob("*/*.jpg") if real.is_dir()
                and int(p.stem.split("_")[3]) in DRAPE_SAMPLES
                and int(p.stem.split("_")[5]) in (1, 2))
rows = []
for path in images:
    fit = fk.fit_image(path, scale=DRAPE_SCALE)   # what `fitkoch fit IMAGE --scale S` does
    r, dm = fit.result, fit.metrics
    # the command line's row fields (`fitkoch fit IMAGE --scale S --json`), short names too
    rows.append(dict(file=str(path), fabric=path.parent.name, n=r.n, nodes=r.n // 2,
                     outline_nodes=dm.nodes, drape_coefficient=dm.drape_coefficient,
                     node_spacing_cv=dm.node_spacing_cv, node_amplitudes=dm.node_amplitudes,
                     iou=fit.iou, fold_height=r.fold_height, second_level=r.second_level,
                     k=r.k, f=r.f, excess_cv=r.excess_cv, radius=r.radius,
                     warnings=r.warnings))
for r in rows:
    r.update(dc=r["drape_coefficient"], cv=r["node_spacing_cv"], height=r["fold_height"],
             second=r["second_level"])
print(f"{len(rows)} real images fitted" if rows else f"{real}: not found; section skipped")

# %%
# NBVAL_IGNORE_OUTPUT
by = defaultdict(list)
for r in rows:
    by[r["fabric"]].append(r)
if rows:
    print(f"{'fabric':10s} {'imgs':>4s} {'IoU':>6s} {'nodes (outline)':>16s} {'right':>6s} "
          f"{'DC':>12s} {'fold h cm':>12s} {'(1-e1)h':>12s} {'k cm':>5s} {'f':>5s} "
          f"{'excess cv':>9s}")
    for fabric, g in sorted(by.items()):
        v = {key: np.array([x[key] for x in g]) for key in
             ("iou", "nodes", "outline_nodes", "dc", "height", "second", "k", "f",
              "excess_cv")}
        mode = Counter(v["nodes"].tolist()).most_common(1)[0][0]
        omode = Counter(v["outline_nodes"].tolist()).most_common(1)[0][0]
        print(f"{fabric:10s} {len(g):4d} {np.median(v['iou']):6.3f} {mode:7d} ({omode:2d})     "
              f"{np.mean(v['nodes'] == v['outline_nodes']):6.0%} "
              f"{v['dc'].mean():6.3f}±{v['dc'].std():.3f} "
              f"{v['height'].mean():6.2f}±{v['height'].std():.2f} "
              f"{v['second'].mean():6.3f}±{v['second'].std():.3f} "
              f"{np.median(v['k']):5.2f} {np.median(v['f']):5.2f} "
              f"{np.median(v['excess_cv']):9.2f}")

# %%
# NBVAL_IGNORE_OUTPUT
if rows:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for i, (fabric, g) in enumerate(sorted(by.items())):
        dc = [x["dc"] for x in g]
        axes[0].plot(dc, [x["height"] for x in g], "o", color=f"C{i}", ms=4, label=fabric)
        axes[1].plot(dc, [x["nodes"] + 0.1 * (i - 2) for x in g], "o", color=f"C{i}", ms=4)
    axes[0].set_xlabel("drape coefficient (outline)")
    axes[0].set_ylabel("fitted fold height (cm)")
    axes[0].legend(fontsize="small")
    axes[1].set_xlabel("drape coefficient (outline)")
    axes[1].set_ylabel("fitted nodes (jittered by fabric)")
    plt.show()

# %% [markdown]
# What the real drape tests show, measured on all 240 images by `benchmarks/drape_real.py`
# (see the project's notes for the figures): the outlines are clean (about 50 ms per image
# from file to metrics) and the fitted closed curve covers the silhouette with a median IoU
# of about 0.99; the fabrics separate by drape coefficient and by fold height. With the
# paper's bounded jitter (every crossing within half a fold of its regular place) the fitted
# node count agreed with the outline's own on little more than half of the images: real
# drapes bunch their nodes further than that, so closed fits take the folds' widths as free
# latents (`_free_spacing`); then BIC alone agreed on about 85 %. Where it still differed,
# the fit nearly always had one or two nodes more: a narrow fold on a shoulder of the
# outline, which fits markedly better but which the drape-test rule (a node rises by at
# least a fifth of the largest rise) does not count. The node rule (`count="nodes"`, the
# command line's default for silhouettes) takes the first count whose fitted folds are all
# nodes by that rule, trying the outline's own count first and then the others in BIC
# order: then the counts agree on about 99 %. Since the rule reads
# the fitted curve as `drape_metrics` reads the outline, this says that the model's folds are
# the drape's nodes, not that the count was found apart from the rule; the outline's own
# count (`drape_metrics`) stays the drape test's node count to report.
#
# The paper gives every fold the same excess fabric `(L − l)/n`, so a fold is as deep as its
# width allows. Real drapes have wide deep nodes beside narrow shallow ones; fitted with the
# paper's model, the apex turns had to lie the shallow folds over sideways, and `f` came out
# at 1.2–1.7 rad on nearly every image, a sink for the misfit rather than a measurement. So a
# closed fit also fits how the excess is shared out among the folds (`StandardDraws.gather`,
# a departure from the paper; docs/design.md, "Uneven excess") and reports how unevenly as
# `excess_cv` (the column above): the rms and the turns fall, and the rows' warnings say
# where turns above 1 rad remain.

# %% [markdown]
# ## 5.7 Does the fit tell fabrics apart?
#
# A fitted number measures the cloth only if it moves less between two drapes of one
# specimen than between fabrics. For each quantity: the re-drape difference (median
# |capture 1 − capture 2| over the samples) against the spread of the fabric means, and the
# fabric named from one image by leave-one-sample-out nearest centroid (standardised
# features; all captures of the image's own sample left out of the centroids) with the
# drape-test metrics alone, the model's quantities alone, and both. Here on the few samples
# fitted above, so the accuracies are rough; `benchmarks/drape_real.py` makes the table from
# all 240 images, with samples 10–12 of every fabric held out of every choice
# (`docs/benchmarks.md` has the figures).

# %%
# NBVAL_IGNORE_OUTPUT
import importlib.util

spec = importlib.util.spec_from_file_location("drape_real", ROOT / "benchmarks" / "drape_real.py")
drape_real = importlib.util.module_from_spec(spec)
spec.loader.exec_module(drape_real)
if rows:
    sep = drape_real.separation(rows)
    drape_real.print_separation(sep)
    warned = sum(bool(r["warnings"]) for r in rows)
    print(f"\n{warned} of {len(rows)} fits carry warnings; median f per fabric:",
          {fab: round(float(np.median([r["f"] for r in g])), 2) for fab, g in sorted(by.items())})
else:
    print(f"{real}: not found; section skipped")
