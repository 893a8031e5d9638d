"""The posterior on repeated drapes: does capture 1's 90 % interval hold capture 2's value?

    .venv/bin/python benchmarks/posterior_redrape.py ../shared/drape_real [--draws D]
        [--chains C] [--warmup W] [--spread S] [--samples 1-9] [--against fit|posterior]
        [--json OUT]

Captures 1 and 2 of a sample are the same face of one specimen draped twice. For each sample
(of the `--samples` given, default all), both captures are fitted as the command line fits an
image (`fk.fit_image`, scale 0.137 cm per pixel), capture 1's posterior is drawn
(`fk.posterior`), and the script counts how often capture 1's 90 % interval contains the
value fitted on capture 2, for the quantities the fit identifies with the fabric free
(`fold_height`, `second_level`, `k`, `f`, `excess_cv`, `radius`), beside the same count for
the Gauss–Newton interval `fit ± 1.645·stderr`. With `--against posterior` capture 2's
posterior is drawn too, and capture 1's posterior interval is held against capture 2's
posterior median (the same estimator on both captures: on a real drape the posterior's
median can lie off the least-squares fit, and the tables say how often capture 1's own fit
lies inside its own interval). A second drape differs from the first by more
than the measurement's noise (the cloth falls differently), so a coverage well below 90 %
says how much of the re-drape difference is the cloth's and not the fit's. Samples 10-12 are
reported apart (the project's hold-out set).

A real drape's posterior is rugged: chains started together at the density's mode drift
apart into different latent configurations (turn and shift patterns that fit the outline
about equally) and do not come back within a few hundred draws. The chains are pooled (a
mixture, each chain one equal part), so an interval spans what the chains visited, and each
sample's between-chain split R-hat (`rhat_max`, over the quantities counted) is kept and the
coverage is also given for the samples whose chains agree (`rhat_max` <= `MIXED`). Beside
each coverage, `(xW)`: how much wider the intervals would have to be (about their centres)
to hold capture 2's value in 90 % of the samples.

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
MIXED = 1.1   # a sample whose chains' split R-hat stays below this counts as mixed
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


def one(paths: dict, draws: int, chains: int, density: str = "natural", warmup: int = 100,
        spread: float = 0.0, against: str = "fit") -> dict:
    """Capture 1's posterior and GN intervals, and capture 2's fitted values (and, with
    `against="posterior"`, capture 2's posterior medians)."""
    first, second = (fk.fit_image(paths[c], scale=SCALE) for c in (1, 2))
    t0 = time.perf_counter()
    post = fk.posterior(first.result, draws=draws, chains=chains, warmup=warmup, seed=0,
                        prior=density, spread=spread)
    seconds = time.perf_counter() - t0
    post2 = None
    if against == "posterior":
        post2 = fk.posterior(second.result, draws=draws, chains=chains, warmup=warmup,
                             seed=0, prior=density, spread=spread)
    out = dict(seconds=seconds, warnings=list(post.warnings), n=(first.result.n,
                                                                 second.result.n),
               fit_warnings=list(first.result.warnings), divergences=post.divergences,
               rhat_max=max(post.rhat.get(q, 1.0) for q in QUANTITIES),
               ess_min=min(post.ess.get(q, math.inf) for q in QUANTITIES),
               upper_limits=dict(post.upper_limits))
    for q in QUANTITIES:
        value = getattr(second.result, q)
        s = post.summary.get(q)
        se = first.result.stderr.get(q, math.nan)
        centre = getattr(first.result, q)
        gn = (centre - Z90 * se, centre + Z90 * se)
        if q == "f" and not first.result.turns_fitted:   # no standard error: its bound
            gn = (0.0, first.result.f_upper)
        out[q] = dict(value=value, fit=centre, lo=s["lo"] if s else math.nan,
                      hi=s["hi"] if s else math.nan, gn_lo=gn[0], gn_hi=gn[1], rhat=post.rhat.get(q, math.nan),
                      chain_medians=[float(v) for v in
                                     _chain_medians(post.draws.get(q))])
        if post2 is not None and q in post2.summary:
            out[q]["value_posterior"] = post2.summary[q]["median"]
    return out


def _value(v: dict, kind: str) -> float:
    """Capture 2's value that capture 1's interval (`kind` "": the posterior's, "gn_": the
    Gauss-Newton one) is held against: the same estimator on both captures, capture 2's
    posterior median where it was drawn (`--against posterior`), else its fit."""
    return v.get("value_posterior", v["value"]) if kind == "" else v["value"]


def _chain_medians(v):
    import numpy as np

    return [] if v is None else np.median(np.asarray(v), axis=1)


def coverage(results: dict, keys, same_n: bool = True) -> dict:
    """Per quantity: the share of samples whose capture-1 interval holds capture 2's value
    (posterior, Gauss-Newton), over the samples `keys` (those fitted to the same fold count
    on both captures with `same_n`)."""
    out = {}
    for q in QUANTITIES:
        hit, gn, own, count = 0, 0, 0, 0
        for key in keys:
            r = results[key]
            if same_n and r["n"][0] != r["n"][1]:
                continue
            v = r[q]
            count += 1
            hit += v["lo"] <= _value(v, "") <= v["hi"]
            gn += v["gn_lo"] <= _value(v, "gn_") <= v["gn_hi"]
            own += v["lo"] <= v["fit"] <= v["hi"]
        out[q] = dict(posterior=hit / count if count else math.nan,
                      gauss_newton=gn / count if count else math.nan, samples=count,
                      own_fit=own / count if count else math.nan,
                      posterior_widening=_widening(results, keys, q, same_n, ""),
                      gauss_newton_widening=_widening(results, keys, q, same_n, "gn_"))
    return out


def _widening(results: dict, keys, q: str, same_n: bool, kind: str) -> float:
    """The factor by which capture 1's intervals (`kind` "": the posterior's, "gn_": the
    Gauss-Newton ones) would have to widen about their centres to hold capture 2's value in
    90 % of the samples: the 90 % quantile of `|value − centre| / half-width`."""
    import numpy as np

    ratios = []
    for key in keys:
        r = results[key]
        if same_n and r["n"][0] != r["n"][1]:
            continue
        v = r[q]
        lo, hi, value = v[kind + "lo"], v[kind + "hi"], _value(v, kind)
        if math.isfinite(lo) and math.isfinite(hi) and hi > lo and math.isfinite(value):
            ratios.append(abs(value - (lo + hi) / 2) / ((hi - lo) / 2))
    return float(np.quantile(ratios, 0.9)) if ratios else math.nan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--draws", type=int, default=400, help="in all, over the chains")
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=100, help="adaptation steps per chain")
    ap.add_argument("--spread", type=float, default=0.0,
                    help="chains but the first from displaced starts (fk.posterior's `spread`)")
    ap.add_argument("--samples", type=_samples, default=None, help="e.g. 1-9 (default: all)")
    ap.add_argument("--density", default="natural", choices=("natural", "coordinates"),
                    help="the posterior's prior (fk.posterior's `prior`)")
    ap.add_argument("--against", default="fit", choices=("fit", "posterior"),
                    help="what capture 1's posterior interval is held against: capture 2's "
                         "fit, or (drawing capture 2's posterior too) its posterior median")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--tables", type=Path, nargs="+", metavar="JSON",
                    help="no sampling: the tables of earlier runs' --json files, pooled")
    args = ap.parse_args(argv)
    if args.tables:
        results = {}
        for path in args.tables:
            for name, r in json.loads(path.read_text())["results"].items():
                results[tuple(int(v) for v in name.split("-"))] = r
        _print_tables(results)
        return 0
    if not args.folder.is_dir():
        print(f"{args.folder}: not found; nothing to evaluate")
        return 0
    found = pairs(args.folder, args.samples)
    t0 = time.perf_counter()
    results = {}
    for key, paths in sorted(found.items()):
        results[key] = one(paths, args.draws, args.chains, args.density, args.warmup,
                           args.spread, args.against)
        r = results[key]
        print(f"fabric {key[0]} sample {key[1]:2d}: n {r['n'][0]}/{r['n'][1]}, "
              f"{r['seconds']:.1f} s, R-hat <= {r['rhat_max']:.2f}, "
              f"{r['divergences']} divergences, "
              + " ".join(f"{q}:{'+' if r[q]['lo'] <= _value(r[q], '') <= r[q]['hi'] else '-'}"
                         f"{'+' if r[q]['gn_lo'] <= _value(r[q], 'gn_') <= r[q]['gn_hi'] else '-'}"
                         for q in QUANTITIES), flush=True)
        if args.json:   # after every sample: a long run's results survive its end
            _write(args.json, {}, results)
    print(f"\n{len(results)} samples in {time.perf_counter() - t0:.0f} s")
    table = _print_tables(results)
    secs = sorted(r["seconds"] for r in results.values())
    if secs:
        print(f"median posterior {secs[len(secs) // 2]:.1f} s ({args.chains} chains, "
              f"{args.draws} draws in all, {args.warmup} warm-up steps each)")
    if args.json:
        _write(args.json, table, results)
    return 0


def _print_tables(results: dict) -> dict:
    """The coverage tables (`coverage`) of `results` by group, printed; **returns** them."""
    groups = {"samples 1-9": [k for k in results if k[1] not in HOLDOUT],
              "hold-out 10-12": [k for k in results if k[1] in HOLDOUT]}
    groups.update({f"{name}, chains mixed (R-hat <= {MIXED})":
                   [k for k in keys if results[k]["rhat_max"] <= MIXED]
                   for name, keys in list(groups.items())})
    table = {}
    for same_n in (True, False):
        for name, keys in groups.items():
            if keys:
                label = f"{name}, {'same fold count' if same_n else 'every pair'}"
                table[label] = coverage(results, keys, same_n)
    drawn = any("value_posterior" in r[q] for r in results.values() for q in QUANTITIES
                if q in r)
    print("capture 1's 90 % interval holds capture 2's value"
          + (" (the posterior's: capture 2's posterior median; Gauss-Newton's: its fit):"
             if drawn else " (its fit):"))
    for name, cov in table.items():
        if not any(c["samples"] for c in cov.values()):
            continue
        print(f"{name}:")
        for q, c in cov.items():
            print(f"  {q:13s} posterior {c['posterior']:5.0%} (x{c['posterior_widening']:5.1f})"
                  f"  Gauss-Newton {c['gauss_newton']:5.0%} (x{c['gauss_newton_widening']:5.1f})"
                  f"  ({c['samples']} samples; capture 1's own fit inside its posterior "
                  f"interval {c['own_fit']:.0%})")
    return table


def _write(path: Path, table: dict, results: dict):
    path.write_text(json.dumps(dict(
        coverage=table, results={f"{a}-{b}": r for (a, b), r in results.items()}), indent=1))


if __name__ == "__main__":
    sys.exit(main())
