"""`fitkoch curve`, `curtain`, `skirt` and `demo`: generate and write."""

from __future__ import annotations

from pathlib import Path

from .common import _key, _out_path


def _cmd_curve(args) -> int:
    import sys

    import fitkoch as fk

    out = _out_path(args.output, (".csv",))
    if args.max_depth is not None and args.mode == "free":
        raise ValueError(f"--max-depth {args.max_depth} is for --mode constrained (the free "
                         "mode has two levels)")
    args.max_depth = 8 if args.max_depth is None else args.max_depth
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
    short = int(args.n - curve.reached.sum()) if args.mode == "constrained" else 0
    if short:   # the paper's rule stops there: said, not refused
        from fitkoch._spline import polyline_length

        print(f"fitkoch: note: {short} of {args.n} folds stopped short of their fabric "
              f"length (the polyline is {float(polyline_length(curve.control)):.1f} of "
              f"{args.fabric:g} cm): their subdivision converges below it or needs more than "
              f"--max-depth {args.max_depth} levels; raise --h or --max-depth, or lower --e1",
              file=sys.stderr)
    return 0


def _cloth_outputs(args) -> tuple:
    """A surface command's output paths, all checked before anything is made or written:
    the mesh, the render (`--png`) and the dress form (`--form`, skirts)."""
    from fitkoch._io import MESH_FORMATS

    out = _out_path(args.output, MESH_FORMATS)
    png = _out_path(args.png, (".png",)) if args.png else None
    form = _out_path(args.form, MESH_FORMATS) if getattr(args, "form", None) else None
    if form is not None and form.resolve() == out.resolve():
        raise ValueError(f"--form {form}: the same file as the skirt's -o (the form would "
                         "replace the skirt); give another name")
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
    import warnings

    import fitkoch as fk

    outputs = _cloth_outputs(args)
    p = fk.SkirtParams(n=args.n, length=args.length, hem_fabric=args.hem_fabric, h=args.h,
                       e1=args.e1, k=args.k, f=args.f, curves=args.curves, rows=args.rows,
                       cols=args.cols)
    with warnings.catch_warnings():   # the library's warning, said here as the refusal
        warnings.filterwarnings("ignore", "the skirt cuts into the dress form")
        mesh = fk.skirt(p, key=_key(args.seed) if (args.k > 0 or args.f > 0) else None)
    gap = fk.form_gap(mesh, p)
    if gap < 0:   # a skirt through its own form is no skirt on it: nothing is written
        raise ValueError(f"the skirt cuts into the dress form by {-gap:.2f} cm (its inward "
                         "folds reach inside it): lower --hem-fabric, give more folds "
                         "(--n) or a longer --length")
    form = fk.dress_form(float(p.waist_girth), float(p.hip_girth), float(p.waist_to_hip),
                         float(p.below_hip))
    _write_cloth(mesh, outputs, lambda png: fk.render_skirt(mesh, form, png, style="both"))
    if outputs[2] is not None:
        path = fk.write_mesh(outputs[2], form)
        print(f"wrote {path}")
    return 0


def _cmd_demo(args) -> int:
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ValueError(f"-o {out}: is a file; give a folder for the demo's files")
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fitkoch as fk

    out.mkdir(parents=True, exist_ok=True)
    written = []

    curtain = fk.curtain(fk.CurtainParams(), key=_key(args.seed))
    written += [fk.write_mesh(out / "curtain.vtp", curtain), out / "curtain.png"]
    fk.render_curtain(curtain, out / "curtain.png")

    form = fk.dress_form()
    skirt = fk.skirt(fk.SkirtParams())
    written += [fk.write_mesh(out / "skirt.vtp", skirt), fk.write_mesh(out / "dress_form.vtp", form),
                out / "skirt.png"]
    fk.render_skirt(skirt, form, out / "skirt.png", style="both")  # Fig. 9: checks and plain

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
