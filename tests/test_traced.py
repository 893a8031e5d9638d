"""Traced programs kept across processes (`fitkoch._traced`): exported once, read back
without tracing, named by everything that shapes them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _traced

TRACES = []


@_traced.program()
def _scaled_sum(tree, *, power: int):
    TRACES.append(power)  # runs only while JAX traces the function
    return {"s": jnp.sum(tree["x"] ** power) * tree["w"], "x": tree["x"] * 2}


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(_traced, "FOLDER", tmp_path)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    TRACES.clear()
    return tmp_path


def _args(n=5):
    return {"x": np.linspace(0.0, 1.0, n), "w": np.float64(3.0)}


def test_exported_once_then_read_back_without_tracing(folder, monkeypatch):
    want = _scaled_sum.jitted(_args(), power=3)
    got = _scaled_sum(_args(), power=3)
    assert len(TRACES) == 2          # the plain jit, then the export
    files = list(folder.glob("scaled_sum-*.jaxexport"))
    assert len(files) == 1
    np.testing.assert_allclose(got["s"], want["s"], rtol=1e-15)
    np.testing.assert_allclose(got["x"], want["x"], rtol=1e-15)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})   # a fresh process: only the file is left
    again = _scaled_sum(_args(), power=3)
    assert len(TRACES) == 2          # read back, not traced
    np.testing.assert_allclose(again["s"], want["s"], rtol=1e-15)


def test_static_arguments_and_shapes_name_their_own_programs(folder):
    _scaled_sum(_args(), power=2)
    _scaled_sum(_args(), power=3)
    _scaled_sum(_args(7), power=3)
    _scaled_sum(_args(7), power=3)   # the same again: this process's program
    assert TRACES == [2, 3, 3]
    assert len(list(folder.glob("scaled_sum-*.jaxexport"))) == 3


def test_an_unreadable_file_is_traced_again_and_rewritten(folder, monkeypatch):
    _scaled_sum(_args(), power=2)
    (path,) = folder.glob("scaled_sum-*.jaxexport")
    path.write_bytes(b"not a program")
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    out = _scaled_sum(_args(), power=2)
    assert TRACES == [2, 2]
    assert float(out["s"]) == pytest.approx(3.0 * np.sum(np.linspace(0, 1, 5) ** 2))
    assert path.read_bytes() != b"not a program"
    assert not list(folder.glob("*.tmp"))


def test_an_unwritable_folder_still_runs(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setattr(_traced, "FOLDER", blocker / "sub")   # cannot be created
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    out = _scaled_sum(_args(), power=1)
    assert float(out["s"]) == pytest.approx(3.0 * 2.5)


def test_a_fit_through_exported_programs_is_the_plain_fit(folder):
    p = fk.KochParams(n=4, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.0, f=0.1)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=200).points)
    pts = pts + np.random.default_rng(3).normal(scale=0.05, size=pts.shape)
    _traced.FOLDER = None
    plain = fk.fit_hem(pts, n=4, fabric=150.0)
    assert not list(folder.iterdir())
    _traced.FOLDER = folder
    exported = fk.fit_hem(pts, n=4, fabric=150.0)
    assert list(folder.glob("solve_single-*.jaxexport"))
    assert (exported.n, exported.steps) == (plain.n, plain.steps)
    for name in ("h", "e1", "k", "f", "rms"):
        assert getattr(exported, name) == pytest.approx(getattr(plain, name), rel=1e-9, abs=1e-12)
    assert exported.stderr == pytest.approx(plain.stderr, rel=1e-6)


SETTING = {"scale": 1.0}


@_traced.program(flags=lambda: (SETTING["scale"],))
def _scaled_by_setting(x, *, shift: float):
    TRACES.append(shift)
    return x * SETTING["scale"] + shift


def test_plain_programs_retrace_for_a_changed_setting_only(monkeypatch):
    """Without `FOLDER` a program is `jax.jit` of the function: the same call is traced once,
    a new static value or a changed module setting (its `flags`) traces anew."""
    monkeypatch.setattr(_traced, "FOLDER", None)
    TRACES.clear()
    x = np.arange(3.0)
    np.testing.assert_array_equal(_scaled_by_setting(x, shift=1.0), x + 1)
    np.testing.assert_array_equal(_scaled_by_setting(x, shift=1.0), x + 1)
    assert TRACES == [1.0]
    _scaled_by_setting(x, shift=2.0)
    assert TRACES == [1.0, 2.0]
    monkeypatch.setitem(SETTING, "scale", 3.0)
    np.testing.assert_array_equal(_scaled_by_setting(x, shift=1.0), 3 * x + 1)
    assert TRACES == [1.0, 2.0, 1.0]


def test_a_first_use_waits_while_another_holds_its_lock(tmp_path):
    """Two holders of a program's lock (here two threads; in the command line two worker
    processes) take turns: the second enters only when the first has left."""
    import threading

    path = tmp_path / "program.lock"
    held, release, entered = threading.Event(), threading.Event(), threading.Event()

    def first():
        with _traced._first_use(path):
            held.set()
            release.wait(10)

    def second():
        with _traced._first_use(path):
            entered.set()

    t1 = threading.Thread(target=first)
    t1.start()
    assert held.wait(10)
    t2 = threading.Thread(target=second)
    t2.start()
    assert not entered.wait(0.3)     # blocked while the first holds the lock
    release.set()
    t1.join(10)
    t2.join(10)
    assert entered.is_set()


def test_a_program_s_first_use_takes_its_lock_file(folder):
    _scaled_sum(_args(), power=2)
    (export,) = folder.glob("scaled_sum-*.jaxexport")
    assert export.with_suffix(".lock").is_file()


def test_ahead_compiles_what_is_free_and_passes_over_what_another_holds(folder):
    """`ahead` compiles a program nobody holds (traced once, nothing run, later calls find
    it), and passes over one whose lock another holder has; without `FOLDER`, nothing."""
    free, held = (_args(5), {"power": 2}), (_args(6), {"power": 3})
    _scaled_sum(*held[:1], **held[1])     # leaves the held program's lock file
    (lock,) = folder.glob("scaled_sum-*.lock")
    _traced._PROGRAMS.clear()             # a fresh process
    TRACES.clear()
    with _traced._first_use(lock):        # another process is compiling it
        with _traced._first_use(lock, wait=False) as mine:
            assert not mine
        done = _traced.ahead([(_scaled_sum, free[:1], free[1]),
                              (_scaled_sum, held[:1], held[1])])
    assert len(done) == 1 and done[0].startswith("scaled_sum-")
    assert TRACES == [2]                  # the free one traced for its export, nothing run
    assert _traced.ahead([(_scaled_sum, free[:1], free[1])]) == []   # in this process now
    out = _scaled_sum(*free[:1], **free[1])
    assert TRACES == [2]
    assert float(out["s"]) == pytest.approx(3.0 * np.sum(np.linspace(0, 1, 5) ** 2))
    _traced.FOLDER = None
    assert _traced.ahead([(_scaled_sum, free[:1], free[1])]) == []


def test_ahead_compiles_spare_programs_only_where_it_would_wait(folder):
    """`spare` is compiled where a call was passed over (another process holds it), and
    not where every call was free: a lone process compiles only what it calls."""
    held, wanted, spare = ((_args(m), {"power": 2}) for m in (7, 8, 9))
    _scaled_sum(*held[:1], **held[1])
    (lock,) = folder.glob("scaled_sum-*.lock")
    _traced._PROGRAMS.clear()
    exports = lambda: len(list(folder.glob("scaled_sum-*.jaxexport")))  # noqa: E731
    done = _traced.ahead([(_scaled_sum, wanted[:1], wanted[1])],
                         spare=lambda: [(_scaled_sum, spare[:1], spare[1])])
    assert len(done) == 1 and exports() == 2    # nothing held: the spare one is left
    _traced._PROGRAMS.clear()
    with _traced._first_use(lock):              # another process is compiling `held`
        passed = _traced.ahead([(_scaled_sum, held[:1], held[1])],
                               spare=lambda: [(_scaled_sum, spare[:1], spare[1])])
    assert len(passed) == 1 and passed[0] not in done and exports() == 3


class _Recording(dict):
    """`_PROGRAMS` that records the digests the calls look up."""

    def __init__(self):
        super().__init__()
        self.looked_up = []

    def get(self, key, default=None):
        self.looked_up.append(key)
        return super().get(key, default)


@pytest.mark.parametrize("closed", [False, True])
def test_a_fit_compiles_ahead_exactly_the_programs_it_calls(folder, monkeypatch, closed):
    """The calls handed to `ahead` are the fit's own (a drifted list would compile programs
    nobody calls, and leave the called ones to be compiled late): in a fresh folder, every
    program of a fold search and a full fit is compiled ahead, none on its call, and each
    compiled ahead is called."""
    programs = _Recording()
    monkeypatch.setattr(_traced, "_PROGRAMS", programs)
    late = []
    first_use = _traced._first_use

    def recording(path, wait=True):
        if wait:
            late.append(path.stem)
        return first_use(path, wait)

    monkeypatch.setattr(_traced, "_first_use", recording)
    if closed:
        t = np.linspace(0, 2 * np.pi, 240, endpoint=False)
        r = 20 + 1.5 * np.cos(6 * t)
        # The node rule: its first try's programs are compiled with the search's.
        result = fk.fit_closed(np.c_[r * np.cos(t), r * np.sin(t)], n_range=(4, 10),
                                 fabric=150.0, max_steps=20, count="nodes")
    else:
        p = fk.KochParams(n=5, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.0, f=0.1)
        pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=200).points)
        result = fk.fit_hem(pts, n_range=(4, 10), fabric=150.0, max_steps=20)
    assert np.isfinite(result.h)
    assert late == []
    names = {f.stem.split("-")[0] for f in folder.glob("*.jaxexport")}
    assert names == {"costs", "solve_batch", "solve_single", "jacobians"}
    assert set(programs) == set(programs.looked_up)


# ---------------------------------------------------------------- a damaged cache


@pytest.fixture
def notes(monkeypatch):
    """This process's notes (`_traced.NOTES`), empty at the start of the test."""
    fresh = {}
    monkeypatch.setattr(_traced, "NOTES", fresh)
    return fresh


def _damaged(data: bytes, how: str) -> bytes:
    if how == "flipped":   # one byte of the serialized program, past the header
        b = bytearray(data)
        b[len(b) // 2] ^= 0x01
        return bytes(b)
    if how == "truncated":
        return data[: len(data) // 2]
    if how == "empty":
        return b""
    return b"\x00garbage" * 50


@pytest.mark.parametrize("how", ["flipped", "truncated", "empty", "garbage"])
def test_a_damaged_program_file_is_set_aside_and_rebuilt(folder, monkeypatch, notes, how):
    """A program file with a flipped byte had ended every later fit in `INVALID_ARGUMENT:
    Failed to deserialize StableHLO`. Now its checksum says it is damaged: it is renamed
    `*.bad`, the program traced anew and written again, the result right, and it is noted
    (once); a later process reads the rebuilt file."""
    want = _scaled_sum.jitted(_args(), power=2)
    _scaled_sum(_args(), power=2)
    (path,) = folder.glob("scaled_sum-*.jaxexport")
    damaged = _damaged(path.read_bytes(), how)
    path.write_bytes(damaged)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})   # a later process
    got = _scaled_sum(_args(), power=2)
    np.testing.assert_allclose(got["s"], want["s"], rtol=1e-15)
    np.testing.assert_allclose(got["x"], want["x"], rtol=1e-15)
    assert path.with_name(path.name + ".bad").read_bytes() == damaged
    rebuilt = path.read_bytes()
    assert rebuilt.startswith(_traced.MAGIC) and rebuilt != damaged
    assert notes["damaged"][0] == 1
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    _scaled_sum(_args(), power=2)
    assert notes["damaged"][0] == 1 and path.read_bytes() == rebuilt   # read back as it is


def test_swapped_program_files_are_known_and_rebuilt(folder, monkeypatch, notes):
    """Two program files swapped (each name holding the other's program) had ended every
    later fit in `Shape mismatch for args[0]`: the header names its program, so each is
    known for another's, set aside and rebuilt."""
    _scaled_sum(_args(5), power=2)
    _scaled_sum(_args(7), power=2)
    a, b = sorted(folder.glob("scaled_sum-*.jaxexport"))
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    for n in (5, 7):
        out = _scaled_sum(_args(n), power=2)
        assert float(out["s"]) == pytest.approx(3.0 * np.sum(np.linspace(0, 1, n) ** 2))
        assert out["x"].shape == (n,)
    assert notes["damaged"][0] == 2 and "holds another program" in notes["damaged"][1]
    assert len(list(folder.glob("*.bad"))) == 2


def test_a_program_file_for_other_inputs_is_rebuilt(folder, monkeypatch, notes):
    """A whole, well-formed file under the right name whose program takes other inputs
    (shapes) than the call's: its input signature is checked before it is used."""
    _scaled_sum(_args(5), power=2)
    (p5,) = folder.glob("scaled_sum-*.jaxexport")
    _scaled_sum(_args(7), power=2)
    (p7,) = set(folder.glob("scaled_sum-*.jaxexport")) - {p5}
    head = len(_traced.MAGIC) + 33 + 65
    payload = p5.read_bytes()[head:]
    digest7 = p7.stem.split("-", 1)[1]
    import hashlib

    p7.write_bytes(_traced.MAGIC + digest7.encode() + b"\n"
                   + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    out = _scaled_sum(_args(7), power=2)
    assert out["x"].shape == (7,)
    assert "takes other inputs" in notes["damaged"][1]


def test_a_half_written_program_is_never_read_and_left_overs_are_removed(folder, monkeypatch,
                                                                        notes):
    """A writer killed half way leaves its temporary file (never read: readers read the
    final name only, which `os.replace` fills at once); an old one is removed by the next
    write of that program, another writer's recent one is left. A final file that holds half
    a program (a writer without the rename, a disk that lost its tail) is rebuilt."""
    import os
    import time

    _scaled_sum(_args(), power=2)
    (path,) = folder.glob("scaled_sum-*.jaxexport")
    data = path.read_bytes()
    old, recent = folder / f"{path.stem}abc.tmp", folder / f"{path.stem}def.tmp"
    for tmp in (old, recent):
        tmp.write_bytes(data[: len(data) // 3])
    os.utime(old, (time.time() - 3600,) * 2)
    path.write_bytes(data[: len(data) // 2])
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    out = _scaled_sum(_args(), power=2)
    assert float(out["s"]) == pytest.approx(3.0 * np.sum(np.linspace(0, 1, 5) ** 2))
    assert notes["damaged"][0] == 1
    assert len(path.read_bytes()) > len(data) // 2       # whole again
    assert not old.exists() and recent.exists()


def test_a_lock_left_by_a_killed_process_does_not_block(tmp_path):
    """A process killed (`kill -9`) while it held a program's lock leaves the lock file,
    with its pid in it: the kernel released the lock itself, so the next first use takes it
    at once (and writes its own pid)."""
    import os
    import subprocess
    import sys
    import time

    path = tmp_path / "program.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time\n"
         "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\n"
         "os.write(fd, str(os.getpid()).encode())\n"
         "print('held', flush=True)\n"
         "time.sleep(120)\n", str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with _traced._first_use(path, wait=False) as mine:
            assert not mine                          # held while its holder lives
    finally:
        holder.kill()
        holder.wait(10)
    assert path.read_text().strip() == str(holder.pid)   # left behind by the dead
    start = time.monotonic()
    with _traced._first_use(path) as mine:
        assert mine
        assert path.read_text().strip() == str(os.getpid())
    assert time.monotonic() - start < 1.0


def test_a_holder_that_makes_no_progress_is_waited_out(tmp_path, monkeypatch, notes):
    """A holder alive but stuck (stopped, hung) is waited for `WAIT_LIMIT` seconds, then
    the waiter goes on without the lock (and notes it)."""
    import threading
    import time

    monkeypatch.setattr(_traced, "WAIT_LIMIT", 0.3)
    path = tmp_path / "program.lock"
    held, release = threading.Event(), threading.Event()

    def stuck():
        with _traced._first_use(path):
            held.set()
            release.wait(20)

    t = threading.Thread(target=stuck)
    t.start()
    try:
        assert held.wait(10)
        start = time.monotonic()
        with _traced._first_use(path) as mine:
            assert mine
        assert 0.3 <= time.monotonic() - start < 5
        assert notes["lock_wait"][0] == 1
    finally:
        release.set()
        t.join(10)


def test_jax_cache_warnings_become_one_note(notes):
    """JAX warns once per program that it could not write (or read) its compilation-cache
    entry (a read-only folder, a full disk): counted as notes, not shown; other warnings
    are shown as before."""
    import warnings

    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        _traced.watch_cache_warnings()
        for i in range(3):
            warnings.warn(f"Error writing persistent compilation cache entry for 'jit_f{i}': "
                          "OSError: [Errno 28] No space left on device")
        warnings.warn("Error reading persistent compilation cache entry for 'jit_g': "
                      "error: Error -5 while decompressing data")
        warnings.warn("something else")
    assert [str(w.message) for w in shown] == ["something else"]
    assert notes["cache_write"][0] == 3 and "No space left" in notes["cache_write"][1]
    assert notes["cache_read"][0] == 1
    lines = _traced.note_lines(notes)
    assert len(lines) == 2 and all(line.startswith("fitkoch: note: ") for line in lines)
    assert lines[0].startswith("fitkoch: note: 3 compiled programs could not be written")
    assert lines[1].startswith("fitkoch: note: 1 compilation cache entry could not be read")


def test_notes_of_workers_merge_into_one_line_each():
    merged = _traced.merge_notes({}, {"damaged": [1, "first: a"]})
    _traced.merge_notes(merged, {"damaged": [2, "first: b"], "read_only": [1, "/c: EROFS"]})
    assert merged == {"damaged": [3, "first: a"], "read_only": [1, "/c: EROFS"]}
    lines = _traced.note_lines(merged)
    assert lines == ["fitkoch: note: 3 cached programs were damaged and rebuilt (set aside as "
                     "*.bad; first: a)",
                     "fitkoch: note: the cache cannot be written (/c: EROFS): programs are "
                     "read from it, new ones are not kept"]


def test_the_fingerprint_covers_subpackages():
    """`fitkoch._fit` is a subpackage: its sources change the programs' names too (a glob
    of the package's own folder had missed them, and stale programs would have been read)."""
    from pathlib import Path

    package = Path(_traced.__file__).parent
    inner = sorted(p for p in package.rglob("*.py") if p.parent != package)
    assert inner, "no subpackage to check"
    _traced._fingerprint.cache_clear()
    try:
        before = _traced._fingerprint()
        real = Path.read_bytes
        target = inner[0]

        def read_bytes(self):
            data = real(self)
            return data + b"# changed\n" if self == target else data

        import unittest.mock

        with unittest.mock.patch.object(Path, "read_bytes", read_bytes):
            _traced._fingerprint.cache_clear()
            assert _traced._fingerprint() != before
    finally:
        _traced._fingerprint.cache_clear()
