"""Eq. 1 (the sine top edge, its arc length, fits, spectra and overhang of hems) and eq. 2
(the buckling energy, n* and its inverse)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import fitkoch as fk

from _cases import generate, open_params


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


@pytest.mark.parametrize("args, message", [
    ((8, 100.0, 90.0), r"fabric = 90.0 must be finite and at least the chord"),
    ((8, 100.0, -5.0), "at least the chord"),
    ((8, 100.0, float("inf")), "must be finite"),
    ((8, 0.0, 150.0), r"chord = 0.0 must be finite and > 0"),
    ((0, 100.0, 150.0), r"n = 0 must be a whole number"),
    ((8.0, 100.0, 150.0), r"n = 8.0 must be a whole number"),
])
def test_sine_edges_that_cannot_be_are_refused(args, message):
    """A fabric shorter than the chord had given a negative amplitude
    (`sine_amplitude(8, 100, 90)` = -1.79) and a curve 104.9 long; n = 0 an infinite one."""
    with pytest.raises(fk.ParameterError, match=message):
        fk.sine_amplitude(*args)
    with pytest.raises(fk.ParameterError, match=message):
        fk.sine_curve(*args, 100)
    with pytest.raises(fk.ParameterError, match=r"points = 1 must be a whole number >= 2"):
        fk.sine_curve(8, 100.0, 150.0, 1)
    assert abs(float(fk.sine_amplitude(8, 100.0, 100.0))) < 1e-6   # no excess: flat


def test_the_preferred_fold_count_traces_as_the_energy_does():
    got = jax.jit(fk.preferred_folds)(150.0, 1.0, 1e-4)
    assert got == pytest.approx(float(fk.preferred_folds(150.0, 1.0, 1e-4)), rel=1e-12)
    whole = jax.jit(lambda f: fk.preferred_folds(f, 1.0, 1e-4, integer=True))(150.0)
    assert int(whole) == int(fk.preferred_folds(150.0, 1.0, 1e-4, integer=True)) == 5
    with pytest.raises(fk.ParameterError, match="fabric"):
        fk.preferred_folds(-1.0, 1.0, 1e-4)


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
    with pytest.raises(fk.ParameterError, match=r"^n = nan must be finite"):   # had given nan
        fk.buckling_energy(float("nan"), 100.0, 1.0, 0.5)
    with pytest.raises(fk.ParameterError, match=r"^reading = "):
        fk.buckling_energy(3, 100.0, 1.0, 0.5, reading="paper")


# ------------------------------------------------------------ eq. 1 against a hem's points

def sine_sum_points(amps, chord, x):
    xs = np.asarray(x)
    y = sum(a * np.sin((k + 1) * np.pi * xs / chord) for k, a in enumerate(amps))
    return jnp.asarray(np.stack([xs, y], axis=-1))


@pytest.mark.parametrize("chord, amps", [
    (100.0, [3.0, 0.0, -1.25, 0.5, 0.0, 0.0, 0.0, 0.125]),
    (37.5, [0.0, 0.0, 0.0, 0.0, 0.0, 6.0]),
])
def test_fourier_fit_recovers_a_sine_sum(rng, chord, amps):
    x = np.sort(rng.uniform(0, chord, 300))
    pts = sine_sum_points(amps, chord, x)
    for terms in (len(amps), len(amps) + 5):          # extra terms come out as zeros
        fit = fk.fourier_fit(pts, terms, chord=chord)
        want = np.concatenate([amps, np.zeros(terms - len(amps))])
        np.testing.assert_allclose(np.asarray(fit.amplitudes), want, atol=1e-10)
        assert float(fit.rms) < 1e-10
    # too few terms: the least-squares solution, as numpy's lstsq finds it
    short = fk.fourier_fit(pts, 3, chord=chord)
    design = np.sin(np.pi * x[:, None] * np.arange(1, 4) / chord)
    ref, *_ = np.linalg.lstsq(design, np.asarray(pts[:, 1]), rcond=None)
    np.testing.assert_allclose(np.asarray(short.amplitudes), ref, atol=1e-10)
    resid = np.asarray(pts[:, 1]) - design @ ref
    np.testing.assert_allclose(float(short.rms), np.sqrt(np.mean(resid**2)), rtol=1e-10)


def test_fourier_fit_chord_defaults_to_last_x():
    pts = sine_sum_points([1.0, 0.5], 80.0, np.linspace(0, 80.0, 50))
    a = fk.fourier_fit(pts, 2)
    b = fk.fourier_fit(pts, 2, chord=80.0)
    assert float(a.chord) == 80.0
    np.testing.assert_allclose(np.asarray(a.amplitudes), np.asarray(b.amplitudes), atol=1e-12)
    np.testing.assert_allclose(np.asarray(fk.fourier_curve(a.amplitudes, a.chord, pts[:, 0])),
                               np.asarray(pts[:, 1]), atol=1e-10)


def test_fourier_rms_matches_each_fit():
    hem = generate(open_params(), key=jax.random.key(3), points=400, arclength=True).points
    rms = np.asarray(fk.fourier_rms(hem, 30))
    assert rms.shape == (30,)
    assert np.all(np.diff(rms) <= 1e-12)              # nested fits: never worse with more terms
    for k in (1, 7, 8, 30):
        np.testing.assert_allclose(rms[k - 1], float(fk.fourier_fit(hem, k).rms), rtol=1e-9)
    # the hem has n = 8 folds: the 8th sine is the first one that helps much
    assert rms[7] < 0.5 * rms[6]


def test_sine_spectrum_of_one_sine_is_one_peak():
    n, chord, fabric = 8, 100.0, 150.0
    pts = fk.sine_curve(n, jnp.asarray(chord), jnp.asarray(fabric), 1001)
    a = float(amplitude(n, jnp.asarray(chord), jnp.asarray(fabric)))
    b = np.asarray(fk.sine_spectrum(pts, 40))
    assert int(np.argmax(np.abs(b))) == n - 1
    np.testing.assert_allclose(b[n - 1], a, rtol=1e-12)
    np.testing.assert_allclose(np.delete(b, n - 1), 0.0, atol=1e-12)


def test_sine_spectrum_of_a_sine_sum_is_its_amplitudes():
    amps = [2.0, -0.5, 0.0, 0.25]
    pts = sine_sum_points(amps, 50.0, np.linspace(0, 50.0, 2001))
    b = np.asarray(fk.sine_spectrum(pts, 6))
    np.testing.assert_allclose(b, amps + [0.0, 0.0], atol=1e-12)


def test_regular_koch_hem_has_only_odd_multiples_of_n():
    # constrained folds with regular draws: every fold is its neighbour shifted by l/n and
    # mirrored, y(x + l/n) = -y(x), so only k = n, 3n, 5n, ... survive (on the polyline itself)
    n = 4
    c = fk.buckling_curve(fk.KochParams(n=n, chord=100.0, fabric=150.0, h=0.5, e1=0.2),
                          mode="constrained")
    b = np.asarray(fk.sine_spectrum(c.control, 8 * n))
    odd = np.zeros(8 * n, bool)
    odd[n - 1::2 * n] = True
    assert np.all(np.abs(b[odd]) > 1e-3)
    np.testing.assert_allclose(b[~odd], 0.0, atol=1e-12)
    assert np.argmax(np.abs(b)) == n - 1


def test_overhang():
    sine = fk.sine_curve(8, jnp.asarray(100.0), jnp.asarray(150.0), 500)
    assert float(fk.overhang(sine)) == 0.0
    # a hand-made curve whose middle segment runs back: (0,0) (2,1) (1,2) (3,0)
    pts = jnp.asarray([[0.0, 0.0], [2.0, 1.0], [1.0, 2.0], [3.0, 0.0]])
    lens = [math.sqrt(5), math.sqrt(2), math.sqrt(8)]
    np.testing.assert_allclose(float(fk.overhang(pts)), lens[1] / sum(lens), rtol=1e-14)
    np.testing.assert_allclose(float(fk.overhang(pts[::-1])), 1 - lens[1] / sum(lens),
                               rtol=1e-14)


def test_koch_hem_overhangs_when_stiffness_is_low():
    stiff = generate(open_params(k=0.0, f=0.0), points=1000).points
    assert float(fk.overhang(stiff)) == 0.0
    # plenty of fabric, tall level-2 triangles (h = 0.9), little recovery: folds lean over
    for e1 in (0.0, 0.05):
        soft = generate(open_params(fabric=200.0, h=0.9, e1=e1, k=0.0, f=0.0),
                        points=1000).points
        assert float(fk.overhang(soft)) > 0.1
        # ... and then no sum of sines follows it: the fit stalls far above a graph's
        rms = np.asarray(fk.fourier_rms(soft, 80))
        assert rms[-1] > 1.0


@pytest.mark.parametrize("fn", [fk.fourier_fit, fk.fourier_rms, fk.sine_spectrum])
def test_eq1_on_points_bad_inputs(fn):
    pts = sine_sum_points([1.0], 10.0, np.linspace(0, 10.0, 20))
    for terms in (0, -2, 2.5, True):
        with pytest.raises(fk.ParameterError, match=r"^terms = "):
            fn(pts, terms)
    with pytest.raises(fk.ParameterError, match=r"^points has shape \(20,\)"):
        fn(pts[:, 1], 2)
    with pytest.raises(fk.ParameterError, match=r"^points has 1 rows; need at least"):
        fn(pts[:1], 1)
    with pytest.raises(fk.ParameterError, match=r"^points must be finite"):
        fn(pts.at[3, 1].set(jnp.nan), 2)
    for chord in (0.0, -1.0, float("nan")):
        with pytest.raises(fk.ParameterError, match=r"^chord = "):
            fn(pts, 2, chord=chord)
    with pytest.raises(fk.ParameterError, match=r"^chord = "):   # a hem not in its frame
        fn(pts.at[-1, 0].set(-3.0), 2)


def test_fourier_fit_needs_more_points_than_terms():
    pts = sine_sum_points([1.0], 10.0, np.linspace(0, 10.0, 12))
    fk.fourier_fit(pts, 10)
    for fn in (fk.fourier_fit, fk.fourier_rms):
        with pytest.raises(fk.ParameterError, match=r"^points has 12 rows; need at least 13$"):
            fn(pts, 11)


def test_overhang_bad_inputs():
    with pytest.raises(fk.ParameterError, match=r"^points has shape"):
        fk.overhang(jnp.zeros((5, 3)))
    with pytest.raises(fk.ParameterError, match=r"^points has 1 rows"):
        fk.overhang(jnp.zeros((1, 2)))
    with pytest.raises(fk.ParameterError, match=r"no length"):
        fk.overhang(jnp.ones((4, 2)))


def test_eq1_on_points_jit_and_float32():
    pts = sine_sum_points([1.0, 0.0, 0.3], 10.0, np.linspace(0, 10.0, 64))
    jitted = jax.jit(lambda p: fk.sine_spectrum(p, 4, chord=10.0))
    np.testing.assert_allclose(np.asarray(jitted(pts)), [1.0, 0.0, 0.3, 0.0], atol=1e-12)
    jover = jax.jit(fk.overhang)
    assert float(jover(pts)) == 0.0
    f32 = pts.astype(jnp.float32)
    fit = fk.fourier_fit(f32, 3)
    assert fit.amplitudes.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(fit.amplitudes), [1.0, 0.0, 0.3], atol=1e-5)
    assert fk.sine_spectrum(f32, 3).dtype == jnp.float32
    assert fk.overhang(f32).dtype == jnp.float32


# ------------------------------------------------------------ eq. 2 read backwards

@pytest.mark.parametrize("L, EI, beta", ENERGY)
def test_preferred_ratio_inverts_preferred_folds(L, EI, beta):
    star = float(fk.preferred_folds(L, EI, beta))
    np.testing.assert_allclose(float(fk.preferred_ratio(star, L)), beta / EI, rtol=1e-12)
    for n in (1, 3, 12):
        ratio = float(fk.preferred_ratio(n, L))
        np.testing.assert_allclose(float(fk.preferred_folds(L, EI, EI * ratio)), n, rtol=1e-12)
        assert int(fk.preferred_folds(L, EI, EI * ratio, integer=True)) == n


def test_preferred_ratio_bad_inputs():
    with pytest.raises(fk.ParameterError, match=r"^fabric = "):
        fk.preferred_ratio(3, 0.0)
    with pytest.raises(fk.ParameterError, match=r"\bn\b"):
        fk.preferred_ratio(0, 100.0)


def test_polar_fourier_fit_recovers_a_known_radius_and_names_bad_input():
    """r(θ) = 10 + cos 6θ + 0.3 sin 3θ about (2, -1): recovered by 6 harmonics to rounding,
    its curve on the outline; 5 harmonics leave the sixth's misfit (rms 1/√2)."""
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    r = 10 + np.cos(6 * t) + 0.3 * np.sin(3 * t)
    pts = np.c_[2 + r * np.cos(t), -1 + r * np.sin(t)]
    fit = fk.polar_fourier_fit(pts, 6)
    assert fit.rms < 1e-10 and fit.parameters == 15
    np.testing.assert_allclose(fit.centre, [2, -1], atol=1e-9)
    want = np.zeros(13)
    want[0], want[6], want[11] = 10.0, 0.3, 1.0     # a0; b3; a6
    np.testing.assert_allclose(fit.coefficients, want, atol=1e-9)
    curve = fit.curve(360)
    np.testing.assert_allclose(np.hypot(*(curve - [2, -1]).T), fit.radius(t[::2]), atol=1e-9)
    assert abs(fk.polar_fourier_fit(pts, 5).rms - np.sqrt(0.5)) < 1e-3
    with pytest.raises(fk.ParameterError, match="integer >= 0"):
        fk.polar_fourier_fit(pts, -1)
    with pytest.raises(fk.ParameterError, match="more than 13 finite points"):
        fk.polar_fourier_fit(pts[:10], 6)
