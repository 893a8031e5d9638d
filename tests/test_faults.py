"""`fitkoch fit` whatever its cache holds, and whatever happens to its processes: damaged,
swapped, moved or unwritable caches, two commands on one cache, a killed command's workers,
`--jobs` beyond the CPUs.

The command runs in subprocesses (`python -m fitkoch`), each with a private cache folder
(`XDG_CACHE_HOME` in pytest's temporary folder), on small hems with the fold count given
(`--n 4`: one set of programs to compile)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from fitkoch._cli import setup as cli_setup
from fitkoch._cli import workers as cli_workers

ROOT = Path(__file__).resolve().parent.parent
HEMS = ROOT / "data_synthetic" / "hems"
A = HEMS / "open_n04_low_noise000_even.csv"
B = HEMS / "open_n04_high_noise010_uneven_rev.csv"
FIT = ["--n", "4", "--json", "--jobs", "1"]


def _env(cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR",
                                                            "XLA_FLAGS")}
    env.update(XDG_CACHE_HOME=str(cache), JAX_PLATFORMS="cpu", MPLBACKEND="Agg",
               PYTHONPATH=str(ROOT))
    return env


def _command(*args):
    return [sys.executable, "-m", "fitkoch", "fit", *map(str, args)]


def _fit(cache: Path, *targets, options=FIT, env=None, prefix=(), timeout=600):
    """Run `fitkoch fit` on `targets` (after the command `prefix`, where given): (status,
    rows, stderr)."""
    done = subprocess.run([*prefix, *_command(*targets, *options)], cwd=ROOT,
                          env=env or _env(cache), capture_output=True, text=True,
                          timeout=timeout)
    return done.returncode, _rows(done.stdout), done.stderr


def _rows(stdout: str) -> list:
    rows = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
    for row in rows:
        row.pop("seconds", None)   # the one field that differs from run to run
    return rows


def _notes(stderr: str) -> list:
    return [line for line in stderr.splitlines() if line.startswith("fitkoch: note:")]


def _clean(stderr: str) -> None:
    """Nothing on stderr but the fits' own warnings and fitkoch's notes: no traceback, no
    warning of JAX's, no error."""
    for line in stderr.splitlines():
        assert line.startswith(("fitkoch: note:", "fitkoch: ")) and "Traceback" not in line \
            and "Warning" not in line, stderr


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A and B fitted alone, from a cold cache: their rows, and the cache they left."""
    cache = tmp_path_factory.mktemp("reference")
    rc, rows, err = _fit(cache, A, B)
    assert rc == 0 and len(rows) == 2 and "error" not in rows[0], err
    _clean(err)
    assert not _notes(err), err
    return SimpleNamespace(rows=rows, cache=cache)


def _copy(cache: Path, to: Path) -> Path:
    shutil.copytree(cache / "fitkoch", to / "fitkoch")
    return to


def _listing(cache: Path, sub: str) -> set:
    return {p.name for p in (cache / "fitkoch" / sub).iterdir()}


# ------------------------------------------------------------------ the cache's files


@pytest.mark.slow
def test_a_moved_cache_is_found_as_it_was(reference, tmp_path):
    """The cache copied to another folder (moved, or another $XDG_CACHE_HOME): nothing is
    traced or compiled anew. XLA's GPU autotuning cache, which JAX turns on by default,
    had put the folder's path in every compilation-cache key: all 44 entries of a hem were
    compiled again. The traced programs' names hold no path."""
    moved = _copy(reference.cache, tmp_path)
    jax_before, traced_before = _listing(moved, "jax"), _listing(moved, "traced")
    rc, rows, err = _fit(moved, A, B)
    assert rc == 0 and rows == reference.rows, err
    assert _listing(moved, "jax") == jax_before
    assert _listing(moved, "traced") == traced_before
    assert not _notes(err), err


@pytest.mark.slow
def test_damaged_and_swapped_programs_are_rebuilt_and_said_once(reference, tmp_path):
    """One program file with a byte flipped, two swapped: each fit that needed them had
    ended in an error row (`Failed to deserialize StableHLO`, `Shape mismatch`), status 1,
    on every later run. Now they are set aside (`*.bad`) and rebuilt, the rows are right,
    stderr says so in one line, and the next run finds the cache whole."""
    cache = _copy(reference.cache, tmp_path)
    traced = cache / "fitkoch" / "traced"
    by_name = {p.name.split("-")[0]: p for p in traced.glob("*.jaxexport")}
    assert {"solve_single", "costs", "jacobians"} <= set(by_name), sorted(by_name)
    flipped = bytearray(by_name["solve_single"].read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF
    by_name["solve_single"].write_bytes(bytes(flipped))
    costs, jacobians = by_name["costs"].read_bytes(), by_name["jacobians"].read_bytes()
    by_name["costs"].write_bytes(jacobians)
    by_name["jacobians"].write_bytes(costs)

    rc, rows, err = _fit(cache, A, B)
    assert rc == 0 and rows == reference.rows, err
    _clean(err)
    notes = _notes(err)
    assert len(notes) == 1 and "3 cached programs were damaged and rebuilt" in notes[0], err
    assert len(list(traced.glob("*.bad"))) == 3
    rc, rows, err = _fit(cache, A)
    assert rc == 0 and rows == reference.rows[:1] and not _notes(err), err


@pytest.mark.slow
def test_a_full_disk_is_said_once_and_its_truncated_entries_are_replaced(reference, tmp_path):
    """Files cut short at 4 KiB (`RLIMIT_FSIZE`: writes fail as on a full disk, leaving what
    was written): the fit finishes, and stderr says once what was not kept (it had one JAX
    `UserWarning` per program). The next run finds the compilation-cache entries cut short,
    compiles them again, says so once, and writes them whole (JAX never overwrites an
    entry: they had been read, and failed, on every run)."""
    limit = 4096
    small_files = [sys.executable, "-c", "import os, resource, sys\n"
                   f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
                   "os.execv(sys.argv[1], sys.argv[1:])"]   # not preexec_fn: no fork of JAX
    rc, rows, err = _fit(tmp_path, A, prefix=small_files)
    assert rc == 0 and rows == reference.rows[:1], err
    _clean(err)
    notes = _notes(err)   # each kind once: not written (traced, compiled), maybe not read
    assert 1 <= len(notes) <= 3 and len(set(notes)) == len(notes), err
    assert sum("could not be written to the compilation cache" in n for n in notes) == 1, err
    jax_folder = tmp_path / "fitkoch" / "jax"
    cut = [p for p in jax_folder.iterdir() if p.stat().st_size == limit]
    assert cut, "nothing was cut short: the test tests nothing"

    rc, rows, err = _fit(tmp_path, A)
    assert rc == 0 and rows == reference.rows[:1], err
    _clean(err)
    assert len(_notes(err)) == 1 and "could not be read" in _notes(err)[0], err
    assert not [p for p in jax_folder.iterdir() if p.stat().st_size == limit]


@pytest.mark.slow
def test_a_cache_that_cannot_be_written_is_read_and_said_once(reference, tmp_path):
    """A cache folder that exists but cannot be written (here one of /proc's, which even
    root cannot write; a read-only mount is the same): the fit finishes, and one line says
    that nothing is kept, where JAX had warned once per program."""
    env = _env(tmp_path)
    env["JAX_COMPILATION_CACHE_DIR"] = "/proc/self/fdinfo"
    rc, rows, err = _fit(tmp_path, A, env=env)
    assert rc == 0 and rows == reference.rows[:1], err
    _clean(err)
    assert len(_notes(err)) == 1 and "cannot be written" in _notes(err)[0], err


def test_a_read_only_cache_is_read_and_not_written(tmp_path, monkeypatch):
    """`_setup_jax` on a folder that cannot be written: JAX is told not to write (it would
    serialize every program and warn), the traced programs are read and not written, and
    it is noted (once)."""
    import tempfile

    import jax

    from fitkoch import _traced

    real = tempfile.mkstemp

    def refused(*args, dir=None, **kwargs):
        if dir is not None and str(dir).startswith(str(tmp_path)):
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kwargs)

    saved = {name: getattr(jax.config, name) for name in (
        "jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_enable_xla_caches")}
    monkeypatch.setattr(tempfile, "mkstemp", refused)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.setattr(_traced, "NOTES", {})
    try:
        cli_setup._setup_jax()
        assert _traced.FOLDER == tmp_path / "fitkoch" / "traced"
        assert _traced.WRITABLE is False
        assert jax.config.jax_persistent_cache_min_compile_time_secs >= 1e9
        lines = _traced.note_lines(_traced.take_notes())
        assert len(lines) == 1 and "cannot be written" in lines[0], lines
    finally:
        _traced.WRITABLE = True
        for name, value in saved.items():
            jax.config.update(name, value)


# ---------------------------------------------------------------- processes side by side


@pytest.mark.slow
def test_two_commands_sharing_a_cache_both_finish_with_the_rows_of_each_alone(reference,
                                                                              tmp_path):
    """Two commands at once on one cold cache (each tracing, exporting and compiling the
    same programs, waiting on each other's locks): both finish, with the rows that each
    gives alone."""
    env = _env(tmp_path)
    runs = [subprocess.Popen(_command(A, B, *FIT), cwd=ROOT, env=env, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for _ in range(2)]
    for run in runs:
        out, err = run.communicate(timeout=600)
        assert run.returncode == 0 and _rows(out) == reference.rows, err
        _clean(err)


def _stat(pid: int):
    """(state, parent pid) of process `pid`, or None where it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1])


def _children(pid: int) -> dict:
    """The live children of `pid`: {pid: command line}."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat is not None and stat[1] == pid and stat[0] != "Z":
                try:
                    found[int(entry.name)] = (entry / "cmdline").read_bytes().replace(
                        b"\0", b" ").decode(errors="replace")
                except OSError:
                    pass
    return found


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] != "Z"


def _every_cpu(command: list) -> list:
    """`command`, started on every CPU of the machine (a small Python that sets its affinity
    and becomes the command: no `preexec_fn`, which would fork this JAX process)."""
    return [sys.executable, "-c", "import os, sys; "
            "os.sched_setaffinity(0, range(os.cpu_count())); os.execv(sys.argv[1], sys.argv[1:])",
            *command]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux's /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_workers_of_a_killed_command_die_with_it(tmp_path, sig):
    """`kill -9` or `kill -TERM` of a `--jobs 2` command had left its two workers (and the
    resource tracker) running for ever, re-parented to PID 1: now they end with it."""
    if (os.cpu_count() or 1) < 2 or not hasattr(os, "sched_setaffinity"):
        pytest.skip("needs two CPUs for two workers")
    # Under pytest-xdist this process is pinned to one CPU, and --jobs is capped at the
    # usable CPUs: the command gets every CPU of the machine, so that it starts two workers.
    parent = subprocess.Popen(_every_cpu(_command(A, B, "--n", "4", "--json", "--jobs", "2")),
                              cwd=ROOT, env=_env(tmp_path), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    left = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            left = _children(parent.pid)
            if sum("spawn_main" in cmd for cmd in left.values()) == 2:
                break
            assert parent.poll() is None, "the command ended before its workers started"
            time.sleep(0.1)
        workers = [pid for pid, cmd in left.items() if "spawn_main" in cmd]
        assert len(workers) == 2, left
        time.sleep(2.0)   # the workers are importing JAX, or compiling, by now
        os.kill(parent.pid, sig)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(pid) for pid in left):
            time.sleep(0.1)
        assert not [pid for pid in left if _alive(pid)], {p: left[p] for p in left
                                                          if _alive(p)}
    finally:
        for pid in left:   # only what this test started, by pid
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait(10)


# ------------------------------------------------------------------------------ --jobs


class _Pool:
    """A stand-in for `ProcessPoolExecutor` that records its workers and maps in place."""

    made = []

    def __init__(self, max_workers, **kwargs):
        self.made.append(max_workers)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, *iterables):
        return map(fn, *iterables)


@pytest.mark.parametrize("jobs, cpus, targets, workers", [
    (8, [0, 1], 5, 2), (None, [0, 1, 2], 5, 3), (2, [0, 1, 2, 3], 5, 2), (8, [0, 1], 1, 0),
    (8, [3], 5, 0)])
def test_jobs_are_at_most_one_per_usable_cpu(monkeypatch, jobs, cpus, targets, workers):
    """`--jobs 8` on 2 CPUs had started 8 workers (2.7 times slower than 2, and 3.3 GB):
    at most one per usable CPU, and one CPU, or one target, fits in this process (0)."""
    import concurrent.futures
    import multiprocessing
    import queue

    _Pool.made = []
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _Pool)
    monkeypatch.setattr(multiprocessing, "get_context",
                        lambda method: SimpleNamespace(Queue=queue.SimpleQueue))
    monkeypatch.setattr(cli_workers, "_usable_cpus", lambda: cpus)
    monkeypatch.setattr(cli_workers, "_setup_jax", lambda: None)
    monkeypatch.setattr(cli_workers, "_fit_or_error", lambda target, args: dict(file=target))
    args = SimpleNamespace(jobs=jobs, targets=[f"t{i}.csv" for i in range(targets)])
    rows = list(cli_workers._fit_rows(args))
    assert [r["file"] for r in rows] == args.targets
    assert _Pool.made == ([workers] if workers else [])


