"""fitkoch: the modified Koch curve model of hanging cloth (Uda, Tsuruoka, Kimura, Miyake),
in JAX, with smooth relaxations for fitting it to data.

The public names live in small private modules and are re-exported here, each loaded on its
first use (PEP 562): `import fitkoch` itself costs milliseconds, not the three seconds of
importing JAX, so that the command line answers `--help` at once and starts its worker
processes without importing JAX first."""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Each private module and the names it exports.
_EXPORTS = {
    "_params": (
        "KochParams", "ParameterError",
    ),
    "_spline": (
        "bernstein", "bezier_blend", "bspline_basis", "bspline_curve", "bspline_eval",
        "clamped_knots", "periodic_coefficients", "periodic_knots", "polyline_length",
        "resample_arclength", "resample_spline", "SplineBand", "spline_band",
    ),
    "_koch": (
        "BucklingCurve", "InterferenceError", "StandardDraws", "buckling_curve",
        "division_points", "draw_standard", "fold_interference", "fold_polylines",
        "free_control_points", "generate_curve", "round_circle",
    ),
    "_fourier": (
        "FourierFit", "PolarFourierFit", "buckling_energy", "fourier_curve", "fourier_fit",
        "fourier_rms", "overhang", "polar_fourier_fit", "preferred_folds", "preferred_ratio",
        "sine_amplitude", "sine_curve", "sine_length", "sine_spectrum",
    ),
    "_cloth": ("ClothMesh", "grid_faces"),
    "_curtain": ("CurtainParams", "curtain", "curtain_surface"),
    "_skirt": ("SkirtParams", "form_gap", "skirt", "skirt_surface"),
    "_form": ("dress_form",),
    "_fit": (
        "ClosedTarget", "FitError", "FitOptions", "FitResult", "HemTarget", "ImageFit",
        "Posterior", "fit_closed", "fit_hem", "fit_image", "fold_probabilities",
        "fold_search", "image_fold_range", "loss_landscape",
        "polyline_distance", "posterior",
        "prepare_closed_target", "prepare_target", "relaxed_fold_search",
    ),
    "_image": (
        "IMAGE_SUFFIXES", "DrapeMetrics", "ImageError", "Outline", "drape_metrics",
        "grey_levels", "image_outline", "outline_from_image", "outline_iou", "read_image",
    ),
    "_io": (
        "CurveFileError", "read_curve", "to_pyvista", "write_curve", "write_mesh",
    ),
    "_render": (
        "RenderError", "check_texture", "plot_curves", "plot_fit", "render_curtain",
        "render_mesh", "render_skirt", "save_figure",
    ),
    "_diagnose": ("fit_warnings",),
    "_photo_warnings": ("drape_warnings", "blur_warnings", "shadow_warnings"),
    "_along": ("residuals_along",),
}
_HOME = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name.startswith("_") and not name.startswith("__"):  # a module (`fitkoch._fit`)
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{name}":
                raise
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module 'fitkoch' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

