"""`fitkoch fit`: outputs checked first, then the rows printed as they come (JSON or text),
the summary, and the exit status (1: a target failed; 130: interrupted)."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import _make_folders, _one_line, _out_path, _output_folder, _strict
from .outputs import _Progress, _Summary
from .targets import _output_stem, _output_stems
from .workers import _fit_rows


def _cmd_fit(args) -> int:
    # Every output is checked before the first fit (a folder that is missing or cannot be
    # written, a summary that is a folder): the fits' time is not spent for nothing.
    if args.posterior_out and not args.posterior:
        raise ValueError("--posterior-out needs --posterior")
    if args.prior is None:
        # The posterior of a fit under the fixed prior has too narrow intervals of the
        # amplitudes (`f`'s held the truth in 70 % of 40 synthetic hems, 92 % fitted).
        args.prior = "fitted" if args.posterior else 0.05
        chosen = bool(args.posterior)   # said once every check has passed
    else:
        chosen = False
    to_make = [_output_folder(folder, f"{flag} files")
               for flag, folder in (("--curve-out", args.curve_out), ("--plot", args.plot),
                                    ("--posterior-out", args.posterior_out)) if folder]
    summary = _out_path(args.summary, (".csv",)) if args.summary else None
    if args.closed and args.n is not None and (args.n < 4 or args.n % 2):
        raise ValueError(f"--n {args.n}: a closed curve has an even fold count of 4 or more")
    if args.fabric is not None and not args.fabric > 0:
        raise ValueError(f"--fabric {args.fabric:g} must be > 0")
    if args.scale is not None and not args.scale > 0:
        raise ValueError(f"--scale {args.scale:g} must be > 0 (cm per pixel, or per unit of a "
                         "point file)")
    diameters = [flag for flag, v in (("--specimen-diameter", args.specimen_diameter),
                                      ("--disc-diameter", args.disc_diameter)) if v is not None]
    args.diameters_given = bool(diameters)
    args.specimen_diameter = 30.0 if args.specimen_diameter is None else args.specimen_diameter
    args.disc_diameter = 18.0 if args.disc_diameter is None else args.disc_diameter
    if args.threshold is not None and not 0 < args.threshold < 1:
        raise ValueError(f"--threshold {args.threshold:g} must be between 0 and 1")
    if not args.specimen_diameter > 0:
        raise ValueError(f"--specimen-diameter {args.specimen_diameter:g} must be > 0 (cm)")
    if not 0 < args.disc_diameter < args.specimen_diameter:
        raise ValueError(f"--disc-diameter {args.disc_diameter:g} must be > 0 and below "
                         f"--specimen-diameter {args.specimen_diameter:g}")
    if args.n is not None and (args.n_min is not None or args.n_max is not None):
        raise ValueError("--n fixes the fold count, --n-min and --n-max bound its search: "
                         "give one or the other")
    if args.whole and args.closed:
        raise ValueError("--whole is for open hems (their ends held); a --closed curve has "
                         "no ends")
    lo, hi = args.n_min or 1, args.n_max or max(24, args.n_min or 1)
    if not 1 <= lo <= hi:
        raise ValueError(f"--n-min {lo} and --n-max {hi} must satisfy 1 <= n-min <= n-max")
    args.targets = _once(args.targets)
    from fitkoch._greys import is_image_file

    images = sum(is_image_file(t) for t in args.targets)
    if args.scale is not None:
        if 0 < images < len(args.targets):
            # Point files in cm beside photos would be shrunk by the photos' scale without
            # a word (a 146 cm hem fitted as 20 cm); which they are, only the user knows.
            raise ValueError("--scale converts images (cm per pixel) and point files (cm per "
                             "unit) alike, and these targets mix both: fit them in separate "
                             "runs (point files in cm take no --scale)")
    _say_what_is_unused(args, images, diameters)
    if args.curve_out or args.plot or args.posterior_out:
        args.output_stems = _output_stems(args.targets)
    _check_clobbering(args, summary)
    _make_folders(f for f in to_make if f is not None)   # every check has passed
    if images and args.scale is None and args.prior != "fitted":
        # A drape test fitted in pixels had warned large_turns and latents_at_cap, the same
        # photo in cm neither: the prior's weight is a length, some 7 px to the cm there.
        print(f"fitkoch: note: no --scale: the {images} image(s) are fitted in pixels "
              f"(lengths in px, no drape coefficient), where the jitter's prior (weight "
              f"{args.prior:g}, a length) holds less than in cm and the warnings can differ: "
              "give --scale (cm per pixel)", file=sys.stderr)
    if chosen:
        print("fitkoch: note: --posterior fits with --prior fitted, under which its "
              "intervals are calibrated (give --prior to choose)", file=sys.stderr)
    summary = _Summary(summary, bool(args.posterior)) if summary is not None else None
    progress = _Progress(len(args.targets), args.progress or (sys.stderr.isatty() and
                                                              len(args.targets) > 1))
    try:
        status = _print_rows(args, progress, summary)
    except KeyboardInterrupt:
        if progress.on and 0 < progress.done < progress.total:
            print(file=sys.stderr)   # end the progress bar's line
        kept = ""
        if summary is not None:
            summary.close()
            kept = f"; the summary's rows so far are in {summary.part}"
        raise _Interrupted(f"interrupted after {progress.done} of {progress.total} "
                           f"targets{kept}") from None
    if summary is not None:
        summary.finish()
    return status


def _say_what_is_unused(args, images: int, diameters) -> None:
    """One line on stderr for each flag given that these targets (`images` of them images)
    do not use: `--closed` (point files'; an image's outline is a silhouette or a line by
    its shape, or by `--silhouette` and `--line`), the drape test's diameters without
    `--scale` (no drape coefficient without it) or with open point files only. They had
    been passed over without a word."""
    if diameters and not images and not args.closed:
        print(f"fitkoch: {' and '.join(diameters)} unused: the drape coefficient is for "
              "silhouettes and --closed outlines", file=sys.stderr)
    if not images:
        return
    if args.closed:
        print(f"fitkoch: --closed is for point files; the {images} image(s) are fitted by "
              "their outline's kind (choose it with --silhouette or --line)", file=sys.stderr)
    if diameters and args.scale is None:
        print(f"fitkoch: {' and '.join(diameters)} unused: the drape coefficient needs "
              "--scale (cm per pixel)", file=sys.stderr)


def _once(targets) -> list:
    """The targets in their order, each file once (`a/x.csv`, `./a/x.csv` and a link to it
    are one): a target given twice was fitted twice and counted twice in its folder's
    means. Says so on stderr."""
    import os

    seen, out = set(), []
    for t in targets:
        where = os.path.realpath(t)
        if where in seen:
            print(f"fitkoch: {t}: given more than once; fitted once", file=sys.stderr)
            continue
        seen.add(where)
        out.append(t)
    return out


def _planned_outputs(args, summary):
    """Every file the command will write, as `(flag, path)`: the summary (and its `.part`),
    each target's `--curve-out`, `--plot` and `--posterior-out` file."""
    out = []
    if summary is not None:
        out += [("--summary", summary), ("--summary", summary.with_name(summary.name + ".part"))]
    for target in args.targets:
        stem = _output_stem(Path(target), args)
        for flag, folder, suffix in (("--curve-out", args.curve_out, ".csv"),
                                     ("--plot", args.plot, ".png"),
                                     ("--posterior-out", args.posterior_out, ".npz")):
            if folder:
                out.append((flag, Path(folder) / f"{stem}{suffix}"))
    return out


def _check_clobbering(args, summary):
    """Refuse (before any fit) an output that would overwrite a target, or another output:
    `--summary x.csv` on the target `x.csv` deleted it, `--curve-out` or `--plot` into the
    targets' own folder replaced a tracing or a photo with the fit."""
    import os

    # realpath, not Path.resolve: a symbolic link loop among the targets is its own row
    # later (resolve raises on it).
    targets = {os.path.realpath(t): t for t in args.targets}
    written = {}
    for flag, path in _planned_outputs(args, summary):
        where = os.path.realpath(path)
        if where in targets:
            raise ValueError(f"{flag} would write {path}, which is the target "
                             f"{targets[where]}: give another file or folder")
        if where in written:
            raise ValueError(f"{flag} would write {path}, which {written[where]} writes too")
        written[where] = flag


def _every_row(args):
    """`_fit_rows`, and where it breaks off (a worker process that died: the pool's
    `BrokenProcessPool`), an error row for each target it did not give."""
    rows, done = _fit_rows(args), 0
    while True:
        try:
            row = next(rows)
        except StopIteration:
            return
        except Exception as err:  # noqa: BLE001  (KeyboardInterrupt passes)
            why = f"not fitted: the run broke off ({type(err).__name__}: {_one_line(err)})"
            for target in args.targets[done:]:
                yield dict(file=str(Path(target)), error=why)
            return
        done += 1
        yield row


def _error(row: dict, name: str) -> str:
    """` ± standard error` of a text row's `name`; nothing where the fit names it
    unidentified or at its bound, where the standard error says nothing (it collapses to
    zero at a bound: `h = 1.0000 ± 0.0000` read as a precise measurement)."""
    if name in row.get("unidentified", ()) or name in row.get("at_bound", ()):
        return ""
    return f" ± {row['stderr'][name]:.4f}"


def _turns(row: dict) -> str:
    """What a text row says of `f` where the turns were held: the model chose no turns,
    and the data bound them (`f_upper`); nothing where they were fitted."""
    if row.get("turns_fitted", True):
        return ""
    upper = row.get("f_upper")
    return " (turns held" + (f"; f < {upper:.3f} at 90 %)" if upper is not None else ")")


# The units of a text row's posterior quantities ("u": the row's own length unit).
_UNIT = {"k": "u", "fabric": "u", "radius": "u", "fold_height": "u", "f": "rad"}


def _posterior_line(row: dict) -> str:
    """A text row's posterior (`--posterior`), on a line of its own: each quantity's median
    and 90 % interval, or its upper limit where the data bound an amplitude rather than
    measure it, and the fitted fold count's probability (`n = 8 fixed` where it was given or
    the only count searched). Nothing for the quantities the row names unidentified (their
    summary is null), nor for the noise scale."""
    post, u = row["posterior"], row.get("units", "cm")
    parts = []
    for name, s in post["summary"].items():
        if s is None or name == "sigma":
            continue
        unit = {"u": f" {u}", "rad": " rad"}.get(_UNIT.get(name), "")
        if name in post["upper_limits"]:
            parts.append(f"{name} < {s['hi']:.3g}{unit}")
        else:
            parts.append(f"{name} {s['median']:.4g} [{s['lo']:.4g}, {s['hi']:.4g}]{unit}")
    p = post["n_probabilities"].get(str(row["n"]))
    if len(post["n_probabilities"]) == 1:   # given (or the one count searched): no measure
        parts.append(f"n = {row['n']} fixed")
    elif p is not None:
        parts.append(f"P(n = {row['n']}) = {p:.3f}")
    doubt = ("rhat", "ess", "divergences", "count", "prior")   # the posterior's own codes
    trust = "" if not any(w.split(":", 1)[0] in doubt
                          for w in row.get("warnings", ())) else " (see its warnings)"
    return f"  posterior, 90 %{trust}: " + ", ".join(parts)


class _Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run, with what the run had done (`main`: one line, status 130)."""


def _print_rows(args, progress, summary) -> int:
    """Fit the targets (`_fit_rows`), print each row as it comes and add it to the summary;
    the exit status: 1 where some row is an error, else 0."""
    import json

    status = 0
    for row in _every_row(args):
        path = Path(row["file"])
        status = 1 if "error" in row else status
        if summary is not None:
            summary.add(row)
        progress.step(path.name)
        for warning in row.get("warnings", ()):
            print(f"fitkoch: {path}: warning: {warning}", file=sys.stderr)
        if "error" in row:  # on stderr with --json too, as the warnings are
            # (messages that already name the file do not name it twice)
            print(f"{path}: error: {row['error'].removeprefix(f'{path}: ')}", file=sys.stderr)
        if args.json:
            print(json.dumps(_strict(row), allow_nan=False), flush=True)
        elif "error" not in row:
            u = row.get("units", "cm")
            extra = (f", IoU = {row['iou']:.4f}, {row['outline_nodes']} outline nodes"
                     if row.get("iou") is not None else "")
            if row.get("drape_coefficient") is not None:
                extra += f", drape coefficient = {row['drape_coefficient']:.3f}"
            # the warnings' codes in the row itself: on stderr alone, `> out.txt` lost them
            codes = [w.split(":", 1)[0] for w in row.get("warnings", ())]
            said = (f", {len(codes)} warning{'s' if len(codes) > 1 else ''} "
                    f"({', '.join(codes)}): not a measurement" if codes else "")
            print(f"{path}: n = {row['n']}, h = {row['h']:.4f}{_error(row, 'h')}, "
                  f"e1 = {row['e1']:.4f}{_error(row, 'e1')}, k = {row['k']:.3f} {u}, "
                  f"f = {row['f']:.3f} rad{_turns(row)}, fabric = {row['fabric']:.2f} {u}, "
                  f"rms = {row['rms']:.3f} {u}{extra}, "
                  + (f"fabric free: {', '.join(row['unidentified'])} trade off (fold height "
                     f"{row['fold_height']:.3f} {u}, (1-e1)·h {row['second_level']:.4f}), "
                     if row.get("unidentified") else "")
                  + f"{'converged' if row['converged'] else 'NOT converged'}{said}"
                  f" ({row['seconds']:.1f} s)")
            if "posterior" in row:
                print(_posterior_line(row))
    return status
