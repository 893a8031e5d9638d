"""Traced programs kept across processes (`fitkoch._traced`): exported once, read back
without tracing, named by everything that shapes them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _fit, _traced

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
    plain = _fit.fit_hem(pts, n=4, fabric=150.0)
    assert not list(folder.iterdir())
    _traced.FOLDER = folder
    exported = _fit.fit_hem(pts, n=4, fabric=150.0)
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
        result = _fit.fit_closed(np.c_[r * np.cos(t), r * np.sin(t)], n_range=(4, 10),
                                 fabric=150.0, max_steps=20)
    else:
        p = fk.KochParams(n=5, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.0, f=0.1)
        pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=200).points)
        result = _fit.fit_hem(pts, n_range=(4, 10), fabric=150.0, max_steps=20)
    assert np.isfinite(result.h)
    assert late == []
    names = {f.stem.split("-")[0] for f in folder.glob("*.jaxexport")}
    assert names == {"costs", "solve_batch", "solve_single", "jacobians"}
    assert set(programs) == set(programs.looked_up)
