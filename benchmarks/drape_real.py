"""Evaluate fitkoch on real drape-test silhouettes (a folder of `fabric_NN/*.jpg`).

    .venv/bin/python benchmarks/drape_real.py ../shared/drape_real [--scale 0.137]
        [--every K] [--json OUT.json] [--summary OUT.csv] [--prior P]

Runs the command line the way a user would (`python -m fitkoch fit FOLDER/*/*.jpg --scale S
--json --summary ...`, one command with its default worker processes, compilation included) and reports per fabric: median
IoU, the fitted node count (mode and spread) against the outline's own, the drape
coefficient, the fitted fold height and (1 - e1)·h (identified with the fabric free; h and e1
alone are not, they are in the JSON), k, f, and the time per image; then the issue's targets
(median IoU >= 0.98, node count right on >= 90 % of images, the whole set <= 120 s).

The images have no licence: they are read from the folder given, never copied. Without the
folder the script says so and exits with status 0 (nothing to evaluate).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent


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
    out = {"fabrics": {}, "images": len(rows), "seconds": round(seconds, 1)}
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
        "set_seconds": {"target": 120, "value": out["seconds"], "met": seconds <= 120},
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="the drape_real folder (fabric_NN/*.jpg)")
    ap.add_argument("--scale", type=float, default=0.137, help="cm per pixel (0.137)")
    ap.add_argument("--every", type=int, default=1, help="every K-th image only (1: all)")
    ap.add_argument("--json", help="also write the report here")
    ap.add_argument("--summary", help="keep the CLI's summary CSV here")
    ap.add_argument("--jobs", type=int, help="the CLI's --jobs (default: its own, a worker "
                    "per CPU)")
    ap.add_argument("--prior", help="the CLI's --prior (default: its own)")
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    images = sorted(folder.glob("*/*.jpg"))[:: max(1, args.every)]
    if not images:
        print(f"{folder}: no drape-test images here; nothing to evaluate")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(args.summary) if args.summary else Path(tmp) / "summary.csv"
        rows, seconds = run_cli(images, args.scale, summary, env=dict(os.environ),
                                jobs=args.jobs, prior=args.prior)
    out = report(rows, seconds)
    print(f"{len(rows)} images in {seconds:.1f} s ({seconds / max(len(rows), 1):.2f} s each, "
          "compilation included)")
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
    for name, t in out["targets"].items():
        print(f"target {name}: {t['value']} ({'met' if t['met'] else 'NOT met'}; {t['target']})")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
