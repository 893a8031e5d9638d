"""Does an image fit's stopping rule move what it reports? Real drape tests fitted twice.

    .venv/bin/python benchmarks/settle_real.py ../shared/drape_real [--samples 1,4,7]
        [--tight 50,1e-5,1000] [--rule 25,1e-2,200] [--tight-rows T.json] [--json OUT.json]

`fit_image` stops its nearest-point fits loosely (`IMAGE_FIT`: a round of 25 steps that
lowers the cost by less than 1 %), where a hem's fit stops at 0.1 % a round of 50. Each
photo (captures 1 and 2 of the samples given, every fabric; and of the hold-out samples 10,
11, 12, reported apart) is fitted as shipped and with a tight rule (`--tight steps,fraction,
max_steps`: by default rounds of 50 steps, 1e-5, up to 1000 steps), and for each reported
quantity the script prints the median of |shipped - tight| beside the fit's own standard
error and beside the re-drape difference (the median |capture 1 - capture 2| of the shipped
fits): a stopping rule whose changes are a small part of the re-drape difference does not
change what the fit says about the cloth. It also prints the cost left (the shipped fit's
data sum of squares less the tight one's, over the tight fit's noise variance: a
chi-square difference) and whether the fold counts agree.

`--rule steps,fraction,max_steps` measures another rule in the shipped one's place (a
candidate, held against the same tight fits); `--tight-rows FILE` keeps the tight fits'
rows there (read when the file exists, else written), so that several candidates are held
against one set of tight fits without fitting them again.

Nothing here is tuned: the rule measured is the shipped one. The photos have no licence:
they are read from the folder given, never copied; without the folder the script says so
and exits with status 0.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

QUANTITIES = ("fold_height", "second_level", "k", "f", "radius", "excess_cv", "h", "e1")
HOLDOUT = (10, 11, 12)
SCALE = 0.137


def _fit(path: Path, settle, max_steps) -> dict:
    from fitkoch._fit.image import fit_image

    t0 = time.perf_counter()
    fit = fit_image(path, scale=SCALE, settle=settle, max_steps=max_steps)
    r = fit.result
    row = {q: float(getattr(r, q)) for q in QUANTITIES}
    row.update(file=path.name, n=r.n, rss=float(r.rss), points=int(r.points_count),
               steps=r.steps, iou=float(fit.iou), seconds=time.perf_counter() - t0,
               stderr={q: float(v) for q, v in r.stderr.items()})
    return row


def _sample_and_capture(name: str) -> tuple[str, str]:
    # Fabric_F_Sample_S_Capture_C.jpg -> ("Fabric_F_Sample_S", "C")
    stem, capture = name.rsplit(".", 1)[0].rsplit("_Capture_", 1)
    return stem, capture


def compare(shipped: list, tight: list) -> dict:
    """The table of one group of photos: per quantity the medians of |shipped - tight|,
    of that over the shipped fit's standard error, the re-drape difference, their ratio;
    the chi-square differences; the fold counts that agree."""
    pairs = [(a, b) for a, b in zip(shipped, tight) if a["n"] == b["n"]]
    captures = {}
    for r in shipped:
        stem, c = _sample_and_capture(r["file"])
        captures.setdefault(stem, {})[c] = r
    out = {"photos": len(shipped), "same_n": len(pairs), "quantities": {}}
    for q in QUANTITIES:
        moved = [abs(a[q] - b[q]) for a, b in pairs]
        scaled = [abs(a[q] - b[q]) / a["stderr"][q] for a, b in pairs
                  if a["stderr"].get(q, 0) > 0]
        redrape = [abs(c["1"][q] - c["2"][q]) for c in captures.values()
                   if "1" in c and "2" in c and c["1"]["n"] == c["2"]["n"]]
        m, rd = statistics.median(moved), statistics.median(redrape) if redrape else float("nan")
        out["quantities"][q] = dict(moved=m, moved_over_stderr=statistics.median(scaled)
                                    if scaled else float("nan"), redrape=rd,
                                    ratio=m / rd if rd > 0 else float("nan"))
    chi2 = sorted((a["rss"] - b["rss"]) / (b["rss"] / (2 * b["points"])) for a, b in pairs)
    out["chi2_left"] = dict(median=statistics.median(chi2), max=chi2[-1], min=chi2[0])
    out["iou"] = (statistics.median(r["iou"] for r in shipped),
                  statistics.median(r["iou"] for r in tight))
    out["seconds"] = (sum(r["seconds"] for r in shipped), sum(r["seconds"] for r in tight))
    out["steps"] = (statistics.median(r["steps"] for r in shipped),
                    statistics.median(r["steps"] for r in tight))
    return out


def _print(name: str, t: dict) -> None:
    print(f"\n{name}: {t['photos']} photos, the same fold count in {t['same_n']}; steps "
          f"(median) {t['steps'][0]:.0f} shipped, {t['steps'][1]:.0f} tight; time "
          f"{t['seconds'][0]:.1f} s shipped, {t['seconds'][1]:.1f} s tight; median IoU "
          f"{t['iou'][0]:.5f} / {t['iou'][1]:.5f}")
    print(f"cost left by the shipped rule (chi-square, over the tight fit's noise): median "
          f"{t['chi2_left']['median']:.2f}, from {t['chi2_left']['min']:.1f} to "
          f"{t['chi2_left']['max']:.1f}")
    print(f"{'quantity':14s} {'|shipped-tight|':>15s} {'/ stderr':>9s} {'re-drape':>9s} "
          f"{'ratio':>6s}")
    for q, v in t["quantities"].items():
        note = "  (unidentified: fabric free)" if q in ("h", "e1") else ""
        print(f"{q:14s} {v['moved']:15.4f} {v['moved_over_stderr']:9.3f} {v['redrape']:9.4f} "
              f"{v['ratio']:6.3f}{note}")


def _rule(text: str):
    """`steps,fraction,max_steps` as `((steps, fraction), max_steps)`."""
    steps, fraction, most = text.split(",")
    return (int(steps), float(fraction)), int(most)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="the drape_real folder (fabric_NN/*.jpg)")
    ap.add_argument("--samples", default="1,4,7",
                    help="samples of every fabric, besides the hold-out 10-12 (default 1,4,7)")
    ap.add_argument("--tight", default="50,1e-5,1000",
                    help="the tight rule: steps a round, fraction, most steps (50,1e-5,1000)")
    ap.add_argument("--rule", help="the rule measured in the shipped one's place: steps a round, "
                    "fraction, most steps (default: IMAGE_FIT's)")
    ap.add_argument("--tight-rows", help="a JSON file of the tight fits' rows: read if it "
                    "exists, else written")
    ap.add_argument("--json", help="also write the tables here")
    args = ap.parse_args(argv)
    if not args.folder or not Path(args.folder).is_dir():
        print(f"no drape-test folder ({args.folder}); nothing to evaluate")
        return 0
    from fitkoch._cli.setup import _setup_jax

    _setup_jax()
    from fitkoch._fit.image import IMAGE_FIT

    tight = _rule(args.tight)
    shipped = _rule(args.rule) if args.rule else (IMAGE_FIT["settle"], IMAGE_FIT["max_steps"])
    cache = Path(args.tight_rows) if args.tight_rows else None
    cached = json.loads(cache.read_text()) if cache and cache.exists() else {}
    if cached and cached["rule"] != json.loads(json.dumps(tight)):
        print(f"{cache} holds the tight rows of another rule ({cached['rule']}); give --tight "
              f"as it was or another file", file=sys.stderr)
        return 2
    groups = {"samples " + args.samples: [int(s) for s in args.samples.split(",")],
              "hold-out samples 10-12": list(HOLDOUT)}
    report = {"shipped": shipped, "tight": tight}
    for name, samples in groups.items():
        files = sorted(p for s in samples for c in (1, 2)
                       for p in Path(args.folder).glob(f"fabric_*/*_Sample_{s}_Capture_{c}.jpg"))
        if not files:
            continue
        rows = {"shipped": [_fit(f, *shipped) for f in files]}
        rows["tight"] = (cached["groups"][name] if name in cached.get("groups", {})
                         else [_fit(f, *tight) for f in files])
        cached.setdefault("groups", {})[name] = rows["tight"]
        report[name] = compare(rows["shipped"], rows["tight"])
        _print(name, report[name])
    if cache:
        cache.write_text(json.dumps({"rule": tight, "groups": cached["groups"]}))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
