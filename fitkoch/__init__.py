"""fitkoch: the modified Koch curve model of hanging cloth (Uda, Tsuruoka, Kimura, Miyake),
in JAX, with smooth relaxations for fitting it to data."""

from ._params import KochParams as KochParams, ParameterError as ParameterError
from ._spline import (
    bernstein as bernstein,
    bezier_blend as bezier_blend,
    bspline_basis as bspline_basis,
    bspline_curve as bspline_curve,
    bspline_eval as bspline_eval,
    clamped_knots as clamped_knots,
    periodic_coefficients as periodic_coefficients,
    periodic_knots as periodic_knots,
    polyline_length as polyline_length,
    resample_arclength as resample_arclength,
    resample_spline as resample_spline,
)
from ._koch import (
    BucklingCurve as BucklingCurve,
    InterferenceError as InterferenceError,
    StandardDraws as StandardDraws,
    buckling_curve as buckling_curve,
    division_points as division_points,
    draw_standard as draw_standard,
    fold_interference as fold_interference,
    fold_polylines as fold_polylines,
    free_control_points as free_control_points,
    generate_curve as generate_curve,
    round_circle as round_circle,
)
from ._fourier import (
    FourierFit as FourierFit,
    buckling_energy as buckling_energy,
    fourier_curve as fourier_curve,
    fourier_fit as fourier_fit,
    fourier_rms as fourier_rms,
    overhang as overhang,
    preferred_folds as preferred_folds,
    preferred_ratio as preferred_ratio,
    sine_amplitude as sine_amplitude,
    sine_curve as sine_curve,
    sine_length as sine_length,
    sine_spectrum as sine_spectrum,
)
from ._cloth import (
    ClothMesh as ClothMesh,
    CurtainParams as CurtainParams,
    SkirtParams as SkirtParams,
    curtain as curtain,
    curtain_surface as curtain_surface,
    dress_form as dress_form,
    form_gap as form_gap,
    grid_faces as grid_faces,
    skirt as skirt,
    skirt_surface as skirt_surface,
)
from ._fit import (
    ClosedTarget as ClosedTarget,
    FitError as FitError,
    FitResult as FitResult,
    HemTarget as HemTarget,
    fit_closed as fit_closed,
    fit_hem as fit_hem,
    fold_search as fold_search,
    loss_landscape as loss_landscape,
    polyline_distance as polyline_distance,
    prepare_closed_target as prepare_closed_target,
    prepare_target as prepare_target,
    relaxed_fold_search as relaxed_fold_search,
)
from ._image import (
    IMAGE_SUFFIXES as IMAGE_SUFFIXES,
    DrapeMetrics as DrapeMetrics,
    ImageError as ImageError,
    Outline as Outline,
    drape_metrics as drape_metrics,
    image_outline as image_outline,
    outline_from_image as outline_from_image,
    outline_iou as outline_iou,
    read_image as read_image,
)
from ._io import (
    CurveFileError as CurveFileError,
    read_curve as read_curve,
    to_pyvista as to_pyvista,
    write_curve as write_curve,
    write_mesh as write_mesh,
)
from ._render import (
    RenderError as RenderError,
    check_texture as check_texture,
    plot_curves as plot_curves,
    render_curtain as render_curtain,
    render_mesh as render_mesh,
    render_skirt as render_skirt,
)

__version__ = "0.1.0"
