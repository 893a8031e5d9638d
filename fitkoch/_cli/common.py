"""What every subcommand shares: the one-line usage error, PRNG keys, output paths checked
before any work."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (`fitkoch: error: ...`) and status 2."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: error: {message}")


class _UsageError(Exception):
    pass


def _key(seed):
    import jax

    return jax.random.key(seed)


def _out_path(path: str, suffixes) -> Path:
    """An output file's path, checked before anything is made: its suffix, its folder
    (there, and writable), and that it is no folder itself."""
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise ValueError(f"{p}: the output must end in {' or '.join(suffixes)}")
    if p.parent != Path("") and not p.parent.is_dir():
        raise FileNotFoundError(f"{p.parent}: no such folder for the output {p.name}")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder; give a file name for the output")
    _writable_folder(p.parent, f"the output {p.name}")
    return p


def _writable_folder(folder, what: str) -> Path:
    """`folder`, where it is a folder that a file can be made in (a probe file, made and
    removed: permissions alone do not say so, for root or in /proc)."""
    import tempfile

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"{folder}: is a file, not a folder for {what}")
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder for {what}")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fitkoch-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise PermissionError(f"{folder}: cannot write {what} there "
                              f"({err.strerror or type(err).__name__})") from None
    return folder


def _output_folder(folder, what: str) -> Path | None:
    """An output folder of per-target files (`--plot DIR`), checked before any work: where
    it exists, that a file can be made in it (`_writable_folder`); where it does not, that
    its nearest existing parent is a folder that one can be made in. **Returns:** the folder
    to make (`_make_folders`, once every check has passed), or None where it exists: the
    README's `--plot annotated/` had been refused until the user made the folder."""
    folder = Path(folder)
    if folder.exists():
        _writable_folder(folder, what)
        return None
    parent = folder.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    _writable_folder(parent, f"{what} (to make {folder})")   # a file there is refused
    return folder


def _make_folders(folders) -> None:
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _strict(value):
    """A row as strict JSON has it: NaN and infinities as `None` (`null`), in nested lists
    and dicts too. Python's `json.dumps` writes `NaN`, which JSON has not: a consumer's
    parser (a browser's `JSON.parse`, `json.loads(..., parse_constant=...)`, jq) refused the
    whole line (a drape test without two nodes has no `node_spacing_cv`)."""
    import math

    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value

