"""Parameter pytrees: validation names the bad parameter; valid values build array leaves."""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk

GOOD = dict(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
NAN, INF = float("nan"), float("inf")


def koch(**kw):
    return fk.KochParams(**{**GOOD, **kw})


def test_valid_params_are_float_leaves():
    p = koch()
    for name in ("chord", "fabric", "h", "e1", "k", "f"):
        leaf = getattr(p, name)
        assert isinstance(leaf, jax.Array) and leaf.dtype == jnp.float64
    assert p.n == 8 and isinstance(p.n, int) and not p.closed
    # numpy integers are accepted as fold counts and become Python ints (static field).
    assert koch(n=np.int64(6)).n == 6 and isinstance(koch(n=np.int64(6)).n, int)
    # n = 1 has no interior division points, so k is not bounded by chord/(2n).
    fk.KochParams(n=1, chord=10.0, fabric=20.0, h=0.5, e1=0.0, k=7.0)


def test_round_circle():
    p = fk.KochParams.round_circle(n=6, radius=12.5, fabric=100.0, h=0.5, e1=0.1)
    assert p.closed and p.n == 6
    np.testing.assert_allclose(float(p.chord), 2 * math.pi * 12.5, rtol=1e-15)
    np.testing.assert_allclose(float(p.radius), 12.5, rtol=1e-15)


@pytest.mark.parametrize("kw, name", [
    (dict(fabric=100.0), "fabric"),           # fabric == chord
    (dict(fabric=80.0), "fabric"),            # fabric < chord
    (dict(chord=0.0), "chord"),
    (dict(chord=-5.0), "chord"),
    (dict(h=0.0), "h"),
    (dict(h=1.0), "h"),
    (dict(h=-0.2), "h"),
    (dict(h=1.5), "h"),
    (dict(e1=-0.1), "e1"),
    (dict(e1=1.0), "e1"),
    (dict(n=0), "n"),
    (dict(n=-3), "n"),
    (dict(n=2.5), "n"),
    (dict(n=4.0), "n"),
    (dict(n="4"), "n"),
    (dict(n=True), "n"),
    (dict(k=100.0 / 16), "k"),                # k == chord/(2n)
    (dict(k=7.0), "k"),
    (dict(k=-0.5), "k"),
    (dict(f=-0.1), "f"),
    (dict(f=1.5708), "f"),                    # an apex turned by a right angle, or more
    (dict(f=3.0), "f"),
    (dict(h=0.5 + 0.7j), "h"),                # complex: its imaginary part was dropped
] + [(dict([(field, bad)]), field)
     for field in ("chord", "fabric", "h", "e1", "k", "f") for bad in (NAN, INF, -INF)])
def test_bad_koch_params(kw, name):
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        koch(**kw)


@pytest.mark.parametrize("n", [np.int64(8), np.array(8), jnp.int32(8), jnp.array(8)])
def test_a_fold_count_as_a_0d_integer_array_is_an_integer(n):
    """`n` given as a numpy integer or a 0-d integer array (numpy's or JAX's) is taken as
    the Python int it holds (a 0-d array was refused as no integer)."""
    p = fk.KochParams(n=n, chord=100.0, fabric=150.0, h=0.5, e1=0.2)
    assert p.n == 8 and type(p.n) is int


def test_parameter_error_is_value_error():
    assert issubclass(fk.ParameterError, ValueError)


@pytest.mark.parametrize("n", [3, 5, 7])
def test_closed_needs_even_n(n):
    with pytest.raises(fk.ParameterError, match=r"^n = .*even"):
        fk.KochParams(n=n, chord=100.0, fabric=150.0, h=0.5, e1=0.2, closed=True)
    with pytest.raises(fk.ParameterError, match=r"^n = .*even"):
        fk.KochParams.round_circle(n=n, radius=10.0, fabric=150.0, h=0.5, e1=0.2)


@pytest.mark.parametrize("radius", [0.0, -1.0, NAN, INF])
def test_bad_radius(radius):
    with pytest.raises(fk.ParameterError, match=r"^radius = "):
        fk.KochParams.round_circle(n=4, radius=radius, fabric=150.0, h=0.5, e1=0.2)


def test_batched_params_are_validated():
    """Batched leaves (for vmap) are checked element by element."""
    fabric = np.array([150.0, 160.0, 170.0])
    p = koch(fabric=fabric)
    assert p.fabric.shape == (3,)
    with pytest.raises(fk.ParameterError, match=r"^h = "):
        koch(fabric=fabric, h=np.array([0.5, 1.2, 0.5]))
    with pytest.raises(fk.ParameterError, match=r"^fabric = "):
        koch(fabric=np.array([150.0, 90.0, 170.0]))
    # leaves that do not broadcast are refused at construction, naming them (a batch of
    # 2 h's with 3 e1's had failed inside JAX, at generation, 13 frames deep)
    with pytest.raises(fk.ParameterError, match=re.escape(
            "the parameters' shapes do not broadcast together (h (2,), e1 (3,))")):
        koch(h=np.array([0.4, 0.5]), e1=np.array([0.1, 0.2, 0.3]))


def test_closed_is_true_or_false():
    """`closed="no"` had been taken as True."""
    assert koch(closed=np.bool_(False)).closed is False
    for bad in ("no", 1, None):
        with pytest.raises(fk.ParameterError, match=r"^closed = .* must be True or False"):
            koch(closed=bad)


def test_repr_shows_the_values():
    """Equinox's repr had shown `h=f64[]`, hiding the numbers."""
    assert repr(koch()) == "KochParams(n=8, chord=100, fabric=150, h=0.5, e1=0.2, k=2, f=0.3)"
    assert repr(fk.KochParams.round_circle(n=6, radius=10, fabric=90.0, h=0.5, e1=0.1)) == (
        "KochParams(n=6, chord=62.8319, fabric=90, h=0.5, e1=0.1, k=0, f=0, closed=True)")
    assert "fabric=float64[3]" in repr(koch(fabric=np.array([150.0, 160.0, 170.0])))


def test_buckling_curve_checks_params_that_skipped_their_checks():
    """`eqx.tree_at`, Equinox's way to change a field, builds a module without its checks:
    `buckling_curve` drew a curve of `h = 2` and of a fabric below the chord."""
    import equinox as eqx

    for field, value, says in (("h", 2.0, "h = 2 is out of range"),
                               ("fabric", 90.0, "fabric = 90 is out of range")):
        bad = eqx.tree_at(lambda m: getattr(m, field), koch(), jnp.asarray(value))
        with pytest.raises(fk.ParameterError, match=re.escape(says)):
            fk.buckling_curve(bad, key=jax.random.key(0))


# ------------------------------------------------------------------ curtain / skirt

@pytest.mark.parametrize("kw, name", [
    (dict(width=0.0), "width"),
    (dict(width=-10.0), "width"),
    (dict(width=NAN), "width"),
    (dict(drop=0.0), "drop"),
    (dict(drop=INF), "drop"),
    (dict(fabric=200.0), "fabric"),           # fabric == width
    (dict(fabric=150.0), "fabric"),
    (dict(h=1.0), "h"),
    (dict(e1=1.0), "e1"),
    (dict(k=10.0), "k"),                      # width/(2n) = 10
    (dict(f=-1.0), "f"),
    (dict(f=NAN), "f"),
    (dict(n=0), "n"),
    (dict(curves=1), "curves"),
    (dict(rows=1), "rows"),
    (dict(cols=3), "cols"),
    (dict(rows=2.5), "rows"),
    (dict(width="200"), "width"),             # a string (JAX's own error named no field)
    (dict(drop=None), "drop"),
])
def test_bad_curtain_params(kw, name):
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.CurtainParams(**kw)


@pytest.mark.parametrize("kw, name", [
    (dict(waist_girth=0.0), "waist_girth"),
    (dict(waist_girth=NAN), "waist_girth"),
    (dict(hip_girth=50.0), "hip_girth"),      # hip below the waist
    (dict(waist_to_hip=0.0), "waist_to_hip"),
    (dict(below_hip=-1.0), "below_hip"),
    (dict(length=10.0), "length"),            # shorter than waist to hip
    (dict(length=INF), "length"),
    (dict(hem_fabric=50.0), "hem_fabric"),
    (dict(flare=-0.1), "flare"),
    (dict(clearance=-1.0), "clearance"),
    (dict(ease=0.0), "ease"),
    (dict(h=0.0), "h"),
    (dict(e1=-0.5), "e1"),
    (dict(k=100.0), "k"),
    (dict(f=-0.2), "f"),
    (dict(n=11), "n"),                        # odd: the folds cannot alternate all round
    (dict(curves=1), "curves"),
    (dict(rows=0), "rows"),
    (dict(panels=0), "panels"),
    (dict(panels=2.0), "panels"),
    (dict(length="60"), "length"),
])
def test_bad_skirt_params(kw, name):
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.SkirtParams(**kw)


@pytest.mark.parametrize("kw, name", [
    (dict(waist_girth=0.0), "waist_girth"),
    (dict(hip_girth=-1.0), "hip_girth"),
    (dict(bust_girth=NAN), "bust_girth"),
    (dict(stand=-1.0), "stand"),
    (dict(rows=1), "rows"),
])
def test_bad_dress_form(kw, name):
    with pytest.raises(fk.ParameterError, match=rf"^{name} = "):
        fk.dress_form(**kw)


def test_numpy_counts_are_counts_and_keys_are_keys():
    """Counts from numpy (`np.int64(2)` panels, an `int32` grid) are ints, as `KochParams`
    takes its `n` (the skirt had refused them as "not an integer"); a key that is not a
    PRNG key is named (`key=0` had ended in JAX's error from deep inside)."""
    s = fk.SkirtParams(panels=np.int64(2), n=np.int64(16), cols=np.int32(128))
    assert type(s.panels) is int and type(s.n) is int and type(s.cols) is int
    assert fk.CurtainParams(n=np.int64(8)).n == 8
    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
    with pytest.raises(fk.ParameterError, match=r"^key = 0 must be a JAX PRNG key"):
        fk.buckling_curve(p, key=0)
    with pytest.raises(fk.ParameterError, match=r"^key = 'a' must be a JAX PRNG key"):
        fk.curtain(fk.CurtainParams(), key="a")
    for key in (jax.random.key(3), jax.random.PRNGKey(3)):
        assert np.all(np.isfinite(np.asarray(fk.buckling_curve(p, key=key).points)))

