"""Compiling for the command line (`fitkoch._traced`): programs compiled side by side on
threads (`Compiler`, `threads`), and JAX's compilation-cache warnings counted as the run's
notes (`watch_cache_warnings`), its unreadable entries removed so that they are written anew.
JAX is imported where it is used (the command line's parent process never imports it)."""

from __future__ import annotations

import contextlib
import functools
import os
import warnings
from pathlib import Path


_JAX_CACHE_WARNINGS = (("Error writing persistent compilation cache entry", "cache_write"),
                       ("Error reading persistent compilation cache entry", "cache_read"))


def watch_cache_warnings() -> None:
    """Count JAX's warnings of compilation-cache entries it could not write or read (one
    per program: a read-only folder or a full disk filled stderr with them) as notes
    instead of printing them. Other warnings are shown as before."""
    shown = warnings.showwarning
    if getattr(shown, "_fitkoch", False):
        return

    def showwarning(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        for start, kind in _JAX_CACHE_WARNINGS:
            if text.startswith(start):
                import jax

                from . import _traced

                # "Error writing ... entry for 'jit_f': OSError: [Errno 28] No space left"
                reason = text.split("': ", 1)[-1] if "': " in text else text
                _traced.note(kind, f"{jax.config.jax_compilation_cache_dir}: {reason}")
                return
        shown(message, category, filename, lineno, file, line)

    showwarning._fitkoch = True
    warnings.showwarning = showwarning
    _drop_unreadable_entries()


def _drop_unreadable_entries() -> None:
    """Remove a compilation-cache entry that JAX cannot read (a file truncated by a full
    disk or a killed writer): JAX compiles the program again but never overwrites an entry
    that exists, so it warned and compiled again on every run. Removed, the entry is
    written anew by that compile. (Wraps a private function of JAX; where JAX has changed,
    nothing is wrapped and such entries are only noted.)"""
    try:
        from jax._src import compilation_cache, lru_cache

        get, suffix = compilation_cache.get_executable_and_time, lru_cache._CACHE_SUFFIX
    except (ImportError, AttributeError):  # pragma: no cover (another JAX)
        return
    if getattr(get, "_fitkoch", False):
        return

    @functools.wraps(get)
    def checked(cache_key, *args, **kwargs):
        try:
            return get(cache_key, *args, **kwargs)
        except Exception:
            import jax

            folder = jax.config.jax_compilation_cache_dir
            if folder and isinstance(cache_key, str) and "/" not in cache_key:
                with contextlib.suppress(OSError):
                    (Path(folder) / f"{cache_key}{suffix}").unlink()
            raise

    checked._fitkoch = True
    compilation_cache.get_executable_and_time = checked


def threads() -> int:
    """How many programs `_traced.ahead` compiles at once: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (no affinity on this platform)
        return max(1, os.cpu_count() or 1)


class Compiler:
    """Compiles lowered programs on `threads` threads (`submit(lowered)`, a future of the
    compiled program); with one thread, at once in the caller's. Leaving the block waits
    for every compile."""

    def __init__(self, threads: int):
        self.threads, self.pool = threads, None
        self.started = set()   # the digests of the programs handed to it

    def __enter__(self):
        if self.threads > 1:
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(self.threads, thread_name_prefix="fitkoch-compile")
        return self

    def __exit__(self, *exc):
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=exc[0] is not None)
        return False

    def submit(self, lowered):
        from concurrent.futures import Future

        if self.pool is not None:
            return self.pool.submit(lowered.compile)
        future = Future()
        try:
            future.set_result(lowered.compile())
        except Exception as err:
            future.set_exception(err)
        return future
