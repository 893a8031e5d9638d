"""Reading and writing curves and meshes.

Curves are CSV files with a header `x,y` (cm; or no header and two columns; commas,
semicolons, tabs or white space between; `#` begins a comment line), one point per row in
order along the curve; `.npy` (an `(N, 2)` array) and `.npz` (arrays `x` and `y`, or one
`(N, 2)` array) are read too. Meshes go through pyvista (imported here only when a mesh is
written or read) as `.vtp`, `.ply` or `.obj`, with their texture coordinates.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from pathlib import Path

import numpy as np

__all__ = ["CurveFileError", "read_curve", "write_curve", "write_mesh", "to_pyvista",
           "MESH_FORMATS"]

MESH_FORMATS = (".vtp", ".ply", ".obj")


class CurveFileError(ValueError):
    """A curve file cannot be read: missing, empty, malformed, or not finite."""


def not_a_file(path) -> str:
    """Why `path` is no regular file to read: a folder, a symbolic link loop, a broken
    symbolic link, something else (a pipe, a device), or nothing there."""
    p = Path(path)
    try:
        os.stat(p)
    except OSError as err:
        if err.errno == errno.ELOOP:
            return "a symbolic link loop, not a file"
        if p.is_symlink():
            return f"a broken symbolic link (to {os.readlink(p)}), not a file"
        if err.errno in (errno.EACCES, errno.EPERM):
            return "cannot be read (permission denied)"
        return "no such file"
    if p.is_dir():
        return "a folder, not a file"
    return "not a regular file (a pipe, a socket or a device)"


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path in `path`'s folder (hidden, with the same suffix) to write to; once
    the block ends without an error it replaces `path` (`os.replace`: at once, so that a
    reader sees the old file or the new one, never a part), else it is removed. A run that
    is killed midway leaves the old file (and at worst the hidden temporary one)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder; give a file name for the output")
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_curve(path, points) -> Path:
    """Write an `(N, 2)` curve as `read_curve` reads it: `.npy` (the array), `.npz` (arrays
    `x` and `y`), anything else CSV with the header `x,y`; returns the path. The file
    appears whole or not at all (`atomic_path`): a write that is cut short leaves no
    shorter curve behind. Values that are not finite are refused (`read_curve` would
    refuse the file)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"a curve must be an (N, 2) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("the curve contains values that are not finite (NaN or inf)")
    path = Path(path)
    if path.parent != Path("") and not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent}: no such folder")
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix in (".npy", ".npz"):
            with open(tmp, "wb") as fh:
                if suffix == ".npy":
                    np.save(fh, pts)
                else:
                    np.savez(fh, x=pts[:, 0], y=pts[:, 1])
        else:
            with open(tmp, "w", newline="") as fh:
                fh.write("x,y\n")
                np.savetxt(fh, pts, delimiter=",", fmt="%.17g")
    return path


# A header's column names: `x`, `y`, optionally with the unit, cm (`x (cm)`, `x [cm]`,
# `x_cm`, `x/cm`); a column in another unit of length is refused with a message, as the fits
# take cm. Other names (`x_err`, `note`) are other columns.
_UNIT = r"(mm|cm|dm|m|km|µm|um|in|inch|inches|ft|px|pixels?)"
_COLUMN = re.compile(rf"([xy])\s*(?:[(\[]\s*{_UNIT}\s*[)\]]|[_/ ]\s*{_UNIT})?")


_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d*(?:[eE][-+]?\d+)?")


def _delimiter(line: str):
    """The delimiter of a CSV's rows, from its first: a tab, a semicolon (a spreadsheet's
    where the decimal mark is a comma), a comma, else runs of white space (`None`), and
    whether the decimal mark is a comma. Numbers with decimal commas apart by spaces
    (`11,560 0,914`) are white space's, with decimal commas."""
    for d in ("\t", ";"):
        if d in line:
            return d, True
    cells = line.split()
    if len(cells) >= 2 and all(_DECIMAL_COMMA.fullmatch(c) for c in cells):
        return None, True
    return ("," if "," in line else None), False


def _cells(line: str, delimiter) -> list:
    # quotes around a cell ("x","y") are a spreadsheet's, not part of the name or number
    return [c.strip().strip('"\'').strip()
            for c in (line.split(delimiter) if delimiter else line.split())]


def _filled(cells: list) -> list:
    """The cells without the empty ones that a trailing delimiter leaves at a row's end."""
    end = len(cells)
    while end and cells[end - 1] == "":
        end -= 1
    return cells[:end]


def _number(cell: str, decimal_comma: bool) -> float:
    return float(cell.replace(",", ".") if decimal_comma else cell)


def _header_columns(path: Path, cells: list) -> tuple[int, int]:
    """The indices of the columns x and y named by a header row `cells`."""
    found = {}
    for i, cell in enumerate(cells):
        m = _COLUMN.fullmatch(cell.lower())
        if m and m.group(1) not in found:
            unit = m.group(2) or m.group(3)
            if unit not in (None, "cm"):
                raise CurveFileError(f"{path}: column {cell!r} is in {unit}; fitkoch takes cm: "
                                     f"convert the values (and name the column {m.group(1)} or "
                                     f"{m.group(1)} (cm)), or name it {m.group(1)} and give the "
                                     f"command line's --scale (cm per {unit})")
            found[m.group(1)] = i
    if "x" not in found or "y" not in found:
        raise CurveFileError(f"{path}: expected a header with columns x,y, found "
                             f"{','.join(cells)}")
    return found["x"], found["y"]


def _from_csv(path: Path) -> np.ndarray:
    """A CSV's points: a header naming the columns `x` and `y` (any order, other columns
    left alone), or no header and two numeric columns; delimited by commas, semicolons
    (then a decimal comma is read as a point), tabs or white space. Lines that begin with
    `#` are comments (`numpy.savetxt` writes its header and footer so); a commented header
    before the first row of numbers (`# x,y`) names the columns where no plain one does.
    Errors give the line's number in the file, blank and comment lines counted."""
    # utf-8-sig: a spreadsheet's CSV often starts with a byte-order mark, which would
    # otherwise stick to the header's first name ("x,y" expected, "\ufeffx,y" found).
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            numbered = list(enumerate(fh.read().splitlines(), start=1))
    except UnicodeDecodeError:
        from ._image import IMAGE_SUFFIXES

        raise CurveFileError(
            f"{path}: not a text file; a hem is CSV (x,y), .npy or .npz, an image "
            f"{', '.join(s.lstrip('.').upper() for s in IMAGE_SUFFIXES)}") from None
    lines = [(i, ln) for i, ln in numbered if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise CurveFileError(f"{path}: the file is empty" if not any(ln.strip() for _, ln in
                                                                    numbered)
                             else f"{path}: no rows of numbers, only comments")
    sep = re.fullmatch(r"\s*sep=(.)\s*", lines[0][1])   # a spreadsheet's first line
    if sep is not None:
        lines = lines[1:]
        if not lines:
            raise CurveFileError(f"{path}: no rows after its 'sep=' line")
    delimiter, comma = _delimiter(lines[0][1])
    if sep is not None:
        delimiter, comma = sep.group(1), sep.group(1) != ","
    first = _cells(lines[0][1], delimiter)
    try:
        [_number(c, comma) for c in first]
        headed = False
    except ValueError:
        headed = True
    if headed:
        ix, iy = _header_columns(path, first)
        lines = lines[1:]
    else:
        named = _commented_header(path, numbered, lines[0][0], delimiter)
        if named is not None:
            ix, iy = named
        elif len(first) == 2:
            ix, iy = 0, 1
        else:
            raise CurveFileError(f"{path}: {len(first)} column(s) and no header: name the "
                                 f"columns x and y in a first row, or give two columns")
    width = len(_filled(first))
    data = []
    for line, text in lines:
        r = _cells(text, delimiter)
        if len(_filled(r)) > width:   # `1,5,2,5` read as x = 1, y = 5 had been fitted
            raise CurveFileError(
                f"{path}: line {line} has {len(_filled(r))} cells where the "
                f"{'header' if headed else 'first row'} has {width}: numbers with decimal "
                "commas in a comma-separated file? Save it with semicolons, or decimal points")
        try:
            data.append((_number(r[ix], comma), _number(r[iy], comma)))
        except (ValueError, IndexError):
            raise CurveFileError(f"{path}: line {line} is not two numbers x,y: {text.strip()}"
                                 ) from None
    return np.asarray(data, dtype=float).reshape(-1, 2)


def _commented_header(path: Path, numbered, before: int, delimiter):
    """The columns `(ix, iy)` named by the last comment line before line `before` that
    names both `x` and `y` (`# x,y`, as `numpy.savetxt(header="x,y")` writes it), else
    `None`. A comment that names them in another unit is refused, as a plain header is."""
    for _, text in reversed(numbered[: before - 1]):
        body = text.lstrip()
        if not body.startswith("#"):
            continue
        cells = _cells(body.lstrip("#").strip(), delimiter)
        names = {m.group(1) for m in map(_COLUMN.fullmatch, map(str.lower, cells)) if m}
        if names == {"x", "y"}:
            return _header_columns(path, cells)
    return None


def is_file_name(value) -> bool:
    """Whether `value` names a file (a `str`, `bytes` or a path) rather than holding data:
    the fits take a point file's name and the image entry points an image file's."""
    return isinstance(value, (str, bytes, os.PathLike))


def read_curve(path) -> np.ndarray:
    """Read a curve as an `(N, 2)` float64 array (CSV `x,y`, `.npy` or `.npz`).

    **Raises:** `CurveFileError` naming the file and the problem (missing, empty, malformed,
    fewer than 3 points, or values that are not finite; a folder, a symbolic link loop);
    every error of the readers (a truncated `.npz`, say) becomes one."""
    path = Path(path)
    if not path.is_file():
        raise CurveFileError(f"{path}: {not_a_file(path)}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            pts = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                named = {name.lower(): name for name in z.files}
                if "x" in named and "y" in named:   # x and y, or X and Y
                    pts = np.stack([np.ravel(z[named["x"]]), np.ravel(z[named["y"]])], -1)
                elif len(z.files) == 1:
                    pts = z[z.files[0]]
                else:
                    raise CurveFileError(f"{path}: expected arrays x and y, found {z.files}")
        else:
            pts = _from_csv(path)
    except CurveFileError:
        raise
    except Exception as err:  # the readers raise many kinds (zipfile.BadZipFile, EOFError)  # noqa: BLE001
        text = " ".join(str(err).split()) or "no message"
        raise CurveFileError(f"{path}: cannot be read ({type(err).__name__}: {text})") from None
    pts = np.asarray(pts)
    if pts.dtype.kind not in "iuf":
        raise CurveFileError(f"{path}: expected numbers, found {pts.dtype}")
    pts = pts.astype(float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise CurveFileError(f"{path}: expected an (N, 2) array of x,y, got shape {pts.shape}")
    if len(pts) < 3:
        raise CurveFileError(f"{path}: {len(pts)} points; a curve needs at least 3")
    if not np.all(np.isfinite(pts)):
        raise CurveFileError(f"{path}: contains values that are not finite (NaN or inf)")
    return pts


def _require_mesh(mesh, where: str) -> None:
    """A `TypeError` naming what `where` was given where it needs a `ClothMesh`."""
    if not all(hasattr(mesh, name) for name in ("vertices", "faces", "uv")):
        raise TypeError(f"{where} needs a ClothMesh (from fitkoch.curtain or fitkoch.skirt); "
                        f"got {type(mesh).__name__}")


def to_pyvista(mesh):
    """A `pyvista.PolyData` of a `ClothMesh`, with its texture coordinates active."""
    import pyvista as pv

    _require_mesh(mesh, "to_pyvista")
    verts = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    cells = np.concatenate([np.full((len(faces), 1), 3, np.int64), faces], 1).ravel()
    poly = pv.PolyData(verts, cells)
    # float32: the PLY writer accepts no other type for texture coordinates.
    poly.active_texture_coordinates = np.asarray(mesh.uv, dtype=np.float32)
    return poly


def write_mesh(path, mesh) -> Path:
    """Write a `ClothMesh` as `.vtp`, `.ply` or `.obj` (with texture coordinates)."""
    if isinstance(mesh, (str, os.PathLike)) and not isinstance(path, (str, os.PathLike)):
        raise TypeError("write_mesh(path, mesh): the path comes first")
    _require_mesh(mesh, "write_mesh")
    path = Path(path)
    if path.suffix.lower() not in MESH_FORMATS:
        raise ValueError(f"{path}: unknown mesh format {path.suffix!r}; "
                         f"use one of {', '.join(MESH_FORMATS)}")
    if path.parent != Path("") and not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent}: no such folder")
    poly = to_pyvista(mesh)
    with atomic_path(path) as tmp:  # the temporary file is removed if the save fails
        poly.save(tmp, recompute_normals=False)  # keep the faces' winding as it is
    return path
