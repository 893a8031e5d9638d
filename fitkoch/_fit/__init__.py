"""Fitting the modified Koch model to hem curves (open curves) and drape outlines (closed).

The way through: target points -> alignment (`prepare_target`) -> residuals of the *same*
generator (`free_control_points` with a real fold count inside a padded capacity, the B-spline
on relaxed knots) -> optimistix Levenberg–Marquardt, many starts in one compiled call ->
fitted parameters, a fold count chosen by an information criterion, Gauss–Newton standard
errors.

Parameters are fitted through unconstrained coordinates (`coords`); the shifts and turns of
the target (its standard draws) are latent parameters with a Gaussian prior; `k` and `f` are
reported as the uniform-equivalent amplitudes `sqrt(3)·rms` of the fitted shifts and turns.

Departures from the paper, closed curves only: the folds' widths are free (`z` are their
log-widths, `coords._free_spacing`), not the paper's crossings jittered by less than half a
fold, since real drapes bunch their nodes further than that; and so is each fold's share of
the excess fabric (`coords._gather`, reported as `excess_cv`), which the paper keeps equal
(docs/design.md, "Uneven excess").

The modules, in the order of the pipeline (each imports only modules before it, `_PIPELINE`):

- `options`: `FitOptions`, the switches that change what the compiled programs compute;
- `targets`: `HemTarget`, `ClosedTarget`, `prepare_target`, `prepare_closed_target`
  (stray points, gaps, live weights);
- `coords`: a problem's static description `_Spec` and its fit coordinates carried to
  the model's parameters and draws;
- `sampling`: the spline's sampling matrices, the moving-knot basis of a real fold count;
- `problems`: a batch of problems as arrays (`_shared`, `_per`);
- `residuals`: nearest-point matching, the data and prior residuals;
- `lm`: Levenberg–Marquardt on normal equations (an optimistix solver), the solvers;
- `batch`: compiled batched solves and start costs, the best solve per label;
- `starts`: the grid of starts, a closed curve's node starts;
- `search`: the fold-count criterion, `fold_search` (by capacity class, the decisive
  stop), `relaxed_fold_search`, `loss_landscape`;
- `report`: `FitResult` from a solve, amplitudes, covariance and standard errors,
  `polyline_distance`;
- `density`: the posterior's log-density (the natural prior, the sampled scales) and its
  mode with the Laplace metric there;
- `posterior`: NUTS draws of a fit's coordinates (BlackJAX), fold-count probabilities;
- `staged`: the staged fit at a fold count, the fitted prior;
- `fits`: `fit_hem`, `fit_closed` (outliers, the node rule);
- `image`: `fit_image`, an image's outline fitted (the command line's image policy).

Design reasons that would crowd the code are in docs/design.md ("The fitting subpackage").
"""

from __future__ import annotations

from .batch import FitError
from .fits import fit_closed, fit_hem
from .image import IMAGE_COUNT, IMAGE_FIT, ImageFit, fit_image, image_fold_range
from .options import FitOptions
from .posterior import Posterior, fold_probabilities, posterior
from .report import FitResult, polyline_distance
from .search import fold_search, loss_landscape, relaxed_fold_search
from .starts import GRID  # noqa: F401  (notebook 04 plots `_fit.GRID`)
from .targets import ClosedTarget, HemTarget, prepare_closed_target, prepare_target

__all__ = ["HemTarget", "ClosedTarget", "prepare_target", "prepare_closed_target", "FitResult",
           "FitError", "FitOptions", "Posterior", "fit_hem", "fit_closed", "fold_search",
           "fold_probabilities", "posterior",
           "relaxed_fold_search", "loss_landscape", "polyline_distance"]

# The modules in import order: each imports only modules before it (tests/test_package.py).
_PIPELINE = ("options", "targets", "coords", "sampling", "problems", "residuals", "lm", "batch",
             "starts", "search", "report", "density", "posterior", "staged", "fits", "image")
