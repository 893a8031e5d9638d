"""JAX for the command line: XLA's flags, the persistent compilation cache, and the notes
of what the cache skipped or redid (said once per run)."""

from __future__ import annotations

import os
import sys
from pathlib import Path


# XLA's older CPU fusion emitters: the solver programs compile in about two thirds of the
# time (a first in-process pass over 22 hems, one core: 54.0 -> 33.5 s, 78.9 -> 48.5 s), and
# run as fast (its warm passes 3.07 against 2.74 s, 4.55 against 2.95 s, in the same pairs).
# The command line is compile-bound on a cold cache. The user's own setting of the flag wins.
COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"
# Python's cyclic garbage collector, made lazier in the command line's processes. Tracing
# the solver programs allocates millions of small objects; at the default threshold (700
# allocations) the collector ran some 700 times in the cold fit of one photo, 5 of them over
# every object of JAX and its libraries. At 50,000 it ran 17 times, the peak memory the same
# (docs/benchmarks.md, "the collector"). The same collections, only fewer: cycles are still
# freed.
GC_THRESHOLD = (50_000, 10, 10)


def _compile_flags():
    """Add `COMPILE_FLAG` to `XLA_FLAGS` where XLA has not started yet (it reads them once;
    worker processes inherit them), unless the user's `XLA_FLAGS` already set that flag.
    Needs no JAX: where JAX is not imported yet, XLA has not started."""
    xla_bridge = sys.modules.get("jax._src.xla_bridge")
    flags = os.environ.get("XLA_FLAGS", "")
    name = COMPILE_FLAG.split("=")[0]
    if name in flags or (xla_bridge is not None and xla_bridge.backends_are_initialized()):
        return
    os.environ["XLA_FLAGS"] = f"{flags} {COMPILE_FLAG}".strip()


def _setup_jax():
    import gc

    gc.set_threshold(*GC_THRESHOLD)   # before JAX's imports, which allocate as much
    import jax

    _compile_flags()
    jax.config.update("jax_enable_x64", True)
    # Dispatch on the CPU synchronously: a fit is thousands of small computations, and
    # handing each to a dispatch thread cost more than the computation (8 drape tests:
    # 17.0 s with asynchronous dispatch, 10.4 s without).
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    # Keep every compiled program (small ones too: each took 20-40 ms to compile again), and
    # the traced solver programs beside them (`fitkoch._traced`: no tracing on a second run).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # JAX's default turns on XLA's GPU autotuning cache in `<cache folder>/...`, and that
    # path is part of every compile option and so of every cache key: a cache folder moved
    # (or reached by another path) missed all its entries (44 of 44 compiled again on one
    # hem). It serves GPUs only; off, the keys hold no path.
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
    from .. import _traced

    _traced.watch_cache_warnings()   # JAX's per-program cache warnings: one note a run
    if not getattr(_setup_jax, "_atexit", False):  # notes no `fit` printed (other commands)
        import atexit

        atexit.register(_print_notes)
        _setup_jax._atexit = True
    own = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if own:  # the user's own persistent cache (JAX reads the variable itself)
        compiled, traced = Path(own), Path(own) / "fitkoch-traced"
    else:
        cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fitkoch"
        compiled, traced = cache / "jax", cache / "traced"
    problem = _cache_problem(compiled)
    if problem == "missing":   # no cache folder to be had: compile (and trace) every time
        jax.config.update("jax_enable_compilation_cache", False)
        _traced.FOLDER = None
        return
    jax.config.update("jax_compilation_cache_dir", str(compiled))
    if problem is not None:
        # Read-only (or not ours): read what it holds, write nothing. Without this, JAX
        # serialized every program only to warn that it could not write it.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1e9)
    traced_problem = _cache_problem(traced, say=problem is None)  # said once, not twice
    _traced.FOLDER = None if traced_problem == "missing" else traced
    _traced.WRITABLE = traced_problem is None


def _cache_problem(folder: Path, say: bool = True):
    """None where `folder` can be written (made if need be); "missing" where it neither
    is nor can be made; "read-only" where it is but cannot be written (noted, if `say`)."""
    import tempfile

    from .. import _traced

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        if say:
            _traced.note("no_cache", f"{folder}: {err.strerror or err}")
        return "missing"
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fitkoch-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        if say:
            _traced.note("read_only", f"{folder}: {err.strerror or err}")
        return "read-only"
    return None


def _print_notes(notes=None) -> None:
    """Print each kind of note once (`fitkoch._traced.note_lines`): what the run skipped or
    redid. `notes`: merged from workers; None: this process's own (taken)."""
    from .. import _traced

    notes = _traced.take_notes() if notes is None else notes
    for line in _traced.note_lines(notes):
        print(line, file=sys.stderr)
