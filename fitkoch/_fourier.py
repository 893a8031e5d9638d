"""The Fourier buckling curve (eq. 1) and the buckling energy (eq. 2), section 2.2.

Eq. 1 is read as `y = Σ_k a_k·sin(kπx/l)` over the chord `[0, l]` (the OCR's `L` in the sine
would not vanish at `x = l`). A regular top edge (section 4) is its one-term case
`y = a·sin(nπx/l)`, with `a` solved so that the arc length equals the fabric length.

Eq. 2 comes in the two readings of MODEL.md: `"ocr"`, as printed, which only grows with `n`,
and `"classical"`, the strut on an elastic foundation it derives from, minimised at
`n* = (L/π)·(β/EI)^(1/4)`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ._koch import round_circle
from ._params import ParameterError

__all__ = [
    "fourier_curve",
    "sine_length",
    "sine_amplitude",
    "sine_curve",
    "buckling_energy",
    "preferred_folds",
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


def _ratio(c):
    """Arc length of `y = a sin(nπx/l)` over `[0, l]`, divided by `l`, as a function of the
    slope amplitude `c = a·nπ/l`: `(1/π)·∫_0^π sqrt(1 + c²cos²θ) dθ` (independent of n)."""
    theta = (jnp.arange(_NODES, dtype=c.dtype) + 0.5) * (jnp.pi / _NODES)
    return jnp.mean(jnp.sqrt(1 + (c[..., None] * jnp.cos(theta)) ** 2), axis=-1)


def sine_length(n: int, chord, amplitude):
    """Arc length of `y = a·sin(nπx/l)` over `[0, l]`."""
    c = jnp.asarray(amplitude) * n * jnp.pi / chord
    return chord * _ratio(c)


def sine_amplitude(n: int, chord, fabric):
    """The amplitude `a` of `y = a·sin(nπx/l)` whose arc length over `[0, l]` is `fabric`.

    Newton's method on the slope amplitude `c = a·nπ/l`: the length is convex and increasing
    in `c` and at least `l·(2/π)·c`, so starting from `c = (π/2)·L/l` (at or above the root)
    the iterates decrease monotonically to it. Gradients come from the implicit function
    theorem, not from differentiating the iterations."""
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
    base circle of circumference `chord` without repeating the end)."""
    if closed and n % 2:
        raise ParameterError(f"n = {n} must be even for a closed curve")
    chord = jnp.asarray(chord)
    a = sine_amplitude(n, chord, fabric)
    frac = jnp.arange(points, dtype=chord.dtype) / (points if closed else points - 1)
    x = frac * chord
    flat = jnp.stack([x, a * jnp.sin(n * jnp.pi * x / chord)], axis=-1)
    return round_circle(flat, chord / (2 * math.pi)) if closed else flat


def _check_energy(n, fabric, EI, beta):
    for name, v in (("fabric", fabric), ("EI", EI), ("beta", beta)):
        v = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ParameterError(f"{name} = {v} must be finite and > 0")
    if np.any(np.asarray(n) <= 0):
        raise ParameterError("n must be > 0")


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
    ceiling of `n*`)."""
    _check_energy(1, fabric, EI, beta)
    star = fabric / jnp.pi * (beta / EI) ** 0.25
    if not integer:
        return star
    lo = jnp.maximum(jnp.floor(star), 1)
    hi = lo + 1
    b_lo = buckling_energy(lo, fabric, EI, beta)
    b_hi = buckling_energy(hi, fabric, EI, beta)
    return jnp.where(b_hi < b_lo, hi, lo).astype(int)
