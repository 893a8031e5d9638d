"""Regenerate the synthetic hem targets in `data_synthetic/` (known parameters, fixed seeds).

    .venv/bin/python data_synthetic/make.py [OUTDIR]

writes `OUTDIR/hems/*.csv` (CSV `x,y`, cm, via `fitkoch.write_curve`) and
`OUTDIR/manifest.json` (default OUTDIR: this folder), then the defects set (`DEFECTS`: hems
with cut ends, a gap, stray points; see "the defects set" below) into `OUTDIR/defects/*.csv`
and `OUTDIR/defects/manifest.json`. Every number comes from fixed seeds:
the parameter table from `numpy.random.default_rng(MASTER_SEED)`, each curve's standard draws
from `jax.random.key(seed)`, its sampling and noise from `numpy.random.default_rng(seed)`;
with float64 on, a rerun gives byte-identical files (same library versions, same machine type).

Each target is made as follows (`c_i` the model curve's points, free mode, `arclength=True`):

- even sampling: `c = buckling_curve(params, key, points=points, arclength=True).points`;
- uneven: a dense curve of `DENSE` points (same call), then a sorted subset of `points` of
  them whose spacing along the curve varies smoothly by a factor `UNEVEN_RATIO` (open curves
  keep both ends);
- `target_i = R(rotation) @ c_i + shift + eps_i`, `eps_i ~ N(0, noise² I)` (cm);
- then the order is reversed if `reversed`.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import fitkoch as fk  # noqa: E402

HERE = Path(__file__).resolve().parent
MASTER_SEED = 19880601
DENSE = 4000          # points of the dense curve that uneven targets are drawn from
UNEVEN_RATIO = 5.0    # largest / smallest spacing of an uneven target
SEED_STEP = 1000      # a seed whose folds still interfere is replaced by seed + SEED_STEP
MAX_SEED_TRIES = 20
JITTER = {"low": (0.1, 0.1), "high": (0.6, 0.5)}   # (k / (chord/(2n)), f in radians)

# (closed, n, jitter, noise in cm, sampling, reversed): the hand-made design of the set.
DESIGN = [
    (False, 4, "low", 0.0, "even", False),
    (False, 4, "high", 0.1, "uneven", True),
    (False, 6, "low", 0.05, "even", True),
    (False, 6, "high", 0.0, "even", False),
    (False, 6, "low", 0.3, "uneven", False),
    (False, 8, "low", 0.1, "even", False),
    (False, 8, "high", 0.2, "uneven", False),
    (False, 8, "low", 0.0, "uneven", True),
    (False, 10, "low", 0.3, "even", False),
    (False, 10, "high", 0.05, "uneven", True),
    (False, 12, "low", 0.0, "even", True),
    (False, 12, "high", 0.2, "even", False),
    (False, 14, "low", 0.1, "uneven", False),
    (False, 14, "high", 0.0, "even", True),
    (True, 12, "low", 0.0, "even", False),
    (True, 12, "high", 0.2, "uneven", True),
    (True, 14, "low", 0.05, "uneven", False),
    (True, 14, "high", 0.0, "even", True),
    (True, 16, "low", 0.1, "even", False),
    (True, 16, "high", 0.3, "uneven", False),
    (True, 18, "low", 0.0, "uneven", True),
    (True, 18, "high", 0.2, "uneven", True),
    (True, 20, "low", 0.1, "even", True),
    (True, 20, "high", 0.05, "even", False),
]
POINT_COUNTS = (250, 300, 350, 400, 450, 500)



def _draw_model(rng, e: dict, closed: bool, n: int, kk: float, f: float) -> None:
    """The model's size, fabric, `h`, `e1`, `k` and `f` of one entry `e`, drawn from `rng`
    (in this order, which the kept files depend on): a closed hem's base radius or an open
    one's chord, the fabric ratio, `h`, `e1`; `k` is `kk` of half a fold's width."""
    if closed:
        radius = round(float(rng.uniform(10.0, 14.0)), 2)
        ratio = float(rng.uniform(1.4, 2.0))
        chord = 2 * math.pi * radius
        e["radius"] = radius
    else:
        chord = round(float(rng.uniform(80.0, 150.0)), 1)
        ratio = float(rng.uniform(1.3, 1.8))
        e["chord"] = chord
    e["fabric"] = round(chord * ratio, 2)
    e["h"] = round(float(rng.uniform(0.35, 0.75)), 3)
    e["e1"] = round(float(rng.uniform(0.05, 0.4)), 3)
    e["k"] = kk * chord / (2 * n)
    e["f"] = f

def file_name(closed, n, jitter, noise, sampling, rev) -> str:
    kind = "closed" if closed else "open"
    return (f"{kind}_n{n:02d}_{jitter}_noise{round(noise * 100):03d}_{sampling}"
            f"{'_rev' if rev else ''}.csv")


def specs() -> list[dict]:
    """The parameter table (the manifest's entries without `standard_draws`), drawn from
    `default_rng(MASTER_SEED)`; the seeds are the first try (see `resolve_seed`)."""
    rng = np.random.default_rng(MASTER_SEED)
    out = []
    for i, (closed, n, jitter, noise, sampling, rev) in enumerate(DESIGN):
        kk, f = JITTER[jitter]
        e = {"file": file_name(closed, n, jitter, noise, sampling, rev), "closed": closed,
             "n": n, "nodes": n // 2 if closed else math.ceil(n / 2)}
        _draw_model(rng, e, closed, n, kk, f)
        e["seed"] = 1000 + i
        e["noise"] = noise
        e["jitter"] = jitter
        e["sampling"] = sampling
        e["reversed"] = rev
        if closed:   # a random phase round the circle, a centre shift
            e["rotation"] = float(rng.uniform(0.0, 2 * math.pi))
            e["shift"] = [round(float(v), 3) for v in rng.uniform(-20.0, 20.0, 2)]
        else:
            e["rotation"] = float(rng.uniform(-math.pi, math.pi))
            e["shift"] = [round(float(v), 3) for v in rng.uniform(-100.0, 100.0, 2)]
        e["points"] = int(rng.choice(POINT_COUNTS))
        out.append(e)
    names = [e["file"] for e in out]
    assert len(set(names)) == len(names), "file names must be unique"
    return out


def params_of(entry: dict) -> fk.KochParams:
    """The `KochParams` of a manifest entry (validated by fitkoch on construction)."""
    common = dict(n=entry["n"], fabric=entry["fabric"], h=entry["h"], e1=entry["e1"],
                  k=entry["k"], f=entry["f"])
    if entry["closed"]:
        return fk.KochParams.round_circle(radius=entry["radius"], **common)
    return fk.KochParams(chord=entry["chord"], **common)


def rotation_matrix(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def transform(curve, entry: dict, noise=None) -> np.ndarray:
    """`R(rotation) @ c_i + shift (+ noise)`, then reversed order if `reversed`."""
    out = np.asarray(curve, float) @ rotation_matrix(entry["rotation"]).T \
        + np.asarray(entry["shift"], float)
    if noise is not None:
        out = out + noise
    return out[::-1].copy() if entry["reversed"] else out


def untransform(target, entry: dict) -> np.ndarray:
    """Inverse of `transform` without noise: back to the model's frame and order."""
    pts = np.asarray(target, float)
    pts = pts[::-1] if entry["reversed"] else pts
    return (pts - np.asarray(entry["shift"], float)) @ rotation_matrix(entry["rotation"])


def uneven_indices(rng, dense: int, m: int, closed: bool) -> np.ndarray:
    """`m` sorted distinct indices into a dense arc-length curve of `dense` points whose
    spacing follows `1 / w(s)`, `w` a smooth density between 1 and `UNEVEN_RATIO` (one to two
    random cycles with a random phase), with a little jitter (±0.1 of a step)."""
    cycles = float(rng.uniform(1.0, 2.0))
    phase = float(rng.uniform(0.0, 2 * math.pi))
    grid = np.linspace(0.0, 1.0, 20001)
    w = np.exp(math.log(UNEVEN_RATIO) * 0.5 * (1 + np.sin(2 * math.pi * cycles * grid + phase)))
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(grid))])
    cdf /= cdf[-1]
    if closed:
        u = (np.arange(m) + 0.5 + rng.uniform(-0.1, 0.1, m)) / m
        s = np.interp(u, cdf, grid)
        idx = np.round(s * dense).astype(np.int64) % dense
    else:
        u = np.arange(m, dtype=float)
        u[1:-1] += rng.uniform(-0.1, 0.1, m - 2)
        s = np.interp(u / (m - 1), cdf, grid)
        idx = np.round(s * (dense - 1)).astype(np.int64)
    idx = np.sort(idx)
    if len(np.unique(idx)) != m:
        raise RuntimeError("uneven sampling picked a dense point twice; raise DENSE")
    return idx


def generate(entry: dict):
    """The target points and the standard draws of one entry (its `seed` as given).

    **Raises:** `fitkoch.InterferenceError` when the folds of this seed cannot be separated."""
    params = params_of(entry)
    seed = entry["seed"]
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    m = entry["points"]
    if entry["sampling"] == "even":
        out = fk.buckling_curve(params, key=key, points=m, arclength=True)
        curve = np.asarray(out.points)
    elif entry["sampling"] == "uneven":
        out = fk.buckling_curve(params, key=key, points=DENSE, arclength=True)
        curve = np.asarray(out.points)[uneven_indices(rng, DENSE, m, entry["closed"])]
    else:
        raise ValueError(f"sampling = {entry['sampling']!r}")
    noise = rng.normal(0.0, entry["noise"], (m, 2)) if entry["noise"] > 0 else None
    draws = {"div": np.asarray(out.draws.div).tolist(), "turn": np.asarray(out.draws.turn).tolist()}
    return transform(curve, entry, noise), draws


def resolve_seed(entry: dict):
    """`generate`, replacing the seed by `seed + SEED_STEP` while the folds interfere."""
    entry = dict(entry)
    for _ in range(MAX_SEED_TRIES):
        try:
            pts, draws = generate(entry)
            return entry, pts, draws
        except fk.InterferenceError:
            entry["seed"] += SEED_STEP
    raise RuntimeError(f"{entry['file']}: folds interfere for every seed tried")


def write_entry(entry: dict, hems: Path):
    """Generate one entry with its seed and write its CSV into `hems`; returns its draws."""
    pts, draws = generate(entry)
    fk.write_curve(Path(hems) / entry["file"], pts)
    return draws


def main(outdir=HERE) -> list[dict]:
    """Write `outdir/hems/*.csv` and `outdir/manifest.json`; returns the manifest entries."""
    outdir = Path(outdir)
    hems = outdir / "hems"
    hems.mkdir(parents=True, exist_ok=True)
    for old in hems.glob("*.csv"):
        old.unlink()
    manifest = []
    for spec in specs():
        entry, pts, draws = resolve_seed(spec)
        fk.write_curve(hems / entry["file"], pts)
        entry["standard_draws"] = draws
        manifest.append(entry)
    doc = {
        "description": "Synthetic hem targets of the modified Koch curve with known parameters; "
                       "made by data_synthetic/make.py.",
        "units": "cm, radians",
        "transform": "target_i = R(rotation) @ c_i + shift + eps_i, eps_i ~ N(0, noise^2 I); "
                     "then reversed order if reversed. c_i: fitkoch.buckling_curve(params, "
                     "key=jax.random.key(seed), points=..., arclength=True).points (free mode), "
                     f"even: points samples; uneven: a sorted subset of {DENSE} samples, "
                     f"spacing varying by a factor {UNEVEN_RATIO:g}",
        "files": manifest,
    }
    (outdir / "manifest.json").write_text(json.dumps(doc, indent=1) + "\n")
    return manifest


# ------------------------------------------------------------------ the defects set
#
# Hems with the defects of real tracings, applied to the noisy points of an even-sampled
# target (`generate` with `sampling = "even"`, never reversed), in this order along the curve:
# - `cut`: the tracing starts and/or ends a little inside the hem: 1-3 % of the points removed
#   at the start, the end or both (`defects.cut = {"start": rows, "end": rows}`);
# - `gap`: part of the hem hidden: one contiguous 5-15 % of the points removed, within the
#   middle 80 % of the curve (`defects.gap = {"start": i, "stop": j}`: the full curve's points
#   `i <= index < j`, the full curve being the `curve_points` samples before any removal);
# - `stray`: dust, a speck: 1-2 % of the remaining rows (never the first or the last)
#   displaced, open hems by 2-5 cm in a random direction, closed hems 1-3 cm radially outward
#   or inward; each is redrawn until its distance to the clean curve (no noise) lies in that
#   range (`defects.stray = {"rows": rows of the OUTPUT file, "index": the full curve's
#   points, "displacement": [dx, dy] cm, "distance": to the clean curve, cm}`).
# The defect draws come from `default_rng([seed, DEFECT_STREAM])`.

DEFECT_MASTER_SEED = 20240917
DEFECT_SEED0 = 2000
DEFECT_STREAM = 7
DEFECT_POINTS = 400
CUT_FRACTION = (0.01, 0.03)      # of the curve's points, at each cut end
GAP_FRACTION = (0.05, 0.15)      # of the curve's points
GAP_WITHIN = (0.1, 0.9)          # the gap lies within this part of the curve
STRAY_FRACTION = (0.01, 0.02)    # of the rows left
STRAY_OPEN_CM = (2.0, 5.0)       # displacement, and distance to the clean curve
STRAY_CLOSED_CM = (1.0, 3.0)
STRAY_TRIES = 1000

# (closed, n, jitter, noise in cm, defect): jitter "free" is k = 0, f = 0; defect is "none"
# or "+"-joined kinds, a cut named by its ends: cut-start, cut-end, cut-both.
DEFECTS = [
    (False, 6, "free", 0.0, "none"),
    (False, 10, "free", 0.1, "none"),
    (False, 8, "low", 0.05, "none"),
    (False, 12, "high", 0.2, "none"),
    (False, 8, "free", 0.05, "cut-both"),
    (False, 12, "free", 0.2, "cut-start"),
    (False, 10, "low", 0.0, "cut-end"),
    (False, 14, "high", 0.1, "cut-both"),
    (False, 10, "free", 0.0, "gap"),
    (False, 14, "free", 0.1, "gap"),
    (False, 6, "low", 0.2, "gap"),
    (False, 8, "high", 0.05, "gap"),
    (False, 12, "free", 0.05, "stray"),
    (False, 6, "free", 0.2, "stray"),
    (False, 14, "low", 0.1, "stray"),
    (False, 10, "high", 0.0, "stray"),
    (False, 14, "free", 0.0, "cut-end+gap"),
    (False, 8, "free", 0.2, "cut-both+gap"),
    (False, 12, "low", 0.05, "cut-start+gap"),
    (False, 6, "high", 0.1, "cut-both+gap"),
    (False, 6, "free", 0.1, "cut-start+stray"),
    (False, 10, "free", 0.05, "cut-both+stray"),
    (False, 8, "low", 0.2, "cut-both+stray"),
    (False, 12, "high", 0.0, "cut-end+stray"),
    (False, 8, "free", 0.1, "gap+stray"),
    (False, 12, "free", 0.0, "gap+stray"),
    (False, 10, "low", 0.1, "gap+stray"),
    (False, 14, "high", 0.2, "gap+stray"),
    (False, 10, "free", 0.2, "cut-both+gap+stray"),
    (False, 14, "free", 0.05, "cut-start+gap+stray"),
    (False, 6, "low", 0.0, "cut-end+gap+stray"),
    (False, 10, "high", 0.05, "cut-both+gap+stray"),
    (True, 12, "free", 0.05, "stray"),
    (True, 16, "free", 0.1, "stray"),
    (True, 14, "low", 0.2, "stray"),
    (True, 16, "high", 0.0, "stray"),
    # closed outlines with a stretch missing (added after the rest: their draws follow)
    (True, 12, "free", 0.05, "gap"),
    (True, 14, "free", 0.1, "gap+stray"),
    (True, 16, "low", 0.0, "gap"),
    (True, 12, "high", 0.1, "gap"),
]


def defect_kinds(defect: str) -> list[str]:
    """The kinds of a design's defect string: `cut-both+gap` -> `["cut", "gap"]`."""
    return [] if defect == "none" else [d.split("-")[0] for d in defect.split("+")]


def defect_file_name(closed, n, jitter, noise, defect) -> str:
    kind = "closed" if closed else "open"
    return f"{kind}_n{n:02d}_{jitter}_noise{round(noise * 100):03d}_{defect.replace('+', '_')}.csv"


def defect_specs() -> list[dict]:
    """The defects set's parameter table (its manifest's entries without `standard_draws`,
    `defects`, `points`, `inliers`), drawn from `default_rng(DEFECT_MASTER_SEED)` as `specs`
    draws the main set's; the seeds are the first try (see `resolve_seed`)."""
    rng = np.random.default_rng(DEFECT_MASTER_SEED)
    out = []
    for i, (closed, n, jitter, noise, defect) in enumerate(DEFECTS):
        kk, f = (0.0, 0.0) if jitter == "free" else JITTER[jitter]
        e = {"file": defect_file_name(closed, n, jitter, noise, defect), "closed": closed,
             "n": n, "nodes": n // 2 if closed else math.ceil(n / 2)}
        _draw_model(rng, e, closed, n, kk, f)
        e["seed"] = DEFECT_SEED0 + i
        e["noise"] = noise
        e["jitter"] = jitter
        e["sampling"] = "even"
        e["reversed"] = False
        if closed:
            e["rotation"] = float(rng.uniform(0.0, 2 * math.pi))
            e["shift"] = [round(float(v), 3) for v in rng.uniform(-20.0, 20.0, 2)]
        else:
            e["rotation"] = float(rng.uniform(-math.pi, math.pi))
            e["shift"] = [round(float(v), 3) for v in rng.uniform(-100.0, 100.0, 2)]
        e["curve_points"] = DEFECT_POINTS
        e["defect"] = defect
        out.append(e)
    names = [e["file"] for e in out]
    assert len(set(names)) == len(names), "file names must be unique"
    return out


def clean_curve(entry: dict) -> np.ndarray:
    """The noise-free target of a defects entry: all `curve_points`, before any defect."""
    pts, _ = generate({**entry, "points": entry["curve_points"], "noise": 0.0})
    return pts


def apply_defects(points, clean, entry: dict):
    """The rows of a defects target and its `defects` record, from the full noisy `points`
    and the `clean` curve (both `curve_points` long), with `default_rng([seed, DEFECT_STREAM])`."""
    rng = np.random.default_rng([entry["seed"], DEFECT_STREAM])
    m = len(points)
    keep = np.ones(m, bool)
    defects = {}
    parts = {} if entry["defect"] == "none" else \
        {d.split("-")[0]: d for d in entry["defect"].split("+")}
    if "cut" in parts:
        ends = parts["cut"].split("-")[1]
        cut = {"start": 0, "end": 0}
        for end in ("start", "end"):
            if ends in (end, "both"):
                cut[end] = max(1, round(float(rng.uniform(*CUT_FRACTION)) * m))
        keep[:cut["start"]] = False
        keep[m - cut["end"]:] = False
        defects["cut"] = cut
    if "gap" in parts:
        g = round(float(rng.uniform(*GAP_FRACTION)) * m)
        lo, hi = round(GAP_WITHIN[0] * m), round(GAP_WITHIN[1] * m) - g
        start = int(rng.integers(lo, hi + 1))
        keep[start:start + g] = False
        defects["gap"] = {"start": start, "stop": start + g}
    index = np.flatnonzero(keep)
    rows = np.asarray(points, float)[keep].copy()
    if "stray" in parts:
        count = max(1, round(float(rng.uniform(*STRAY_FRACTION)) * len(rows)))
        which = np.sort(rng.choice(np.arange(1, len(rows) - 1), count, replace=False))
        lo, hi = STRAY_CLOSED_CM if entry["closed"] else STRAY_OPEN_CM
        centre = np.asarray(entry["shift"], float)
        disp, dist = [], []
        for r in which:
            for _ in range(STRAY_TRIES):
                size = float(rng.uniform(lo, hi))
                if entry["closed"]:   # radially, outward or inward
                    u = rows[r] - centre
                    u = u / np.hypot(*u) * (1.0 if rng.uniform() < 0.5 else -1.0)
                else:
                    a = float(rng.uniform(0.0, 2 * math.pi))
                    u = np.array([math.cos(a), math.sin(a)])
                p = rows[r] + size * u
                d = float(fk.polyline_distance(p[None], clean, closed=entry["closed"])[0])
                if lo <= d <= hi:
                    break
            else:
                raise RuntimeError(f"{entry['file']}: no stray displacement found for row {r}")
            rows[r] = p
            disp.append((size * u).tolist())
            dist.append(round(d, 4))
        defects["stray"] = {"rows": which.tolist(), "index": index[which].tolist(),
                            "displacement": disp, "distance": dist}
    return rows, defects


def generate_defects(entry: dict):
    """The rows, the `defects` record and the standard draws of one defects entry (its `seed`
    as given). **Raises:** `fitkoch.InterferenceError` as `generate` does."""
    full = {**entry, "points": entry["curve_points"]}
    points, draws = generate(full)
    clean = points if entry["noise"] == 0 else clean_curve(entry)
    rows, defects = apply_defects(points, clean, entry)
    return rows, defects, draws


def resolve_defect_seed(entry: dict):
    """`generate_defects`, replacing the seed by `seed + SEED_STEP` while the folds interfere."""
    entry = dict(entry)
    for _ in range(MAX_SEED_TRIES):
        try:
            return (entry, *generate_defects(entry))
        except fk.InterferenceError:
            entry["seed"] += SEED_STEP
    raise RuntimeError(f"{entry['file']}: folds interfere for every seed tried")


def defect_entry(entry: dict, rows, defects, draws) -> dict:
    """The manifest entry: the spec with `points`, `inliers`, `defects`, `standard_draws`."""
    strays = len(defects.get("stray", {}).get("rows", []))
    return {**entry, "points": len(rows), "inliers": len(rows) - strays, "defects": defects,
            "standard_draws": draws}


def write_defect_entry(entry: dict, folder: Path) -> dict:
    """Generate one defects entry with its seed, write its CSV into `folder`; returns its
    manifest entry."""
    spec = {k: v for k, v in entry.items()
            if k not in ("points", "inliers", "defects", "standard_draws")}
    rows, defects, draws = generate_defects(spec)
    fk.write_curve(Path(folder) / entry["file"], rows)
    return defect_entry(spec, rows, defects, draws)


def main_defects(outdir=HERE) -> list[dict]:
    """Write `outdir/defects/*.csv` and `outdir/defects/manifest.json`; returns the entries."""
    folder = Path(outdir) / "defects"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.csv"):
        old.unlink()
    manifest = []
    for spec in defect_specs():
        entry, rows, defects, draws = resolve_defect_seed(spec)
        fk.write_curve(folder / entry["file"], rows)
        manifest.append(defect_entry(entry, rows, defects, draws))
    doc = {
        "description": "Synthetic hem targets with the defects of real tracings (cut ends, a "
                       "gap, stray points) and known parameters; made by data_synthetic/make.py "
                       "(main_defects).",
        "units": "cm, radians",
        "transform": "as the main set (data_synthetic/manifest.json), even sampling of "
                     "curve_points samples, never reversed; jitter 'free': k = 0, f = 0. Then "
                     "the defects, in this order: cut (rows removed at the start/end), gap "
                     "(the full curve's points start <= i < stop removed), stray (rows of the "
                     "output file displaced by displacement; distance: to the clean curve)",
        "points": "rows in the file; inliers: rows that are not stray",
        "files": manifest,
    }
    (folder / "manifest.json").write_text(json.dumps(doc, indent=1) + "\n")
    return manifest


if __name__ == "__main__":
    _out = sys.argv[1] if len(sys.argv) > 1 else HERE
    main(_out)
    main_defects(_out)
