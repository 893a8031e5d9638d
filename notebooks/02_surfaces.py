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
# # 2. From buckling curves to cloth surfaces (Figs. 6–9)
#
# Notebook 1 built one **buckling curve**, a horizontal section of hanging cloth whose
# waves are the folds, with the modified Koch curve. Section 4 of Uda, Tsuruoka, Kimura and
# Miyake's paper stacks `m + 1` such curves, `Q(0)` (the top edge) down to `Q(m)` (the
# hem), and lofts a surface through them with a **Bézier** blend. Section 5 shows a
# 200 × 200 cm curtain with random folds (Fig. 8) and a two-panel flared skirt on a dress
# form (Figs. 7 and 9). The hanging set-up of Fig. 1 (a cloth on a rail, its hem pushed
# together) is drawn in [notebook 00, the lesson](00_lesson.ipynb).
#
# The paper gives two physical reasons for this construction. A fold, once formed, is
# fairly stable down the cloth, and the shape loses its regularity bit by bit from the
# regular top edge (fixed by hooks) to the irregular hem. `fitkoch` reads these as
# follows (see `docs/model.md` and the docs of `fitkoch._cloth`):
#
# * the top edge is the regular sine `y = a·sin(nπx/l)` of eq. 1, with `a` solved so that
#   its arc length is the fabric length;
# * every curve below it is a free modified Koch curve, and **all of them share the same
#   standard draws**, so a fold keeps its identity all the way down;
# * the jitter amplitudes `k`, `f` grow linearly with depth: section `i` of `m` gets `i/m`
#   of the hem's jitter (the top edge has none);
# * every curve of the stack is checked for interference, and overlapping folds are
#   redrawn for the whole stack;
# * every Koch section is made as long as the fabric it stands for. This departs from the
#   paper, which accepts the B-spline's shortfall (section 3.3, and below).

# %%
# %matplotlib inline
import jax

jax.config.update("jax_enable_x64", True)

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import fitkoch as fk
from fitkoch import _cloth as fitkoch_cloth

plt.rcParams.update({"figure.dpi": 80, "savefig.dpi": 80, "font.size": 9})


def show(img, ax=None, title=None, pad=8):
    """Show a rendered image (an array from fitkoch's render functions), cropped to the
    object (the background is white)."""
    rows, cols = np.nonzero((np.asarray(img)[..., :3] < 250).any(-1))
    img = img[max(rows.min() - pad, 0): rows.max() + pad, max(cols.min() - pad, 0): cols.max() + pad]
    if ax is None:  # one image pixel to one figure pixel, readable at full size
        dpi = plt.rcParams["figure.dpi"]
        _, ax = plt.subplots(figsize=(img.shape[1] / dpi, img.shape[0] / dpi + 0.35))
    ax.imshow(img)
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return ax


# %% [markdown]
# ## 2.1 The Bézier loft (section 4, Fig. 6)
#
# Each curve `Q_i` is resampled at the same arc-length fractions `u`, so that point `u`
# of one curve corresponds to point `u` of the next. The surface point at depth `t ∈ [0, 1]`
# is
#
# `S(u, t) = Σ_i B_i^m(t)·Q_i(u)`, with `B_i^m(t) = C(m, i)·t^i·(1 - t)^(m-i)`, the
# Bernstein polynomials.
#
# This makes each vertical line of the cloth a Bézier curve whose control points are the
# `m + 1` section curves at that `u`. The paper chose a Bézier curve because it always
# passes through its two end control points (the top edge and the hem) and holds the
# points in between strongly, which damps the twist and waviness that the random draws
# would otherwise put into the cloth's interior. The Bernstein basis for `m = 4`:

# %%
t = np.linspace(0, 1, 200)
fig, ax = plt.subplots(figsize=(6, 2.4))
ax.plot(t, np.asarray(fk.bernstein(4, t)))
ax.set_xlabel("t (0 = top edge, 1 = hem)")
ax.set_title("Bernstein polynomials $B_i^4(t)$: only $B_0$ and $B_4$ reach 1")
plt.show()

# %% [markdown]
# A small curtain, 5 sections (`m = 4`) on a coarse grid: 6 folds on a 120 cm rail with
# 180 cm of fabric, hanging 100 cm. `ClothMesh.curves` holds the stack of section curves
# `(m + 1, cols, 3)`, and `ClothMesh.vertices` the lofted surface (`rows × cols` points).

# %%
small_p = fk.CurtainParams(n=6, width=120.0, drop=100.0, fabric=180.0, k=3.0, f=0.4,
                           curves=5, rows=25, cols=97)
small = fk.curtain(small_p, key=jax.random.key(3))
Q = np.asarray(small.curves)                          # (5, 97, 3)
S = np.asarray(small.vertices).reshape(*small.shape, 3)  # (25, 97, 3)
print("curves:", Q.shape, " surface grid:", S.shape)
print("top row of the surface is Q(0):", bool(np.allclose(S[0], Q[0], atol=1e-9)))
print("bottom row of the surface is Q(m):", bool(np.allclose(S[-1], Q[-1], atol=1e-9)))

fig = plt.figure(figsize=(9, 4.2))
ax = fig.add_subplot(1, 1, 1, projection="3d")
for i in range(0, S.shape[1], 4):
    ax.plot(S[:, i, 0], S[:, i, 1], S[:, i, 2], color="0.65", lw=0.6)
for i, q in enumerate(Q):
    ax.plot(q[:, 0], q[:, 1], q[:, 2], color=plt.cm.viridis(i / 4), lw=1.6,
            label=f"Q({i})" + (" top edge (sine)" if i == 0 else " hem" if i == 4 else ""))
ax.set_box_aspect((120, 40, 100))
ax.view_init(elev=18, azim=-70)
ax.set_xlabel("x (cm)")
ax.set_zlabel("z (cm)")
ax.set_yticks([])
ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5))
ax.set_title("Fig. 6: section curves (colour) and vertical lines of the loft (grey)", y=0.95)
plt.show()

# %% [markdown]
# Here is one vertical line of that surface seen from the side, its depth `y` against the
# height `z`. The five dots are the control points `Q_i(u)` at the same `u`. The surface
# starts on `Q(0)` and ends on `Q(m)`, but it only approaches the middle curves: they pull
# the line towards them rather than lie on it. The sections are evenly spaced in height,
# so the Bézier loft is linear in `z` (`z = -drop·t`), and all the smoothing acts on the
# fold's depth.

# %%
j = 40
fig, ax = plt.subplots(figsize=(4.2, 3.8))
ax.plot(Q[:, j, 1], Q[:, j, 2], "o--", color="C1", label="control points $Q_i(u)$")
ax.plot(S[:, j, 1], S[:, j, 2], "-", color="C0", lw=2, label="surface $S(u, t)$")
ax.set_xlabel("y (cm, depth of the fold)")
ax.set_ylabel("z (cm)")
ax.set_title(f"one vertical line, u = {j}/{S.shape[1] - 1}")
ax.legend(fontsize="small")
plt.show()

# %% [markdown]
# ## 2.2 The curtain (Fig. 8)
#
# The curtain of Fig. 8 is 200 × 200 cm with random folds. `fk.CurtainParams()` defaults
# to that: a 200 cm rail and a 200 cm drop, 10 folds, 400 cm of fabric (twice the rail,
# a usual fullness for curtains), `h = 0.5`, `e1 = 0.2`, over 9 sections. At the hem the
# folds' division points shift by up to `k = 8` cm (fold widths from 4 to 36 cm against
# 20), each apex turns by up to `f = 0.6` rad (34°), and the folds share the excess fabric
# unevenly (`uneven = 0.7`: a fold keeps 30 % to 170 % of the mean excess). The last is
# not in the paper, whose folds all keep the same excess, so that their depths vary only
# with their widths; the closed fits of notebook 5 found real drapes sharing their excess
# very unevenly. We use a 128 × 128 grid (the default is 256 × 256) to keep this notebook
# fast. `fk.render_curtain` renders the mesh off-screen with pyvista.

# %%
cur_p = fk.CurtainParams(rows=128, cols=128)
cur = fk.curtain(cur_p, key=jax.random.key(8))
print(f"vertices {tuple(cur.vertices.shape)}, faces {tuple(cur.faces.shape)}, "
      f"sections {tuple(cur.curves.shape)}")
show(fk.render_curtain(cur, window_size=(800, 600)), title="Fig. 8: curtain, 200 × 200 cm, random folds")
plt.show()

# %% [markdown]
# Seen from above, the section curves show how the regularity is lost from top to hem.
# The top edge is the regular sine, and each section below carries the same draws with
# a larger share of the hem's jitter. The folds keep their places (a fold stays a fold)
# while their widths, depths and lean drift.
#
# Every section is as long as the fabric. The sine of the top edge is exactly `L = 400` cm
# long, but a free Koch curve made with `fabric = L` is not: `e1 = 0.2` takes back a fifth
# of every apex displacement, and the B-spline cuts the corners (section 3.3 of the paper
# accepts this error). Made so, the sections would be several per cent shorter than the top
# edge just above them, a step in length that a rectangle of cloth does not have. `fitkoch`
# raises each section's fabric parameter until its spline is `L` long
# (`fitkoch._cloth._matched`).

# %%
C = np.asarray(cur.curves)
lengths = np.sqrt((np.diff(C[:, :, :2], axis=1) ** 2).sum(-1)).sum(-1)
paper = np.asarray(fitkoch_cloth._koch_rows(cur_p.sections(), cur.draws, cur_p.cols))
paper_len = np.sqrt((np.diff(paper, axis=1) ** 2).sum(-1)).sum(-1)
print("section lengths (cm), Q(0) to Q(8):", " ".join(f"{x:.0f}" for x in lengths))
print("the paper's Koch sections, Q(1) to Q(8):", " ".join(f"{x:.0f}" for x in paper_len))
print(f"deepest fold: top edge {np.abs(C[0, :, 1]).max():.1f} cm, hem {np.abs(C[-1, :, 1]).max():.1f} cm")
fig, axes = plt.subplots(2, 1, figsize=(9, 6.8), layout="constrained",
                         gridspec_kw={"height_ratios": [3, 1.2]})
fk.plot_curves(C[::2, :, :2], ax=axes[0], offset=40.0, lw=1.2)
for i in range(0, C.shape[0], 2):
    axes[0].text(204, -40.0 * (i // 2), f"Q({i})", va="center", fontsize="small")
axes[0].set_xlim(-5, 218)
axes[0].set_ylabel("y (cm), offset")
axes[0].set_title("sections from above, top edge Q(0) to hem Q(8)")
axes[1].plot(C[0, :, 0], C[0, :, 1], color="0.5", lw=1.2, label="top edge Q(0), sine")
axes[1].plot(C[-1, :, 0], C[-1, :, 1], color="C3", lw=1.6, label="hem Q(8)")
axes[1].set_aspect("equal")
axes[1].set_xlim(-5, 218)
axes[1].set_xlabel("x (cm)")
axes[1].legend(fontsize="small", loc="center right")
axes[1].set_title("hem over the top edge")
plt.show()

# %% [markdown]
# ## 2.3 The dress form (Fig. 7)
#
# The skirt hangs on a dress form, a dummy set up in 3-D space. Fig. 7 gives the waist
# girth as 60 (radius `WR` 9.5) and the hip girth as 85 (radius `HR` 13.5). It also reads
# "15" and "11.0", which `docs/model.md` takes as 15 cm from waist to hip and 11 cm of form
# below the hip (the OCR is unclear here). The figure shows no torso; `fk.dress_form()`
# gives it one from the Japanese women's size standard JIS L 4005, whose size 7YR has the
# paper's hip, 85 cm, and a bust of 80 cm. The heights above the waist (bust 18 cm,
# shoulders 28.5 cm, neck 34 to 42 cm) are this project's choice, not measurements. It is a
# surface of revolution, a cosine ease between the measured girths, on a pole and a foot.

# %%
form = fk.dress_form()
# its profile: the first meridian of the rows × cols grid (the two cap centres come last)
V = np.asarray(form.vertices)[: form.shape[0] * form.shape[1]].reshape(*form.shape, 3)
zf, rf = V[::-1, 0, 2], np.hypot(V[::-1, 0, 0], V[::-1, 0, 1])   # z increasing
for name, zz in (("bust", 18.0), ("waist", 0.0), ("hip", -15.0)):
    print(f"{name:5s} at z = {zz:+5.1f} cm: girth {2 * np.pi * np.interp(zz, zf, rf):.0f} cm")
fig, axes = plt.subplots(1, 2, figsize=(8, 3.8), layout="constrained",
                         gridspec_kw={"width_ratios": [1, 1.3]})
axes[0].plot(rf, zf, "k")
axes[0].plot(-rf, zf, "k")
for zz, label in ((18.0, "bust 80"), (0.0, "waist 60"), (-15.0, "hip 85"), (-26.0, "hip + 11")):
    axes[0].axhline(zz, color="C0", lw=0.6, ls="--")
    axes[0].text(15, zz + 0.6, label, fontsize="small", color="C0")
axes[0].set_aspect("equal")
axes[0].set_xlabel("radius (cm)")
axes[0].set_ylabel("z (cm), waist at 0")
axes[0].set_title("profile")
show(fk.render_mesh([(form, dict(color="#d8c8b0", specular=0.1))], window_size=(500, 600)),
     ax=axes[1], title="Fig. 7: the dress form")
plt.show()

# %% [markdown]
# ## 2.4 The flared skirt (Fig. 9)
#
# Fig. 9 is a two-panel flared skirt with **regular** folds (no random draws), shown with
# a check texture and without. `fk.skirt()` cuts it as a skirt is cut:
#
# * the waistband lies on the form's waist (0.5 mm off it, `waist_gap`): its girth is the
#   waist's, 60 cm, and it holds no folds (a circle, where the paper's top edge is a sine);
# * from the waist to the hip the skirt follows the form, its base circle 1.5 cm off the
#   form at the hip (`clearance`), the fabric only a little longer than the base circle;
# * below the hip the base circle widens (`flare`, 0.15 cm per cm) and the fabric's girth
#   grows to `hem_fabric` = 200 cm at the 60 cm hem: the excess goes into the folds;
# * two panels, their seams at the sides at fixed crossing points of the folds (6 folds a
#   panel, each panel's folds its own), each seam a small ridge (`seam`, 3 mm);
# * the texture in the cloth's own units: `u` the arc length along the row from the
#   panel's centre line, `v` the distance down the cloth, both in checks of `check` = 4 cm,
#   so a check is as large at the hem as at the waist (where the girth is a third).
#
# The loft blends each section's angle and offset from its base circle and puts them round
# the base circle of the row's own depth (a departure from the paper's blend of the points),
# so that the surface follows the form between the sections.

# %%
sk_p = fk.SkirtParams(rows=128, cols=128)
sk = fk.skirt(sk_p)
show(fk.render_skirt(sk, form, window_size=(600, 800), style="both"),
     title="Fig. 9: two-panel flared skirt, regular folds, with and without the check texture")
plt.show()

# %% [markdown]
# The waistband and the checks, measured on the mesh: the girth of the top row, and the
# centimetres of cloth per check along the waist, along the hem and down the cloth.

# %%
G = np.asarray(sk.vertices).reshape(*sk.shape, 3)
UV = np.asarray(sk.uv).reshape(*sk.shape, 2)
per = sk_p.cols // sk_p.panels
girth = lambda row: np.linalg.norm(np.diff(row, axis=0), axis=-1).sum()
print(f"waistband girth {girth(G[0]):.1f} cm (form 60.0), hem girth {girth(G[-1]):.0f} cm")
for name, r in (("waist", 0), ("hem", -1)):
    cm = np.linalg.norm(np.diff(G[r, :per], axis=0), axis=-1) / np.diff(UV[r, :per, 0])
    print(f"along the {name}: {cm.mean():.2f} cm a check")
cm = np.linalg.norm(np.diff(G[:, per // 2], axis=0), axis=-1) / -np.diff(UV[:, per // 2, 1])
print(f"down the cloth: {cm.mean():.2f} cm a check")
seams = [np.round(np.degrees(np.arctan2(G[-1, j * per, 1], G[-1, j * per, 0]))) % 360
         for j in range(sk_p.panels)]
print("seams round the hem at", ", ".join(f"{a:.0f}°" for a in seams))

# %% [markdown]
# The same skirt with random folds: give jitter amplitudes and a key. As for the curtain,
# the jitter grows from nothing at the waist to `k`, `f` at the hem, and all sections
# share one set of draws. Below we show the render and the waist, hip and hem sections
# from above, with the form's hip circle for comparison.

# %%
skr_p = fk.SkirtParams(rows=128, cols=128, k=2.0, f=0.4)
skr = fk.skirt(skr_p, key=jax.random.key(9))
fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), layout="constrained")
show(fk.render_skirt(skr, form, window_size=(480, 640)), ax=axes[0],
     title="random folds (k = 2 cm, f = 0.4 rad at the hem)")
Cs = np.asarray(skr.curves)
th = np.linspace(0, 2 * np.pi, 200)
hip_r = 85 / (2 * np.pi)
per = skr_p.cols // skr_p.panels
axes[1].plot(hip_r * np.cos(th), hip_r * np.sin(th), color="0.6", lw=1, ls="--", label="form at the hip")
for i, name in ((0, "waist (sine)"), (2, f"z = {Cs[2, 0, 2]:.0f} cm (hip)"), (-1, "hem")):
    axes[1].plot(Cs[i, :, 0], Cs[i, :, 1], lw=1.3, label=name)
axes[1].set_aspect("equal")
axes[1].legend(fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5))
axes[1].set_title("sections from above")
plt.show()

# %% [markdown]
# The middle sections are control points, not lines on the surface: the surface is the
# blend of all sections, so it is what must clear the form. Below is the least gap between
# the skirt's vertices and the form at the same height, over the form's height (negative:
# the form shows through). `fk.skirt` checks this with `fk.form_gap` and warns when the
# surface cuts into the form. The closest place is the waistband, 0.5 mm off the form.

# %%
def clearance(points):
    """Least radial gap (cm) between the points and the form, over the form's height."""
    p = np.asarray(points).reshape(-1, 3)
    p = p[p[:, 2] >= zf[0]]
    return float(np.min(np.hypot(p[:, 0], p[:, 1]) - np.interp(p[:, 2], zf, rf)))


print(f"hip section Q(2) (a control curve): {clearance(Cs[2]):+.2f} cm")
print(f"random skirt surface:               {clearance(skr.vertices):+.2f} cm")
print(f"regular skirt surface (Fig. 9):     {clearance(sk.vertices):+.2f} cm")
print(f"fk.form_gap of the regular skirt:   {fk.form_gap(sk, sk_p):+.2f} cm")

# %% [markdown]
# ## 2.5 Exporting a mesh
#
# `fk.write_mesh` writes a `ClothMesh` as `.vtp`, `.ply` or `.obj` with its texture
# coordinates (through pyvista), so the cloth can be opened in other tools.

# %%
import pyvista as pv

with tempfile.TemporaryDirectory() as tmp:
    for name in ("curtain.ply", "curtain.obj", "skirt.vtp"):
        mesh = cur if name.startswith("curtain") else sk
        path = fk.write_mesh(Path(tmp) / name, mesh)
        back = pv.read(path)
        print(f"{path.name:12s} {back.n_points:6d} points {back.n_cells:6d} triangles, "
              f"texture coordinates: {back.active_texture_coordinates is not None}")

# %% [markdown]
# **Summary.** A cloth surface is a stack of buckling curves with one shared set of draws:
# a regular sine on top (eq. 1), then free modified Koch curves whose jitter grows towards
# the hem, each as long as the fabric. They are lofted by the Bézier blend `S(u, t) = Σ B_i^m(t)·Q_i(u)`, which passes
# through the top edge and the hem and uses the sections in between as control points.
