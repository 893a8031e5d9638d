"""The rows of `fitkoch fit`, fitted in this process or by worker processes side by side
(spawned, pinned to a CPU each, ended with their parent)."""

from __future__ import annotations

import os

from .setup import _compile_flags, _print_notes, _setup_jax
from .targets import _fit_or_error


def _worker_start(cpus, parent=None):
    """A worker process: JAX set up as in the command line, the process pinned to one CPU
    of its own (taken from the queue `cpus`), and bound to die with its parent (pid
    `parent`). Unpinned, two workers on two cores ran each fit some three times slower than
    one alone (the scheduler moving their threads about); pinned, each runs as fast as one
    alone."""
    import queue

    _die_with_parent(parent)
    try:
        os.sched_setaffinity(0, {cpus.get(timeout=10)})
    except (AttributeError, OSError, queue.Empty):  # pragma: no cover (no affinity here)
        pass
    _setup_jax()


def _die_with_parent(parent) -> None:
    """End this worker when its parent `parent` dies: `kill -9` or `kill -TERM` of the
    command had left its workers (and their compiles, and the locks they held) running
    for ever, re-parented to PID 1. Linux: the kernel sends SIGKILL (`PR_SET_PDEATHSIG`);
    elsewhere a daemon thread looks every second. A parent already gone: exit now."""
    if parent is None:
        return
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:   # 1: PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError, ImportError):  # pragma: no cover (not Linux)
        import threading
        import time

        def watch():
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="fitkoch-parent-watch").start()
    if os.getppid() != parent:  # died before the above was in place
        os._exit(1)


def _fit_noted(target: str, args):
    """A worker's `_fit_or_error`, with the notes of what it skipped or redid meanwhile
    (`fitkoch._traced.take_notes`), for the parent to print once for the whole run."""
    from .. import _traced

    row = _fit_or_error(target, args)
    return row, _traced.take_notes()


def _usable_cpus() -> list:
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return list(range(os.cpu_count() or 1))


def _fit_rows(args):
    """Each target's row, in the order given: fitted here (`--jobs 1`, or a single target)
    or by `--jobs` worker processes side by side (default, and at most: one per usable
    CPU). A worker is a fresh process (spawned, pinned to a CPU of its own, ended with its
    parent) that compiles once, or loads the persistent compilation cache, and then fits
    target after target. At the end, what the run skipped or redid in its cache, once
    (`_print_notes`)."""
    cpus = _usable_cpus()
    # More workers than CPUs only share them, each compiling the same programs and holding
    # its own JAX (--jobs 8 on 2 CPUs: 2.7 times slower, 3.3 GB).
    jobs = min(args.jobs or len(cpus), len(cpus), len(args.targets))
    if jobs <= 1:
        _setup_jax()
        try:
            for target in args.targets:
                yield _fit_or_error(target, args)
        finally:
            _print_notes()
        return
    import itertools
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from .. import _traced   # imports no JAX

    _compile_flags()  # for the workers; this process itself does not import JAX
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    for i in range(jobs):
        queue.put(cpus[i % len(cpus)])
    notes = {}
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_start,
                                 initargs=(queue, os.getpid())) as pool:
            for row, worker_notes in pool.map(_fit_noted, args.targets,
                                              itertools.repeat(args)):
                _traced.merge_notes(notes, worker_notes)
                yield row
    finally:
        if notes:
            _print_notes(notes)
