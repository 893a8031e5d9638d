"""Parameter pytrees of the modified Koch curve, validated on construction.

Every geometric parameter is an array leaf so that `jax.grad` and `jax.vmap` reach it;
the fold count `n` and the `closed` flag fix array shapes and are static fields.
Validation runs wherever the values are concrete (plain numbers, numpy or JAX arrays,
batched arrays too); under `jit`/`vmap` tracing it is skipped, since the values are not
known yet.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["ParameterError", "KochParams", "validate_koch", "points_array"]


class ParameterError(ValueError):
    """A parameter is outside its valid range, or not finite. The message names it."""


def points_array(points, what: str, minimum: int = 1) -> np.ndarray:
    """`points` as float64 `(N, 2)`, checked, or a `ParameterError` naming `what` and the
    fix: points as columns (`(2, N)`: give `points.T`), a third column (give
    `points[:, :2]`), fewer than `minimum`, values not finite. The fits and the functions
    that read a fit against its points (`residuals_along`, `fit_warnings`, `plot_fit`,
    `polyline_distance`) take points alike: those had reshaped any array to `(-1, 2)`, and
    `residuals_along(fit, points.T)` gave 1000 made-up residuals, rms 37.6."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 2 and p.shape[0] == 2 and p.shape[1] != 2 and p.shape[1] >= minimum:
        # as plotting code keeps them (x in one row, y in the other)
        raise ParameterError(f"{what} needs its points as rows, (N, 2); got shape {p.shape}, "
                             "the points as columns: give points.T")
    if p.ndim == 2 and p.shape[1] == 3 and len(p) >= minimum:
        raise ParameterError(f"{what} needs points as rows of x and y, (N, 2); got shape "
                             f"{p.shape}, a third column (z?): give points[:, :2]")
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < minimum:
        raise ParameterError(f"{what} needs at least {minimum} points (N, 2); got shape "
                             f"{p.shape}")
    if not np.all(np.isfinite(p)):
        raise ParameterError(f"{what}: the points contain values that are not finite")
    return p


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def _fmt(v: np.ndarray) -> str:
    v = np.asarray(v)
    if v.size == 1:
        return f"{float(v.reshape(())):g}"
    return f"{np.array2string(v.ravel()[:6], precision=6)}{' ...' if v.size > 6 else ''}"


def _require(name: str, value, ok, valid: str):
    """Raise `ParameterError` naming the parameter, its value and the valid range."""
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} = {_fmt(v)} is not finite; valid range: {valid}")
    if not np.all(ok):
        bad = np.broadcast_to(v, np.shape(ok))[~np.asarray(ok)] if np.ndim(ok) else v
        raise ParameterError(f"{name} = {_fmt(bad)} is out of range; valid range: {valid}")


def validate_koch(n, chord, fabric, h, e1, k, f, closed) -> None:
    """Check the parameters of one buckling curve (or a batch of them) and raise
    `ParameterError` with a one-line message for the first that is invalid."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ParameterError(f"n = {n!r} must be an integer number of folds (n >= 1)")
    if n < 1:
        raise ParameterError(f"n = {n} is out of range; valid range: integer n >= 1")
    if closed and n % 2:
        raise ParameterError(
            f"n = {n} must be even for a closed curve, so that the folds alternate all round"
        )
    chord, fabric, h, e1, k, f = (np.asarray(x, dtype=float) for x in (chord, fabric, h, e1, k, f))
    _require("chord", chord, chord > 0, "chord > 0 (cm)")
    _require("fabric", fabric, fabric > chord, f"fabric > chord (chord = {_fmt(chord)} cm)")
    _require("h", h, (h > 0) & (h < 1), "0 < h < 1")
    _require("e1", e1, (e1 >= 0) & (e1 < 1), "0 <= e1 < 1")
    kmax = chord / (2 * n)
    _require("k", k, (k >= 0) & ((k < kmax) | (n == 1)),
             f"0 <= k < chord/(2n) = {_fmt(kmax)} cm, so that the crossing points stay in order")
    _require("f", f, (f >= 0) & (f < math.pi / 2),
             "0 <= f < π/2 (radians): an apex turned by a right angle lies on its base line")


def checked_indices(values, count: int, what: str, index: str) -> np.ndarray:
    """`values` as integer indices into `count` points, or a `ParameterError` naming one
    that is no point's (`what`: the argument's name, `index`: what one of them is called)."""
    v = np.asarray(values).reshape(-1)
    if v.size and not np.issubdtype(v.dtype, np.integer):
        raise ParameterError(f"{what} must be indices of the points (integers); got "
                             f"{v.dtype} values")
    bad = v[(v < 0) | (v >= count)]
    if bad.size:
        raise ParameterError(f"{index} {int(bad[0])} is not one of the {count} points "
                             f"(0 to {count - 1})")
    return v.astype(int)


def _integral(n) -> bool:
    """Whether `n` is a concrete integer that is not a Python int: a numpy integer, or a
    0-d integer array (numpy's or JAX's; a traced one stays as it is, and is refused)."""
    if isinstance(n, np.integer):
        return True
    return (isinstance(n, (np.ndarray, jax.Array)) and not isinstance(n, jax.core.Tracer)
            and n.ndim == 0 and jnp.issubdtype(n.dtype, jnp.integer))


def _leaf(name: str, value):
    """A parameter's value as a JAX array, or a `ParameterError` naming it where it is not a
    number (a string, None: JAX's own error named no parameter)."""
    if isinstance(value, (str, bytes)) or value is None:
        raise ParameterError(f"{name} = {value!r} must be a number")
    try:
        out = jnp.asarray(value)
    except TypeError:
        raise ParameterError(f"{name} = {value!r} must be a number") from None
    if not (jnp.issubdtype(out.dtype, jnp.number) or out.dtype == bool) or jnp.issubdtype(
            out.dtype, jnp.complexfloating):
        raise ParameterError(f"{name} = {value!r} must be a number")
    return out


class KochParams(eqx.Module):
    """Parameters of one buckling curve made by the modified Koch curve (docs/model.md).

    **Arguments:**

    - `n`: number of folds (half-waves) between the ends; even for a closed curve.
    - `chord`: the span `l` of the hanging line (cm); for a closed curve the base circle's
      circumference `2πR`.
    - `fabric`: the fabric length `L` along the curve (cm), `fabric > chord`.
    - `h`: elasticity coefficient, `0 < h < 1`; the apex ratio decays as `h^(j-1)`.
    - `e1`: bending-stiffness coefficient, `0 <= e1 < 1`; recovery `g = e1·v`.
    - `k`: fold-size irregularity (cm): interior division points shift by `k·ξ`, `ξ ∈ [-1, 1]`.
      Must stay below `chord/(2n)` so that the crossings stay in order.
    - `f`: fold fluctuation (radians): each apex turns by `f·ξ` away from the perpendicular.
      Below `π/2`: an apex turned by a right angle would lie on its base line.
    - `closed`: the curve runs round a base circle of radius `chord/(2π)`.
    """

    n: int = eqx.field(static=True)
    chord: jax.Array
    fabric: jax.Array
    h: jax.Array
    e1: jax.Array
    k: jax.Array
    f: jax.Array
    closed: bool = eqx.field(static=True)

    def __init__(self, n, chord, fabric, h, e1, k=0.0, f=0.0, closed=False):
        # One floating dtype for all leaves (the widest given; Python numbers are weak).
        leaves = [_leaf(name, x) for name, x in zip(("chord", "fabric", "h", "e1", "k", "f"),
                                                    (chord, fabric, h, e1, k, f))]
        dtype = jnp.result_type(*leaves, float)
        if not jnp.issubdtype(dtype, jnp.floating):
            dtype = jnp.result_type(float)
        (self.chord, self.fabric, self.h, self.e1, self.k, self.f) = (
            x.astype(dtype) for x in leaves)
        self.n = n if isinstance(n, bool) else (int(n) if _integral(n) else n)
        if not isinstance(closed, (bool, np.bool_)):
            # `closed="no"` had been taken as True
            raise ParameterError(f"closed = {closed!r} must be True or False")
        self.closed = bool(closed)

    def __check_init__(self):
        leaves = (self.chord, self.fabric, self.h, self.e1, self.k, self.f)
        names = ("chord", "fabric", "h", "e1", "k", "f")
        try:
            np.broadcast_shapes(*(np.shape(x) for x in leaves))
        except ValueError:
            # A batch of 2 h's with 3 e1's had failed 13 frames inside JAX, at generation.
            shaped = ", ".join(f"{a} {tuple(np.shape(x))}" for a, x in zip(names, leaves)
                               if np.ndim(x))
            raise ParameterError(f"the parameters' shapes do not broadcast together ({shaped}):"
                                 " give a batch one shape") from None
        if _concrete(*leaves):
            validate_koch(self.n, *leaves, self.closed)

    def __repr__(self) -> str:
        # Equinox's repr showed `h=f32[]`: the values are what a reader wants to see.
        def value(x):
            if isinstance(x, jax.core.Tracer) or np.ndim(x):
                return f"{jnp.dtype(x.dtype).name}{list(np.shape(x))}"
            return f"{float(x):.6g}"

        fields = ", ".join(f"{a}={value(getattr(self, a))}"
                           for a in ("chord", "fabric", "h", "e1", "k", "f"))
        return (f"KochParams(n={self.n}, {fields}"
                f"{', closed=True' if self.closed else ''})")

    @classmethod
    def round_circle(cls, n: int, radius, fabric, h, e1, k=0.0, f=0.0) -> "KochParams":
        """A closed curve round a base circle of the given `radius` (cm)."""
        r = np.asarray(radius, dtype=float)
        _require("radius", r, r > 0, "radius > 0 (cm)")
        return cls(n=n, chord=2 * math.pi * jnp.asarray(radius), fabric=fabric, h=h, e1=e1, k=k, f=f,
                   closed=True)

    @property
    def radius(self) -> jax.Array:
        """Radius `R = chord/(2π)` of the base circle (meaningful for closed curves)."""
        return self.chord / (2 * math.pi)

    @property
    def dtype(self):
        return jnp.result_type(self.chord, self.fabric, self.h, self.e1, self.k, self.f)


def _require_key_for_jitter(k, f, key, draws) -> None:
    """Raise `ParameterError` when jitter amplitudes are set but nothing draws the jitter,
    or when `key` is not a PRNG key (`key=0` had ended in JAX's error 12 frames deep)."""
    if key is not None and not _is_key(key):
        raise ParameterError(f"key = {key!r} must be a JAX PRNG key: jax.random.key(seed)")
    if key is None and draws is None and (np.any(np.asarray(k) != 0) or np.any(np.asarray(f) != 0)):
        raise ParameterError("k and f are jitter amplitudes: give a key (or draws) for them")


def _is_key(key) -> bool:
    """A typed PRNG key (`jax.random.key`) or a raw one (`jax.random.PRNGKey`: uint32, (2,)),
    traced ones included."""
    if not isinstance(key, (jax.Array, np.ndarray)):
        return False
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        return True
    return key.dtype == jnp.uint32 and key.shape[-1:] == (2,)

