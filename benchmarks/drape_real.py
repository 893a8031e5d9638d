"""Evaluate fitkoch on real drape-test silhouettes (a folder of `fabric_NN/*.jpg`).

    .venv/bin/python benchmarks/drape_real.py ../shared/drape_real [--scale 0.137]
        [--every K] [--json OUT.json] [--summary OUT.csv] [--prior P]
        [--save-rows ROWS.json | --rows ROWS.json]

Runs the command line the way a user would (`python -m fitkoch fit FOLDER/*/*.jpg --scale S
--json --summary ...`, one command with its default worker processes, compilation included) and reports per fabric: median
IoU, the fitted node count (mode and spread) against the outline's own, the drape
coefficient, the fitted fold height and (1 - e1)·h (identified with the fabric free; h and e1
alone are not, they are in the JSON), k, f, and the time per image; then the issue's targets
(median IoU >= 0.98, node count right on >= 90 % of images, the whole set <= 120 s).

Does the fit tell fabrics apart? For every quantity, the model's (`n`, fold height, (1-e1)h,
k, f, excess_cv, radius) and the drape test's (drape coefficient, outline nodes, node spacing CV, mean
node amplitude):

- re-drape difference: the median over samples of |capture 1 - capture 2| (the same face of
  one specimen draped twice), beside the spread of the fabrics (the standard deviation, n - 1,
  of the fabrics' means over all their images) and their ratio (re-drape / spread: small means
  the quantity separates fabrics well);
- the fabric named from one image: leave-one-sample-out nearest centroid on z-scored features.
  For each image the four captures of its own sample (its fabric's sample S) are left out; the
  z-scores (mean and standard deviation) and the fabrics' centroids come from the images of all
  the other samples; the image is given the nearest centroid's fabric. Two distances: the
  linear discriminant's (the positive scale quantities as logarithms, Mahalanobis's distance
  in the pooled within-fabric covariance, so that a feature that moves from drape to drape or
  repeats another weighs less), the one the target is judged by, and plain Euclidean distance
  (every feature weighs the same; the table before 2026-12-23). Accuracy with the drape-test
  metrics alone, the model's quantities alone and both (chance 1/5 with five fabrics), on all
  images, on samples 1-9 and on the hold-out samples.

  The discriminant was chosen on samples 1-9 alone (hold-out rows dropped, trained and tested
  leave-one-sample-out among them): of Euclidean, per-feature variance, pooled covariance and
  Ledoit-Wolf shrunk covariance, each on raw and on log scales, it named the fabric best with
  both feature sets (0.922 against 0.872 for the Euclidean distance).

Hold-out: samples 10, 11 and 12 of every fabric are held out. No choice (thresholds, feature
sets, fitting options) is tuned on them; their accuracy is reported apart (their centroids
are still leave-one-sample-out over all samples, hold-out ones included, like every image's).
The project's target: both together at least 10 points above the metrics alone on the hold-out
samples.

`--save-rows FILE.json` keeps the CLI's JSON rows; `--rows FILE.json` reuses them instead of
fitting again (the folder may then be left out).

The images have no licence: they are read from the folder given, never copied. Without the
folder the script says so and exits with status 0 (nothing to evaluate).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent

MODEL = ("n", "fold_height", "second_level", "k", "f", "excess_cv", "radius")
METRICS = ("drape_coefficient", "outline_nodes", "node_spacing_cv", "mean_amplitude")
QUANTITIES = MODEL + METRICS
FEATURE_SETS = {"metrics": METRICS, "model": MODEL, "both": MODEL + METRICS}
HOLDOUT = frozenset({10, 11, 12})
_NAME = re.compile(r"fabric_0*(\d+)_sample_0*(\d+)_capture_0*(\d+)", re.IGNORECASE)


def parse_name(path):
    """(fabric, sample, capture) from a name `.../Fabric_N_Sample_S_Capture_C.jpg`, or None."""
    m = _NAME.search(Path(str(path)).stem)
    return tuple(int(g) for g in m.groups()) if m else None


def value(row, key):
    """A row's quantity as a finite float, or None (failed row, missing or not finite);
    `mean_amplitude` is the mean of the row's `node_amplitudes`."""
    if "error" in row:
        return None
    if key == "mean_amplitude":
        amps = row.get("node_amplitudes")
        v = statistics.fmean(amps) if amps else None
    else:
        v = row.get(key)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _labelled(rows):
    """(fabric, sample, capture, row) for the rows whose file name parses."""
    out = []
    for r in rows:
        name = parse_name(r.get("file", ""))
        if name is not None:
            out.append((*name, r))
    return out


def redrape_table(rows, quantities=QUANTITIES) -> dict:
    """Per quantity: `redrape`, the median over samples of |capture 1 - capture 2|; `spread`,
    the standard deviation (n - 1) of the fabrics' means (each over all the fabric's images);
    `ratio` = redrape / spread; `mean_redrape` (the mean of the differences) and `changed`
    (the fraction of pairs that differ at all: a count's median difference is mostly 0); and
    the counts (`pairs`, `fabrics`). None where undefined."""
    labelled = _labelled(rows)
    out = {}
    for q in quantities:
        by_fabric = defaultdict(list)
        caps = defaultdict(dict)
        for fabric, sample, capture, r in labelled:
            v = value(r, q)
            if v is None:
                continue
            by_fabric[fabric].append(v)
            caps[(fabric, sample)][capture] = v
        diffs = [abs(c[1] - c[2]) for c in caps.values() if 1 in c and 2 in c]
        means = [statistics.fmean(v) for _, v in sorted(by_fabric.items())]
        redrape = statistics.median(diffs) if diffs else None
        spread = statistics.stdev(means) if len(means) >= 2 else None
        ratio = (redrape / spread if redrape is not None and spread else None)
        out[q] = {"redrape": redrape, "spread": spread, "ratio": ratio,
                  "mean_redrape": statistics.fmean(diffs) if diffs else None,
                  "changed": sum(d > 0 for d in diffs) / len(diffs) if diffs else None,
                  "pairs": len(diffs), "fabrics": len(means)}
    return out


# Positive scale quantities, compared as logarithms by the discriminant classifier (their
# spreads grow with their size); floored so that a value at 0 stays finite.
LOG_QUANTITIES = frozenset({"k", "fold_height", "second_level", "radius", "mean_amplitude",
                            "node_spacing_cv", "excess_cv"})
LOG_FLOOR = 1e-3
CLASSIFIERS = ("lda", "centroid")


def nearest_centroid_predictions(rows, features, classifier="centroid"):
    """[(fabric, sample, capture, predicted fabric)] by leave-one-sample-out nearest centroid:
    for each (fabric, sample) its images are left out, the other images give the z-scores
    (mean, std; a constant feature keeps std 1) and the fabrics' centroids, and each of its
    images gets the nearest centroid's fabric. Rows lacking a feature (or failed) are left out.

    `classifier`: "centroid", Euclidean distance in z-scores (every feature weighs the same);
    "lda", linear discriminant analysis: the quantities of `LOG_QUANTITIES` as logarithms, and
    the distance Mahalanobis's in the pooled within-fabric covariance of the training images
    (a feature that moves from drape to drape, or repeats another, weighs less)."""
    import numpy as np

    if classifier not in CLASSIFIERS:
        raise ValueError(f"classifier {classifier!r}: one of {', '.join(CLASSIFIERS)}")
    data = []
    for fabric, sample, capture, r in _labelled(rows):
        vals = [value(r, q) for q in features]
        if None not in vals:
            if classifier == "lda":
                vals = [math.log(max(v, LOG_FLOOR)) if q in LOG_QUANTITIES else v
                        for q, v in zip(features, vals)]
            data.append((fabric, sample, capture, vals))
    if not data:
        return []
    fab = np.array([d[0] for d in data])
    grp = np.array([d[0] * 100_000 + d[1] for d in data])
    x = np.array([d[3] for d in data], dtype=float).reshape(len(data), len(features))
    preds = [None] * len(data)
    for g in np.unique(grp):
        test, train = grp == g, grp != g
        fabrics = np.unique(fab[train])
        if fabrics.size == 0:
            continue
        mu, sd = x[train].mean(axis=0), x[train].std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        z = (x - mu) / sd
        centroids = np.stack([z[train & (fab == f)].mean(axis=0) for f in fabrics])
        diff = z[test][:, None, :] - centroids[None]
        if classifier == "lda":
            within = np.concatenate([z[train & (fab == f)] - c
                                     for f, c in zip(fabrics, centroids)])
            cov = np.atleast_2d(np.cov(within, rowvar=False))
            dist = np.einsum("nki,ij,nkj->nk", diff, np.linalg.pinv(cov), diff)
        else:
            dist = (diff ** 2).sum(axis=-1)
        for i, k in zip(np.flatnonzero(test), dist.argmin(axis=1)):
            preds[i] = int(fabrics[k])
    return [(d[0], d[1], d[2], p) for d, p in zip(data, preds) if p is not None]


def nearest_centroid_accuracy(rows, features, holdout=HOLDOUT, classifier="centroid") -> dict:
    """Accuracy of `nearest_centroid_predictions` on all images, on the samples not in
    `holdout` (`samples_1_9` for the default hold-out) and on the hold-out samples, each
    {accuracy, correct, images}; with the chance level (1 / fabrics)."""
    preds = nearest_centroid_predictions(rows, features, classifier=classifier)
    holdout = frozenset(holdout)

    def acc(keep):
        sel = [(f, p) for f, s, _, p in preds if keep(s)]
        right = sum(f == p for f, p in sel)
        return {"accuracy": right / len(sel) if sel else None, "correct": right,
                "images": len(sel)}

    fabrics = {f for f, *_ in preds}
    return {"features": list(features), "all": acc(lambda s: True),
            "samples_1_9": acc(lambda s: s not in holdout),
            "holdout": acc(lambda s: s in holdout),
            "chance": 1 / len(fabrics) if fabrics else None}


def gain_interval(rows, better, worse, classifier="lda", holdout=HOLDOUT, draws=2000,
                  level=0.9, seed=0) -> dict:
    """How much more often the features `better` name the fabric than `worse`, with a
    bootstrap interval over specimens: the images of one (fabric, sample) share a specimen,
    so the specimens are resampled (within each fabric), not the images. For the samples not
    in `holdout` (`samples_1_9`) and the hold-out ones: {gain, low, high, specimens}, the
    interval the central `level` of `draws` resamplings (fixed `seed`)."""
    import numpy as np

    right = {}
    for feats, key in ((better, "b"), (worse, "w")):
        for f, s, c, p in nearest_centroid_predictions(rows, feats, classifier=classifier):
            right.setdefault((f, s, c), {})[key] = float(p == f)
    both = {k: v for k, v in right.items() if len(v) == 2}
    rng = np.random.default_rng(seed)
    out = {}
    for part, keep in (("samples_1_9", lambda s: s not in holdout),
                       ("holdout", lambda s: s in holdout)):
        per = defaultdict(lambda: [0.0, 0])          # specimen: [sum of b - w, images]
        for (f, s, c), v in both.items():
            if keep(s):
                per[(f, s)][0] += v["b"] - v["w"]
                per[(f, s)][1] += 1
        if not per:
            out[part] = {"gain": None, "low": None, "high": None, "specimens": 0}
            continue
        by_fabric = defaultdict(list)
        for (f, _), v in sorted(per.items()):
            by_fabric[f].append(v)
        groups = [np.array(v) for v in by_fabric.values()]
        total = sum(g[:, 0].sum() for g in groups) / sum(g[:, 1].sum() for g in groups)
        boot = np.empty(draws)
        for i in range(draws):
            picks = [g[rng.integers(0, len(g), len(g))] for g in groups]
            boot[i] = sum(x[:, 0].sum() for x in picks) / sum(x[:, 1].sum() for x in picks)
        lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
        out[part] = {"gain": float(total), "low": float(lo), "high": float(hi),
                     "specimens": len(per)}
    return out


def separation(rows, holdout=HOLDOUT) -> dict:
    """The re-drape table and the three accuracies (metrics, model, both) of `rows` for each
    classifier (`accuracy` with the discriminant, the one the target is judged by;
    `accuracy_centroid` with plain nearest centroid); the accuracies on the images that have
    every quantity, so that the three are comparable."""
    usable = [r for r in rows if all(value(r, q) is not None for q in QUANTITIES)]
    accs = {c: {name: nearest_centroid_accuracy(usable, feats, holdout=holdout, classifier=c)
                for name, feats in FEATURE_SETS.items()} for c in CLASSIFIERS}
    acc = accs["lda"]
    gain = None
    if acc["both"]["holdout"]["accuracy"] is not None and \
            acc["metrics"]["holdout"]["accuracy"] is not None:
        gain = acc["both"]["holdout"]["accuracy"] - acc["metrics"]["holdout"]["accuracy"]
    gains = {f"{b}_over_metrics": gain_interval(usable, FEATURE_SETS[b], METRICS,
                                                 holdout=holdout) for b in ("both", "model")}
    return {"redrape": redrape_table(rows), "classifier": "lda", "accuracy": acc,
            "accuracy_centroid": accs["centroid"], "holdout_samples": sorted(holdout),
            "holdout_gain_both_over_metrics": gain, "gains": gains}


def print_separation(sep: dict):
    print("\nre-drape (median |capture 1 - capture 2|) against the spread of the fabric means "
          "(std); ratio small: separates fabrics")
    print(f"{'quantity':18s} {'kind':7s} {'re-drape':>9s} {'spread':>9s} {'ratio':>7s} "
          f"{'pairs':>5s} {'mean':>9s} {'changed':>7s}")
    fmt = lambda v, w, p: f"{v:{w}.{p}f}" if v is not None else f"{'-':>{w}s}"  # noqa: E731
    for q, t in sep["redrape"].items():
        kind = "model" if q in MODEL else "metric"
        print(f"{q:18s} {kind:7s} {fmt(t['redrape'], 9, 4)} {fmt(t['spread'], 9, 4)} "
              f"{fmt(t['ratio'], 7, 3)} {t['pairs']:5d} {fmt(t['mean_redrape'], 9, 4)} "
              f"{fmt(t['changed'], 7, 2)}")
    titles = {"accuracy": "linear discriminant: log scales, pooled within-fabric covariance",
              "accuracy_centroid": "nearest centroid, z-scores"}
    for key, title in titles.items():
        acc = sep[key]
        chance = acc["both"]["chance"]
        print(f"\nfabric from one image (leave-one-sample-out {title}; chance {chance:.2f}):"
              if chance else "\nfabric from one image: no usable images")
        print(f"{'features':9s} {'all':>13s} {'samples 1-9':>13s} {'hold-out':>13s}")
        for name, a in acc.items():
            cells = [f"{a[k]['accuracy']:.3f} ({a[k]['images']:3d})"
                     if a[k]["accuracy"] is not None else f"{'-':>13s}"
                     for k in ("all", "samples_1_9", "holdout")]
            print(f"{name:9s} " + " ".join(f"{c:>13s}" for c in cells))
    print("\ngain over the metrics alone (discriminant), with a 90 % interval by resampling "
          "specimens:")
    for name, g in sep.get("gains", {}).items():
        cells = [f"{g[k]['gain']:+.3f} [{g[k]['low']:+.3f}, {g[k]['high']:+.3f}]"
                 if g[k]["gain"] is not None else "-" for k in ("samples_1_9", "holdout")]
        print(f"{name:17s} samples 1-9 {cells[0]:>24s}   hold-out {cells[1]:>24s}")


def run_cli(images, scale: float, summary: Path, env=None, jobs=None, prior=None):
    cmd = [sys.executable, "-m", "fitkoch", "fit", *map(str, images), "--scale", str(scale),
           "--json", "--summary", str(summary)] + ([f"--jobs={jobs}"] if jobs else []) + (
           ["--prior", str(prior)] if prior is not None else [])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE.parent, env=env)
    seconds = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"fitkoch fit failed (status {proc.returncode}): {proc.stderr[-2000:]}")
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    return rows, seconds


def report(rows, seconds: float) -> dict:
    by = defaultdict(list)
    for r in rows:
        by[Path(r["file"]).parent.name].append(r)
    out = {"fabrics": {}, "images": len(rows),
           "seconds": round(seconds, 1) if seconds is not None else None}
    for fabric, group in sorted(by.items()):
        ok = [r for r in group if "error" not in r]
        nodes = Counter(r["nodes"] for r in ok)
        med = (lambda key: round(statistics.median(r[key] for r in ok), 4)) if ok else None
        out["fabrics"][fabric] = {
            "images": len(group), "failed": len(group) - len(ok),
            "median_iou": med("iou") if ok else None,
            "nodes_mode": nodes.most_common(1)[0][0] if ok else None,
            "nodes_range": [min(nodes), max(nodes)] if ok else None,
            "nodes_right": sum(r["nodes"] == r["outline_nodes"] for r in ok),
            "median_dc": med("drape_coefficient") if ok else None,
            **({f"median_{k}": med(k) for k in ("h", "e1", "k", "f", "fold_height",
                                                   "second_level")} if ok else {}),
            "converged": sum(bool(r["converged"]) for r in ok),
            "median_seconds": med("seconds") if ok else None,
        }
    ok = [r for r in rows if "error" not in r]
    out["median_iou"] = round(statistics.median(r["iou"] for r in ok), 4) if ok else None
    out["nodes_right_fraction"] = (round(sum(r["nodes"] == r["outline_nodes"] for r in ok)
                                         / len(rows), 4) if rows else None)
    out["targets"] = {
        "median_iou": {"target": 0.98, "value": out["median_iou"],
                       "met": out["median_iou"] is not None and out["median_iou"] >= 0.98},
        "nodes_right_fraction": {"target": 0.9, "value": out["nodes_right_fraction"],
                                 "met": (out["nodes_right_fraction"] or 0) >= 0.9},
        "set_seconds": {"target": 120, "value": out["seconds"],
                        "met": seconds is not None and seconds <= 120},
    }
    out["separation"] = sep = separation(rows)
    gain = sep["holdout_gain_both_over_metrics"]
    out["targets"]["holdout_both_over_metrics"] = {
        "target": 0.1, "value": round(gain, 4) if gain is not None else None,
        "met": gain is not None and gain >= 0.1 - 1e-9}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="the drape_real folder (fabric_NN/*.jpg)")
    ap.add_argument("--scale", type=float, default=0.137, help="cm per pixel (0.137)")
    ap.add_argument("--every", type=int, default=1, help="every K-th image only (1: all)")
    ap.add_argument("--json", help="also write the report here")
    ap.add_argument("--summary", help="keep the CLI's summary CSV here")
    ap.add_argument("--jobs", type=int, help="the CLI's --jobs (default: its own, a worker "
                    "per CPU)")
    ap.add_argument("--prior", help="the CLI's --prior (default: its own)")
    ap.add_argument("--rows", help="reuse the JSON rows of an earlier run (--save-rows) "
                    "instead of fitting")
    ap.add_argument("--save-rows", help="write the CLI's JSON rows (and the time) here")
    args = ap.parse_args(argv)
    if args.rows:
        saved = json.loads(Path(args.rows).read_text())
        rows, seconds = (saved, None) if isinstance(saved, list) else (saved["rows"],
                                                                       saved.get("seconds"))
    else:
        if args.folder is None:
            ap.error("a folder or --rows is needed")
        folder = Path(args.folder)
        images = sorted(folder.glob("*/*.jpg"))[:: max(1, args.every)]
        if not images:
            print(f"{folder}: no drape-test images here; nothing to evaluate")
            return 0
        with tempfile.TemporaryDirectory() as tmp:
            summary = Path(args.summary) if args.summary else Path(tmp) / "summary.csv"
            rows, seconds = run_cli(images, args.scale, summary, env=dict(os.environ),
                                    jobs=args.jobs, prior=args.prior)
    if args.save_rows:
        Path(args.save_rows).write_text(json.dumps({"rows": rows, "seconds": seconds}))
    out = report(rows, seconds)
    if seconds is None:
        print(f"{len(rows)} images (rows of {args.rows}: time not saved)")
    else:
        print(f"{len(rows)} images in {seconds:.1f} s ({seconds / max(len(rows), 1):.2f} s "
              "each, compilation included)")
    print("(the fabric length is free, so h, e1 and the fabric trade off: the table gives the "
          "identified fold height A and (1-e1)h; the JSON has h and e1 too)")
    print(f"{'fabric':10s} {'imgs':>4s} {'IoU':>6s} {'nodes':>8s} {'right':>6s} {'DC':>6s} "
          f"{'A cm':>6s} {'(1-e1)h':>7s} {'k':>6s} {'f':>6s} {'s/img':>6s}")
    for fabric, f in out["fabrics"].items():
        if f["median_iou"] is None:
            print(f"{fabric:10s} {f['images']:4d} all failed")
            continue
        print(f"{fabric:10s} {f['images']:4d} {f['median_iou']:6.3f} "
              f"{f['nodes_mode']:3d} {f['nodes_range'][0]:2d}-{f['nodes_range'][1]:<2d} "
              f"{f['nodes_right']:3d}/{f['images']:<2d} {f['median_dc']:6.3f} "
              f"{f['median_fold_height']:6.3f} {f['median_second_level']:7.3f} "
              f"{f['median_k']:6.2f} {f['median_f']:6.2f} "
              f"{f['median_seconds']:6.2f}")
    print_separation(out["separation"])
    for name, t in out["targets"].items():
        print(f"target {name}: {t['value']} ({'met' if t['met'] else 'NOT met'}; {t['target']})")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
