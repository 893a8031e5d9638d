"""Fit the synthetic targets against their manifest and print the recovery table.

    .venv/bin/python data_synthetic/evaluate.py [--open-only] [--search] [--json] [--prior P]

By default each target is fitted with its true fold count and fabric length given; `--search`
chooses the fold count by the criterion instead (n = 2..24 open, 4..24 closed), the issue's
acceptance set-up (tests/test_recovery.py asserts it). Prints one row per target: |Δh|, |Δe1|, rms against
1.5·noise + 0.05 cm, and the time of the fit (compilation included on the first fit of each
fold count).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import fitkoch as fk  # noqa: E402
from fitkoch import _fit  # noqa: E402


def evaluate(entry: dict, search: bool, prior=0.05) -> dict:
    pts = fk.read_curve(HERE / "hems" / entry["file"])
    t0 = time.perf_counter()
    if entry["closed"]:
        r = _fit.fit_closed(pts, n=None if search else entry["n"], fabric=entry["fabric"],
                            prior=prior)
    else:
        r = _fit.fit_hem(pts, n=None if search else entry["n"], fabric=entry["fabric"],
                         prior=prior)
    seconds = time.perf_counter() - t0
    return dict(file=entry["file"], jitter=entry["jitter"], noise=entry["noise"],
                n_true=entry["n"], n=r.n, dh=abs(r.h - entry["h"]), de1=abs(r.e1 - entry["e1"]),
                rms=r.rms, rms_limit=1.5 * entry["noise"] + 0.05, converged=r.converged,
                k_true=entry["k"], k=r.k, f_true=entry["f"], f=r.f, turns_fitted=r.turns_fitted,
                seconds=seconds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--open-only", action="store_true")
    ap.add_argument("--search", action="store_true", help="choose n by the criterion")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--prior", default="0.05",
                    help="the latents' prior: a weight (default 0.05) or 'fitted'")
    args = ap.parse_args(argv)
    prior = args.prior if args.prior == "fitted" else float(args.prior)
    manifest = json.loads((HERE / "manifest.json").read_text())
    entries = [e for e in manifest["files"] if not (args.open_only and e["closed"])]
    entries.sort(key=lambda e: (e["closed"], e["n"]))
    for e in entries:
        row = evaluate(e, args.search, prior)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            ok = (row["n"] == row["n_true"] and row["rms"] <= row["rms_limit"]
                  and (row["jitter"] == "high" or (row["dh"] <= 0.05 and row["de1"] <= 0.05)))
            print(f"{row['file']:42s} n {row['n']:2d}/{row['n_true']:2d}  |dh| {row['dh']:.3f}  "
                  f"|de1| {row['de1']:.3f}  rms {row['rms']:.3f} (<= {row['rms_limit']:.3f})  "
                  f"k {row['k']:.2f}/{row['k_true']:.2f}  f {row['f']:.2f}/{row['f_true']:.2f}  "
                  f"{'conv' if row['converged'] else 'NOT conv'}  {row['seconds']:5.1f} s  "
                  f"{'ok' if ok else 'MISS'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
