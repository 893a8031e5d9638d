"""Does a drape test's fit depend on how the photo is turned? Real drape tests fitted as
they are, mirrored and turned.

    .venv/bin/python benchmarks/orientation_real.py ../shared/drape_real [--every K]
        [--turn DEGREES] [--json OUT.json] [--save-rows ROWS.json | --rows ROWS.json]

A photo's orientation says nothing about the cloth: the same drape seen from below (a
mirror image) or with the camera turned is the same measurement. Each photo is fitted as it
is, mirrored left to right (exact, the same pixels) and turned by `--turn` degrees (default
37; resampled, the corners white), through the command line as a user runs it
(`fitkoch fit ... --scale 0.137 --json`, its default worker processes). For each reported
quantity the script prints, over the photos whose fold count the copy keeps, the median and
90th percentile of |original - copy|, of that over the original fit's standard error, and
the median beside the re-drape difference (the median |capture 1 - capture 2| of the
originals, `drape_real.redrape_table`); how often the copy keeps the fold count, how often
it fits with the lower rms; and the fabric tables (`drape_real.separation`) of the mirrored
photos beside the originals'. Samples 1-9 and the hold-out samples 10-12 apart.

Nothing is tuned here: the fit measured is the shipped one. The photos have no licence: the
copies are written to a temporary folder and removed, never kept; without the folder the
script says so and exits with status 0.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from drape_real import (HOLDOUT, MODEL, parse_name, redrape_table,  # noqa: E402
                        run_cli, separation)

SCALE = 0.137
QUANTITIES = MODEL[1:] + ("drape_coefficient",)   # n is counted apart (kept or not)
VARIANTS = ("mirror", "turned")


def _copies(images, folder: Path, turn: float) -> dict:
    """The mirrored and turned copies of `images` under `folder` (PNG, lossless), named as
    the originals so that `parse_name` reads them: `{variant: [paths]}`."""
    import numpy as np
    import skimage.io
    import skimage.transform

    out = {v: [] for v in VARIANTS}
    for path in images:
        img = skimage.io.imread(path)
        grey = img[..., :3].mean(-1) if img.ndim == 3 else img.astype(float)
        grey = grey / (255.0 if img.dtype == np.uint8 else max(float(grey.max()), 1.0))
        turned = skimage.transform.rotate(grey, turn, mode="constant", cval=1.0, order=1)
        for variant, pixels in (("mirror", grey[:, ::-1]), ("turned", turned)):
            target = folder / variant / (Path(path).stem + ".png")
            target.parent.mkdir(parents=True, exist_ok=True)
            skimage.io.imsave(target, np.round(np.clip(pixels, 0, 1) * 255).astype(np.uint8),
                              check_contrast=False)
            out[variant].append(target)
    return out


def _key(row):
    name = parse_name(row.get("file", ""))
    return name if name is not None and "error" not in row else None


def _percentile(values, q: float):
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)]


def compare(original: list, copy: list, holdout: bool) -> dict:
    """The table of one variant over one group of photos (hold-out samples or not)."""
    keep = lambda key: key is not None and ((key[1] in HOLDOUT) == holdout)  # noqa: E731
    first = {_key(r): r for r in original if keep(_key(r))}
    second = {_key(r): r for r in copy if keep(_key(r))}
    both = sorted(set(first) & set(second))
    same = [k for k in both if first[k]["n"] == second[k]["n"]]
    redrape = redrape_table([first[k] for k in first], QUANTITIES)
    out = {"photos": len(both), "same_n": len(same),
           "lower_rms": sum(second[k]["rms"] < first[k]["rms"] for k in same),
           "quantities": {}}
    for q in QUANTITIES:
        moved = [abs(first[k][q] - second[k][q]) for k in same
                 if first[k].get(q) is not None and second[k].get(q) is not None]
        se = [abs(first[k][q] - second[k][q]) / first[k]["stderr"][q] for k in same
              if (first[k].get("stderr") or {}).get(q) and second[k].get(q) is not None]
        rd = redrape[q]["redrape"]
        med = statistics.median(moved) if moved else None
        out["quantities"][q] = dict(
            median=med, p90=_percentile(moved, 0.9),
            median_over_stderr=statistics.median(se) if se else None,
            p90_over_stderr=_percentile(se, 0.9),
            beyond_2_stderr=(sum(x > 2 for x in se) / len(se)) if se else None,
            redrape=rd, over_redrape=(med / rd) if med is not None and rd else None)
    return out


def _cell(x, fmt):
    return "-" if x is None else format(x, fmt)


def print_table(name: str, t: dict):
    print(f"\n{name}: {t['photos']} photos, fold count kept on {t['same_n']}, the copy's rms "
          f"lower on {t['lower_rms']} of them")
    print(f"{'quantity':18s} {'median':>8s} {'p90':>8s} {'/se med':>8s} {'/se p90':>8s} "
          f"{'>2 se':>6s} {'re-drape':>8s} {'/re-drape':>9s}")
    for q, v in t["quantities"].items():
        print(f"{q:18s} {_cell(v['median'], '8.4f')} {_cell(v['p90'], '8.4f')} "
              f"{_cell(v['median_over_stderr'], '8.2f')} {_cell(v['p90_over_stderr'], '8.2f')} "
              f"{_cell(v['beyond_2_stderr'], '6.0%')} {_cell(v['redrape'], '8.4f')} "
              f"{_cell(v['over_redrape'], '9.2f')}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="the drape_real folder (fabric_NN/*.jpg)")
    ap.add_argument("--every", type=int, default=1, help="every K-th photo (default all)")
    ap.add_argument("--turn", type=float, default=37.0, help="the turned copies' angle, "
                    "degrees (default 37)")
    ap.add_argument("--json", help="write the tables here")
    ap.add_argument("--rows", help="reuse the rows of an earlier run (--save-rows)")
    ap.add_argument("--save-rows", help="write every fit's JSON row here")
    args = ap.parse_args(argv)
    if args.rows:
        rows = json.loads(Path(args.rows).read_text())
    else:
        if args.folder is None:
            ap.error("a folder or --rows is needed")
        images = sorted(Path(args.folder).glob("*/*.jpg"))[:: max(1, args.every)]
        if not images:
            print(f"{args.folder}: no drape-test images here; nothing to evaluate")
            return 0
        with tempfile.TemporaryDirectory() as tmp:
            copies = _copies(images, Path(tmp), args.turn)
            every = list(images) + [p for v in VARIANTS for p in copies[v]]
            fitted, seconds = run_cli(every, SCALE, Path(tmp) / "summary.csv")
            print(f"{len(every)} fits in {seconds:.1f} s")
            by_file = {r["file"]: r for r in fitted}
            rows = {"original": [by_file[str(p)] for p in images if str(p) in by_file]}
            for v in VARIANTS:
                rows[v] = [by_file[str(p)] for p in copies[v] if str(p) in by_file]
        if args.save_rows:
            Path(args.save_rows).write_text(json.dumps(rows))
    out = {"turn_degrees": args.turn, "tables": {}, "fabric_tables": {}}
    for v in VARIANTS:
        for group, holdout in (("samples_1_9", False), ("holdout", True)):
            t = compare(rows["original"], rows[v], holdout)
            out["tables"][f"{v}_{group}"] = t
            print_table(f"{v} ({'samples 1-9' if group == 'samples_1_9' else group})", t)
    print("\nfabric from one image (drape_real's discriminant), both feature sets over the "
          "metrics alone:")
    for name in ("original", "mirror"):
        sep = separation(rows[name])
        g = sep["gains"]["both_over_metrics"]
        out["fabric_tables"][name] = {k: g[k]["gain"] for k in ("samples_1_9", "holdout")}
        print(f"{name:9s} samples 1-9 {_cell(g['samples_1_9']['gain'], '+.3f')}   "
              f"hold-out {_cell(g['holdout']['gain'], '+.3f')}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
