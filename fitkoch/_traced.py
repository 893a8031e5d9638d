"""Traced programs kept across processes (`jax.export`), for the command line's start-up.

JAX's persistent compilation cache spares a second run the XLA compilation, but not the
tracing and lowering that come before it: every process traces the solver's loop (optimistix
Levenberg–Marquardt, a batch of problems one after another under `lax.map`) afresh: 4.8 s
of tracing and 3.2 s of lowering in a cold run of the command line on 100 hems. With
`FOLDER` set (the command line sets it, beside its compilation cache), a `program` is traced
once, exported (`jax.export`, serialized StableHLO) and written there; a later process
reads it back and calls it, which lowers a small wrapper and finds the compiled code in the
compilation cache. Without `FOLDER` (the library's default) a `program` is `jax.jit` of the
function (its keyword arguments static), nothing else.

An exported program is named by a digest of everything that shapes it: the function, its
static arguments, its inputs' tree, shapes and dtypes, the source of every fitkoch module,
the versions of JAX, jaxlib, equinox, lineax and optimistix, and the JAX settings that
change traced code (x64). A changed source or library gives new names; stale files are
never read. A file that cannot be read back (truncated, another format) is traced again and
rewritten.

Worker processes side by side (`fitkoch fit --jobs`) would trace and compile the same
programs at the same time on a cold cache, each slowing the other. A program's first use
in a process therefore holds a lock file beside it (`fcntl.flock`) while it is traced,
exported and compiled; a second process that needs it meanwhile waits, then reads the
exported program and finds the compiled code in the compilation cache.

Waiting is idle time, and on a cold cache every worker needs the same programs at once. So
a fit first hands `ahead` the programs it is about to call, in order, with their arguments:
each that is neither in this process nor held by another process is traced, exported and
compiled there and then (`jax.jit(...).lower(...).compile()`, nothing run); each that
another process holds is passed over, and read back when the fit reaches it. Two workers at
the same stage so compile different programs side by side; and a worker that passed one
over, and would wait for it, compiles the programs it is likely to need next (`spare`: a
fold search's next class of counts) meanwhile.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import os
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp

FOLDER: Path | None = None   # where exported programs are kept; None: plain `jit`
_PROGRAMS: dict = {}         # this process's callables, by digest
_LIBRARIES = ("jax", "jaxlib", "equinox", "lineax", "optimistix")


@functools.cache
def _fingerprint() -> str:
    """A digest of fitkoch's sources and the versions of the libraries it traces through."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}={importlib.metadata.version(lib)}\0".encode())
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            h.update(f"{lib}=?\0".encode())
    return h.hexdigest()


def _digest(name: str, static: dict, leaves, treedef, flags) -> str:
    parts = [name, repr(sorted(static.items())), repr(treedef),
             repr([(tuple(x.shape), str(x.dtype)) for x in leaves]), repr(flags),
             f"x64={jax.config.jax_enable_x64}", jax.default_backend(), _fingerprint()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _path(name: str, digest: str, suffix: str) -> Path:
    """A program's file in `FOLDER`: its export (`.jaxexport`) or its lock (`.lock`)."""
    return FOLDER / f"{name}-{digest}{suffix}"


def _load_or_export(fn, name: str, digest: str, args, static: dict):
    path = _path(name, digest, ".jaxexport")
    try:
        exported = jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # absent, unreadable or of another format: trace it again
        exported = jax.export.export(jax.jit(functools.partial(fn, **static)))(*args)
        _write(path, exported)
    return jax.jit(exported.call)


def _write(path: Path, exported) -> None:
    """Write an exported program atomically (workers side by side never read half a file);
    where the folder cannot be written, the program serves this process only."""
    tmp = None
    try:
        data = exported.serialize()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
        tmp = None
    except (OSError, ImportError):  # ImportError: jax.export needs flatbuffers to serialize
        pass
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


@contextlib.contextmanager
def _first_use(path: Path, wait: bool = True):
    """Hold an exclusive lock on `path` (created if need be) while the block runs, and yield
    True; with `wait=False`, yield False at once where another holder has it. Where locks are
    not to be had (no `fcntl`, a folder that cannot be written), run unlocked (True)."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield True
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        except OSError:  # pragma: no cover (a file system without locks)
            pass
        yield True
    finally:
        os.close(fd)  # closing the file releases the lock


def ahead(calls, spare=None) -> list:
    """Compile the programs of `calls` (`(program, args, static)` each, in the order they
    will be called) that are neither in this process nor held by another process; pass over
    the ones another process holds. Where one was passed over (this process would wait for
    it), go on in the same way with the programs of `spare()` (a callable, so that the calls
    are made only then): ones that will probably be needed later (a fold search's next
    class), compiled meanwhile rather than waiting idle.
    With `FOLDER` unset, nothing (plain `jit` compiles on the first call). **Returns:** the
    names (with digests) of the programs compiled or read here."""
    if FOLDER is None:
        return []
    done, passed = [], False
    for prog, args, static in calls:
        name = prog.ahead(*args, **static)
        passed |= name is False
        if name:
            done.append(name)
    if passed and spare is not None:
        done += ahead(spare())
    return done


def _array(x):
    return x if hasattr(x, "shape") and hasattr(x, "dtype") else jnp.asarray(x)


def program(flags=lambda: ()):
    """Decorate `fn(*arrays, **static)`: `jax.jit` of it, or (with `FOLDER` set)
    its exported program. Array arguments are positional pytrees of arrays; the keyword
    arguments are static (hashable, with a stable `repr`). `flags`: a callable returning the
    module settings that change what `fn` traces (part of the program's name)."""

    def wrap(fn):
        jits = {}

        def jitted(*args, **static):
            # `jax.jit` with every keyword static: its dispatch costs microseconds, where
            # `equinox.filter_jit`'s partitioning of the arguments costs about a millisecond a
            # call (a tenth of a small fit). One per set of static names and `flags()` value,
            # so that a changed module setting traces anew.
            key = (tuple(sorted(static)), flags())
            if key not in jits:
                # A function object of its own: JAX keeps traces by function, and the same
                # function under another setting must not find the old trace.
                jits[key] = jax.jit(functools.wraps(fn)(lambda *a, **k: fn(*a, **k)),
                                    static_argnames=key[0])
            return jits[key](*args, **static)

        name = fn.__name__.lstrip("_")

        def named(args, static):
            # Arrays as they are (numpy ones too: `jit` takes them in at a tenth of the cost
            # of converting each leaf first), anything else as a JAX array.
            args = jax.tree_util.tree_map(_array, args)
            leaves, treedef = jax.tree_util.tree_flatten(args)
            return args, _digest(name, static, leaves, treedef, flags())

        @functools.wraps(fn)
        def call(*args, **static):
            if FOLDER is None:
                return jitted(*args, **static)
            args, digest = named(args, static)
            prog = _PROGRAMS.get(digest)
            if prog is not None:
                return prog(*args)
            with _first_use(_path(name, digest, ".lock")):
                prog = _load_or_export(fn, name, digest, args, static)
                out = prog(*args)  # compiled here, or read from the compilation cache
            _PROGRAMS[digest] = prog
            return out

        def compile_ahead(*args, **static):
            """Compile (or read back) this call's program now, unless it is in this process
            already or another process holds it. **Returns:** its name where it was
            compiled or read here, None where it is in this process already, False where
            another process holds it."""
            args, digest = named(args, static)
            if digest in _PROGRAMS:
                return None
            with _first_use(_path(name, digest, ".lock"), wait=False) as mine:
                if not mine:
                    return False
                prog = _load_or_export(fn, name, digest, args, static)
                prog.lower(*args).compile()  # fills jit's own caches and the persistent one
            _PROGRAMS[digest] = prog
            return f"{name}-{digest}"

        call.jitted = jitted
        call.ahead = compile_ahead
        return call

    return wrap
