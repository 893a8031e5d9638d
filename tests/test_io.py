"""Curve files (CSV, .npy, .npz) and mesh files (.vtp, .ply, .obj)."""

import numpy as np
import pytest

import fitkoch as fk

pv = pytest.importorskip("pyvista")


# ------------------------------------------------------------------ curves


def test_curve_csv_round_trip(tmp_path, rng):
    pts = rng.normal(size=(57, 2)) * 30
    path = fk.write_curve(tmp_path / "hem.csv", pts)
    assert path == tmp_path / "hem.csv"
    assert path.read_text().splitlines()[0] == "x,y"
    back = fk.read_curve(path)
    assert back.dtype == np.float64 and back.shape == (57, 2)
    np.testing.assert_array_equal(back, pts)          # %.17g: exact


@pytest.mark.parametrize("suffix", [".csv", ".npy", ".npz", ".txt"])
def test_write_curve_writes_what_read_curve_reads_by_suffix(tmp_path, rng, suffix):
    """`.npy` and `.npz` are written as such (a `.npy` got CSV text, which `read_curve`
    then refused as pickled data), anything else as CSV; not-finite values are refused
    (the file could not be read back)."""
    pts = rng.normal(size=(20, 2))
    path = fk.write_curve(tmp_path / f"c{suffix}", pts)
    np.testing.assert_array_equal(fk.read_curve(path), pts)
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        fk.write_curve(tmp_path / f"bad{suffix}", bad)
    assert not (tmp_path / f"bad{suffix}").exists()


def test_curve_csv_with_a_byte_order_mark(tmp_path):
    """A spreadsheet's CSV (UTF-8 with a byte-order mark, CRLF): it was refused with
    "expected a header with columns x,y, found x,y"."""
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbfx,y\r\n1,2\r\n3,4\r\n5,6\r\n")
    np.testing.assert_array_equal(fk.read_curve(path), [[1, 2], [3, 4], [5, 6]])


def test_curve_csv_header_columns_in_any_order(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("Y, X ,note\n1,2,a\n3,4,b\n\n5,6,c\n")
    np.testing.assert_array_equal(fk.read_curve(path), [[2, 1], [4, 3], [6, 5]])


CSV_AS_USERS_WRITE_THEM = [
    ("no header, two columns", "1,2\n3,4\n5,6\n"),
    ("semicolons and decimal commas", "x;y\n1;2\n3,0;4\n5;6,0\n"),
    ("tabs", "x\ty\n1\t2\n3\t4\n5\t6\n"),
    ("tabs, no header", "1\t2\n3\t4\n5\t6\n"),
    ("white space", "x y\n1 2\n  3    4\n5 6\n"),
    ("quoted cells", '"x","y"\n"1","2"\n"3","4"\n5,6\n'),
    ("units in cm", "x (cm),y (cm)\n1,2\n3,4\n5,6\n"),
    ("units in cm, underscored", "X_cm;Y_cm\n1;2\n3;4\n5;6\n"),
    ("other columns named like x", "x_err,x,y,y_err\n0,1,2,0\n0,3,4,0\n0,5,6,0\n"),
    ("comment lines", "# traced 2026-12-24\nx,y\n1,2\n# a gap here\n3,4\n5,6\n# end\n"),
    ("a commented header, numpy.savetxt's", "# x,y\n1,2\n3,4\n5,6\n# the footer\n"),
    ("a commented header naming the columns", "# a note\n# y x\n2 1\n4 3\n6 5\n"),
    # a spreadsheet's "sep=" first line (Excel's); it had been taken for the header
    ("Excel's sep= line", "sep=;\nx;y\n1;2\n3,0;4\n5;6\n"),
    # decimal commas apart by spaces: "expected a header ... found 1,0 2,0"
    ("spaces and decimal commas", "1,0 2,0\n3,0 4,0\n5 6,0\n"),
    ("a trailing delimiter", "x,y,\n1,2,\n3,4,\n5,6\n"),
]


@pytest.mark.parametrize("name, text", CSV_AS_USERS_WRITE_THEM,
                         ids=[c[0] for c in CSV_AS_USERS_WRITE_THEM])
def test_curve_csv_as_users_write_them(tmp_path, name, text):
    """A tracing tool's or a spreadsheet's CSV: without a header (two columns), delimited by
    semicolons (with decimal commas), tabs or white space, quoted, its columns named with
    their unit (cm). Each was refused with "expected a header with columns x,y"."""
    path = tmp_path / "hem.csv"
    path.write_text(text)
    np.testing.assert_array_equal(fk.read_curve(path), [[1, 2], [3, 4], [5, 6]])


def test_curve_csv_from_numpy_savetxt(tmp_path, rng):
    """`numpy.savetxt` with a header and a footer, the way a Python user writes a hem: it
    was refused with "expected a header with columns x,y, found # x,y"."""
    pts = rng.normal(size=(12, 2))
    path = tmp_path / "hem.csv"
    np.savetxt(path, pts, delimiter=",", header="x,y", footer="traced by hand")
    np.testing.assert_allclose(fk.read_curve(path), pts, rtol=1e-15)
    np.savetxt(path, pts[:, ::-1], header="y x")   # white space, the columns the other way
    np.testing.assert_allclose(fk.read_curve(path), pts, rtol=1e-15)


def test_curve_csv_errors_name_the_line_of_the_file(tmp_path):
    """A bad row's line number is the file's own, blank and comment lines counted (the
    blank lines were skipped in the count)."""
    path = tmp_path / "hem.csv"
    path.write_text("# hem\nx,y\n\n1,2\n\n3,4\n# note\n5,x\n")
    with pytest.raises(fk.CurveFileError, match="line 8 is not two numbers x,y: 5,x"):
        fk.read_curve(path)


@pytest.mark.parametrize("kind", ["npy", "npz_xy", "npz_XY", "npz_single"])
def test_read_curve_numpy_files(tmp_path, rng, kind):
    pts = rng.normal(size=(20, 2))
    if kind == "npy":
        path = tmp_path / "c.npy"
        np.save(path, pts)
    elif kind == "npz_xy":
        path = tmp_path / "c.npz"
        np.savez(path, x=pts[:, 0], y=pts[:, 1])
    elif kind == "npz_XY":   # had been refused: "expected arrays x and y"
        path = tmp_path / "c.npz"
        np.savez(path, X=pts[:, 0], Y=pts[:, 1])
    else:
        path = tmp_path / "c.npz"
        np.savez(path, curve=pts)
    np.testing.assert_array_equal(fk.read_curve(path), pts)
    # integer arrays are read as floats
    ipath = tmp_path / "i.npy"
    np.save(ipath, np.arange(10).reshape(5, 2))
    back = fk.read_curve(ipath)
    assert back.dtype == np.float64


def _write(path, content):
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    elif isinstance(content, dict):
        np.savez(path, **content)
    else:
        np.save(path, content)
    return path


BAD_FILES = [
    ("empty.csv", "", "empty"),
    ("blank.csv", "\n\n  \n", "empty"),
    ("comments.csv", "# x,y\n# nothing traced\n", "no rows of numbers, only comments"),
    ("comment_in_mm.csv", "# x_mm,y_mm\n1,2\n3,4\n5,6\n", "column 'x_mm' is in mm"),
    ("header.csv", "x,y\n", "0 points"),
    ("wide_noheader.csv", "1,2,3\n4,5,6\n7,8,9\n", "3 column(s) and no header"),
    ("in_mm.csv", "x_mm,y_mm\n1,2\n3,4\n5,6\n", "column 'x_mm' is in mm; fitkoch takes cm"),
    ("in_px.csv", "x (px),y (px)\n1,2\n3,4\n5,6\n", "or name it x and give the command "
                                                   "line's --scale (cm per px)"),
    # decimal commas in a comma-separated file (quoted or not): 1,5 read as x = 1, y = 5
    ("decimal_commas.csv", 'x,y\n"1,5","2,5"\n"3,5","4,5"\n"5,5","6,5"\n',
     "line 2 has 4 cells where the header has 2: numbers with decimal commas"),
    ("decimal_commas_bare.csv", "1,5,2,5\n3,5,4,5\n", "4 column(s) and no header"),
    ("in_m.csv", "x [m];y [m]\n1;2\n3;4\n5;6\n", "is in m;"),
    ("malformed.csv", "x,y\n1,2\n3,abc\n5,6\n", "line 3"),
    ("short_row.csv", "x,y\n1,2\n3\n5,6\n", "line 3"),
    ("nan.csv", "x,y\n1,2\nnan,4\n5,6\n", "not finite"),
    ("inf.csv", "x,y\n1,2\n3,inf\n5,6\n", "not finite"),
    ("two.csv", "x,y\n1,2\n3,4\n", "at least 3"),
    ("wide.npy", np.zeros((5, 3)), "shape"),
    ("flat.npy", np.zeros(10), "shape"),
    ("cube.npy", np.zeros((4, 2, 2)), "shape"),
    ("nan.npy", np.array([[0.0, 1.0], [np.nan, 2.0], [3.0, 4.0]]), "not finite"),
    ("text.npy", np.array([["a", "b"]] * 4), "numbers"),
    ("complex.npy", np.ones((4, 2), complex), "numbers"),
    ("many.npz", dict(a=np.zeros((4, 2)), b=np.zeros((4, 2))), "x and y"),
    ("ragged.npz", dict(x=np.zeros(4), y=np.zeros(5)), "cannot be read"),
    ("photo.tga", b"\x00\x00\x02\x00\xff\xfe\x89PNG" * 20, "not a text file; a hem is CSV"),
]


@pytest.mark.parametrize("name, content, words", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_read_curve_bad_files(tmp_path, name, content, words):
    path = _write(tmp_path / name, content)
    with pytest.raises(fk.CurveFileError) as err:
        fk.read_curve(path)
    msg = str(err.value)
    assert str(path) in msg and words in msg and "\n" not in msg


def test_read_curve_missing_and_corrupt(tmp_path):
    with pytest.raises(fk.CurveFileError, match="no such file"):
        fk.read_curve(tmp_path / "missing.csv")
    with pytest.raises(fk.CurveFileError, match="a folder, not a file"):
        fk.read_curve(tmp_path)                        # a folder is not a file
    bad = tmp_path / "corrupt.npy"
    bad.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(fk.CurveFileError, match="corrupt.npy"):
        fk.read_curve(bad)
    pickled = tmp_path / "obj.npy"
    np.save(pickled, np.array([{"a": 1}] * 3, dtype=object), allow_pickle=True)
    with pytest.raises(fk.CurveFileError, match="obj.npy"):
        fk.read_curve(pickled)
    assert issubclass(fk.CurveFileError, ValueError)


@pytest.mark.parametrize("cut", ["half", "short", "header"])
def test_read_curve_truncated_npz(tmp_path, cut):
    """A truncated `.npz` (zipfile.BadZipFile, inside numpy) is a `CurveFileError`, one
    line."""
    path = tmp_path / "c.npz"
    np.savez(path, x=np.arange(50.0), y=np.arange(50.0))
    data = path.read_bytes()
    path.write_bytes({"half": data[: len(data) // 2], "short": data[:-30],
                      "header": data[:10]}[cut])
    with pytest.raises(fk.CurveFileError) as err:
        fk.read_curve(path)
    assert str(err.value).startswith(f"{path}: cannot be read (") and "\n" not in str(err.value)


def test_read_curve_truncated_npy(tmp_path):
    path = tmp_path / "c.npy"
    np.save(path, np.ones((100, 2)))
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(fk.CurveFileError, match=r"c.npy: cannot be read \(ValueError: "):
        fk.read_curve(path)


def test_read_curve_says_what_is_not_a_file(tmp_path):
    import os

    loop, broken = tmp_path / "loop.csv", tmp_path / "broken.csv"
    os.symlink(loop.name, loop)
    os.symlink("elsewhere.csv", broken)
    for path, words in ((tmp_path, "a folder, not a file"),
                        (loop, "a symbolic link loop, not a file"),
                        (broken, "a broken symbolic link (to elsewhere.csv), not a file"),
                        (tmp_path / "none.csv", "no such file")):
        with pytest.raises(fk.CurveFileError) as err:
            fk.read_curve(path)
        assert str(err.value) == f"{path}: {words}"


def test_write_curve_is_whole_or_not_at_all(tmp_path, monkeypatch):
    """A write cut short (here: an error half-way through) leaves the old curve as it was
    and no temporary file; a write that ends replaces it."""
    path = fk.write_curve(tmp_path / "hem.csv", np.ones((10, 2)))
    old = path.read_bytes()

    def savetxt_cut(fh, pts, **kwargs):
        fh.write("1,2\n3,4\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savetxt", savetxt_cut)
    with pytest.raises(KeyboardInterrupt):
        fk.write_curve(path, np.zeros((1000, 2)))
    assert path.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["hem.csv"]
    monkeypatch.undo()
    fk.write_curve(path, np.zeros((20, 2)))
    assert fk.read_curve(path).shape == (20, 2)
    assert [p.name for p in tmp_path.iterdir()] == ["hem.csv"]
    with pytest.raises(IsADirectoryError, match="is a folder"):
        fk.write_curve(tmp_path, np.zeros((20, 2)))


def test_write_curve_bad(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        fk.write_curve(tmp_path / "c.csv", np.zeros((4, 3)))
    with pytest.raises(FileNotFoundError, match="no such folder"):
        fk.write_curve(tmp_path / "nope" / "c.csv", np.zeros((4, 2)))


# ------------------------------------------------------------------ meshes


@pytest.mark.parametrize("suffix", [".vtp", ".ply", ".obj"])
@pytest.mark.parametrize("which", ["curtain", "skirt", "form"])
def test_mesh_round_trip(tmp_path, suffix, which, request):
    mesh = request.getfixturevalue({"curtain": "curtain_mesh", "skirt": "skirt_mesh",
                                    "form": "form_mesh"}[which])
    path = fk.write_mesh(tmp_path / f"m{suffix}", mesh)
    assert path.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"m{suffix}"]   # no temp file left
    back = pv.read(path)
    v = np.asarray(mesh.vertices)
    assert back.n_points == len(v)
    assert back.n_cells == mesh.faces.shape[0]
    scale = np.abs(v).max()
    np.testing.assert_allclose(np.asarray(back.points), v, rtol=0, atol=1e-6 * scale)
    tc = back.active_texture_coordinates
    assert tc is not None and tc.shape == (len(v), 2)
    np.testing.assert_allclose(tc, np.asarray(mesh.uv), rtol=0, atol=1e-6)
    faces = np.asarray(back.regular_faces)
    np.testing.assert_array_equal(faces, np.asarray(mesh.faces))


def test_to_pyvista(curtain_mesh):
    poly = fk.to_pyvista(curtain_mesh)
    assert poly.n_points == curtain_mesh.vertices.shape[0]
    assert poly.is_all_triangles
    assert poly.active_texture_coordinates.dtype == np.float32


@pytest.mark.parametrize("name", ["m.stl", "m.txt", "m", "m.vtk"])
def test_write_mesh_unknown_extension(tmp_path, curtain_mesh, name):
    with pytest.raises(ValueError, match="unknown mesh format"):
        fk.write_mesh(tmp_path / name, curtain_mesh)
    assert not any(tmp_path.iterdir())


def test_write_mesh_missing_folder(tmp_path, curtain_mesh):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        fk.write_mesh(tmp_path / "nope" / "m.vtp", curtain_mesh)


@pytest.mark.parametrize("suffix", [".obj", ".vtp"])
def test_write_mesh_leaves_no_temporary_file(tmp_path, curtain_mesh, monkeypatch, suffix):
    """A save that fails midway (here: after part of the file) leaves no hidden
    `.m.*.tmp.obj` behind, nor a mesh; nor does a mesh path that is a folder."""
    from pathlib import Path

    def save_cut(self, filename, **kwargs):
        Path(filename).write_text("# part of a mesh\n")
        raise OSError("disk full")

    monkeypatch.setattr(pv.PolyData, "save", save_cut)
    with pytest.raises(OSError, match="disk full"):
        fk.write_mesh(tmp_path / f"m{suffix}", curtain_mesh)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    (tmp_path / f"d{suffix}").mkdir()
    with pytest.raises(IsADirectoryError, match="is a folder"):
        fk.write_mesh(tmp_path / f"d{suffix}", curtain_mesh)
    assert [p.name for p in tmp_path.iterdir()] == [f"d{suffix}"]
