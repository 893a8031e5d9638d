"""The argument parser of the command line and its value checks."""

from __future__ import annotations

import argparse
import math

from .._defaults import CURTAIN, POSTERIOR, SKIRT
from .common import _Parser
from .fitcmd import _cmd_fit
from .generate import _cmd_curtain, _cmd_curve, _cmd_demo, _cmd_skirt


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give 1 or more")
    return v


def _seed(text):
    """`--seed`: an integer that JAX's keys take (64 bits, signed): a larger one had ended
    in an `OverflowError` traceback."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not -2**63 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"{text} is beyond a 64-bit seed (-2**63 to 2**63 - 1)")
    return v


def _draws(text):
    """`--posterior`'s draws, from `POSTERIOR`'s least (its chains' `min_chain_draws` each)
    to its most. A file name there is a target that the optional value took."""
    import os

    try:
        v = int(text)
    except ValueError:
        if os.path.exists(text):
            raise argparse.ArgumentTypeError(
                f"{text!r} is a file, not a number of draws: give --posterior after the "
                "targets, or with its number (--posterior 1000)") from None
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    least = POSTERIOR["chains"] * POSTERIOR["min_chain_draws"]
    if not least <= v <= POSTERIOR["max_draws"]:
        raise argparse.ArgumentTypeError(f"{v} draws: give {least} to {POSTERIOR['max_draws']} "
                                         f"({POSTERIOR['min_chain_draws']} or more for each of "
                                         f"the {POSTERIOR['chains']} chains)")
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


# The largest samples of `generate`: a curve of 10^6 points took 12 s and 1.6 GB and one of
# 10^8 ran out of memory without a word; a 2048 x 2048 grid took 1.5 GB (4096: some 6 GB).
MAX_POINTS = 1_000_000
MAX_GRID = 4096


def _at_most(limit: int, what: str):
    """An argparse type: a positive integer up to `limit` (`what` says why not beyond)."""
    def parse(text):
        v = _positive_int(text)
        if v > limit:
            raise argparse.ArgumentTypeError(f"{v} is more than {limit} ({what})")
        return v
    return parse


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
    p.add_argument("--f", type=_number, default=f,
                   help=f"apex-turn jitter, radians, below π/2 (default {f})")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")


def _grid_options(p, rows, cols, curves):
    p.add_argument("--curves", type=_positive_int, default=curves,
                   help=f"sections, top and hem included (default {curves})")
    grid = _at_most(MAX_GRID, "a grid's side")
    p.add_argument("--rows", type=grid, default=rows,
                   help=f"surface rows, at most {MAX_GRID} (default {rows})")
    p.add_argument("--cols", type=grid, default=cols,
                   help=f"surface columns, at most {MAX_GRID} (default {cols})")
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
    c.add_argument("--chord", type=_number, help="span of an open curve, cm (required unless "
                   "--closed)")
    c.add_argument("--closed", action="store_true", help="a closed curve round a base circle")
    c.add_argument("--radius", type=_number, help="base circle radius of a closed curve, cm")
    _koch_options(c, n=8, fabric=..., h=0.5, e1=0.2, k=0.0, f=0.0)
    c.add_argument("--mode", choices=("free", "constrained"), default="free",
                   help="free: two levels + B-spline; constrained: subdivide to the fabric length")
    c.add_argument("--points", type=_at_most(MAX_POINTS, "a curve's samples"), default=1000,
                   help=f"samples, at most {MAX_POINTS} (default 1000)")
    c.add_argument("--max-depth", type=_positive_int,
                   help="constrained mode: most levels (default 8; the free mode has two)")
    c.add_argument("--arclength", action="store_true", help="space samples by arc length")
    c.add_argument("-o", "--output", required=True, help="CSV file to write")
    c.set_defaults(func=_cmd_curve)

    t = what.add_parser("curtain", help="a curtain mesh (Fig. 8)")
    c = CURTAIN
    t.add_argument("--width", type=_number, default=c["width"],
                   help=f"rail span, cm (default {c['width']:g})")
    t.add_argument("--drop", type=_number, default=c["drop"],
                   help=f"hanging length, cm (default {c['drop']:g})")
    _koch_options(t, **{key: c[key] for key in ("n", "fabric", "h", "e1", "k", "f")})
    _grid_options(t, c["rows"], c["cols"], c["curves"])
    t.set_defaults(func=_cmd_curtain)

    s = what.add_parser("skirt", help="a two-panel flared skirt on the dress form (Figs. 7, 9)")
    c = SKIRT
    s.add_argument("--length", type=_number, default=c["length"],
                   help=f"waist to hem, cm (default {c['length']:g})")
    s.add_argument("--hem-fabric", type=_number, default=c["hem_fabric"],
                   help=f"fabric girth at the hem, cm (default {c['hem_fabric']:g})")
    _koch_options(s, fabric=None, **{key: c[key] for key in ("n", "h", "e1", "k", "f")})
    _grid_options(s, c["rows"], c["cols"], c["curves"])
    s.add_argument("--form", help="also write the dress form mesh here")
    s.set_defaults(func=_cmd_skirt)

    ft = sub.add_parser("fit", help="fit the model to hem curves (CSV x,y, .npy, .npz) and "
                        "images (PNG, JPEG, TIFF, BMP, GIF, WebP: silhouettes, traced lines)")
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
                    help="closed curves, fold count searched: the BIC choice, or the first "
                    "whose fitted folds are all drape-test nodes, the outline's own count "
                    "tried first, then the others in BIC order (default: nodes for "
                    "silhouettes, bic for point files)")
    ft.add_argument("--full-search", action="store_true",
                    help="open hems: fit every fold count of the search (by default it stops "
                    "once a count's BIC beats every other fitted count's by 20)")
    ft.add_argument("--whole", action="store_true",
                    help="open hems: the target is the whole hem, its end points the hem's "
                    "ends (held); by default the target may be a piece of the hem (a tracing "
                    "that starts inside the ends, a cropped photo) and the ends are fitted")
    ft.add_argument("--posterior", nargs="?", type=_draws, const=1000, metavar="DRAWS",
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
    ft.add_argument("--prior", type=_prior,
                    help="the latent shifts' and turns' prior: its weight (default 0.05: a "
                    "full-range shift costs a residual of 0.05 cm), or 'fitted': scales "
                    "k and f, estimated with the fit (empirical Bayes; about twice the time; "
                    "the default with --posterior, whose intervals it calibrates)")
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
                    help="cm per pixel of an image, or per unit of a point file (a hem "
                    "traced in pixels), not both in one run; default: images fitted in "
                    "pixels (fabric length free), point files taken as cm")
    ft.add_argument("--specimen-diameter", type=_number,
                    help="drape tests: the specimen's diameter, cm (default 30; with --scale)")
    ft.add_argument("--disc-diameter", type=_number,
                    help="drape tests: the support disc's diameter, cm (default 18; with "
                    "--scale)")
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
    d.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    d.set_defaults(func=_cmd_demo)
    return parser
