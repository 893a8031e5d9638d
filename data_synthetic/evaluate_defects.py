"""Fit the defects set (`data_synthetic/defects/`) through the command line and check it.

    .venv/bin/python data_synthetic/evaluate_defects.py [--only PATTERN] [--json OUT] [--strict]
                                                        [--per-fold P]

Each hem is fitted as a user would: `fitkoch fit FILE --fabric F --json --jobs 1 --curve-out
DIR` (`--closed` for closed hems), the fabric from the manifest, the fold count searched;
the command line runs in this process (`fitkoch._cli.main`, stdout captured), so JAX is
imported and set up once. The acceptance criteria of each hem:

- jitter-free (`k = 0`, `f = 0`): fold count exact, |Δh| <= 0.05, |Δe1| <= 0.05,
  fitted f <= 0.15 rad, fitted k <= 0.05·chord/n (closed: the base circumference for the
  chord);
- jittered: fold count exact, inlier rms <= 1.5·noise + 0.05 cm.

The inlier rms is computed here: the rms distance of the manifest's non-stray rows to the
fitted curve (`--curve-out`), `fitkoch.polyline_distance` (closed curves: `closed=True`).
A row warns when its JSON has a non-empty `warnings` list (or a `warning`), `converged:
false`, or an `error`. A miss without a warning is confident garbage: the summary counts
passes, misses with a warning and misses without (the number that must reach 0).
`--strict`: exit status 1 when any miss has no warning. `--per-fold P`: each hem thinned
first, evenly by index, to `round(P·n)` of its rows (8 at least; `n` its folds), as a hem
traced by hand with a few clicks a fold; the criteria are the same, the inlier rms taken
over the rows kept.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFECTS = HERE / "defects"
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402

import fitkoch as fk  # noqa: E402
from fitkoch import _cli  # noqa: E402

TOL_H = TOL_E1 = 0.05
TOL_F = 0.15          # rad
TOL_K = 0.05          # of chord / n


def kept_rows(entry: dict, per_fold: float | None) -> np.ndarray:
    """The rows of the hem fitted: all, or `round(per_fold·n)` of them evenly by index."""
    rows = entry["points"]
    if per_fold is None:
        return np.arange(rows)
    count = max(int(round(per_fold * entry["n"])), 8)
    return np.unique(np.round(np.linspace(0, rows - 1, count)).astype(int))


def fit_row(entry: dict, curve_dir: Path, source: Path | None = None) -> dict:
    """The command line's JSON row of one hem (or `{"error": ...}` when it printed none);
    `source`: the file to fit in place of the hem's own."""
    source = DEFECTS / entry["file"] if source is None else source
    argv = ["fit", str(source), "--fabric", repr(entry["fabric"]), "--json",
            "--jobs", "1", "--curve-out", str(curve_dir)]
    argv += ["--closed"] if entry["closed"] else []
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = _cli.main(argv)
    lines = [ln for ln in out.getvalue().splitlines() if ln.strip().startswith("{")]
    if not lines:
        return {"error": err.getvalue().strip() or f"exit status {status}, no output"}
    return json.loads(lines[-1])


def warnings_of(row: dict) -> list:
    """The row's warnings: its `warnings` list, `warning`, `converged: false`, `error`."""
    w = list(row.get("warnings") or [])
    if row.get("warning"):
        w.append(str(row["warning"]))
    if row.get("converged") is False:
        w.append("not converged")
    if "error" in row:
        w.append(f"error: {row['error']}")
    return w


def inlier_rms(entry: dict, curve_dir: Path, kept=None):
    """The rms distance of the hem's inlier rows (of the rows `kept`) to the fitted curve
    (None: no curve)."""
    path = curve_dir / f"{Path(entry['file']).stem}.csv"
    if not path.exists():
        return None
    pts = fk.read_curve(DEFECTS / entry["file"])
    kept = np.arange(len(pts)) if kept is None else np.asarray(kept)
    stray = set(entry["defects"].get("stray", {}).get("rows", []))
    inl = pts[[i for i in kept if i not in stray]]
    d = fk.polyline_distance(inl, fk.read_curve(path), closed=entry["closed"])
    return float(np.sqrt(np.mean(d * d)))


def _length(entry: dict) -> float:
    """The hem's length scale: an open hem's chord, a closed one's base circumference."""
    return 2 * math.pi * entry["radius"] if entry["closed"] else entry["chord"]


def check(entry: dict, row: dict, rms) -> tuple[bool, list]:
    """Whether the hem passes, and the criteria it misses."""
    if "error" in row:
        return False, ["error"]
    miss = []
    if row["n"] != entry["n"]:
        miss.append(f"n {row['n']}/{entry['n']}")
    if entry["jitter"] == "free":
        if abs(row["h"] - entry["h"]) > TOL_H:
            miss.append("h")
        if abs(row["e1"] - entry["e1"]) > TOL_E1:
            miss.append("e1")
        if abs(row["f"]) > TOL_F:
            miss.append("f")
        if abs(row["k"]) > TOL_K * _length(entry) / entry["n"]:
            miss.append("k")
    else:
        limit = 1.5 * entry["noise"] + 0.05
        if rms is None or not rms <= limit:
            miss.append("rms")
    return not miss, miss


def evaluate(entry: dict, curve_dir: Path, per_fold: float | None = None) -> dict:
    kept, source = kept_rows(entry, per_fold), None
    if per_fold is not None:
        source = curve_dir / "thinned" / entry["file"]
        source.parent.mkdir(exist_ok=True)
        fk.write_curve(source, fk.read_curve(DEFECTS / entry["file"])[kept])
    t0 = time.perf_counter()
    row = fit_row(entry, curve_dir, source)
    seconds = time.perf_counter() - t0
    rms = inlier_rms(entry, curve_dir, kept) if "error" not in row else None
    ok, miss = check(entry, row, rms)
    warns = warnings_of(row)
    status = "pass" if ok else ("miss (warned)" if warns else "GARBAGE")
    get = row.get
    return dict(file=entry["file"], closed=entry["closed"], jitter=entry["jitter"],
                noise=entry["noise"], defect=entry["defect"], n_true=entry["n"], n=get("n"),
                h_true=entry["h"], h=get("h"), e1_true=entry["e1"], e1=get("e1"),
                k_true=entry["k"], k=get("k"), f_true=entry["f"], f=get("f"),
                k_limit=TOL_K * _length(entry) / entry["n"],
                rms_fit=get("rms"), rms_inliers=rms, rms_limit=1.5 * entry["noise"] + 0.05,
                converged=get("converged"), warnings=warns, passed=ok, missed=miss,
                rows_fitted=int(len(kept)),
                status=status, seconds=round(seconds, 3), error=get("error"))


def _tag(warning: str) -> str:
    """A warning's name: its text up to the first colon (`misfit: ...` -> `misfit`)."""
    head = warning.split(":", 1)[0]
    return head if len(head) <= 24 else head[:24] + "..."


def _fmt(v, spec):
    return format(v, spec) if isinstance(v, (int, float)) and not isinstance(v, bool) \
        and math.isfinite(v) else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="fit only the files whose name matches this glob")
    ap.add_argument("--json", metavar="OUT", help="write the per-hem results to this file")
    ap.add_argument("--strict", action="store_true",
                    help="exit status 1 when a miss carries no warning")
    ap.add_argument("--per-fold", type=float, metavar="P",
                    help="thin each hem to P rows a fold first (evenly by index)")
    args = ap.parse_args(argv)
    entries = json.loads((DEFECTS / "manifest.json").read_text())["files"]
    if args.only:
        entries = [e for e in entries if fnmatch.fnmatch(e["file"], args.only)]
    if not entries:
        print(f"no file matches {args.only!r}", file=sys.stderr)
        return 2
    results = []
    t0 = time.perf_counter()
    print(f"{'file':46s} {'defect':20s} {'n':>5s} {'|dh|':>6s} {'|de1|':>6s} {'k':>5s} "
          f"{'f':>5s} {'rms_in':>7s} {'limit':>6s} {'s':>5s}  result")
    with tempfile.TemporaryDirectory() as tmp:
        for e in entries:
            r = evaluate(e, Path(tmp), args.per_fold)
            results.append(r)
            dh = abs(r["h"] - r["h_true"]) if r["h"] is not None else None
            de1 = abs(r["e1"] - r["e1_true"]) if r["e1"] is not None else None
            n = f"{r['n']}/{r['n_true']}" if r["n"] is not None else f"-/{r['n_true']}"
            note = r["status"] + (f" [{', '.join(r['missed'])}]" if r["missed"] else "")
            if r["warnings"]:
                note += f" warn: {', '.join(dict.fromkeys(_tag(w) for w in r['warnings']))}"
            print(f"{r['file']:46s} {r['defect']:20s} {n:>5s} {_fmt(dh, '6.3f')} "
                  f"{_fmt(de1, '6.3f')} {_fmt(r['k'], '5.2f')} {_fmt(r['f'], '5.2f')} "
                  f"{_fmt(r['rms_inliers'], '7.3f')} {r['rms_limit']:6.3f} "
                  f"{r['seconds']:5.1f}  {note}", flush=True)
    total = time.perf_counter() - t0
    passes = sum(r["passed"] for r in results)
    warned = sum(not r["passed"] and bool(r["warnings"]) for r in results)
    garbage = sum(not r["passed"] and not r["warnings"] for r in results)
    alarms = sum(r["passed"] and bool(r["warnings"]) for r in results)
    summary = dict(hems=len(results), passes=passes, passes_warned=alarms, misses_warned=warned,
                   misses_unwarned=garbage, seconds=round(total, 1), per_fold=args.per_fold)
    print(f"{len(results)} hems: {passes} pass ({alarms} of them with a warning), {warned} miss "
          f"with a warning, {garbage} miss without a warning (confident garbage; must be 0), "
          f"{total:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "hems": results}, indent=1)
                                   + "\n")
    return 1 if args.strict and garbage else 0


if __name__ == "__main__":
    sys.exit(main())
