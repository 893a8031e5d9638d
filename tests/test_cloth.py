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


# ------------------------------------------------------------------ curtain, long grid

LONG = dict(rows=24, cols=256, curves=5)   # rows fine enough to measure lengths along


@pytest.fixture(scope="module")
def long_curtain():
    p = fk.CurtainParams(**LONG)
    return p, fk.curtain(p, key=jax.random.key(8))


def row_lengths(grid):
    return np.linalg.norm(np.diff(grid, axis=1), axis=-1).sum(-1)


def test_curtain_sections_as_long_as_the_fabric(long_curtain):
    """No drop in length below the top edge: the sine and every Koch section are as long as
    the fabric, and the surface's rows change smoothly from the top edge to the hem."""
    p, mesh = long_curtain
    fabric = float(p.fabric)
    sections = row_lengths(np.asarray(mesh.curves))
    # the polylines of 256 samples are a little shorter than the splines they sample
    np.testing.assert_allclose(sections, fabric, rtol=4e-3)
    assert np.ptp(sections) < 1e-3 * fabric
    rows = row_lengths(grid_of(mesh))
    np.testing.assert_allclose(rows, fabric, rtol=1.5e-2)
    assert np.max(np.abs(np.diff(rows))) < 4e-3 * fabric


def test_curtain_paper_sections_would_be_shorter(long_curtain):
    """The length matching is doing something: the paper's sections (fabric parameter equal
    to the fabric) are several per cent shorter than the fabric."""
    from fitkoch._cloth import _koch_rows

    p, mesh = long_curtain
    paper = np.asarray(_koch_rows(p.sections(), mesh.draws, p.cols))
    assert np.all(row_lengths(paper) < 0.95 * float(p.fabric))


def test_curtain_random_folds_are_visible(long_curtain):
    """The hem's folds are as deep as the top edge's at least, and differ from each other in
    width and depth (the defaults' k and f)."""
    p, mesh = long_curtain
    stack = np.asarray(mesh.curves)
    top, hem = stack[0], stack[-1]
    assert np.abs(hem[:, 1]).max() >= np.abs(top[:, 1]).max()
    assert np.ptp(hem[:, 1]) >= np.ptp(top[:, 1])
    cuts = np.nonzero(np.diff(np.sign(hem[1:-1, 1])))[0] + 1
    folds = np.split(hem[1:-1], cuts)
    assert len(folds) == p.n
    widths = np.array([f[-1, 0] - f[0, 0] for f in folds[1:-1]])
    depths = np.array([np.abs(f[:, 1]).max() for f in folds])
    assert widths.max() > 1.6 * widths.min()
    assert depths.max() > 1.25 * depths.min()


# ------------------------------------------------------------------ skirt


def panel_faces(rows, cols, panels):
    return 2 * (rows - 1) * (cols - panels)


def test_skirt_mesh_shape(skirt_mesh, skirt_params):
    p = skirt_params
    rows, cols = p.rows, p.cols
    assert skirt_mesh.shape == (rows, cols) and skirt_mesh.vertices.shape == (rows * cols, 3)
    assert skirt_mesh.uv.shape == (rows * cols, 2) and skirt_mesh.curves.shape == (p.curves, cols, 3)
    f = np.asarray(skirt_mesh.faces)
    assert f.dtype == np.int32 and f.shape == (panel_faces(rows, cols, p.panels), 3)
    # the panels are separate sheets: no face joins one panel's columns to another's
    per = cols // p.panels
    col_panel = (f % cols) // per
    assert np.all(np.ptp(col_panel, axis=1) == 0)
    for j in range(p.panels):
        mine = f[col_panel[:, 0] == j]
        directed = Counter((int(t[i]), int(t[(i + 1) % 3])) for t in mine for i in range(3))
        assert max(directed.values()) == 1
        boundary = [e for e in directed if (e[1], e[0]) not in directed]
        assert len(boundary) == 2 * (rows - 1) + 2 * (per - 1)


def test_skirt_seams(skirt_mesh, skirt_params):
    """Each seam is a repeated column at angle 2π·j/panels, with the texture's u jumping
    across it; below the waistband it stands out as a ridge."""
    p = skirt_params
    g = grid_of(skirt_mesh)
    uv = np.asarray(skirt_mesh.uv).reshape(p.rows, p.cols, 2)
    per = p.cols // p.panels
    for j in range(p.panels):
        a, b = (j * per - 1) % p.cols, j * per
        np.testing.assert_allclose(g[:, a], g[:, b], atol=1e-12)
        ang = np.arctan2(g[:, b, 1], g[:, b, 0]) % (2 * math.pi)
        want = 2 * math.pi * j / p.panels
        off = np.angle(np.exp(1j * (ang - want)))
        assert np.max(np.abs(off)) < math.radians(1.5), np.degrees(off)
        # u runs from -half a panel to +half a panel: a jump at the seam (none at the waist
        # band's length, but the same sign change at every row)
        assert np.all(uv[:, a, 0] > 0) and np.all(uv[:, b, 0] < 0)
    # the ridge: the seam's radius exceeds the mean of its neighbours' near the hem
    r = np.hypot(g[..., 0], g[..., 1])
    hem_seam = r[-1, per]
    assert hem_seam > 0.5 * (r[-1, per - 2] + r[-1, per + 1]) + 0.5 * float(p.seam)
    np.testing.assert_allclose(r[0, [per - 1, per]], r[0, per + 1], rtol=1e-12)   # no ridge at the waist


def test_skirt_waist_on_the_form(skirt_mesh, skirt_params):
    p = skirt_params
    top = grid_of(skirt_mesh)[0]
    np.testing.assert_array_equal(top[:, 2], 0.0)
    wr = float(p.waist_girth) / (2 * math.pi)
    r = np.hypot(top[:, 0], top[:, 1])
    # the waistband is a circle `waist_gap` off the form: its girth is the waist's, to 3 mm
    np.testing.assert_allclose(r, wr + float(p.waist_gap), rtol=1e-12)
    assert 0 <= r.min() - wr <= 0.1
    girth = row_lengths(top[None])[0]
    assert abs(girth - float(p.waist_girth)) < 0.35
    # and the whole skirt clears the form, by no more than the waist gap at its closest
    gap = fk.form_gap(skirt_mesh, p)
    assert 0 <= gap <= float(p.waist_gap) + 1e-9


def test_skirt_follows_the_form_to_the_hip(skirt_params):
    """Between the waist and the hip no row cuts into the form, and each row's mean radius
    stays within the base circle's clearance (and half a centimetre of ease ripples) of it:
    the loft does not cut the corner from the waistband to the widening sections."""
    from fitkoch._form import form_radius

    p = fk.SkirtParams(**{**GRID, "rows": 61})
    g = grid_of(fk.skirt(p))
    z = g[:, 0, 2]
    upper = -z <= float(p.waist_to_hip)
    r = np.hypot(g[upper, :, 0], g[upper, :, 1])
    form = form_radius(z[upper], 60.0, 85.0, 15.0, 11.0)
    assert np.all(r >= form[:, None])
    excess = r.mean(1) - form
    assert excess[0] == pytest.approx(float(p.waist_gap))
    assert np.all(excess <= float(p.clearance) + 0.5)


def test_skirt_checks_in_the_cloths_units(skirt_params):
    """A check is `check` cm of cloth wherever it is: along the waist and along the hem
    (whose girth is three times the waist's), and down the cloth."""
    p = fk.SkirtParams(rows=48, cols=128, curves=5)
    mesh = fk.skirt(p)
    g = grid_of(mesh)
    uv = np.asarray(mesh.uv).reshape(p.rows, p.cols, 2)
    per = p.cols // p.panels
    check = float(p.check)
    for row in (0, -1):
        du = np.diff(uv[row, :per, 0])
        dp = np.linalg.norm(np.diff(g[row, :per], axis=0), axis=-1)
        np.testing.assert_allclose(dp / du, check, rtol=1e-9)
        assert np.ptp(uv[row, :per, 0]) * check == pytest.approx(dp.sum(), rel=1e-9)
    girths = row_lengths(g[[0, -1]])
    assert girths[1] > 3 * girths[0]
    # down the cloth: v counts checks of distance along each column
    dv = -np.diff(uv[:, per // 2, 1])
    dp = np.linalg.norm(np.diff(g[:, per // 2], axis=0), axis=-1)
    np.testing.assert_allclose(dp / dv, check, rtol=1e-9)
    # the checks round the hem outnumber those round the waist as the girths do
    count = [np.ptp(uv[r, :per, 0]) * p.panels for r in (0, -1)]
    np.testing.assert_allclose(np.array(count) * check, girths, rtol=1e-9)


def test_skirt_sections_as_long_as_the_fabric():
    p = fk.SkirtParams(rows=8, cols=256, curves=5, seam=0.0)
    from fitkoch._skirt import _depths, _profile

    mesh = fk.skirt(p)
    stack = np.asarray(mesh.curves)
    want = np.asarray(_profile(p, _depths(p))[1])
    per = p.cols // p.panels
    got = sum(row_lengths(stack[:, j * per: (j + 1) * per]) for j in range(p.panels))
    # below the hip, as long as the fabric (the polylines of 128 samples a panel cut a
    # little off the splines); at the hip the fabric is 1 % longer than the base circle, but
    # a Koch section's second level bulges by (1 - e1)·h·s/2 however little the excess: it
    # cannot be shorter than some 3 % more than its base circle, and is left at that
    below = np.asarray(_depths(p)) > float(p.waist_to_hip)
    np.testing.assert_allclose(got[below], want[below], rtol=3e-3)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-4)      # the waistband
    hip = ~below
    hip[0] = False
    assert np.all(got[hip] >= want[hip]) and np.all(got[hip] < 1.05 * want[hip])
    assert np.all(np.diff(want) > 0)          # the fabric's girth grows to the hem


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
    from fitkoch._skirt import _profile

    r_hem = float(_profile(p, jnp.asarray(length))[0])
    per = p.cols // p.panels
    ring = np.concatenate([stack[-1, j * per: (j + 1) * per - 1] for j in range(p.panels)])
    off = np.hypot(ring[:, 0], ring[:, 1]) - r_hem
    assert sign_changes(np.concatenate([off, off[:1]])) == p.n
    ang = np.unwrap(np.arctan2(stack[-1, :, 1], stack[-1, :, 0]))
    np.testing.assert_allclose(ang[-1] - ang[0], 2 * math.pi, rtol=1e-9)   # once round
    assert shoelace(ring[:, :2]) > shoelace(stack[0, :-1, :2]) > 0       # flared


def test_skirt_faces_outward(skirt_mesh, skirt_params):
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
    assert mesh.shape == (p.rows, p.cols)
    top = grid_of(mesh)[0]
    regular = grid_of(fk.skirt(skirt_params))[0]
    np.testing.assert_allclose(top, regular, atol=1e-12)   # the waist stays regular
    assert not np.allclose(grid_of(mesh)[-1], grid_of(fk.skirt(skirt_params))[-1])
    # the seams' division point never moves: each panel keeps its own folds
    assert float(mesh.draws.div[p.n // 2 - 1]) == 0.0
    assert np.count_nonzero(np.asarray(mesh.draws.div)) == p.n - 2
    assert fk.form_gap(mesh, p) >= 0
    with pytest.raises(fk.ParameterError, match=r"\bk\b.*key"):
        fk.skirt(p)


def test_folds_that_overlap_without_jitter_are_not_told_to_lower_it():
    """A regular skirt of 1000 cm of hem overlaps in every draw, with nothing to redraw: it
    had been told "after 100 fresh draws; lower k, f or h" with `k = f = 0`."""
    with pytest.raises(fk.InterferenceError, match="overlap with no jitter, so nothing to "
                                                   "redraw: lower h or hem_fabric"):
        fk.skirt(fk.SkirtParams(**GRID, hem_fabric=1000.0))


def test_a_skirt_through_its_form_warns():
    """Four folds reach some 4 cm inside the dress form: the library warns (with what to
    change), the command line refuses and writes nothing (`test_cli`)."""
    p = fk.SkirtParams(**GRID, n=4)
    with pytest.warns(UserWarning, match=r"cuts into the dress form by \d\.\d\d cm; raise "
                                         "clearance, lower hem_fabric, give more folds"):
        mesh = fk.skirt(p)
    assert fk.form_gap(mesh, p) < -1.0


@pytest.mark.parametrize("bad, match", [
    (dict(n=10, panels=4), "multiple of panels"),
    (dict(cols=30, panels=4), "cols"),
    (dict(check=0.0), "check"),
])
def test_skirt_params_refused(bad, match):
    with pytest.raises(fk.ParameterError, match=match):
        fk.SkirtParams(**{**GRID, **bad})


def test_a_loft_of_as_many_sections_as_allowed_is_finite_and_more_are_refused():
    """The loft's Bézier degree is `curves - 1`: at the limit its surface is finite and
    spans the curtain as a few sections do; one more is refused in one line (at 10000 its
    binomial coefficients had overflowed, an `OverflowError` traceback)."""
    from fitkoch._cloth import MAX_CURVES

    key = jax.random.key(0)
    few = grid_of(fk.curtain(fk.CurtainParams(curves=5, rows=8, cols=16), key=key))
    many = grid_of(fk.curtain(fk.CurtainParams(curves=MAX_CURVES, rows=8, cols=16), key=key))
    assert np.all(np.isfinite(many))
    np.testing.assert_allclose(many[0], few[0], atol=1e-9)          # the top edge, as given
    np.testing.assert_allclose(many.min((0, 1)), few.min((0, 1)), atol=2.0)
    np.testing.assert_allclose(many.max((0, 1)), few.max((0, 1)), atol=2.0)
    for params in (fk.CurtainParams, fk.SkirtParams):
        with pytest.raises(fk.ParameterError, match=f"curves = {MAX_CURVES + 1} is more than"):
            params(curves=MAX_CURVES + 1)


# ------------------------------------------------------------------ dress form

FORM = dict(rows=64, cols=16)


def form_rings(form):
    rows, cols = form.shape
    return np.asarray(form.vertices)[:-2].reshape(rows, cols, 3)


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


def test_dress_form_girths():
    """The torso passes through its measured girths at their heights (bust 80 cm, JIS
    L 4005 size 7YR; waist 60 and hip 85 cm, Fig. 7), the waist the narrowest and bust and
    hip the widest of the torso between the shoulders and the form's lower edge."""
    form = fk.dress_form(**FORM)
    v = form_rings(form)
    z = v[:, 0, 2]
    r = np.linalg.norm(v[..., :2], axis=-1)
    np.testing.assert_allclose(np.ptp(r, axis=1), 0.0, atol=1e-12)   # rings
    assert np.all(np.diff(z) < 0)                                    # top to bottom
    zi, ri = z[::-1], r[::-1, 0]
    for height, girth in ((0.0, 60.0), (-15.0, 85.0), (18.0, 80.0)):
        assert np.interp(height, zi, ri) * 2 * math.pi == pytest.approx(girth, abs=0.6)
    torso = (z <= 28.5) & (z >= -26.0)
    assert np.argmin(np.abs(z - 0.0)) == np.flatnonzero(torso)[np.argmin(r[torso, 0])] or \
        r[torso, 0].min() >= 60 / (2 * math.pi) - 0.05
    assert r[torso, 0].max() <= 85.0 / (2 * math.pi) + 1e-9
    # above the torso the neck (narrower than the waist), below it the stand's pole
    assert r[z > 36, 0].max() < 60 / (2 * math.pi)
    assert z[-1] < -26.0 - 40.0 and np.min(r[(z < -30) & (z > -60), 0]) < 2.0


def test_dress_form_without_stand():
    form = fk.dress_form(stand=0.0, **FORM)
    v = form_rings(form)
    assert v[-1, 0, 2] == pytest.approx(-26.0)
    assert np.hypot(*v[-1, 0, :2]) == pytest.approx(0.96 * 85 / (2 * math.pi))


def test_dress_form_faces_outward():
    """A closed surface with consistently oriented faces uses every edge once in each
    direction; with outward normals its signed volume is positive."""
    form = fk.dress_form(**FORM)
    poly = fk.to_pyvista(form).clean(tolerance=1e-9, absolute=True)
    v = np.asarray(poly.points)
    f = np.asarray(poly.regular_faces)
    directed = Counter((int(t[i]), int(t[(i + 1) % 3])) for t in f for i in range(3))
    twice = sum(1 for count in directed.values() if count > 1)
    assert twice == 0, f"faces are not consistently oriented: {twice} edges used twice"
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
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
