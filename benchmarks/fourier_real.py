"""Eq. 1 on real outlines: a polar Fourier series against the Koch fit, at the same number of
free parameters, on real drape-test silhouettes.

    .venv/bin/python benchmarks/fourier_real.py ../shared/drape_real --rows ROWS.json
        [--every K] [--json OUT]

The paper says a few sines do not describe real drape. A closed outline is eq. 1 wrapped round
its centre: `fk.polar_fourier_fit` fits `r(θ) = a_0 + Σ_k (a_k cos kθ + b_k sin kθ)` to the
outline's points. For each image (every `--every`-th) the script compares, by the distance
from the outline's points to each curve (rms, cm) and by the IoU with the silhouette:

- the Koch fit, from the rows that `benchmarks/drape_real.py --save-rows` kept (`--rows`;
  without it the images are fitted here by `fk.fit_image`); its free parameters are those its
  fold-count criterion counts (`_free_params`: h, e1, the fabric, size, phase, centre, the
  folds' widths and excess shares, and the apex turns where kept);
- the polar Fourier series with as many free parameters (`2K + 3`: the coefficients and the
  centre), and with "a few sines": `K = n/2` (one harmonic per node) and `K = n`.

Prints medians per fabric and overall, and how often each beats the Koch fit. The images
have no licence: they are read from the folder given, never copied; numbers only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import fitkoch as fk  # noqa: E402

SCALE = 0.137


def koch_parameters(n: int, turns: bool) -> int:
    """The Koch fit's free parameters at `n` folds (closed, fabric free), as its criterion
    counts them (`fitkoch._fit.coords._free_params`)."""
    from fitkoch._fit.coords import _free_params, _Spec

    spec = _Spec(capacity=n, samples=1, loss="chamfer", fabric_free=True,
                 turns=3 if turns else 0, closed=True)
    return _free_params(n, spec)


def fourier_figures(outline, harmonics: int) -> dict:
    """rms (cm) and IoU of the polar Fourier fit of `harmonics` to an outline (pixels)."""
    pts = np.asarray(outline.points) * SCALE
    fit = fk.polar_fourier_fit(pts, harmonics)
    curve = fit.curve(4000)
    dist = fk.polyline_distance(pts, curve, closed=True)
    return dict(rms=float(np.sqrt(np.mean(dist**2))),
                iou=fk.outline_iou(curve / SCALE, outline.mask), parameters=fit.parameters)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--rows", type=Path, help="JSON rows of benchmarks/drape_real.py --save-rows")
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if not args.folder.is_dir():
        print(f"{args.folder}: not found; nothing to evaluate")
        return 0
    rows = {}
    if args.rows:
        data = json.loads(args.rows.read_text())
        for r in data if isinstance(data, list) else data["rows"]:
            if "error" not in r:
                rows[Path(r["file"]).name] = r
    files = sorted(args.folder.glob("*/*.jpg"))[:: args.every]
    out = []
    for path in files:
        outline = fk.image_outline(path)
        r = rows.get(path.name)
        if r is None:
            fit = fk.fit_image(path, scale=SCALE)
            r = dict(n=fit.result.n, rms=fit.result.rms, iou=fit.iou,
                     turns_fitted=fit.result.turns_fitted)
        n, p = r["n"], koch_parameters(r["n"], r["turns_fitted"])
        same = fourier_figures(outline, (p - 3) // 2)
        few, double = fourier_figures(outline, n // 2), fourier_figures(outline, n)
        out.append(dict(file=path.name, fabric=path.parent.name, n=n, koch_parameters=p,
                        koch=dict(rms=r["rms"], iou=r["iou"]), fourier_same=same,
                        fourier_nodes=few, fourier_n=double))
    by = defaultdict(list)
    for o in out:
        by[o["fabric"]].append(o)
    by["all"] = out
    print(f"{len(out)} images; medians (rms cm / IoU) and the share where Fourier beats Koch on rms")
    print(f"{'':10s} {'Koch':>15s} {'Fourier same p':>22s} {'Fourier K=n/2':>22s} "
          f"{'Fourier K=n':>22s}")
    for name, g in sorted(by.items(), key=lambda kv: (kv[0] == "all", kv[0])):
        def med(key, part):
            return statistics.median(o[key][part] for o in g)

        def beats(key):
            return sum(o[key]["rms"] < o["koch"]["rms"] for o in g) / len(g)

        cells = [f"{med(k, 'rms'):6.3f}/{med(k, 'iou'):.4f} ({beats(k):4.0%})"
                 for k in ("fourier_same", "fourier_nodes", "fourier_n")]
        print(f"{name:10s} {med('koch', 'rms'):6.3f}/{med('koch', 'iou'):.4f}  " + " ".join(
            f"{c:>22s}" for c in cells))
    print(f"median parameters: Koch {statistics.median(o['koch_parameters'] for o in out)}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
