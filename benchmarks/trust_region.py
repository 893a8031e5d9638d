"""Levenberg–Marquardt's trust region: fitkoch's (`fitkoch.FitOptions().lm_trust`) against
optimistix's default (`optx.ClassicalTrustRegion()`), on the synthetic targets.

    python benchmarks/trust_region.py            # steps of the fixed-n problem, open targets
    python benchmarks/trust_region.py --fits 2   # and whole fits (fold search included), timed

For each open target of `data_synthetic/`: the fixed-n arc-length problem with every latent
free (the benchmark's, `run._lm_problems`: the 8 best grid starts at the true fold count and
fabric), solved from each start with both regions; the total steps and the relative
difference of the best costs. With `--fits R`: every target (open and closed) fitted whole
(`fit_hem` / `fit_closed`, fabric given, fold count searched) with each region in turn
(`options=FitOptions(lm_trust=...)`), `R` rounds after one that compiles; the best time of
each, and the fold counts found.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optimistix as optx  # noqa: E402

import fitkoch as fk  # noqa: E402
from fitkoch import _fit  # noqa: E402
from fitkoch._fit.lm import _solver  # noqa: E402
from fitkoch._fit.problems import _take  # noqa: E402
from fitkoch._fit.residuals import _residuals  # noqa: E402
import run as bench  # noqa: E402

REGIONS = {"fitkoch": fk.FitOptions().lm_trust, "optimistix": None}


def _solvers():
    ours = _solver("lm", fk.FitOptions())
    return {"fitkoch": ours,
            "optimistix": eqx.tree_at(lambda s: s.search, ours, optx.ClassicalTrustRegion())}


def fixed_n_steps(entry: dict) -> dict:
    """Total steps over the starts and the best cost, per region, for one open target."""
    n, fabric = int(entry["n"]), float(entry["fabric"])
    target = _fit.prepare_target(fk.read_curve(bench.ROOT / "data_synthetic" / "hems"
                                               / entry["file"]))
    thetas, per, shared, spec, _ = bench._lm_problems(target, n, fabric, bench.FIT_BATCH)
    out = {}
    for name, solver in _solvers().items():
        @jax.jit
        def run(th, a, solver=solver):
            sol = optx.least_squares(lambda y, b: _residuals(y, b, spec), solver, th, a,
                                     max_steps=256, throw=False)
            return sol.stats["num_steps"], jnp.sum(sol.state.f_info.residual ** 2)

        solved = [run(_take(thetas, i), {**shared, **_take(per, i)})
                  for i in range(len(per["sign"]))]
        out[name] = (sum(int(s) for s, _ in solved), min(float(c) for _, c in solved))
    return out


def _fit_whole(entry: dict, options: fk.FitOptions):
    points = fk.read_curve(bench.ROOT / "data_synthetic" / "hems" / entry["file"])
    fit = _fit.fit_closed if entry["closed"] else _fit.fit_hem
    return fit(points, fabric=entry["fabric"], options=options)


def whole_fits(entries, rounds: int) -> dict:
    """The best time of each target's whole fit and its fold count, per region."""
    times = {name: {e["file"]: [] for e in entries} for name in REGIONS}
    found = {}
    for r in range(rounds + 1):
        for name, region in REGIONS.items():
            options = fk.FitOptions(lm_trust=region)
            for e in entries:
                t0 = time.perf_counter()
                res = _fit_whole(e, options)
                if r:
                    times[name][e["file"]].append(time.perf_counter() - t0)
                found[name, e["file"]] = res.n
    return {name: {f: (min(t), found[name, f]) for f, t in by.items()}
            for name, by in times.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fits", type=int, default=0, metavar="R",
                    help="also time whole fits of every target, R rounds (default: no)")
    opts = ap.parse_args(argv)
    entries = bench._manifest()
    total = dict.fromkeys(REGIONS, 0)
    print(f"fixed-n problem, {bench.FIT_BATCH} starts each: steps (fitkoch / optimistix)")
    for e in entries:
        if e["closed"]:
            continue
        row = fixed_n_steps(e)
        for name in REGIONS:
            total[name] += row[name][0]
        rel = row["fitkoch"][1] / row["optimistix"][1] - 1
        print(f"  {e['file']:40s} {row['fitkoch'][0]:5d} / {row['optimistix'][0]:5d}   "
              f"best cost {rel:+.1e}", flush=True)
    print(f"  {'all':40s} {total['fitkoch']:5d} / {total['optimistix']:5d}")
    if opts.fits:
        res = whole_fits(entries, opts.fits)
        print(f"whole fits, best of {opts.fits} rounds: seconds (fitkoch / optimistix), n found")
        for e in entries:
            (ta, na), (tb, nb) = res["fitkoch"][e["file"]], res["optimistix"][e["file"]]
            print(f"  {e['file']:40s} {ta:6.3f} / {tb:6.3f}   n {na} / {nb} (true {e['n']})")
        print(f"  {'all':40s} {sum(t for t, _ in res['fitkoch'].values()):6.2f} / "
              f"{sum(t for t, _ in res['optimistix'].values()):6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
