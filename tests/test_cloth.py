"""Cloth surfaces: the curtain, the skirt and the dress form (small grids)."""

import math
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import fitkoch as fk
from _cases import GRID


def grid_of(mesh):
    rows, cols = mesh.shape
    return np.asarray(mesh.vertices).reshape(rows, cols, 3)


def area_vector(mesh):
    """Σ over the triangles of ½·(b - a) × (c - a): the surface's vector area."""
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return 0.5 * np.cross(b - a, c - a).sum(0)


def shoelace(xy):
    """Signed area of a closed polygon (counter-clockwise positive)."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def sign_changes(y):
    y = y[np.abs(y) > 1e-9]
    return int(np.count_nonzero(np.diff(np.sign(y))))


def check_grid_mesh(mesh, rows, cols, curves):
    assert mesh.shape == (rows, cols)
    assert mesh.vertices.shape == (rows * cols, 3)
    assert mesh.faces.shape == (2 * (rows - 1) * (cols - 1), 3)
    assert mesh.faces.dtype == jnp.int32
    assert mesh.uv.shape == (rows * cols, 2)
    assert mesh.curves.shape == (curves, cols, 3)
    f = np.asarray(mesh.faces)
    assert f.min() == 0 and f.max() == rows * cols - 1
    assert np.all(np.isfinite(np.asarray(mesh.vertices)))
    # every cell is split into two triangles and the grid is one consistently oriented sheet:
    # each interior edge is used once in each direction, boundary edges once
    directed = Counter((int(t[i]), int(t[(i + 1) % 3])) for t in f for i in range(3))
    assert max(directed.values()) == 1
    boundary = [e for e in directed if (e[1], e[0]) not in directed]
    assert len(boundary) == 2 * (rows - 1) + 2 * (cols - 1)


def test_grid_faces():
    f = fk.grid_faces(3, 4)
    assert f.shape == (12, 3) and f.dtype == np.int32
    # every vertex of the 3 × 4 grid is used, each triangle lies in one cell
    assert set(f.ravel()) == set(range(12))
    r, c = np.divmod(f, 4)
    assert np.all(np.ptp(r, axis=1) == 1) and np.all(np.ptp(c, axis=1) == 1)


# ------------------------------------------------------------------ curtain


def test_curtain_mesh_shape(curtain_mesh, curtain_params):
    p = curtain_params
    check_grid_mesh(curtain_mesh, p.rows, p.cols, p.curves)
    uv = np.asarray(curtain_mesh.uv)
    assert uv.min() >= 0 and uv.max() <= 1
    uv = uv.reshape(p.rows, p.cols, 2)
    np.testing.assert_allclose(uv[0, :, 0], np.linspace(0, 1, p.cols))   # u across
    np.testing.assert_allclose(uv[:, 0, 1], np.linspace(1, 0, p.rows))   # v down


def test_curtain_top_edge_is_the_sine(curtain_mesh, curtain_params):
    p = curtain_params
    top = grid_of(curtain_mesh)[0]
    np.testing.assert_allclose(top, np.asarray(curtain_mesh.curves[0]), atol=1e-12)
    np.testing.assert_array_equal(top[:, 2], 0.0)
    width, fabric = float(p.width), float(p.fabric)
    a = float(fk.sine_amplitude(p.n, jnp.asarray(width), jnp.asarray(fabric)))
    np.testing.assert_allclose(top[[0, -1], 0], [0.0, width], atol=1e-9)
    # the top row lies on chords between samples of the sine 8·cols apart: off by at most
    # the chord's sag a·(nπ/l)²·dx²/8
    w = p.n * math.pi / width
    dx = width / (8 * p.cols - 1)
    sag = a * w**2 * dx**2 / 8
    assert np.max(np.abs(top[:, 1] - a * np.sin(w * top[:, 0]))) <= 1.01 * sag + 1e-12
    assert np.max(top[:, 1]) > 0.95 * a and np.min(top[:, 1]) < -0.95 * a
    # spaced evenly by arc length along the sine (whose length is the fabric's)
    s = [quad(lambda t: math.sqrt(1 + (a * w * math.cos(w * t)) ** 2), 0, x, limit=200)[0]
         for x in top[:, 0]]
    np.testing.assert_allclose(np.diff(s), fabric / (p.cols - 1), rtol=2e-3)


def test_curtain_rows(curtain_mesh, curtain_params):
    p = curtain_params
    g = grid_of(curtain_mesh)
    stack = np.asarray(curtain_mesh.curves)
    drop, width = float(p.drop), float(p.width)
    np.testing.assert_allclose(g[-1], stack[-1], atol=1e-12)           # through the hem
    # the Bernstein blend of heights spread evenly is linear in t: row r is at -drop·r/(rows-1)
    np.testing.assert_allclose(g[..., 2], np.broadcast_to(
        -drop * np.linspace(0, 1, p.rows)[:, None], g.shape[:2]), atol=1e-12)
    np.testing.assert_allclose(stack[:, 0, 2], -drop * np.linspace(0, 1, p.curves), atol=1e-12)
    # every section hangs from the rail's ends and has its n folds alternating
    np.testing.assert_allclose(stack[:, 0, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(stack[:, -1, :2], np.broadcast_to([width, 0.0], (p.curves, 2)),
                               atol=1e-9)
    for curve in stack:
        assert sign_changes(curve[1:-1, 1]) == p.n - 1
    # the hem is irregular, the top edge is not: the hem differs from its mirror image
    hem = stack[-1]
    assert np.max(np.abs(hem[:, 1] + np.interp(width - hem[:, 0], hem[:, 0], hem[:, 1]))) > 0.1


def test_curtain_faces_the_front(curtain_mesh, curtain_params):
    """The vector area of a sheet is fixed by its boundary: the curtain's boundary projects onto
    the x-z plane as the width × drop rectangle, so the vector area is (0, -width·drop, ·) when
    the faces are counter-clockwise seen from the front (-y)."""
    p = curtain_params
    av = area_vector(curtain_mesh)
    np.testing.assert_allclose(av[1], -float(p.width) * float(p.drop), rtol=1e-9)
    assert abs(av[0]) <= 1e-9 * float(p.width) * float(p.drop)


def test_curtain_rebuilds_from_its_draws(curtain_mesh, curtain_params):
    draws = curtain_mesh.draws
    assert draws.div.shape == (curtain_params.n - 1,) and draws.turn.shape == (curtain_params.n, 3)
    again = fk.curtain(curtain_params, draws=draws)
    np.testing.assert_array_equal(np.asarray(again.vertices), np.asarray(curtain_mesh.vertices))


def test_curtain_needs_key_for_jitter():
    with pytest.raises(fk.ParameterError, match=r"\bk\b.*key"):
        fk.curtain(fk.CurtainParams(**GRID))


# ------------------------------------------------------------------ skirt


def test_skirt_mesh_shape(skirt_mesh, skirt_params):
    p = skirt_params
    check_grid_mesh(skirt_mesh, p.rows, p.cols, p.curves)
    uv = np.asarray(skirt_mesh.uv).reshape(p.rows, p.cols, 2)
    np.testing.assert_allclose(uv[0, :, 0], np.linspace(0, p.panels, p.cols))
    np.testing.assert_allclose(uv[:, 0, 1], np.linspace(1, 0, p.rows))
    g = grid_of(skirt_mesh)
    np.testing.assert_allclose(g[:, 0], g[:, -1], atol=1e-12)         # the seam is repeated


def test_skirt_waist_on_circle(skirt_mesh, skirt_params):
    p = skirt_params
    top = grid_of(skirt_mesh)[0]
    np.testing.assert_array_equal(top[:, 2], 0.0)
    r0 = float(p.waist_girth) / (2 * math.pi) + float(p.clearance)
    fabric0 = max(float(p.waist_girth), (1 + float(p.ease)) * 2 * math.pi * r0)
    a = float(fk.sine_amplitude(p.n, jnp.asarray(2 * math.pi * r0), jnp.asarray(fabric0)))
    r = np.linalg.norm(top[:, :2], axis=1)
    phi = np.arctan2(top[:, 1], top[:, 0])
    assert np.all(r >= r0 - a - 1e-9) and np.all(r <= r0 + a + 1e-9)
    assert r.max() > r0 + 0.9 * a and r.min() < r0 - 0.9 * a
    # on the sine round the circle: n half-waves, r = r0 + a·sin(n·φ/2), up to the chords'
    # sag between the 8·cols samples it is resampled from
    step = fabric0 / (8 * p.cols)
    curvature = a * (p.n / (2 * r0)) ** 2 + 1 / (r0 - a)
    sag = curvature * step**2 / 8
    assert np.max(np.abs(r - (r0 + a * np.sin(p.n * phi / 2)))) <= 3 * sag


def test_skirt_rows_and_hem(skirt_mesh, skirt_params):
    p = skirt_params
    g = grid_of(skirt_mesh)
    stack = np.asarray(skirt_mesh.curves)
    length = float(p.length)
    np.testing.assert_allclose(g[-1], stack[-1], atol=1e-12)
    np.testing.assert_allclose(g[0], stack[0], atol=1e-12)
    np.testing.assert_allclose(g[..., 2], np.broadcast_to(
        -length * np.linspace(0, 1, p.rows)[:, None], g.shape[:2]), atol=1e-12)
    # the hem hangs round its base circle, folds alternating out and in all round
    hr = float(p.hip_girth) / (2 * math.pi)
    r_hem = hr + float(p.clearance) + float(p.flare) * (length - float(p.waist_to_hip))
    rad = np.linalg.norm(stack[-1, :-1, :2], axis=1)
    off = rad - r_hem
    assert sign_changes(np.concatenate([off, off[:1]])) == p.n
    ang = np.unwrap(np.arctan2(stack[-1, :, 1], stack[-1, :, 0]))
    np.testing.assert_allclose(ang[-1] - ang[0], 2 * math.pi, rtol=1e-9)   # once round
    # flared: the hem encloses more than the waist
    assert shoelace(stack[-1, :-1, :2]) > shoelace(stack[0, :-1, :2]) > 0


def test_skirt_faces_outward(skirt_mesh):
    """For a tube, the vector area is that of its end loops: (A_hem - A_waist)·z when the faces
    are counter-clockwise seen from outside (outward normals)."""
    g = grid_of(skirt_mesh)
    av = area_vector(skirt_mesh)
    want = shoelace(g[-1, :, :2]) - shoelace(g[0, :, :2])
    np.testing.assert_allclose(av[2], want, rtol=1e-9)
    assert abs(av[0]) + abs(av[1]) <= 1e-9 * abs(want)


def test_skirt_with_jitter(skirt_params):
    p = fk.SkirtParams(**GRID, k=1.0, f=0.2)
    mesh = fk.skirt(p, key=jax.random.key(2))
    check_grid_mesh(mesh, p.rows, p.cols, p.curves)
    top = grid_of(mesh)[0]
    regular = grid_of(fk.skirt(skirt_params))[0]
    np.testing.assert_allclose(top, regular, atol=1e-12)   # the waist stays regular
    assert not np.allclose(grid_of(mesh)[-1], grid_of(fk.skirt(skirt_params))[-1])
    with pytest.raises(fk.ParameterError, match=r"\bk\b.*key"):
        fk.skirt(p)


# ------------------------------------------------------------------ dress form

FORM = dict(rows=25, cols=16)   # z from 22 down to -26 in steps of 2: the waist is a row


def test_dress_form_is_closed(form_mesh):
    pv = pytest.importorskip("pyvista")
    rows, cols = form_mesh.shape
    assert form_mesh.vertices.shape == (rows * cols + 2, 3)
    assert form_mesh.faces.shape == (2 * (rows - 1) * (cols - 1) + 2 * (cols - 1), 3)
    poly = fk.to_pyvista(form_mesh)
    assert isinstance(poly, pv.PolyData)
    # the seam (angle 0 and 2π) is repeated for the texture; merged, the surface is closed
    merged = poly.clean(tolerance=1e-9, absolute=True)
    assert merged.n_points == rows * cols - rows + 2
    assert merged.n_open_edges == 0
    assert merged.is_manifold


def test_dress_form_waist_and_hip():
    form = fk.dress_form(**FORM)
    v = np.asarray(form.vertices)[:-2].reshape(FORM["rows"], FORM["cols"], 3)
    z = v[:, 0, 2]
    r = np.linalg.norm(v[..., :2], axis=-1)
    np.testing.assert_allclose(np.ptp(r, axis=1), 0.0, atol=1e-12)   # rings
    waist = int(np.argmin(np.abs(z)))
    assert z[waist] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(r[waist, 0], 60.0 / (2 * math.pi), rtol=1e-12)
    assert r[waist, 0] == pytest.approx(r[:, 0].min())          # the waist is the narrowest
    assert r[:, 0].max() <= 85.0 / (2 * math.pi) + 1e-12          # nothing wider than the hip


def test_dress_form_faces_outward():
    """A closed surface with consistently oriented faces uses every edge once in each
    direction; with outward normals its signed volume is positive."""
    form = fk.dress_form(**FORM)
    poly = fk.to_pyvista(form).clean(tolerance=1e-9, absolute=True)
    v = np.asarray(poly.points)
    f = np.asarray(poly.regular_faces)
    directed = Counter((int(t[i]), int(t[(i + 1) % 3])) for t in f for i in range(3))
    twice = sum(1 for count in directed.values() if count > 1)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    side = 2 * (FORM["rows"] - 1) * (FORM["cols"] - 1)
    side_volume = np.einsum("ij,ij->i", a[:side], np.cross(b[:side], c[:side])).sum() / 6
    assert twice == 0, (f"faces are not consistently oriented: {twice} edges are used twice in "
                        f"one direction; signed volume of the side faces alone {side_volume:.1f}")
    signed_volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert signed_volume > 0
    np.testing.assert_allclose(signed_volume, poly.volume, rtol=1e-9)


# ------------------------------------------------------------------ seeds


def test_curtain_seed_reproducible(curtain_mesh, curtain_params):
    again = fk.curtain(curtain_params, key=jax.random.key(1))
    np.testing.assert_array_equal(np.asarray(again.vertices), np.asarray(curtain_mesh.vertices))
    np.testing.assert_array_equal(np.asarray(again.curves), np.asarray(curtain_mesh.curves))
    other = fk.curtain(curtain_params, key=jax.random.key(2))
    assert not np.allclose(np.asarray(other.vertices), np.asarray(curtain_mesh.vertices))


def test_skirt_seed_reproducible():
    p = fk.SkirtParams(**GRID, k=1.0, f=0.2)
    a = fk.skirt(p, key=jax.random.key(3))
    b = fk.skirt(p, key=jax.random.key(3))
    c = fk.skirt(p, key=jax.random.key(4))
    np.testing.assert_array_equal(np.asarray(a.vertices), np.asarray(b.vertices))
    assert not np.allclose(np.asarray(a.vertices), np.asarray(c.vertices))
