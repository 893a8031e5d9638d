"""Calibration of the posterior (`fk.posterior`) on hems with known truth.

    .venv/bin/python benchmarks/posterior.py [--hems N] [--start I] [--draws D] [--prior P]
        [--scales sampled|fixed] [--turns marginal|held] [--json OUT]

Makes `N` synthetic hems from hem `I` on (two processes can share the set: `--start 0` and
`--start 50` of 100), open and closed, several fold counts, noise 0.05-0.3 cm, jitter-free
and jittered, some open ones with cut ends or stray points (fixed seeds), fits each
at its fold count with the fabric given (`fit_hem` / `fit_closed`, defaults otherwise),
samples its posterior, and counts how often the 90 % interval contains the truth of `h`, `e1`,
`k` and `f` (for `k` and `f`: the amplitudes of the hem's own draws, `sqrt(3)·rms`, as the fit
reports them), beside the same count for the Gauss–Newton interval `fit ± 1.645·stderr`.
Prints the coverage per parameter, the time per posterior, and its effective draws per second;
`--json` is written after every hem (a run cut off keeps the hems it did).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_cpu_enable_async_dispatch", False)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

import fitkoch as fk  # noqa: E402

PARAMS = ("h", "e1", "k", "f")
Z90 = 1.6448536269514722


def make_hem(i: int, noise_seed: int | None = None, noise_scale: float = 1.0):
    """Hem `i` of the calibration set: `(points, truth, closed, fabric, n)`; `noise_seed`,
    `noise_scale`: the same hem with another draw of its noise, or its noise scaled (0: none),
    for diagnosis."""
    rng = np.random.default_rng(7000 + i)
    closed = i % 4 == 3
    n = int(rng.choice([10, 12, 14, 16])) if closed else int(rng.choice([6, 8, 10, 12]))
    h, e1 = float(rng.uniform(0.35, 0.7)), float(rng.uniform(0.05, 0.35))
    jitter = i % 3          # 0: none, 1: low, 2: high
    noise = float(rng.choice([0.05, 0.1, 0.2, 0.3]))
    if closed:
        radius = float(rng.uniform(10, 14))
        fabric = 2 * np.pi * radius * float(rng.uniform(1.35, 1.6))
        k = (0.0, 0.1, 0.3)[jitter] * 2 * np.pi * radius / (2 * n)
        p = fk.KochParams.round_circle(n, radius=radius, fabric=fabric, h=h, e1=e1, k=k,
                                       f=(0.0, 0.1, 0.4)[jitter])
    else:
        chord = float(rng.uniform(80, 150))
        fabric = chord * float(rng.uniform(1.35, 1.7))
        k = (0.0, 0.1, 0.4)[jitter] * chord / (2 * n)
        p = fk.KochParams(n=n, chord=chord, fabric=fabric, h=h, e1=e1, k=k,
                          f=(0.0, 0.1, 0.4)[jitter])
    curve = fk.buckling_curve(p, key=jax.random.key(7000 + i), points=300, arclength=True)
    eps = rng.normal(scale=noise, size=(300, 2))
    if noise_seed is not None:
        eps = np.random.default_rng(noise_seed).normal(scale=noise, size=(300, 2))
    pts = np.asarray(curve.points) + noise_scale * eps
    div, turn = np.asarray(curve.draws.div), np.asarray(curve.draws.turn)
    if closed:   # shifts about their mean, all n crossings (as the fit reports k)
        shifts = np.append(div * p.k, 0.0)
        shifts = shifts - shifts.mean()
        k_real = float(np.sqrt(3 * np.mean(shifts**2)))
    else:
        k_real = float(np.sqrt(3 * np.mean((div * p.k) ** 2))) if n > 1 else 0.0
    f_real = float(np.sqrt(3 * np.mean((turn * p.f) ** 2)))
    if not closed and i % 5 == 1:   # a defect: ends cut, or stray points
        pts = pts[6:-4]
    elif not closed and i % 5 == 2:
        idx = rng.choice(np.arange(5, len(pts) - 5), size=4, replace=False)
        pts[idx] += rng.normal(size=(4, 2)) * 3.0
    truth = dict(h=h, e1=e1, k=k_real, f=f_real)
    return pts, truth, closed, fabric, n


def _gauss_newton_holds(r, p: str, truth: float) -> bool:
    """Whether the fit's own 90 % interval holds the truth: `fit ± 1.645·stderr`, and for `f`
    where the criterion held the turns (no standard error), `[0, f_upper]`."""
    if p == "f" and not r.turns_fitted:
        return bool(truth <= r.f_upper)
    return bool(abs(getattr(r, p) - truth) <= Z90 * r.stderr[p])


def _fits_only(args) -> int:
    """`--fits-only`: each hem fitted at its count, and whether the fit's own 90 % interval
    holds the truth (`_gauss_newton_holds`), with the held turns' bounds."""
    rows, t_all = [], time.perf_counter()
    for i in range(args.start, args.start + args.hems):
        pts, truth, closed, fabric, n = make_hem(i)
        fit = fk.fit_closed if closed else fk.fit_hem
        r = fit(pts, n=n, fabric=fabric,
                prior=args.prior if args.prior == "fitted" else float(args.prior))
        row = dict(hem=i, closed=closed, n=n, turns_fitted=bool(r.turns_fitted),
                   f_upper=None if r.turns_fitted else r.f_upper)
        for p in PARAMS:
            row[p] = dict(truth=truth[p], fit=getattr(r, p), se=_gauss_newton_holds(r, p, truth[p]))
        rows.append(row)
        print(f"hem {i:3d} {'closed' if closed else 'open  '} n={n:2d} "
              + " ".join(f"{p}:{'+' if row[p]['se'] else '-'}" for p in PARAMS)
              + ("" if r.turns_fitted else f"  turns held, f_upper {r.f_upper:.3f} "
                 f"(truth {truth['f']:.3f})"), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    held = [r for r in rows if not r["turns_fitted"]]
    print(f"\n{len(rows)} hems in {time.perf_counter() - t_all:.0f} s; coverage of the fits' "
          "own 90 % intervals:")
    for p in PARAMS:
        print(f"  {p:3s} {np.mean([r[p]['se'] for r in rows]):6.1%}")
    jittered = [r for r in held if r["f"]["truth"] > 0]
    if held:
        print(f"turns held on {len(held)}: median f_upper "
              f"{np.median([r['f_upper'] for r in held]):.3f}; it holds the truth on "
              f"{sum(r['f']['se'] for r in jittered)} of the {len(jittered)} jittered")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hems", type=int, default=100)
    ap.add_argument("--start", type=int, default=0, help="the first hem's index")
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--density", default="natural", choices=("natural", "coordinates"),
                    help="the posterior's prior (fk.posterior's `prior`)")
    ap.add_argument("--scales", default="sampled", choices=("sampled", "fixed"),
                    help="a fitted prior's scales sampled with the latents (fk.posterior's "
                         "`hierarchical`, the default) or held at the fit's")
    ap.add_argument("--turns", default="marginal", choices=("marginal", "held"),
                    help="turns the criterion held: sampled (fk.posterior's `turns`, the "
                         "default) or held at zero")
    ap.add_argument("--json", help="write the per-hem results here")
    ap.add_argument("--prior", default="0.05", help="the fits' prior: a weight or 'fitted'")
    ap.add_argument("--fits-only", action="store_true",
                    help="no chains: the fits' own 90 %% intervals alone (`fit ± 1.645·stderr`, "
                         "`[0, f_upper]` where the turns are held), in seconds a hem")
    args = ap.parse_args(argv)
    if args.fits_only:
        return _fits_only(args)
    rows, t_all = [], time.perf_counter()
    for i in range(args.start, args.start + args.hems):
        pts, truth, closed, fabric, n = make_hem(i)
        fit = fk.fit_closed if closed else fk.fit_hem
        prior = args.prior if args.prior == "fitted" else float(args.prior)
        r = fit(pts, n=n, fabric=fabric, prior=prior)
        post = fk.posterior(r, draws=args.draws, prior=args.density,
                            hierarchical=args.scales == "sampled", turns=args.turns)
        row = dict(hem=i, closed=closed, n=n, seconds=post.seconds, warnings=list(post.warnings),
                   ess_min=min(post.ess.values()), divergences=post.divergences,
                   turns_fitted=bool(r.turns_fitted))
        for p in PARAMS:
            s = post.summary[p]
            row[p] = dict(truth=truth[p], fit=getattr(r, p), lo=s["lo"], hi=s["hi"],
                          post=bool(s["lo"] <= truth[p] <= s["hi"]),
                          se=_gauss_newton_holds(r, p, truth[p]))
        rows.append(row)
        print(f"hem {i:3d} {'closed' if closed else 'open  '} n={n:2d} "
              + " ".join(f"{p}:{'+' if row[p]['post'] else '-'}{'+' if row[p]['se'] else '-'}"
                         for p in PARAMS)
              + f"  {post.seconds:5.1f} s  ess>={row['ess_min']:.0f} {row['warnings'] or ''}",
              flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))
    print(f"\n{len(rows)} hems in {time.perf_counter() - t_all:.0f} s; coverage of the 90 % "
          "intervals (posterior / Gauss-Newton stderr):")
    for p in PARAMS:
        post = np.mean([r[p]["post"] for r in rows])
        se = np.mean([r[p]["se"] for r in rows])
        print(f"  {p:3s} {post:6.1%}   {se:6.1%}")
    secs = np.median([r["seconds"] for r in rows])
    print(f"median posterior time {secs:.1f} s ({args.draws} draws)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
