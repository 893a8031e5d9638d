"""Shared set-up of the fitkoch test suite.

JAX is configured before anything imports fitkoch: float64 everywhere (the oracles are compared
to 1e-10 and tighter) and strict dtype promotion, so that an implicit float32/float64 mix in the
library is an error rather than a silent up-cast; synchronous CPU dispatch, as the command
line has it (the fits' many small computations run faster).

Compiles dominate the run time, so the fixtures below fix a few shapes (fold counts, sample
counts, surface grids) that the test modules share.
"""

import os


def _pin_xdist_worker():
    """Under pytest-xdist, pin worker `gwN` to one CPU of its own (N modulo the usable CPUs),
    before JAX starts its threads: unpinned, two JAX processes on two cores each run some
    three times slower than one alone (the CLI's `--jobs` workers are pinned for the same
    reason). Notebook kernels started by nbval inherit the worker's CPU."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if not worker.startswith("gw") or not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[int(worker[2:]) % len(cpus)]})


_pin_xdist_worker()
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_cpu_enable_async_dispatch", False)  # as the CLI: faster small solves

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import fitkoch as fk  # noqa: E402

from _cases import GRID  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """The notebooks' cells (nbval) count as slow: `./dev test -m "not slow"`, the quick
    loop, runs the tests of tests/ that take seconds, not the notebooks (minutes each)."""
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def key():
    return jax.random.key(0)


@pytest.fixture(scope="session")
def curtain_params():
    return fk.CurtainParams(**GRID)


@pytest.fixture(scope="session")
def curtain_mesh(curtain_params):
    return fk.curtain(curtain_params, key=jax.random.key(1))


@pytest.fixture(scope="session")
def skirt_params():
    return fk.SkirtParams(**GRID)


@pytest.fixture(scope="session")
def skirt_mesh(skirt_params):
    return fk.skirt(skirt_params)


@pytest.fixture(scope="session")
def form_mesh():
    return fk.dress_form(rows=16, cols=16)


@pytest.fixture
def rng():
    return np.random.default_rng(20240601)


@pytest.fixture(autouse=True)
def _traced_folder_restored():
    """The command line's `main` sets `fitkoch._traced.FOLDER` (exported programs); a test
    that runs it in this process leaves the library as it found it."""
    from fitkoch import _traced

    folder = _traced.FOLDER
    yield
    _traced.FOLDER = folder
