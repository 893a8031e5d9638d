"""One target of `fitkoch fit`: a hem file or an image fitted, and its JSON row (the fields,
the posterior, the curve and plot files); any failure becomes the target's error row."""

from __future__ import annotations

from pathlib import Path

from .common import _one_line


def _fit_one(path: Path, args) -> dict:
    import time

    import numpy as np

    import fitkoch as fk

    from fitkoch._fit.targets import dense_thinned
    from fitkoch._greys import is_image_file

    t0 = time.perf_counter()
    if is_image_file(path):
        return _fit_image(path, args, t0)
    given = fk.read_curve(path)
    points, kept = dense_thinned(given)
    scale = args.scale   # cm per unit of the file (a hem traced in pixels), else cm
    if scale is not None:
        points = points * scale
    n_min = args.n_min or 2
    n_max = args.n_max or max(24, n_min)
    extra = ()   # warnings of the drape test's own (a closed outline's, diameters given)
    if args.closed:
        # The outline's own drape-test nodes: the search reaches two past them (a 20-node
        # outline had been searched up to 24 folds, 12 nodes, and fitted with 2), and with
        # a drape test's diameters given, its drape metrics (as a photo's, in cm).
        try:
            metrics = fk.drape_metrics(points, scale=1.0,
                                       specimen_diameter=args.specimen_diameter,
                                       disc_diameter=args.disc_diameter)
        except ValueError:   # too few points: the fit says so in its own words
            metrics = None
        if metrics is not None:
            n_max = args.n_max or max(n_max, 2 * metrics.nodes + 4)
        result = fk.fit_closed(points, n=args.n, fabric=args.fabric,
                               n_range=(max(4, n_min), n_max), solver=args.solver,
                               count=args.count or "bic", prior=args.prior,
                               robust=not args.keep_all)
        size = dict(radius=result.radius, chord=result.chord)
        nodes = result.n // 2
        if args.diameters_given and metrics is not None:
            m = metrics.as_dict()
            size.update(outline_nodes=metrics.nodes, drape_coefficient=m["drape_coefficient"],
                        node_angles=m["node_angles"], node_amplitudes=m["node_amplitudes"],
                        node_spacing_cv=m["node_spacing_cv"], area=m["area"],
                        perimeter=m["perimeter"])
            extra = fk.drape_warnings(metrics, specimen_diameter=args.specimen_diameter,
                                      disc_diameter=args.disc_diameter, points=len(points))
    else:
        result = fk.fit_hem(points, n=args.n, fabric=args.fabric,
                            n_range=(n_min, n_max), loss=args.loss,
                            solver=args.solver, prior=args.prior, **_search(args))
        size = dict(chord=result.chord)
        nodes = (result.n + 1) // 2
    row = dict(file=str(path), units="cm", scale=scale, closed=bool(args.closed), n=result.n,
               nodes=nodes, **size,
               **_fit_fields(result, args, kept), points=len(given), points_fitted=len(points),
               seconds=round(time.perf_counter() - t0, 3), stderr=_stderr_field(result))
    if extra:
        row.update(warnings=row["warnings"] + list(extra), ok=False)
    stem = _output_stem(path, args)
    _add_posterior(row, result, args, stem)
    if args.curve_out:   # in the file's own units, as an image's curve is in its pixels
        curve = np.asarray(result.curve)
        fk.write_curve(Path(args.curve_out) / f"{stem}.csv",
                       curve if scale is None else curve / scale)
    if args.plot:
        _agg()
        fk.save_figure(fk.plot_fit(result, points, title=path.name),
                       Path(args.plot) / f"{stem}.png")
    return row


def _add_posterior(row: dict, result, args, stem: str) -> None:
    """With `--posterior`: the posterior's summary in the row (`posterior`: medians and
    90 % intervals, `null` for the quantities the row names `unidentified`, fold-count
    probabilities, R-hat, effective draws, divergences), its
    warnings among the row's, and with `--posterior-out` its draws as `STEM.npz`."""
    if not args.posterior:
        return
    import numpy as np

    import fitkoch as fk
    from fitkoch._io import atomic_path

    post = fk.posterior(result, draws=args.posterior)
    # `null` for a quantity the row names unidentified, as its `stderr` is: along the
    # ridge of the fabric free, a chain's interval of `h` is where it wandered, not a
    # measurement (the draws are kept in `--posterior-out`).
    void = set(result.unidentified)
    row["posterior"] = dict(
        summary={name: None if name in void else s for name, s in post.summary.items()},
        n_probabilities={str(m): p for m, p in post.n_probabilities.items()},
        rhat=post.rhat, ess=post.ess, divergences=post.divergences,
        identified=list(post.identified), upper_limits=post.upper_limits,
        seconds=round(post.seconds, 3))
    row["warnings"] = row["warnings"] + list(post.warnings)
    row["ok"] = row["ok"] and not post.warnings
    if args.posterior_out:
        path = Path(args.posterior_out) / f"{stem}.npz"
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **post.draws)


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
    """The fields of a fit's JSON row that every kind of target has (`FitResult.as_dict`,
    in the rows' order, with `fabric_given` and `prior`). `warnings`: the fit's
    (`fitkoch._diagnose`); `ok`: converged, and no warnings; `outliers`: indices into the
    points given (`kept`: the indices of the points fitted, where `dense_thinned` thinned them);
    `f_upper`: where the turns were held, the 90 % upper limit of `f` (`FitResult`)."""
    from fitkoch._fit.report import _row_fields

    d = _row_fields(result)
    outliers = d["outliers"]["indices"]
    if kept is not None:
        outliers = [int(kept[i]) for i in outliers]
    row = {name: d[name] for name in ("h", "e1", "k", "f", "f_upper", "fabric")}
    row.update(fabric_given=args.fabric is not None)
    row.update({name: d[name] for name in ("rms", "fold_height", "second_level", "unidentified",
                                           "at_bound", "turns_fitted")})
    row.update(prior=args.prior)
    row.update({name: d[name] for name in ("converged", "steps", "ok", "warnings")})
    row.update(outliers=dict(count=len(outliers), indices=outliers))
    return row


def _stderr_field(result) -> dict:
    """A row's `stderr`: the fit's standard errors, `null` for one it does not give (`f`
    with the turns held) and for a parameter the row names `unidentified` (the fabric
    free: `h` read as 0.996 ± 0.000006 where any `h` along a line fits as well) or
    `at_bound` (where the Gauss–Newton error collapses towards zero). The text row leaves
    those out for the same reason (`fitcmd._error`)."""
    from fitkoch._fit.report import _row_fields

    return _row_fields(result)["stderr"]


def _fit_image(path: Path, args, t0) -> dict:
    """Fit one image (`fitkoch.fit_image`): a silhouette by the closed model (IoU and drape
    metrics), a traced line by the open model; in cm when `--scale` is given, else pixels."""
    import time
    import warnings

    import fitkoch as fk
    from fitkoch import _traced

    caught = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UserWarning)
            fit = fk.fit_image(path, scale=args.scale, kind=args.kind, threshold=args.threshold,
                               n=args.n, fabric=args.fabric, n_range=(args.n_min, args.n_max),
                               prior=args.prior, whole=args.whole,
                               **({"count": args.count} if args.count else {}),
                               robust=not args.keep_all, solver=args.solver,
                               specimen_diameter=args.specimen_diameter,
                               disc_diameter=args.disc_diameter, name=str(path))
    finally:   # the run's one line for them all (`_traced.note_lines`), the others as they are
        for w in caught:
            if str(w.message).startswith("whole=True not used"):
                _traced.note("unused_whole", str(path))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    result, outline = fit.result, fit.outline
    row = dict(file=str(path), kind=outline.kind, closed=outline.closed, units=fit.units,
               scale=args.scale)
    if outline.closed:
        row.update(n=result.n, nodes=result.n // 2, outline_nodes=fit.metrics.nodes,
                   trimmed=outline.trimmed,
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
                   area=m["area"], perimeter=m["perimeter"])
    row.update(seconds=round(time.perf_counter() - t0, 3), stderr=_stderr_field(result))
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
    """Plots of the command line are files: matplotlib's file-only backend, no window. A
    title in a script its font lacks (a file named in Chinese) is drawn with boxes, and
    matplotlib's warning of each missing glyph, with its source line, is not a user's
    business on stderr."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    warnings.filterwarnings("ignore", message=r"Glyph \d+ .* missing from", category=UserWarning)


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
