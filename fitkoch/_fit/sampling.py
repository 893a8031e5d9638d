"""Sampling the model's spline: the sampling matrices of a fold count (precomputed, dense),
the moving-knot basis of a real fold count (with its own derivative rule), and the model's
control points with the matrix that samples them (`_control`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._koch import free_control_points
from .._spline import bspline_basis, relaxed_clamped_knots, sample_matrix, spline_band
from .coords import _Spec, _unpack
from .targets import DENSE

def _relaxed_basis(folds, spec: _Spec, dtype):
    """The dense sampling matrix of the padded open spline for a real fold count (its knots
    move with the count; Cox–de Boor on traced knots)."""
    return _moving_knot_basis(folds, spec.capacity, DENSE * spec.samples)


def _knot_basis(folds, capacity: int, samples: int):
    """The `(samples, 4·capacity + 1)` basis of the padded clamped spline whose knots sit
    where a real count `folds` puts them (`relaxed_clamped_knots`)."""
    u = jnp.linspace(0, 1, samples, dtype=folds.dtype)
    knots = relaxed_clamped_knots(4 * capacity + 1, 4 * folds + 1)
    return bspline_basis(u, knots, xp=jnp)


_moving_knot_basis = jax.custom_jvp(_knot_basis, nondiff_argnums=(1, 2))


@_moving_knot_basis.defjvp
def _moving_knot_basis_jvp(capacity, samples, primals, tangents):
    # The basis depends on the fold count alone: its derivative is one matrix, taken once
    # (forward mode, one tangent) and scaled by each tangent, rather than every Jacobian
    # column pushed through the Cox–de Boor recursion (docs/design.md).
    (folds,), (dfolds,) = primals, tangents
    basis, slope = jax.jvp(lambda m: _knot_basis(m, capacity, samples), (folds,),
                           (jnp.ones_like(folds),))
    return basis, slope * dfolds


def _sampling(n: int, spec: _Spec, dtype):
    """The sparse sampling matrix of the spline of `n` folds (its first `4n + 1` control points,
    or the ring of `4n` for a closed curve) at `DENSE·samples` parameters."""
    n_ctrl = 4 * n if spec.closed else 4 * n + 1
    index, weight = sample_matrix(n_ctrl, DENSE * spec.samples, spec.closed)
    return index, weight.astype(dtype)


def _basis_matrix(n: int, spec: _Spec, dtype) -> np.ndarray:
    """The sampling matrix of `_sampling` as a dense `(DENSE·samples, capacity control points)`
    array (the padded folds' columns zero); precomputed per fold count. Dense on purpose: in
    the solver's forward-mode Jacobian every column pushes the control points' tangents
    through it, and one matrix product does that far faster on CPUs than a batched gather."""
    index, weight = _sampling(n, spec, dtype)
    cols = 4 * spec.capacity if spec.closed else 4 * spec.capacity + 1
    out = np.zeros((index.shape[0], cols), dtype)
    np.add.at(out, (np.arange(index.shape[0])[:, None], index), weight)
    return out


def _sampling_args(ns, spec: _Spec, dtype) -> dict:
    """The dense sampling matrices of the fold counts `ns` (`_basis_matrix`, numpy, one per
    entry) and their bands (`spline_band`, for `resample_spline`'s derivative), each made
    once per distinct count: `basis` `(len(ns), N, C)` and the band's `band_first`,
    `band_lo` (plain arrays: the exported programs of `_traced` take no named tuples)."""
    ns = [int(m) for m in np.asarray(ns)]
    mats = {m: _basis_matrix(m, spec, dtype) for m in dict.fromkeys(ns)}
    bands = {m: spline_band(b, xp=np) for m, b in mats.items()}
    return {"basis": np.stack([mats[m] for m in ns]),
            "band_first": np.stack([bands[m].first for m in ns]),
            "band_lo": np.stack([bands[m].lo for m in ns])}


def _control(theta, args, spec: _Spec):
    """The model's control points (in its own frame) and its dense sampling matrix (the
    precomputed one of the fold count, or the relaxed count's moving-knot basis)."""
    params, draws, folds = _unpack(theta, args, spec)
    ctrl, _ = free_control_points(params, draws, folds=folds)
    basis = _relaxed_basis(folds, spec, ctrl.dtype) if spec.relaxed else args["basis"]
    return ctrl, basis
