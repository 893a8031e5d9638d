"""The posterior on repeated drapes: does capture 1's 90 % interval hold capture 2's value?

    .venv/bin/python benchmarks/posterior_redrape.py ../shared/drape_real [--draws D]
        [--chains C] [--samples 1-9] [--json OUT]

Captures 1 and 2 of a sample are the same face of one specimen draped twice. For each sample
(of the `--samples` given, default all), both captures are fitted as the command line fits an
image (`fk.fit_image`, scale 0.137 cm per pixel), capture 1's posterior is drawn
(`fk.posterior`), and the script counts how often capture 1's 90 % interval contains the
value fitted on capture 2, for the quantities the fit identifies with the fabric free
(`fold_height`, `second_level`, `k`, `f`, `excess_cv`, `radius`), beside the same count for
the Gauss–Newton interval `fit ± 1.645·stderr`. A second drape differs from the first by more
than the measurement's noise (the cloth falls differently), so a coverage well below 90 %
says how much of the re-drape difference is the cloth's and not the fit's. Samples 10-12 are
reported apart (the project's hold-out set).

The images have no licence: they are read from the folder given, never copied. Without the
folder the script says so and exits with status 0.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import fitkoch as fk  # noqa: E402

QUANTITIES = ("fold_height", "second_level", "k", "f", "excess_cv", "radius")
HOLDOUT = frozenset({10, 11, 12})
SCALE = 0.137
Z90 = 1.6448536269514722
_NAME = re.compile(r"fabric_0*(\d+)_sample_0*(\d+)_capture_0*(\d+)", re.IGNORECASE)


def _samples(text: str) -> set:
    """`1-9`, `10,11`: a set of sample numbers."""
    out = set()
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out |= set(range(int(lo), int(hi or lo) + 1))
    return out


def pairs(folder: Path, samples: set | None):
    """`{(fabric, sample): {capture: path}}` of the samples with captures 1 and 2."""
    found = defaultdict(dict)
    for path in sorted(folder.glob("*/*.jpg")):
        m = _NAME.search(path.stem)
        if m:
            fabric, sample, capture = (int(g) for g in m.groups())
            if capture in (1, 2) and (samples is None or sample in samples):
                found[(fabric, sample)][capture] = path
    return {key: v for key, v in found.items() if len(v) == 2}


def one(paths: dict, draws: int, chains: int, density: str = "natural") -> dict:
    """Capture 1's posterior and GN intervals, and capture 2's fitted values."""
    first, second = (fk.fit_image(paths[c], scale=SCALE) for c in (1, 2))
    t0 = time.perf_counter()
    post = fk.posterior(first.result, draws=draws, chains=chains, seed=0, prior=density)
    seconds = time.perf_counter() - t0
    out = dict(seconds=seconds, warnings=list(post.warnings), n=(first.result.n,
                                                                 second.result.n))
    for q in QUANTITIES:
        value = getattr(second.result, q)
        s = post.summary.get(q)
        se = first.result.stderr.get(q, math.nan)
        centre = getattr(first.result, q)
        out[q] = dict(value=value, lo=s["lo"] if s else math.nan, hi=s["hi"] if s else math.nan,
                      gn_lo=centre - Z90 * se, gn_hi=centre + Z90 * se)
    return out


def coverage(results: dict, keys) -> dict:
    """Per quantity: the share of samples whose capture-1 interval holds capture 2's value
    (posterior, Gauss-Newton), over the samples `keys` fitted to the same fold count."""
    out = {}
    for q in QUANTITIES:
        hit, gn, count = 0, 0, 0
        for key in keys:
            r = results[key]
            if r["n"][0] != r["n"][1]:
                continue
            v = r[q]
            count += 1
            hit += v["lo"] <= v["value"] <= v["hi"]
            gn += v["gn_lo"] <= v["value"] <= v["gn_hi"]
        out[q] = dict(posterior=hit / count if count else math.nan,
                      gauss_newton=gn / count if count else math.nan, samples=count)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--draws", type=int, default=500)
    ap.add_argument("--chains", type=int, default=2)
    ap.add_argument("--samples", type=_samples, default=None, help="e.g. 1-9 (default: all)")
    ap.add_argument("--density", default="natural", choices=("natural", "coordinates"),
                    help="the posterior's prior (fk.posterior's `prior`)")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    if not args.folder.is_dir():
        print(f"{args.folder}: not found; nothing to evaluate")
        return 0
    found = pairs(args.folder, args.samples)
    t0 = time.perf_counter()
    results = {}
    for key, paths in sorted(found.items()):
        results[key] = one(paths, args.draws, args.chains, args.density)
        r = results[key]
        print(f"fabric {key[0]} sample {key[1]:2d}: n {r['n'][0]}/{r['n'][1]}, "
              f"{r['seconds']:.1f} s{'  ' + '; '.join(r['warnings']) if r['warnings'] else ''}",
              flush=True)
    groups = {"samples 1-9": [k for k in results if k[1] not in HOLDOUT],
              "hold-out 10-12": [k for k in results if k[1] in HOLDOUT]}
    table = {name: coverage(results, keys) for name, keys in groups.items() if keys}
    print(f"\n{len(results)} samples in {time.perf_counter() - t0:.0f} s; "
          "capture 1's 90 % interval holds capture 2's value (same fold count only):")
    for name, cov in table.items():
        print(f"{name}:")
        for q, c in cov.items():
            print(f"  {q:13s} posterior {c['posterior']:5.0%}  Gauss-Newton "
                  f"{c['gauss_newton']:5.0%}  ({c['samples']} samples)")
    if args.json:
        args.json.write_text(json.dumps(dict(
            coverage=table, results={f"{a}-{b}": r for (a, b), r in results.items()}),
            indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
