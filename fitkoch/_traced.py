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
never read. The names hold no path: a cache folder moved elsewhere is found as it was.

A program file begins with a header: a magic line, the program's own digest (a file that
holds another program, two files swapped, is known as such) and a SHA-256 of the serialized
program after it (a truncated file, a flipped byte). A file that fails these checks, does not
deserialize, takes other inputs (tree, shapes, dtypes) than the call's, or does not lower
and compile, is set aside (renamed `*.bad`) and the program traced, exported and written
anew; the command line says once, at the end of a run, how many it rebuilt (`notes`).
Programs are written to a temporary file and renamed into place (`os.replace`): no reader
sees half a file, and a writer killed half way leaves only its `*.tmp`, removed later.

Worker processes side by side (`fitkoch fit --jobs`) would trace and compile the same
programs at the same time on a cold cache, each slowing the other. A program's first use
in a process therefore holds a lock file beside it (`fcntl.flock`) while it is traced,
exported and compiled; a second process that needs it meanwhile waits, then reads the
exported program and finds the compiled code in the compilation cache. The kernel releases
a lock when its holder dies (`kill -9` included): a lock file left behind holds nothing, and
the holder's pid written in it is for people only. A holder that lives but makes no progress
(stopped, hung) is waited for `WAIT_LIMIT` seconds at most; then the waiter builds the
program itself (a duplicate compile, never a wrong result).

Whatever the cache holds, a run finishes: what it had to skip or redo (damaged programs,
files or compilation-cache entries that could not be written or read, a lock waited out)
is counted in `NOTES`, and the command line prints each kind once per run (`note_lines`).

Waiting is idle time, and on a cold cache every worker needs the same programs at once. So
a fit first hands `ahead` the programs it is about to call, in order, with their arguments:
each that is neither in this process nor held by another process is traced, exported and
compiled there and then (`jax.jit(...).lower(...).compile()`, nothing run), the compiles on
threads side by side (XLA compiles without Python's lock: the next program is traced while
the last compiles, and two compile at once on two cores); each that another process holds
is passed over, and read back when the fit reaches it. Two workers at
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
import time
from pathlib import Path

from . import _compiling
from ._compiling import watch_cache_warnings  # noqa: F401  (the command line's set-up)

# JAX is imported where it is used: the command line's parent process, which starts the
# workers and prints their notes, never imports it (three seconds).

FOLDER: Path | None = None   # where exported programs are kept; None: plain `jit`
WRITABLE = True              # False: `FOLDER` is read from, nothing is written to it
_PROGRAMS: dict = {}         # this process's callables, by digest
_LIBRARIES = ("jax", "jaxlib", "equinox", "lineax", "optimistix")
MAGIC = b"fitkoch traced program 1\n"   # a program file's first line
WAIT_LIMIT = 300.0           # seconds a first use waits for another holder of its lock
STALE_TMP = 600.0            # seconds after which another writer's `*.tmp` is left over
NOTES: dict = {}             # kind -> [count, detail]: what this process skipped or redid
# Compile options (`program(options=...)`) of a program that runs once or a few times a fit
# on small arrays: LLVM's optimisations off, so that it compiles far sooner, for code that
# runs a little slower. The same numbers to rounding (no fast-math either way).
QUICK = {"xla_backend_optimization_level": 0}


def note(kind: str, detail: str = "", count: int = 1) -> None:
    """Count one event of `kind` (see `note_lines`), keeping the first `detail`."""
    entry = NOTES.setdefault(kind, [0, detail])
    entry[0] += count


def take_notes() -> dict:
    """This process's notes since the last take (a worker hands them to its parent)."""
    notes = {kind: list(entry) for kind, entry in NOTES.items()}
    NOTES.clear()
    return notes


def merge_notes(into: dict, notes: dict) -> dict:
    """Add `notes` (from `take_notes`, of another process) to `into`."""
    for kind, (count, detail) in notes.items():
        entry = into.setdefault(kind, [0, detail])
        entry[0] += count
    return into


def note_lines(notes: dict) -> list:
    """One line per kind of note: what a run skipped or redid, for stderr."""
    def s(n, word):   # "1 entry", "2 entries"; "1 program", "2 programs"
        plural = word[:-1] + "ies" if word.endswith("y") else word + "s"
        return f"{n} {word if n == 1 else plural}"

    def was(n):
        return "was" if n == 1 else "were"

    text = {
        "damaged": lambda n, d: f"{s(n, 'cached program')} {was(n)} damaged and rebuilt "
                                f"(set aside as *.bad; {d})",
        "unwritten": lambda n, d: f"{s(n, 'traced program')} could not be kept in the cache "
                                  f"({d}): traced again on the next run",
        "cache_write": lambda n, d: f"{s(n, 'compiled program')} could not be written to the "
                                    f"compilation cache ({d}): compiled again on the next run",
        "cache_read": lambda n, d: f"{s(n, 'compilation cache entry')} could not be read "
                                   f"and {was(n)} compiled again ({d})",
        "read_only": lambda n, d: f"the cache cannot be written ({d}): programs are read "
                                  "from it, new ones are not kept",
        "no_cache": lambda n, d: f"no cache folder ({d}): every program is compiled anew",
        "unused_whole": lambda n, d: f"--whole unused for {s(n, 'image')} whose outline is a "
                                     f"closed silhouette, which has no ends (first: {d})",
        "lock_wait": lambda n, d: f"{s(n, 'program')} held by another process for over "
                                  f"{WAIT_LIMIT:g} s {was(n)} built here instead ({d})",
    }
    return [f"fitkoch: note: {text.get(kind, lambda n, d: f'{kind}: {d}')(count, detail)}"
            for kind, (count, detail) in notes.items()]


@functools.cache
def _fingerprint() -> str:
    """A digest of fitkoch's sources and the versions of the libraries it traces through."""
    h = hashlib.sha256()
    package = Path(__file__).parent
    for path in sorted(package.rglob("*.py")):  # subpackages too; paths relative, no folder
        h.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes()
                 + b"\0")
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}={importlib.metadata.version(lib)}\0".encode())
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            h.update(f"{lib}=?\0".encode())
    return h.hexdigest()


def _digest(name: str, static: dict, leaves, treedef, flags) -> str:
    import jax

    parts = [name, repr(sorted(static.items())), repr(treedef),
             repr([(tuple(x.shape), str(x.dtype)) for x in leaves]), repr(flags),
             f"x64={jax.config.jax_enable_x64}", jax.default_backend(), _fingerprint()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _path(name: str, digest: str, suffix: str) -> Path:
    """A program's file in `FOLDER`: its export (`.jaxexport`) or its lock (`.lock`)."""
    return FOLDER / f"{name}-{digest}{suffix}"


def _read(path: Path, digest: str, args):
    """The exported program in `path`, checked, or None where there is no file; raises
    `_Damaged` (with the reason) where the file is not this program's, or is damaged."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as err:  # unreadable: not worth setting aside, trace it again
        raise _Damaged(f"unreadable: {err}", set_aside=False) from None
    import jax

    head = MAGIC + digest.encode() + b"\n"
    if not data.startswith(MAGIC):
        raise _Damaged("not a fitkoch program file")
    if not data.startswith(head):
        raise _Damaged("holds another program")
    check, payload = data[len(head):len(head) + 65], data[len(head) + 65:]
    if check != hashlib.sha256(payload).hexdigest().encode() + b"\n":
        raise _Damaged("checksum mismatch (truncated or altered)")
    try:
        exported = jax.export.deserialize(bytearray(payload))
    except Exception as err:
        raise _Damaged(f"does not deserialize: {_first_line(err)}") from None
    leaves, tree = jax.tree_util.tree_flatten((tuple(args), {}))
    if (exported.in_tree != tree
            or [(tuple(a.shape), str(a.dtype)) for a in exported.in_avals]
            != [(tuple(x.shape), str(x.dtype)) for x in leaves]):
        raise _Damaged("takes other inputs than the call's")
    return exported


class _Damaged(Exception):
    def __init__(self, why: str, set_aside: bool = True):
        super().__init__(why)
        self.set_aside = set_aside


def _first_line(err) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}"[:200]


def _set_aside(path: Path, why: str) -> None:
    """Rename a damaged program file `*.bad` (kept to look at; never read) and note it."""
    try:
        os.replace(path, path.with_name(path.name + ".bad"))
    except OSError:
        with contextlib.suppress(OSError):
            path.unlink()
    note("damaged", f"first: {path.name}: {why}")


def _load_or_export(fn, name: str, digest: str, args, static: dict, options=None):
    """The program, ready to call on `args`: read back from its file, checked, lowered and
    compiled (the compiled code, as a rule, from the compilation cache); or, where there is
    no file or it is damaged, traced, exported and written anew. `options`: XLA's compile
    options for it (`program`)."""
    prog, read = _load(fn, name, digest, args, static, options)
    if read:
        try:
            prog.lower(*args).compile()   # a later call finds it compiled
        except Exception as err:
            return _rebuild(fn, name, digest, args, static, options, err)
    return prog


def _load(fn, name: str, digest: str, args, static: dict, options=None):
    """`(program, read)`: the program read back from its file and checked (`read` True;
    not compiled yet), or, where there is no file or it is damaged, traced, exported and
    written anew (`read` False). The exported program is the same whatever the compile
    `options`; the compilation cache keeps each set of options apart."""
    import jax

    path = _path(name, digest, ".jaxexport")
    try:
        exported = _read(path, digest, args)
        if exported is not None:
            return jax.jit(exported.call, compiler_options=options), True
    except _Damaged as err:
        if err.set_aside:
            _set_aside(path, str(err))
    exported = jax.export.export(jax.jit(functools.partial(fn, **static)))(*args)
    _write(path, exported, digest)
    return jax.jit(exported.call, compiler_options=options), False


def _rebuild(fn, name: str, digest: str, args, static: dict, options, err):
    """A program read back from its file that did not compile (`err`): the file set aside,
    the program traced, exported and written anew."""
    _set_aside(_path(name, digest, ".jaxexport"), f"does not compile: {_first_line(err)}")
    return _load(fn, name, digest, args, static, options)[0]


def _write(path: Path, exported, digest: str) -> None:
    """Write an exported program with its header, atomically (workers side by side never
    read half a file); where the folder cannot be written, the program serves this process
    only (noted)."""
    if not WRITABLE:   # the command line found the folder read-only, and said so
        return
    tmp = None
    try:
        payload = bytes(exported.serialize())
        data = (MAGIC + digest.encode() + b"\n" + hashlib.sha256(payload).hexdigest().encode()
                + b"\n" + payload)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
        tmp = None
        _remove_stale_tmp(path)
    except ImportError:  # jax.export needs flatbuffers to serialize
        pass
    except OSError as err:
        note("unwritten", f"{path.parent}: {type(err).__name__}: {err.strerror or err}")
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                Path(tmp).unlink()


def _remove_stale_tmp(path: Path) -> None:
    """Remove the temporary files of `path`'s program that writers killed half way left."""
    now = time.time()
    for tmp in path.parent.glob(f"{path.stem}*.tmp"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime > STALE_TMP:
                tmp.unlink()


@contextlib.contextmanager
def _first_use(path: Path, wait: bool = True):
    """Hold an exclusive lock on `path` (created if need be) while the block runs, and yield
    True; with `wait=False`, yield False at once where another holder has it. Where locks are
    not to be had (no `fcntl`, a folder that cannot be written), run unlocked (True). A lock
    whose holder died is free (the kernel releases `flock`s); one held longer than
    `WAIT_LIMIT` seconds is waited out: the block runs unlocked (noted)."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield True
        return
    try:
        deadline, pause = time.monotonic() + WAIT_LIMIT, 0.005
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if not wait:
                    yield False
                    return
                if time.monotonic() > deadline:
                    note("lock_wait", f"first: {path.name}, held by pid {_holder(fd)}")
                    break
                time.sleep(pause)
                pause = min(2 * pause, 0.1)
                continue
            except OSError:  # pragma: no cover (a file system without locks)
                break
            with contextlib.suppress(OSError):   # the holder's pid, for people to read
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            break
        yield True
    finally:
        os.close(fd)  # closing the file releases the lock


def _holder(fd) -> str:
    try:
        return os.pread(fd, 32, 0).decode().strip() or "?"
    except (OSError, UnicodeDecodeError):
        return "?"


def ahead(calls, spare=None) -> list:
    """Compile the programs of `calls` (`(program, args, static)` each, in the order they
    will be called) that are neither in this process nor held by another process; pass over
    the ones another process holds. Where one was passed over (this process would wait for
    it), go on in the same way with the programs of `spare()` (a callable, so that the calls
    are made only then): ones that will probably be needed later (a fold search's next
    class), compiled meanwhile rather than waiting idle.

    The programs are compiled side by side, by as many threads as this process has CPUs
    (`_compiling.threads`): XLA compiles without Python's lock, so while one program
    compiles, the next is traced, exported or read here, and two compile at once on two
    cores. The compiled code is the same as one by one. Each program's lock is held until
    every compile of the call is done.
    With `FOLDER` unset, nothing (plain `jit` compiles on the first call). **Returns:** the
    names (with digests) of the programs compiled or read here."""
    if FOLDER is None:
        return []
    done, passed = [], False
    with contextlib.ExitStack() as locks:
        jobs = []
        with _compiling.Compiler(_compiling.threads()) as compiler:
            for prog, args, static in calls:
                job = prog.start_ahead(locks, compiler, *args, **static)
                passed |= job is False
                if job:
                    jobs.append(job)
        done = [finish() for finish in jobs]   # every compile has ended here
    if passed and spare is not None:
        done += ahead(spare())
    return done


def _array(x):
    if hasattr(x, "shape") and hasattr(x, "dtype"):
        return x
    import jax.numpy as jnp

    return jnp.asarray(x)


def program(flags=lambda: (), options=None):
    """Decorate `fn(*arrays, **static)`: `jax.jit` of it, or (with `FOLDER` set)
    its exported program. Array arguments are positional pytrees of arrays; the keyword
    arguments are static (hashable, with a stable `repr`). `flags`: a callable returning the
    module settings that change what `fn` traces (part of the program's name). `options`:
    XLA's compile options for this program (`jax.jit(compiler_options=...)`), the same with
    `FOLDER` set or not, e.g. `QUICK`."""

    def wrap(fn):
        import jax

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
                                    static_argnames=key[0], compiler_options=options)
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
                prog = _load_or_export(fn, name, digest, args, static, options)
                out = prog(*args)  # compiled here, or read from the compilation cache
            _PROGRAMS[digest] = prog
            return out

        def compile_ahead(*args, **static):
            """Compile (or read back) this call's program now, unless it is in this process
            already or another process holds it. **Returns:** its name where it was
            compiled or read here, None where it is in this process already, False where
            another process holds it."""
            with contextlib.ExitStack() as locks:
                finish = start_ahead(locks, _compiling.Compiler(1), *args, **static)
                return finish() if finish else finish

        def start_ahead(locks, compiler, *args, **static):
            """`compile_ahead`, its compile handed to `compiler` (`_compiling.Compiler`) and its lock
            held in `locks` (a `contextlib.ExitStack`): None where the program is in this
            process already, False where another process holds it, else a callable to call
            once the compile has ended, which returns the program's name."""
            args, digest = named(args, static)
            if digest in _PROGRAMS or digest in compiler.started:
                return None
            if not locks.enter_context(_first_use(_path(name, digest, ".lock"), wait=False)):
                return False
            compiler.started.add(digest)
            prog, read = _load(fn, name, digest, args, static, options)
            # fills jit's own caches and the persistent one
            compiled = compiler.submit(prog.lower(*args))

            def finish():
                nonlocal prog
                try:
                    compiled.result()
                except Exception as err:
                    if not read:
                        raise
                    prog = _rebuild(fn, name, digest, args, static, options, err)
                    prog.lower(*args).compile()
                _PROGRAMS[digest] = prog
                return f"{name}-{digest}"

            return finish

        call.jitted = jitted
        call.ahead = compile_ahead
        call.start_ahead = start_ahead
        return call

    return wrap
