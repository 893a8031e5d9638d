"""Eq. 1 (the sine top edge and its arc length) and eq. 2 (the buckling energy)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import fitkoch as fk


def quad_length(n, chord, amplitude):
    """Arc length of y = a·sin(nπx/l) over [0, l] by adaptive quadrature, one half-wave at a
    time (each is smooth)."""
    w = n * math.pi / chord

    def speed(x):
        return math.sqrt(1.0 + (amplitude * w * math.cos(w * x)) ** 2)

    step = chord / n
    return sum(quad(speed, i * step, (i + 1) * step, epsabs=0, epsrel=1e-13, limit=200)[0]
               for i in range(n))


CASES = [  # (n, chord, fabric): fabric/chord from just above 1 to 4
    (1, 100.0, 100.1),
    (1, 50.0, 200.0),
    (8, 100.0, 101.0),
    (8, 100.0, 150.0),
    (8, 200.0, 800.0),
    (20, 72.5, 290.0),
    (20, 30.0, 30.03),
    (20, 250.0, 300.0),
]

# n is static: three fold counts, one compile each
amplitude = jax.jit(fk.sine_amplitude, static_argnums=0)
length = jax.jit(fk.sine_length, static_argnums=0)
_grad = jax.jit(jax.grad(fk.sine_amplitude, argnums=(1, 2)), static_argnums=0)


@pytest.mark.parametrize("n, chord, fabric", CASES)
def test_sine_amplitude_gives_fabric_length(n, chord, fabric):
    a = float(amplitude(n, jnp.asarray(chord), jnp.asarray(fabric)))
    assert a > 0
    np.testing.assert_allclose(quad_length(n, chord, a), fabric, rtol=1e-8)
    np.testing.assert_allclose(float(length(n, jnp.asarray(chord), jnp.asarray(a))),
                               quad_length(n, chord, a), rtol=1e-10)


def test_sine_amplitude_is_increasing_in_fabric():
    fabric = jnp.linspace(100.5, 400.0, 16)
    a = np.asarray(jax.vmap(lambda f: fk.sine_amplitude(8, jnp.asarray(100.0), f))(fabric))
    assert np.all(np.diff(a) > 0)


@pytest.mark.parametrize("n, chord, fabric", [(1, 50.0, 200.0), (8, 100.0, 150.0),
                                              (20, 30.0, 30.03), (20, 72.5, 290.0)])
def test_sine_amplitude_gradient(n, chord, fabric):
    g_chord, g_fabric = (float(g) for g in _grad(n, jnp.asarray(chord), jnp.asarray(fabric)))

    def a(c, f):
        return float(amplitude(n, jnp.asarray(c), jnp.asarray(f)))

    excess = fabric - chord
    h = 1e-4 * excess                     # small against the distance to fabric == chord
    fd_fabric = (a(chord, fabric + h) - a(chord, fabric - h)) / (2 * h)
    fd_chord = (a(chord + h, fabric) - a(chord - h, fabric)) / (2 * h)
    np.testing.assert_allclose(g_fabric, fd_fabric, rtol=1e-5)
    np.testing.assert_allclose(g_chord, fd_chord, rtol=1e-5)
    assert g_fabric > 0 > g_chord


def test_sine_curve():
    n, chord, fabric = 8, 100.0, 150.0
    pts = np.asarray(fk.sine_curve(n, jnp.asarray(chord), jnp.asarray(fabric), 4001))
    a = float(amplitude(n, jnp.asarray(chord), jnp.asarray(fabric)))
    np.testing.assert_allclose(pts[:, 0], np.linspace(0, chord, 4001), atol=1e-12)
    np.testing.assert_allclose(pts[:, 1], a * np.sin(n * np.pi * pts[:, 0] / chord), atol=1e-12)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    np.testing.assert_allclose(seg, fabric, rtol=1e-5)          # fine polyline ~ arc length
    closed = np.asarray(fk.sine_curve(n, jnp.asarray(chord), jnp.asarray(fabric), 400,
                                      closed=True))
    r = np.linalg.norm(closed, axis=1)
    radius = chord / (2 * np.pi)
    ang = np.arctan2(closed[:, 1], closed[:, 0])
    # n half-waves round the loop: x = R·angle, y = a·sin(nπx/l) = a·sin(n·angle/2)
    np.testing.assert_allclose(r, radius + a * np.sin(n * ang / 2), atol=1e-12)
    with pytest.raises(fk.ParameterError, match=r"^n = "):
        fk.sine_curve(7, jnp.asarray(chord), jnp.asarray(fabric), 10, closed=True)


def test_fourier_curve():
    x = jnp.linspace(0.0, 50.0, 101)
    amps = jnp.asarray([2.0, -0.5, 0.25])
    y = np.asarray(fk.fourier_curve(amps, 50.0, x))
    xs = np.asarray(x)
    want = sum(float(a) * np.sin((k + 1) * np.pi * xs / 50.0) for k, a in enumerate(amps))
    np.testing.assert_allclose(y, want, atol=1e-12)
    np.testing.assert_allclose(y[[0, -1]], 0.0, atol=1e-12)   # vanishes at both ends


# ------------------------------------------------------------------ energy (eq. 2)

ENERGY = [(100.0, 1.0, 0.5), (200.0, 0.05, 2.0), (30.0, 10.0, 0.01), (150.0, 3.0, 3.0)]


@pytest.mark.parametrize("L, EI, beta", ENERGY)
def test_preferred_folds_minimises_classical_energy(L, EI, beta):
    star = float(fk.preferred_folds(L, EI, beta))
    np.testing.assert_allclose(star, L / math.pi * (beta / EI) ** 0.25, rtol=1e-14)
    grid = np.linspace(0.05, 4 * max(star, 1.0), 200_001)
    energy = np.asarray(fk.buckling_energy(jnp.asarray(grid), L, EI, beta))
    best = grid[np.argmin(energy)]
    assert abs(best - star) <= 2 * (grid[1] - grid[0])
    # it is a minimum: the energy rises on both sides
    b = np.asarray(fk.buckling_energy(jnp.asarray([star * 0.9, star, star * 1.1]), L, EI, beta))
    assert b[1] < b[0] and b[1] < b[2]


@pytest.mark.parametrize("L, EI, beta", ENERGY + [(10.0, 5.0, 0.001)])   # last: n* < 1
def test_preferred_folds_integer(L, EI, beta):
    n_int = fk.preferred_folds(L, EI, beta, integer=True)
    assert jnp.issubdtype(n_int.dtype, jnp.integer)
    ns = np.arange(1, 20 + 4 * int(math.ceil(float(fk.preferred_folds(L, EI, beta)))))
    energy = np.asarray(fk.buckling_energy(jnp.asarray(ns), L, EI, beta))
    assert int(n_int) == ns[np.argmin(energy)]


@pytest.mark.parametrize("L, EI, beta", ENERGY)
def test_ocr_reading_increases_with_n(L, EI, beta):
    ns = jnp.arange(1.0, 40.0)
    energy = np.asarray(fk.buckling_energy(ns, L, EI, beta, reading="ocr"))
    assert np.all(np.diff(energy) > 0)
    # and both readings share the n² term
    classical = np.asarray(fk.buckling_energy(ns, L, EI, beta))
    pre = math.pi**2 * EI / L**2
    np.testing.assert_allclose(energy - pre * np.asarray(ns) ** 2,
                               pre * beta * L**2 / (math.pi**4 * EI), rtol=1e-9)
    np.testing.assert_allclose(classical - pre * np.asarray(ns) ** 2,
                               pre * beta * L**4 / (math.pi**4 * EI * np.asarray(ns) ** 2),
                               rtol=1e-9)


NAN = float("nan")


@pytest.mark.parametrize("kw, name", [
    (dict(EI=0.0), "EI"), (dict(EI=-1.0), "EI"), (dict(EI=NAN), "EI"),
    (dict(beta=NAN), "beta"), (dict(beta=-2.0), "beta"),
    (dict(fabric=0.0), "fabric"), (dict(fabric=float("inf")), "fabric"),
])
def test_energy_bad_inputs(kw, name):
    args = dict(fabric=100.0, EI=1.0, beta=0.5)
    args.update(kw)
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.preferred_folds(args["fabric"], args["EI"], args["beta"])
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.buckling_energy(3, args["fabric"], args["EI"], args["beta"])


def test_energy_bad_n_and_reading():
    with pytest.raises(fk.ParameterError, match=r"\bn\b"):
        fk.buckling_energy(0, 100.0, 1.0, 0.5)
    with pytest.raises(fk.ParameterError, match=r"^reading = "):
        fk.buckling_energy(3, 100.0, 1.0, 0.5, reading="paper")
