"""The `fitkoch` command line: a thin argparse layer over the library.

Each subcommand is one small function; `main(argv=None)` returns the exit status, so it can be
tested directly. Bad option values and unreadable inputs end in one line on stderr naming the
problem, and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

__all__ = ["main"]



class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (`fitkoch: error: ...`) and status 2."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: error: {message}")


class _UsageError(Exception):
    pass


# XLA's older CPU fusion emitters: the solver programs compile in about two thirds of the
# time (a first in-process pass over 22 hems, one core: 54.0 -> 33.5 s, 78.9 -> 48.5 s), and
# run as fast (its warm passes 3.07 against 2.74 s, 4.55 against 2.95 s, in the same pairs).
# The command line is compile-bound on a cold cache. The user's own setting of the flag wins.
COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _compile_flags():
    """Add `COMPILE_FLAG` to `XLA_FLAGS` where XLA has not started yet (it reads them once;
    worker processes inherit them), unless the user's `XLA_FLAGS` already set that flag.
    Needs no JAX: where JAX is not imported yet, XLA has not started."""
    xla_bridge = sys.modules.get("jax._src.xla_bridge")
    flags = os.environ.get("XLA_FLAGS", "")
    name = COMPILE_FLAG.split("=")[0]
    if name in flags or (xla_bridge is not None and xla_bridge.backends_are_initialized()):
        return
    os.environ["XLA_FLAGS"] = f"{flags} {COMPILE_FLAG}".strip()


def _setup_jax():
    import jax

    _compile_flags()
    jax.config.update("jax_enable_x64", True)
    # Dispatch on the CPU synchronously: a fit is thousands of small computations, and
    # handing each to a dispatch thread cost more than the computation (8 drape tests:
    # 17.0 s with asynchronous dispatch, 10.4 s without).
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    # Keep every compiled program (small ones too: each took 20-40 ms to compile again), and
    # the traced solver programs beside them (`fitkoch._traced`: no tracing on a second run).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # JAX's default turns on XLA's GPU autotuning cache in `<cache folder>/...`, and that
    # path is part of every compile option and so of every cache key: a cache folder moved
    # (or reached by another path) missed all its entries (44 of 44 compiled again on one
    # hem). It serves GPUs only; off, the keys hold no path.
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
    from . import _traced

    _traced.watch_cache_warnings()   # JAX's per-program cache warnings: one note a run
    if not getattr(_setup_jax, "_atexit", False):  # notes no `fit` printed (other commands)
        import atexit

        atexit.register(_print_notes)
        _setup_jax._atexit = True
    own = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if own:  # the user's own persistent cache (JAX reads the variable itself)
        compiled, traced = Path(own), Path(own) / "fitkoch-traced"
    else:
        cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fitkoch"
        compiled, traced = cache / "jax", cache / "traced"
    problem = _cache_problem(compiled)
    if problem == "missing":   # no cache folder to be had: compile (and trace) every time
        jax.config.update("jax_enable_compilation_cache", False)
        _traced.FOLDER = None
        return
    jax.config.update("jax_compilation_cache_dir", str(compiled))
    if problem is not None:
        # Read-only (or not ours): read what it holds, write nothing. Without this, JAX
        # serialized every program only to warn that it could not write it.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1e9)
    traced_problem = _cache_problem(traced, say=problem is None)  # said once, not twice
    _traced.FOLDER = None if traced_problem == "missing" else traced
    _traced.WRITABLE = traced_problem is None


def _cache_problem(folder: Path, say: bool = True):
    """None where `folder` can be written (made if need be); "missing" where it neither
    is nor can be made; "read-only" where it is but cannot be written (noted, if `say`)."""
    import tempfile

    from . import _traced

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        if say:
            _traced.note("no_cache", f"{folder}: {err.strerror or err}")
        return "missing"
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fitkoch-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        if say:
            _traced.note("read_only", f"{folder}: {err.strerror or err}")
        return "read-only"
    return None


def _print_notes(notes=None) -> None:
    """Print each kind of note once (`fitkoch._traced.note_lines`): what the run skipped or
    redid. `notes`: merged from workers; None: this process's own (taken)."""
    from . import _traced

    notes = _traced.take_notes() if notes is None else notes
    for line in _traced.note_lines(notes):
        print(line, file=sys.stderr)


def _key(seed):
    import jax

    return jax.random.key(seed)


def _out_path(path: str, suffixes) -> Path:
    """An output file's path, checked before anything is made: its suffix, its folder
    (there, and writable), and that it is no folder itself."""
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise ValueError(f"{p}: the output must end in {' or '.join(suffixes)}")
    if p.parent != Path("") and not p.parent.is_dir():
        raise FileNotFoundError(f"{p.parent}: no such folder for the output {p.name}")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder; give a file name for the output")
    _writable_folder(p.parent, f"the output {p.name}")
    return p


def _writable_folder(folder, what: str) -> Path:
    """`folder`, where it is a folder that a file can be made in (a probe file, made and
    removed: permissions alone do not say so, for root or in /proc)."""
    import tempfile

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder for {what}")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fitkoch-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise PermissionError(f"{folder}: cannot write {what} there "
                              f"({err.strerror or type(err).__name__})") from None
    return folder


# ------------------------------------------------------------------ generate curve


def _cmd_curve(args) -> int:
    import fitkoch as fk

    out = _out_path(args.output, (".csv",))
    if args.closed:
        if args.radius is None:
            raise ValueError("--closed needs --radius CM (the base circle's radius)")
        if args.chord is not None:
            raise ValueError("give --radius for a closed curve, not --chord")
        params = fk.KochParams.round_circle(n=args.n, radius=args.radius, fabric=args.fabric,
                                            h=args.h, e1=args.e1, k=args.k, f=args.f)
    else:
        if args.chord is None:
            raise ValueError("--chord CM is required for an open curve (or --closed --radius CM)")
        if args.radius is not None:
            raise ValueError("--radius goes with --closed")
        params = fk.KochParams(n=args.n, chord=args.chord, fabric=args.fabric, h=args.h,
                               e1=args.e1, k=args.k, f=args.f)
    jitter = args.k > 0 or args.f > 0
    curve = fk.buckling_curve(params, key=_key(args.seed) if jitter else None, mode=args.mode,
                              points=args.points, max_depth=args.max_depth,
                              arclength=args.arclength)
    fk.write_curve(out, curve.points)
    print(f"wrote {out} ({args.points} points, {args.mode} mode)")
    return 0


# --------------------------------------------------------------- generate surfaces


def _cloth_outputs(args) -> tuple:
    """A surface command's output paths, all checked before anything is made or written:
    the mesh, the render (`--png`) and the dress form (`--form`, skirts)."""
    from fitkoch._io import MESH_FORMATS

    out = _out_path(args.output, MESH_FORMATS)
    png = _out_path(args.png, (".png",)) if args.png else None
    form = _out_path(args.form, MESH_FORMATS) if getattr(args, "form", None) else None
    return out, png, form


def _write_cloth(mesh, outputs, render):
    import fitkoch as fk

    out, png, _ = outputs
    fk.write_mesh(out, mesh)
    print(f"wrote {out} ({mesh.vertices.shape[0]} vertices, {mesh.faces.shape[0]} triangles)")
    if png is not None:
        render(png)
        print(f"wrote {png}")


def _cmd_curtain(args) -> int:
    import fitkoch as fk

    outputs = _cloth_outputs(args)
    p = fk.CurtainParams(n=args.n, width=args.width, drop=args.drop, fabric=args.fabric,
                         h=args.h, e1=args.e1, k=args.k, f=args.f, curves=args.curves,
                         rows=args.rows, cols=args.cols)
    mesh = fk.curtain(p, key=_key(args.seed))
    _write_cloth(mesh, outputs, lambda png: fk.render_curtain(mesh, png))
    return 0


def _cmd_skirt(args) -> int:
    import fitkoch as fk

    outputs = _cloth_outputs(args)
    p = fk.SkirtParams(n=args.n, length=args.length, hem_fabric=args.hem_fabric, h=args.h,
                       e1=args.e1, k=args.k, f=args.f, curves=args.curves, rows=args.rows,
                       cols=args.cols)
    mesh = fk.skirt(p, key=_key(args.seed) if (args.k > 0 or args.f > 0) else None)
    form = fk.dress_form(float(p.waist_girth), float(p.hip_girth), float(p.waist_to_hip),
                         float(p.below_hip))
    _write_cloth(mesh, outputs, lambda png: fk.render_skirt(mesh, form, png))
    if outputs[2] is not None:
        path = fk.write_mesh(outputs[2], form)
        print(f"wrote {path}")
    return 0


# -------------------------------------------------------------------------- fit


def _fit_one(path: Path, args) -> dict:
    import time

    import numpy as np

    import fitkoch as fk
    from fitkoch import _fit

    t0 = time.perf_counter()
    if path.suffix.lower() in fk.IMAGE_SUFFIXES:
        return _fit_image(path, args, t0)
    given = fk.read_curve(path)
    points, kept = _thinned(given)
    n_min = args.n_min or 2
    n_max = args.n_max or max(24, n_min)
    if args.closed:
        result = _fit.fit_closed(points, n=args.n, fabric=args.fabric,
                                 n_range=(max(4, n_min), n_max), solver=args.solver,
                                 count=args.count or "bic", prior=args.prior,
                                 robust=not args.keep_all)
        size = dict(radius=result.radius, chord=result.chord)
        nodes = result.n // 2
    else:
        result = _fit.fit_hem(points, n=args.n, fabric=args.fabric,
                              n_range=(n_min, n_max), loss=args.loss,
                              solver=args.solver, prior=args.prior, **_search(args))
        size = dict(chord=result.chord)
        nodes = (result.n + 1) // 2
    row = dict(file=str(path), closed=bool(args.closed), n=result.n, nodes=nodes, **size,
               **_fit_fields(result, args, kept), points=len(given), points_fitted=len(points),
               seconds=round(time.perf_counter() - t0, 3), stderr=result.stderr)
    stem = _output_stem(path, args)
    _add_posterior(row, result, args, stem)
    if args.curve_out:
        fk.write_curve(Path(args.curve_out) / f"{stem}.csv", np.asarray(result.curve))
    if args.plot:
        _agg()
        fk.save_figure(fk.plot_fit(result, points, title=path.name),
                       Path(args.plot) / f"{stem}.png")
    return row


def _add_posterior(row: dict, result, args, stem: str) -> None:
    """With `--posterior`: the posterior's summary in the row (`posterior`: medians and
    90 % intervals, fold-count probabilities, R-hat, effective draws, divergences), its
    warnings among the row's, and with `--posterior-out` its draws as `STEM.npz`."""
    if not args.posterior:
        return
    import numpy as np

    import fitkoch as fk
    from fitkoch._io import atomic_path

    post = fk.posterior(result, draws=args.posterior)
    row["posterior"] = dict(
        summary=post.summary, n_probabilities={str(m): p for m, p in post.n_probabilities.items()},
        rhat=post.rhat, ess=post.ess, divergences=post.divergences,
        identified=list(post.identified), seconds=round(post.seconds, 3))
    row["warnings"] = row["warnings"] + list(post.warnings)
    row["ok"] = row["ok"] and not post.warnings
    if args.posterior_out:
        path = Path(args.posterior_out) / f"{stem}.npz"
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **post.draws)


def _thinned(points):
    """A dense target thinned before the fit (`fitkoch._fit.image.thinned`)."""
    from fitkoch._fit.image import thinned

    return thinned(points)


def _output_stem(path: Path, args) -> str:
    """The file name (without suffix) of a target's `--curve-out` and `--plot` files: its
    own stem, or `stem-2`, `stem-3`, ... where an earlier target has that stem
    (`_output_stems`)."""
    return getattr(args, "output_stems", {}).get(str(path), path.stem)


def _output_stems(targets) -> dict:
    """Each target's output stem (`_output_stem`), in the order given: the first target of
    a stem keeps it, a later one of the same stem (`a/x.csv`, `b/x.csv`; or `x.csv` and
    `x.png`) gets `x-2`, `x-3`, ..., passing over the stems that targets have of their
    own. The same target given twice has one stem."""
    paths = [str(Path(t)) for t in targets]
    own = {Path(t).stem for t in paths}
    stems, taken = {}, set()
    for t in paths:
        if t in stems:
            continue
        stem = name = Path(t).stem
        k = 1
        while name in taken or (k > 1 and name in own):
            k += 1
            name = f"{stem}-{k}"
        stems[t] = name
        taken.add(name)
    return stems


def _search(args) -> dict:
    """An open hem's fit options: `--full-search` fits every count (no early stop),
    `--whole` holds the target's ends as the hem's, `--keep-all` keeps every point."""
    return dict(whole=args.whole, robust=not args.keep_all,
                **({"decisive": None} if args.full_search else {}))


def _fit_fields(result, args, kept=None) -> dict:
    """The fields of a fit's JSON row that every kind of target has. `warnings`: the fit's
    (`fitkoch._diagnose`); `ok`: converged, and no warnings; `outliers`: indices into the
    points given (`kept`: the indices of the points fitted, where `_thinned` thinned them)."""
    outliers, warnings = [int(i) for i in result.outliers], list(result.warnings)
    if kept is not None:
        outliers = [int(kept[i]) for i in outliers]
    return dict(h=result.h, e1=result.e1, k=result.k, f=result.f, fabric=result.fabric,
                fabric_given=args.fabric is not None, rms=result.rms,
                fold_height=result.fold_height, second_level=result.second_level,
                unidentified=list(result.unidentified), at_bound=list(result.at_bound),
                turns_fitted=result.turns_fitted, prior=args.prior,
                converged=result.converged, steps=result.steps,
                ok=bool(result.converged) and not warnings, warnings=list(warnings),
                outliers=dict(count=len(outliers), indices=outliers))


def _fit_image(path: Path, args, t0) -> dict:
    """Fit one image (`fitkoch.fit_image`): a silhouette by the closed model (IoU and drape
    metrics), a traced line by the open model; in cm when `--scale` is given, else pixels."""
    import time

    import fitkoch as fk

    fit = fk.fit_image(path, scale=args.scale, kind=args.kind, threshold=args.threshold,
                       n=args.n, fabric=args.fabric, n_range=(args.n_min, args.n_max),
                       prior=args.prior, whole=args.whole, **({"count": args.count} if args.count else {}),
                       robust=not args.keep_all, solver=args.solver,
                       specimen_diameter=args.specimen_diameter,
                       disc_diameter=args.disc_diameter, name=str(path))
    result, outline = fit.result, fit.outline
    row = dict(file=str(path), kind=outline.kind, closed=outline.closed, units=fit.units,
               scale=args.scale)
    if outline.closed:
        row.update(n=result.n, nodes=result.n // 2, outline_nodes=fit.metrics.nodes,
                   radius=result.radius, excess_cv=result.excess_cv, chord=result.chord,
                   node_check={str(m // 2): c for m, c in result.node_check.items()})
    else:
        row.update(n=result.n, nodes=(result.n + 1) // 2, chord=result.chord)
    row.update(_fit_fields(result, args, fit.kept), points=len(outline.points),
               points_fitted=len(outline.points) if fit.kept is None else len(fit.kept),
               iou=fit.iou)
    if fit.metrics is not None:
        m = fit.metrics.as_dict()
        row.update(drape_coefficient=m["drape_coefficient"], node_angles=m["node_angles"],
                   node_amplitudes=m["node_amplitudes"], node_spacing_cv=m["node_spacing_cv"],
                   area=m["area"])
    row.update(seconds=round(time.perf_counter() - t0, 3), stderr=result.stderr)
    stem = _output_stem(path, args)
    _add_posterior(row, result, args, stem)
    if args.curve_out:
        fk.write_curve(Path(args.curve_out) / f"{stem}.csv", fit.curve_px)
    if args.plot:
        _agg()
        title = path.name
        if fit.metrics is not None:
            dc = fit.metrics.drape_coefficient
            title += (f" ({fit.metrics.nodes} outline nodes, IoU {fit.iou:.3f}, "
                      + (f"DC {dc:.3f})" if dc is not None else "DC: no scale)"))
        fk.save_figure(fk.plot_fit(fit, image=fk.read_image(path), title=title),
                       Path(args.plot) / f"{stem}.png")
    return row


def _agg() -> None:
    """Plots of the command line are files: matplotlib's file-only backend, no window."""
    import matplotlib

    matplotlib.use("Agg")


class _Progress:
    """A one-line progress bar on stderr (`\r`-updated), shown on a terminal or when asked."""

    def __init__(self, total: int, on: bool):
        self.total, self.on, self.done = total, on, 0

    def step(self, name: str):
        self.done += 1
        if self.on:
            filled = round(30 * self.done / self.total)
            print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} "
                  f"{name[-40:]:40s}", end="" if self.done < self.total else "\n",
                  file=sys.stderr, flush=True)


SUMMARY_COLUMNS = ("file", "folder", "row", "kind", "units", "n", "nodes", "outline_nodes",
                   "h", "e1", "k", "f", "excess_cv", "fabric", "radius", "chord", "fold_height",
                   "second_level", "rms", "iou",
                   "drape_coefficient", "node_spacing_cv", "converged", "outliers", "seconds",
                   "warnings", "error")


def _write_summary(path: Path, rows: list) -> None:
    """One row per target, then one per folder with the means of its numeric columns (and
    the count of its targets that failed)."""
    summary = _Summary(path)
    for r in rows:
        summary.add(r)
    summary.finish()


class _Summary:
    """The `--summary` table, written as the rows come: made (empty of rows) before the
    first fit, so that an output that cannot be written fails at once; the old table, of an
    earlier run, removed then, so that it is never taken for this run's. The rows go to
    `<summary>.part` (flushed one by one); `finish` adds the folders' means and renames it
    to the summary, so that a table under the summary's name is always a whole run's. An
    interrupted run leaves its rows so far in the `.part` file."""

    def __init__(self, path: Path):
        import csv

        self.path, self.part = Path(path), Path(path).with_name(Path(path).name + ".part")
        if self.path.is_dir():
            raise IsADirectoryError(f"{self.path}: is a folder; give a file name for the "
                                    "summary")
        try:
            self.fh = open(self.part, "w", newline="")
        except OSError as err:
            raise PermissionError(f"{self.part}: cannot write the summary "
                                  f"({err.strerror or type(err).__name__})") from None
        self.path.unlink(missing_ok=True)
        self.writer = csv.DictWriter(self.fh, fieldnames=SUMMARY_COLUMNS, extrasaction="ignore")
        self.writer.writeheader()
        self.fh.flush()
        self.rows = []

    def add(self, row: dict) -> None:
        r = _summary_row(row)
        self.rows.append(r)
        self.writer.writerow(r)
        self.fh.flush()

    def close(self) -> None:
        """Stop (an interrupted run): the rows so far stay in the `.part` file."""
        self.fh.close()

    def finish(self) -> None:
        from collections import defaultdict

        import numpy as np

        by_folder = defaultdict(list)
        for r in self.rows:
            by_folder[r["folder"]].append(r)
        for folder, group in by_folder.items():
            mean = {"file": folder, "folder": folder, "row": "folder mean",
                    "warnings": f"{sum(bool(r.get('warnings')) for r in group)} of "
                                f"{len(group)} warned",
                    "error": f"{sum('error' in r for r in group)} of {len(group)} failed"}
            for col in SUMMARY_COLUMNS[5:-1]:
                vals = [r[col] for r in group if isinstance(r.get(col), (int, float))
                        and r.get(col) is not None]
                if vals:
                    mean[col] = round(float(np.mean(vals)), 6)
            self.writer.writerow(mean)
        self.fh.close()
        os.replace(self.part, self.path)


def _summary_row(row: dict) -> dict:
    """A JSON row as the summary writes it: its warnings' codes joined by `;`, its outliers'
    count."""
    out = {**row, "folder": str(Path(row["file"]).parent), "row": "target"}
    if "warnings" in row:
        out["warnings"] = ";".join(w.split(":", 1)[0] for w in row["warnings"])
    if "outliers" in row:
        out["outliers"] = row["outliers"]["count"]
    return out


def _fit_or_error(target: str, args) -> dict:
    """A target's row, or a row with its `error` (one line): whatever goes wrong with one
    target, the others are fitted (only Ctrl-C, `KeyboardInterrupt`, and `SystemExit` end
    the run). The input's own problems (value and file errors, said by the library) are
    given as they are; any other exception is fitkoch's failure, and says so."""
    path = Path(target)
    try:
        return _fit_one(path, args)
    except (ValueError, OSError, RuntimeError) as err:
        return dict(file=str(path), error=_one_line(err))
    except Exception as err:  # noqa: BLE001  (a fault of fitkoch on this target)
        return dict(file=str(path), error=f"the fit failed with an internal error "
                    f"({type(err).__name__}: {_one_line(err)}); please report it")


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _worker_start(cpus, parent=None):
    """A worker process: JAX set up as in the command line, the process pinned to one CPU
    of its own (taken from the queue `cpus`), and bound to die with its parent (pid
    `parent`). Unpinned, two workers on two cores ran each fit some three times slower than
    one alone (the scheduler moving their threads about); pinned, each runs as fast as one
    alone."""
    import queue

    _die_with_parent(parent)
    try:
        os.sched_setaffinity(0, {cpus.get(timeout=10)})
    except (AttributeError, OSError, queue.Empty):  # pragma: no cover (no affinity here)
        pass
    _setup_jax()


def _die_with_parent(parent) -> None:
    """End this worker when its parent `parent` dies: `kill -9` or `kill -TERM` of the
    command had left its workers (and their compiles, and the locks they held) running
    for ever, re-parented to PID 1. Linux: the kernel sends SIGKILL (`PR_SET_PDEATHSIG`);
    elsewhere a daemon thread looks every second. A parent already gone: exit now."""
    if parent is None:
        return
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:   # 1: PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError, ImportError):  # pragma: no cover (not Linux)
        import threading
        import time

        def watch():
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="fitkoch-parent-watch").start()
    if os.getppid() != parent:  # died before the above was in place
        os._exit(1)


def _fit_noted(target: str, args):
    """A worker's `_fit_or_error`, with the notes of what it skipped or redid meanwhile
    (`fitkoch._traced.take_notes`), for the parent to print once for the whole run."""
    from . import _traced

    row = _fit_or_error(target, args)
    return row, _traced.take_notes()


def _usable_cpus() -> list:
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return list(range(os.cpu_count() or 1))


def _fit_rows(args):
    """Each target's row, in the order given: fitted here (`--jobs 1`, or a single target)
    or by `--jobs` worker processes side by side (default, and at most: one per usable
    CPU). A worker is a fresh process (spawned, pinned to a CPU of its own, ended with its
    parent) that compiles once, or loads the persistent compilation cache, and then fits
    target after target. At the end, what the run skipped or redid in its cache, once
    (`_print_notes`)."""
    cpus = _usable_cpus()
    # More workers than CPUs only share them, each compiling the same programs and holding
    # its own JAX (--jobs 8 on 2 CPUs: 2.7 times slower, 3.3 GB).
    jobs = min(args.jobs or len(cpus), len(cpus), len(args.targets))
    if jobs <= 1:
        _setup_jax()
        try:
            for target in args.targets:
                yield _fit_or_error(target, args)
        finally:
            _print_notes()
        return
    import itertools
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from . import _traced   # imports no JAX

    _compile_flags()  # for the workers; this process itself does not import JAX
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    for i in range(jobs):
        queue.put(cpus[i % len(cpus)])
    notes = {}
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_start,
                                 initargs=(queue, os.getpid())) as pool:
            for row, worker_notes in pool.map(_fit_noted, args.targets,
                                              itertools.repeat(args)):
                _traced.merge_notes(notes, worker_notes)
                yield row
    finally:
        if notes:
            _print_notes(notes)


def _cmd_fit(args) -> int:
    import json

    # Every output is checked before the first fit (a folder that is missing or cannot be
    # written, a summary that is a folder): the fits' time is not spent for nothing.
    if args.posterior_out and not args.posterior:
        raise ValueError("--posterior-out needs --posterior")
    for flag, folder in (("--curve-out", args.curve_out), ("--plot", args.plot),
                         ("--posterior-out", args.posterior_out)):
        if folder:
            _writable_folder(folder, f"{flag} files")
    summary = _out_path(args.summary, (".csv",)) if args.summary else None
    if args.closed and args.n is not None and (args.n < 4 or args.n % 2):
        raise ValueError(f"--n {args.n}: a closed curve has an even fold count of 4 or more")
    if args.fabric is not None and not args.fabric > 0:
        raise ValueError(f"--fabric {args.fabric:g} must be > 0")
    if args.scale is not None and not args.scale > 0:
        raise ValueError(f"--scale {args.scale:g} must be > 0 (cm per pixel)")
    if args.threshold is not None and not 0 < args.threshold < 1:
        raise ValueError(f"--threshold {args.threshold:g} must be between 0 and 1")
    if not 0 < args.disc_diameter < args.specimen_diameter:
        raise ValueError(f"--disc-diameter {args.disc_diameter:g} must be > 0 and below "
                         f"--specimen-diameter {args.specimen_diameter:g}")
    lo, hi = args.n_min or 1, args.n_max or max(24, args.n_min or 1)
    if not 1 <= lo <= hi:
        raise ValueError(f"--n-min {lo} and --n-max {hi} must satisfy 1 <= n-min <= n-max")
    if args.curve_out or args.plot or args.posterior_out:
        args.output_stems = _output_stems(args.targets)
    summary = _Summary(summary) if summary is not None else None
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
        if args.json:
            print(json.dumps(row), flush=True)
        elif "error" in row:  # messages that already name the file do not name it twice
            print(f"{path}: error: {row['error'].removeprefix(f'{path}: ')}", file=sys.stderr)
        else:
            u = row.get("units", "cm")
            extra = (f", IoU = {row['iou']:.4f}, {row['outline_nodes']} outline nodes"
                     if row.get("iou") is not None else "")
            print(f"{path}: n = {row['n']}, h = {row['h']:.4f} ± {row['stderr']['h']:.4f}, "
                  f"e1 = {row['e1']:.4f} ± {row['stderr']['e1']:.4f}, k = {row['k']:.3f} {u}, "
                  f"f = {row['f']:.3f} rad, fabric = {row['fabric']:.2f} {u}, "
                  f"rms = {row['rms']:.3f} {u}{extra}, "
                  + (f"fabric free: {', '.join(row['unidentified'])} trade off (fold height "
                     f"{row['fold_height']:.3f} {u}, (1-e1)·h {row['second_level']:.4f}), "
                     if row.get("unidentified") else "")
                  + f"{'converged' if row['converged'] else 'NOT converged'}"
                  f" ({row['seconds']:.1f} s)")
    return status


# ------------------------------------------------------------------------- demo


def _cmd_demo(args) -> int:
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fitkoch as fk

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    curtain = fk.curtain(fk.CurtainParams(), key=_key(args.seed))
    written += [fk.write_mesh(out / "curtain.vtp", curtain), out / "curtain.png"]
    fk.render_curtain(curtain, out / "curtain.png")

    form = fk.dress_form()
    skirt = fk.skirt(fk.SkirtParams())
    written += [fk.write_mesh(out / "skirt.vtp", skirt), fk.write_mesh(out / "dress_form.vtp", form),
                out / "skirt.png"]
    fk.render_skirt(skirt, form, out / "skirt.png")

    # Curves: the rounding of a constrained fold with depth, and free hems with jitter.
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5))
    regular = fk.KochParams(n=4, chord=100.0, fabric=150.0, h=0.5, e1=0.15)
    depths = [1, 2, 3, 5]
    fk.plot_curves([fk.buckling_curve(regular, mode="constrained", max_depth=d).control
                    for d in depths], axes[0], offset=25.0, labels=[f"depth {d}" for d in depths])
    axes[0].set_title("Constrained folds, deeper subdivision (h = 0.5, e1 = 0.15)")
    free = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.5, f=0.35)
    hems = [fk.buckling_curve(free, key=k).points for k in jax.random.split(_key(args.seed), 3)]
    fk.plot_curves(hems, axes[1], offset=18.0, labels=[f"draw {i + 1}" for i in range(3)])
    axes[1].set_title("Free folds with jitter: three hems (k = 2.5 cm, f = 0.35 rad)")
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)
    written.append(out / "curves.png")
    written.append(fk.write_curve(out / "hem.csv", hems[0]))

    print(f"fitkoch demo: wrote {len(written)} files to {out.resolve()}/")
    for p in written:
        print(f"  {p}")
    return 0


# ----------------------------------------------------------------------- parser


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give 1 or more")
    return v


# The most folds `fitkoch fit` fits or searches: the fit resamples a target to 128 points
# (`SAMPLES`), two to a fold at 64; and a fold count far beyond (--n 1000) had run for
# over 10 minutes and 3.3 GB before it was stopped.
MAX_FOLDS = 64


def _fold_count(text):
    """`fit`'s `--n`, `--n-min`, `--n-max`: a fold count from 1 to `MAX_FOLDS`."""
    v = _positive_int(text)
    if v > MAX_FOLDS:
        raise argparse.ArgumentTypeError(f"{v} folds is more than the fit supports "
                                         f"(at most {MAX_FOLDS})")
    return v


def _number(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _prior(text):
    """`--prior`: `fitted`, or a weight >= 0."""
    if text == "fitted":
        return text
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: give a weight >= 0 or 'fitted'")
    return v


def _koch_options(p, *, n, fabric, h, e1, k, f):
    p.add_argument("--n", type=_positive_int, default=n, help=f"folds, half-waves (default {n})")
    if fabric is ...:
        p.add_argument("--fabric", type=_number, required=True,
                       help="fabric length along the curve, cm (> chord)")
    elif fabric is not None:
        p.add_argument("--fabric", type=_number, default=fabric,
                       help=f"fabric width gathered on the rail, cm (default {fabric:g})")
    p.add_argument("--h", type=_number, default=h, help=f"elasticity coefficient, 0 < h < 1 (default {h})")
    p.add_argument("--e1", type=_number, default=e1, help=f"bending stiffness, 0 <= e1 < 1 (default {e1})")
    p.add_argument("--k", type=_number, default=k, help=f"fold-size jitter, cm (default {k})")
    p.add_argument("--f", type=_number, default=f, help=f"apex-turn jitter, radians (default {f})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _grid_options(p, rows, cols):
    p.add_argument("--curves", type=_positive_int, default=9, help="sections, top and hem included (default 9)")
    p.add_argument("--rows", type=_positive_int, default=rows, help=f"surface rows (default {rows})")
    p.add_argument("--cols", type=_positive_int, default=cols, help=f"surface columns (default {cols})")
    p.add_argument("-o", "--output", required=True, help="mesh file: .vtp, .ply or .obj")
    p.add_argument("--png", help="also render to this PNG")


def _parser() -> argparse.ArgumentParser:
    import fitkoch

    parser = _Parser(prog="fitkoch", description="The modified Koch curve model of hanging "
                     "cloth (Uda, Tsuruoka, Kimura, Miyake): curves, surfaces, renders.")
    parser.add_argument("--version", action="version", version=f"fitkoch {fitkoch.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    gen = sub.add_parser("generate", help="generate a curve, a curtain or a skirt")
    what = gen.add_subparsers(dest="what", required=True, parser_class=_Parser)

    c = what.add_parser("curve", help="one buckling curve (hem) as CSV x,y in cm")
    c.add_argument("--chord", type=_number, help="span of the open curve, cm")
    c.add_argument("--closed", action="store_true", help="a closed curve round a base circle")
    c.add_argument("--radius", type=_number, help="base circle radius of a closed curve, cm")
    _koch_options(c, n=8, fabric=..., h=0.5, e1=0.2, k=0.0, f=0.0)
    c.add_argument("--mode", choices=("free", "constrained"), default="free",
                   help="free: two levels + B-spline; constrained: subdivide to the fabric length")
    c.add_argument("--points", type=_positive_int, default=1000, help="samples (default 1000)")
    c.add_argument("--max-depth", type=_positive_int, default=8,
                   help="constrained mode: most levels (default 8)")
    c.add_argument("--arclength", action="store_true", help="space samples by arc length")
    c.add_argument("-o", "--output", required=True, help="CSV file to write")
    c.set_defaults(func=_cmd_curve)

    t = what.add_parser("curtain", help="a curtain mesh (Fig. 8)")
    t.add_argument("--width", type=_number, default=200.0, help="rail span, cm (default 200)")
    t.add_argument("--drop", type=_number, default=200.0, help="hanging length, cm (default 200)")
    _koch_options(t, n=10, fabric=300.0, h=0.5, e1=0.2, k=4.0, f=0.35)
    _grid_options(t, 256, 256)
    t.set_defaults(func=_cmd_curtain)

    s = what.add_parser("skirt", help="a two-panel flared skirt on the dress form (Figs. 7, 9)")
    s.add_argument("--length", type=_number, default=60.0, help="waist to hem, cm (default 60)")
    s.add_argument("--hem-fabric", type=_number, default=200.0,
                   help="fabric girth at the hem, cm (default 200)")
    _koch_options(s, n=12, fabric=None, h=0.5, e1=0.1, k=0.0, f=0.0)
    _grid_options(s, 128, 256)
    s.add_argument("--form", help="also write the dress form mesh here")
    s.set_defaults(func=_cmd_skirt)

    ft = sub.add_parser("fit", help="fit the model to hem curves (CSV x,y, .npy, .npz) and "
                        "images (PNG, JPEG: silhouettes, traced lines)")
    ft.add_argument("targets", nargs="+", help="target files")
    ft.add_argument("--closed", action="store_true",
                    help="closed curves round a base circle (even fold counts)")
    ft.add_argument("--fabric", type=_number, help="the fabric length, cm (default: fitted)")
    ft.add_argument("--n", type=_fold_count,
                    help=f"the fold count, 1 to {MAX_FOLDS} (default: chosen by BIC)")
    ft.add_argument("--n-min", type=_fold_count,
                    help="fold-count search from (default 2; silhouettes: 2 nodes below "
                    "the outline's own count)")
    ft.add_argument("--n-max", type=_fold_count,
                    help=f"fold-count search to, at most {MAX_FOLDS} (default 24; "
                    "silhouettes: 2 nodes above)")
    ft.add_argument("--count", choices=("bic", "nodes"),
                    help="closed curves, fold count searched: the BIC choice, or the first in "
                    "BIC order whose fitted folds are all drape-test nodes (default: nodes "
                    "for silhouettes, bic for point files)")
    ft.add_argument("--full-search", action="store_true",
                    help="open hems: fit every fold count of the search (by default it stops "
                    "once a count's BIC beats every other fitted count's by 20)")
    ft.add_argument("--whole", action="store_true",
                    help="open hems: the target is the whole hem, its end points the hem's "
                    "ends (held); by default the target may be a piece of the hem (a tracing "
                    "that starts inside the ends, a cropped photo) and the ends are fitted")
    ft.add_argument("--posterior", nargs="?", type=_positive_int, const=1000, metavar="DRAWS",
                    help="also sample the posterior at the fitted fold count (NUTS, 4 chains; "
                    "default 1000 draws): each row gets its medians, 90%% intervals, fold-count "
                    "probabilities and diagnostics")
    ft.add_argument("--posterior-out", metavar="DIR",
                    help="with --posterior: write each target's draws to DIR/STEM.npz")
    ft.add_argument("--keep-all", action="store_true",
                    help="keep every point: no stray points or outliers left out (by default "
                    "they are, and the row's outliers and warnings name them)")
    ft.add_argument("--loss", choices=("arclength", "chamfer"), default="arclength",
                    help="residuals: arc-length (ordered points) or chamfer (unordered)")
    ft.add_argument("--solver", choices=("lm", "dogleg", "bfgs"), default="lm",
                    help="optimistix solver: Levenberg-Marquardt (default), Dogleg or BFGS")
    ft.add_argument("--prior", type=_prior, default=0.05,
                    help="the latent shifts' and turns' prior: its weight (default 0.05: a "
                    "full-range shift costs a residual of 0.05 cm), or 'fitted': scales "
                    "k and f, estimated with the fit (empirical Bayes; about twice the time)")
    ft.add_argument("--json", action="store_true", help="one JSON object per target per line")
    ft.add_argument("--curve-out", help="folder for the fitted curves (<stem>.csv; a later "
                    "target of a stem already taken, as b/x.csv after a/x.csv: <stem>-2.csv)")
    ft.add_argument("--plot", help="folder for overlays of target and fit (<stem>.png, "
                    "named as --curve-out's)")
    kind = ft.add_mutually_exclusive_group()
    kind.add_argument("--silhouette", dest="kind", action="store_const", const="silhouette",
                      help="images: the object is a filled silhouette (a closed hem)")
    kind.add_argument("--line", dest="kind", action="store_const", const="line",
                      help="images: the object is a traced hem line (an open hem)")
    ft.set_defaults(kind="auto")
    ft.add_argument("--threshold", type=_number,
                    help="images: grey level between object and background, 0..1 (default Otsu)")
    ft.add_argument("--scale", type=_number,
                    help="images: cm per pixel (default: fit in pixels, fabric length free)")
    ft.add_argument("--specimen-diameter", type=_number, default=30.0,
                    help="drape tests: the specimen's diameter, cm (default 30)")
    ft.add_argument("--disc-diameter", type=_number, default=18.0,
                    help="drape tests: the support disc's diameter, cm (default 18)")
    ft.add_argument("--summary", help="write a CSV table: one row per target and per folder "
                    "(the rows go to SUMMARY.part as they come, renamed to SUMMARY at the end; "
                    "an old SUMMARY is removed at the start)")
    ft.add_argument("--jobs", type=_positive_int,
                    help="fit this many targets side by side in worker processes, at most "
                    "one per usable CPU (default: one per usable CPU; 1: in this process)")
    ft.add_argument("--progress", action="store_true",
                    help="show a progress bar on stderr (default: on a terminal)")
    ft.set_defaults(func=_cmd_fit)

    d = sub.add_parser("demo", help="curtain, skirt, dress form, curve plots into a folder")
    d.add_argument("-o", "--output", default="out", help="folder (default out/)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    d.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None) -> int:
    """Run the command line with `argv` (default `sys.argv[1:]`); returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except _UsageError as err:
        print(err, file=sys.stderr)
        return 2
    except SystemExit as exit_:  # --help, --version
        return int(exit_.code or 0)
    try:
        if args.func is not _cmd_fit:  # `fit` sets JAX up where it fits: here or in workers
            _setup_jax()
        return args.func(args)
    except KeyboardInterrupt as err:  # Ctrl-C: one line, status 130 (128 + SIGINT)
        print(f"fitkoch: {str(err) or 'interrupted'}", file=sys.stderr)
        return 130
    except Exception as err:
        if not isinstance(err, _user_errors()):
            raise
        print(f"fitkoch: error: {err}", file=sys.stderr)
        return 2


def _user_errors() -> tuple:
    """The errors that are the user's input (one line, status 2), not fitkoch's bugs: value
    and file errors, and fitkoch's own of the modules loaded (one not loaded raised none)."""
    errors = [ValueError, OSError]
    for module, name in (("fitkoch._koch", "InterferenceError"),
                         ("fitkoch._render", "RenderError")):
        if module in sys.modules:
            errors.append(getattr(sys.modules[module], name))
    return tuple(errors)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
