"""The Fourier buckling curve (eq. 1) and the buckling energy (eq. 2), section 2.2.

Eq. 1 is read as `y = Σ_k a_k·sin(kπx/l)` over the chord `[0, l]` (the OCR's `L` in the sine
would not vanish at `x = l`). A regular top edge (section 4) is its one-term case
`y = a·sin(nπx/l)`, with `a` solved so that the arc length equals the fabric length.

Eq. 1 against the Koch curve: `sine_spectrum` projects an open hem on the sines of eq. 1,
`fourier_fit` and `fourier_rms` fit the first `K` of them by least squares, and `overhang`
measures how much of a curve folds back (runs towards smaller `x`), which no sum of sines
`y(x)` can follow, however many terms it has. A closed outline (a drape test's shadow) is
eq. 1 wrapped round its centre: `polar_fourier_fit` fits its radius as a Fourier series of
the angle, `r(θ) = a_0 + Σ_k (a_k·cos kθ + b_k·sin kθ)`.

Eq. 2 comes in the two readings of docs/model.md: `"ocr"`, as printed, which only grows with `n`,
and `"classical"`, the strut on an elastic foundation it derives from, minimised at
`n* = (L/π)·(β/EI)^(1/4)`; `preferred_ratio` reads it backwards, the `β/EI` whose `n*` is a
given fold count.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._koch import round_circle
from ._params import ParameterError, _concrete

__all__ = [
    "FourierFit",
    "fourier_curve",
    "fourier_fit",
    "fourier_rms",
    "sine_spectrum",
    "overhang",
    "PolarFourierFit",
    "polar_fourier_fit",
    "sine_length",
    "sine_amplitude",
    "sine_curve",
    "buckling_energy",
    "preferred_folds",
    "preferred_ratio",
]

# The arc-length integrand is smooth and periodic in θ, so the trapezoidal rule on a full
# period converges geometrically; 512 nodes give ~1e-15 relative error up to L/l ≈ 20.
_NODES = 512


def fourier_curve(amplitudes, chord, x):
    """Eq. 1: `y(x) = Σ_k a_k·sin(kπx/l)`, `k = 1..len(amplitudes)`."""
    a = jnp.asarray(amplitudes)
    x = jnp.asarray(x)
    k = jnp.arange(1, a.shape[-1] + 1, dtype=x.dtype)
    return jnp.sin(jnp.pi * x[..., None] * k / chord) @ a


# ------------------------------------------------------------ eq. 1 on a hem's points

def _check_terms(terms) -> None:
    if isinstance(terms, bool) or not isinstance(terms, (int, np.integer)) or terms < 1:
        raise ParameterError(f"terms = {terms!r} must be an integer >= 1")


def _hem_points(points, least: int):
    """`points` as a floating `(N, 2)` array with `N >= least`, finite where concrete."""
    pts = jnp.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ParameterError(f"points has shape {tuple(pts.shape)}; expected (N, 2) with x, y")
    if pts.shape[0] < least:
        raise ParameterError(f"points has {pts.shape[0]} rows; need at least {least}")
    if not jnp.issubdtype(pts.dtype, jnp.floating):
        pts = pts.astype(jnp.result_type(float))
    if _concrete(pts) and not np.all(np.isfinite(np.asarray(pts))):
        raise ParameterError("points must be finite (no NaN or inf)")
    return pts


def _hem_chord(pts, chord):
    """The chord `l`: given, or the `x` of the last point (a hem in its frame ends at `(l, 0)`)."""
    c = pts[-1, 0] if chord is None else jnp.asarray(chord, dtype=pts.dtype)
    if _concrete(c):
        v = np.asarray(c, dtype=float)
        if v.shape != () or not np.isfinite(v) or v <= 0:
            raise ParameterError(f"chord = {v} must be one finite number > 0 (cm); an open hem "
                                 "in its frame runs from (0, 0) to (chord, 0)")
    return c


def _sines(x, chord, terms: int):
    """The design matrix of eq. 1, `sin(kπx/l)` for `k = 1..terms`, shape `(N, terms)`."""
    k = jnp.arange(1, terms + 1, dtype=x.dtype)
    return jnp.sin(jnp.pi * x[:, None] * k / chord)


class FourierFit(eqx.Module):
    """The least-squares fit of eq. 1 with `K` terms to the points of an open hem.

    - `amplitudes`: `a_1 .. a_K` (cm), for `fourier_curve(amplitudes, chord, x)`.
    - `rms`: root mean square of the residuals `y_i - Σ_k a_k·sin(kπx_i/l)` (cm).
    - `chord`: the chord `l` the sines run over (cm).
    """

    amplitudes: jax.Array
    rms: jax.Array
    chord: jax.Array


@functools.partial(jax.jit, static_argnames="terms")
def _fit(pts, chord, terms: int):
    a = _sines(pts[:, 0], chord, terms)
    amps = jnp.linalg.lstsq(a, pts[:, 1])[0]
    r = pts[:, 1] - a @ amps
    return amps, jnp.sqrt(jnp.mean(r * r))


def fourier_fit(points, terms: int, *, chord=None) -> FourierFit:
    """Fit eq. 1, `y = Σ_{k=1..K} a_k·sin(kπx/l)`, to the points of an open hem by least
    squares (vertical residuals, every point weighted alike).

    **Arguments:**

    - `points`: `(N, 2)`, the hem in its frame: from `(0, 0)` to `(chord, 0)`, as
      `buckling_curve` makes it. Sample it evenly by arc length (`arclength=True`) for a fit
      that weighs the curve by length. `N >= K + 2` (the ends, where every sine vanishes,
      carry no information).
    - `terms`: the number of sines `K >= 1`.
    - `chord`: the chord `l` (cm); `None` takes the `x` of the last point.

    **Returns:** a `FourierFit` (amplitudes, rms, chord).

    A curve that folds back (`overhang(points) > 0`) is not the graph of a function `y(x)`; the
    rms of any number of terms then stays above a floor set by the folded-back parts."""
    _check_terms(terms)
    pts = _hem_points(points, int(terms) + 2)
    c = _hem_chord(pts, chord)
    amps, rms = _fit(pts, c, int(terms))
    return FourierFit(amplitudes=amps, rms=rms, chord=c)


@functools.partial(jax.jit, static_argnames="terms")
def _rms(pts, chord, terms: int):
    # The fits with the first k sines, k = 1..K, are nested projections: one QR of the K-term
    # design matrix gives them all. Residuals are formed explicitly (not as |y|² - |Qᵀy|²),
    # so that small rms values keep their digits.
    q, _ = jnp.linalg.qr(_sines(pts[:, 0], chord, terms))
    y = pts[:, 1]
    partial = jnp.cumsum(q * (q.T @ y), axis=1)
    return jnp.sqrt(jnp.mean((y[:, None] - partial) ** 2, axis=0))


def fourier_rms(points, terms: int, *, chord=None):
    """The rms residual (cm) of the least-squares fit of eq. 1 with `k` terms, for every
    `k = 1..terms` at once: `fourier_rms(p, K)[k - 1] == fourier_fit(p, k).rms`.

    Arguments as for `fourier_fit`. **Returns:** shape `(terms,)`, non-increasing."""
    _check_terms(terms)
    pts = _hem_points(points, int(terms) + 2)
    return _rms(pts, _hem_chord(pts, chord), int(terms))


@functools.partial(jax.jit, static_argnames="terms")
def _spectrum(pts, chord, terms: int):
    g = pts[:, 1:2] * _sines(pts[:, 0], chord, terms)          # (N, K)
    dx = jnp.diff(pts[:, 0])
    return (2 / chord) * jnp.sum(0.5 * (g[1:] + g[:-1]) * dx[:, None], axis=0)


def sine_spectrum(points, terms: int, *, chord=None):
    """The sine spectrum of an open hem: `b_k = (2/l)·∫ y·sin(kπx/l) dx` along the curve,
    `k = 1..terms`, by the trapezoidal rule on its points (sample it finely).

    For a hem that is the graph of `y(x)` these are its Fourier sine coefficients over the
    chord, the amplitudes `a_k` of eq. 1 that reproduce it (`y = b·sin(nπx/l)` gives `b_n = b`
    and nothing else). The integral runs along the curve, so it is defined for a hem that
    folds back too: there the folded-back parts enter with `dx < 0`.

    **Arguments:** `points` `(N, 2)`, `N >= 2`, and `chord` as for `fourier_fit`; `terms >= 1`.

    **Returns:** `b_1 .. b_terms` (cm), shape `(terms,)`."""
    _check_terms(terms)
    pts = _hem_points(points, 2)
    return _spectrum(pts, _hem_chord(pts, chord), int(terms))


def overhang(points):
    """The fraction of a curve's length on which it folds back, running towards smaller `x`.

    0 for the graph of a function `y(x)` traversed left to right (every sum of sines of eq. 1);
    above 0 for a fold that leans over its own base, which eq. 1 cannot represent.

    **Arguments:** `points`, `(N, 2)` with `N >= 2`, in order along the curve (an open hem in
    its frame, from `x = 0` to `x = chord`).

    **Returns:** a number in `[0, 1]`: the length of the segments with `Δx < 0` over the
    whole length."""
    pts = _hem_points(points, 2)
    d = jnp.diff(pts, axis=0)
    sq = jnp.sum(d * d, axis=-1)
    seg = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1)), 0)
    total = jnp.sum(seg)
    if _concrete(total) and not float(total) > 0:
        raise ParameterError("points must not all coincide (the curve has no length)")
    return jnp.sum(jnp.where(d[:, 0] < 0, seg, 0)) / total


# ------------------------------------------------------------ the sine top edge

def _ratio(c):
    """Arc length of `y = a sin(nπx/l)` over `[0, l]`, divided by `l`, as a function of the
    slope amplitude `c = a·nπ/l`: `(1/π)·∫_0^π sqrt(1 + c²cos²θ) dθ` (independent of n)."""
    theta = (jnp.arange(_NODES, dtype=c.dtype) + 0.5) * (jnp.pi / _NODES)
    return jnp.mean(jnp.sqrt(1 + (c[..., None] * jnp.cos(theta)) ** 2), axis=-1)


def sine_length(n: int, chord, amplitude):
    """Arc length of `y = a·sin(nπx/l)` over `[0, l]`."""
    c = jnp.asarray(amplitude) * n * jnp.pi / chord
    return chord * _ratio(c)


def _check_sine(n, chord, fabric) -> None:
    """A `ParameterError` for a sine edge that cannot be: `n` not a whole number >= 1, a
    chord not finite and > 0, a fabric shorter than the chord (its amplitude had come out
    negative, `sine_amplitude(8, 100, 90)` = -1.79, and its curve 104.9 long). Skipped for
    traced values (under `jit`, `vmap`, `grad`)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"n = {n!r} must be a whole number of folds >= 1")
    if not _concrete(chord, fabric):
        return
    c, f = np.asarray(chord, dtype=float), np.asarray(fabric, dtype=float)
    if not np.all(np.isfinite(c)) or np.any(c <= 0):
        raise ParameterError(f"chord = {c} must be finite and > 0")
    if not np.all(np.isfinite(f)) or np.any(f < c):
        raise ParameterError(f"fabric = {f} must be finite and at least the chord ({c}): a "
                             "sine edge is as long as its fabric")


def sine_amplitude(n: int, chord, fabric):
    """The amplitude `a` of `y = a·sin(nπx/l)` whose arc length over `[0, l]` is `fabric`
    (at least the chord `l`; a `ParameterError` otherwise).

    Newton's method on the slope amplitude `c = a·nπ/l`: the length is convex and increasing
    in `c` and at least `l·(2/π)·c`, so starting from `c = (π/2)·L/l` (at or above the root)
    the iterates decrease monotonically to it. Gradients come from the implicit function
    theorem, not from differentiating the iterations."""
    _check_sine(n, chord, fabric)
    return _sine_amplitude(n, chord, fabric)


def _sine_amplitude(n: int, chord, fabric):
    """`sine_amplitude`, its arguments checked already."""
    chord = jnp.asarray(chord)
    fabric = jnp.asarray(fabric, dtype=chord.dtype) if not isinstance(fabric, jax.Array) else fabric
    ratio = fabric / chord

    def solve(r):
        r = jax.lax.stop_gradient(r)
        c = jnp.pi / 2 * r

        def step(_, c):
            theta = (jnp.arange(_NODES, dtype=c.dtype) + 0.5) * (jnp.pi / _NODES)
            cos2 = jnp.cos(theta) ** 2
            root = jnp.sqrt(1 + c[..., None] ** 2 * cos2)
            g = jnp.mean(root, -1) - r
            dg = jnp.mean(c[..., None] * cos2 / root, -1)
            return jnp.where(dg > 0, c - g / jnp.where(dg > 0, dg, 1), c)

        return jax.lax.fori_loop(0, 60, step, c)

    c = solve(ratio)
    # Implicit-function gradient: dc/dr = 1 / (dR/dc) at the root.
    theta = (jnp.arange(_NODES, dtype=c.dtype) + 0.5) * (jnp.pi / _NODES)
    cos2 = jnp.cos(theta) ** 2
    dR = jnp.mean(c[..., None] * cos2 / jnp.sqrt(1 + c[..., None] ** 2 * cos2), -1)
    c = c + (ratio - jax.lax.stop_gradient(ratio)) / jax.lax.stop_gradient(jnp.where(dR > 0, dR, 1))
    return c * chord / (n * jnp.pi)


def sine_curve(n: int, chord, fabric, points: int, *, closed: bool = False):
    """A regular top edge: `y = a·sin(nπx/l)` with its arc length equal to `fabric`.

    Sampled at `points` values of `x` evenly over `[0, l]` (both ends; closed curves round a
    base circle of circumference `chord` without repeating the end). A closed curve is the
    open one (of arc length `fabric`) rolled round the circle, `y` along its radius: rolled,
    it is a little longer than `fabric` (0.7 % for 8 folds of fabric 150 round 100)."""
    _check_sine(n, chord, fabric)
    if closed and n % 2:
        raise ParameterError(f"n = {n} must be even for a closed curve")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise ParameterError(f"points = {points!r} must be a whole number >= 2")
    chord = jnp.asarray(chord)
    a = _sine_amplitude(n, chord, fabric)
    frac = jnp.arange(points, dtype=chord.dtype) / (points if closed else points - 1)
    x = frac * chord
    flat = jnp.stack([x, a * jnp.sin(n * jnp.pi * x / chord)], axis=-1)
    return round_circle(flat, chord / (2 * math.pi)) if closed else flat


# ------------------------------------------------------------ eq. 2

def _check_energy(n, fabric, EI, beta):
    for name, v in (("fabric", fabric), ("EI", EI), ("beta", beta)):
        v = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ParameterError(f"{name} = {v} must be finite and > 0")
    v = np.asarray(n, dtype=float)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):   # NaN had given NaN, 0 a refusal
        raise ParameterError(f"n = {v} must be finite and > 0")


def buckling_energy(n, fabric, EI, beta, reading: str = "classical"):
    """Eq. 2, the buckling energy `B(n)` of `n` folds (half-waves) on fabric length `L`.

    - `"classical"`: `B = (π²·EI/L²)·(n² + β·L⁴/(π⁴·EI·n²))`, minimised at `n*`.
    - `"ocr"`: `B = (π²·EI/L²)·(n² + β·L²/(π⁴·EI))`, as the OCR prints it; grows with `n`.
    """
    if reading not in ("classical", "ocr"):
        raise ParameterError(f"reading = {reading!r}; valid readings: classical, ocr")
    if not any(isinstance(x, jax.core.Tracer) for x in (n, fabric, EI, beta)):
        _check_energy(n, fabric, EI, beta)
    n = jnp.asarray(n)
    n = n.astype(jnp.result_type(float)) if not jnp.issubdtype(n.dtype, jnp.floating) else n
    pre = jnp.pi**2 * EI / fabric**2
    if reading == "classical":
        return pre * (n**2 + beta * fabric**4 / (jnp.pi**4 * EI * n**2))
    return pre * (n**2 + beta * fabric**2 / (jnp.pi**4 * EI))


def preferred_folds(fabric, EI, beta, *, integer: bool = False):
    """The fold count `n* = (L/π)·(β/EI)^(1/4)` that minimises the classical `B(n)`.

    With `integer=True`, the whole number `n >= 1` with the least `B(n)` (the floor or the
    ceiling of `n*`). Traceable (`jit`, `vmap`, `grad`), as `buckling_energy` is."""
    if _concrete(fabric, EI, beta):
        _check_energy(1, fabric, EI, beta)
    star = fabric / jnp.pi * (beta / EI) ** 0.25
    if not integer:
        return star
    lo = jnp.maximum(jnp.floor(star), 1)
    hi = lo + 1
    b_lo = buckling_energy(lo, fabric, EI, beta)
    b_hi = buckling_energy(hi, fabric, EI, beta)
    return jnp.where(b_hi < b_lo, hi, lo).astype(int)


def preferred_ratio(n, fabric):
    """The ratio `β/EI` (cm⁻⁴) at which `n` folds are preferred, `n* = n`: eq. 2 (classical)
    read backwards, `β/EI = (π·n/L)⁴`.

    The Koch model takes the fold count as given; this is the stiffness ratio that would make
    eq. 2 choose it. Only the ratio matters: `n*` is unchanged when `EI` and `β` scale
    together."""
    _check_energy(n, fabric, 1.0, 1.0)
    n = jnp.asarray(n)
    n = n.astype(jnp.result_type(float)) if not jnp.issubdtype(n.dtype, jnp.floating) else n
    return (jnp.pi * n / fabric) ** 4


class PolarFourierFit(NamedTuple):
    """The least-squares fit of a closed outline's radius by `K` harmonics of the angle.

    - `centre`: `(2,)` the centre the radius is taken about (the outline's centroid);
    - `coefficients`: `(2K + 1,)`, `a_0, a_1, b_1, …, a_K, b_K`;
    - `rms`: the rms of the radial residuals `r_i − r(θ_i)`;
    - `parameters`: what the fit chose, `2K + 3` (the coefficients and the centre).

    `curve(points)` samples the fitted outline `(points, 2)`, counter-clockwise from θ = 0."""

    centre: np.ndarray
    coefficients: np.ndarray
    rms: float

    @property
    def harmonics(self) -> int:
        return (len(self.coefficients) - 1) // 2

    @property
    def parameters(self) -> int:
        return len(self.coefficients) + 2

    def radius(self, theta):
        return _polar_design(np.asarray(theta, dtype=float), self.harmonics) @ self.coefficients

    def curve(self, points: int = 2000) -> np.ndarray:
        t = np.linspace(0.0, 2 * np.pi, int(points), endpoint=False)
        r = self.radius(t)
        return self.centre + np.c_[r * np.cos(t), r * np.sin(t)]


def _polar_design(theta, harmonics: int) -> np.ndarray:
    k = np.arange(1, harmonics + 1)
    cols = [np.ones_like(theta)]
    for c, s in zip(np.cos(np.outer(theta, k)).T, np.sin(np.outer(theta, k)).T):
        cols += [c, s]
    return np.stack(cols, axis=-1)


def polar_fourier_fit(points, harmonics: int) -> PolarFourierFit:
    """Fit `r(θ) = a_0 + Σ_{k=1..K} (a_k·cos kθ + b_k·sin kθ)` to a closed outline's points
    by least squares, `r` and `θ` about the outline's centroid (numpy; nothing traced).

    **Arguments:** `points` `(N, 2)`, ordered round the outline (so that the centroid is the
    enclosed area's), `N > 2K + 1`; `harmonics` `K >= 0`.

    An outline that folds back on itself as seen from its centre (a fold's overhang: two radii
    at one angle) is no function `r(θ)`; the fit then follows neither branch, and no number of
    harmonics removes that misfit."""
    p = np.asarray(points, dtype=float)
    if not isinstance(harmonics, (int, np.integer)) or isinstance(harmonics, bool) \
            or harmonics < 0:
        raise ParameterError(f"harmonics = {harmonics!r} must be an integer >= 0")
    if p.ndim != 2 or p.shape[1] != 2 or len(p) <= 2 * harmonics + 1 \
            or not np.all(np.isfinite(p)):
        raise ParameterError(f"a polar Fourier fit of {harmonics} harmonics needs more than "
                             f"{2 * harmonics + 1} finite points (N, 2); got {p.shape}")
    from ._image import _centroid

    centre = _centroid(p)
    d = p - centre
    theta, r = np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])
    a = _polar_design(theta, int(harmonics))
    coef = np.linalg.lstsq(a, r, rcond=None)[0]
    rms = float(np.sqrt(np.mean((r - a @ coef) ** 2)))
    return PolarFourierFit(centre=centre, coefficients=coef, rms=rms)
