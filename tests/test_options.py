"""`fitkoch.FitOptions`: the fits' switches travel as a static part of each problem into the
traced programs (two options, two programs), and no module setting is read while tracing."""

import jax
import numpy as np
import optimistix as optx
import pytest

import fitkoch as fk
from fitkoch import _fit, _traced
from fitkoch._fit import batch, fits, lm, residuals, starts
from fitkoch._fit.coords import _Spec


def test_defaults_equality_and_checks():
    o = fk.FitOptions()
    assert (o.across, o.normal_lm, o.lm_trust, o.tol, o.structured_jacobian) == (
        True, True, (0.75, 10.0), (1e-6, 1e-6), True)
    assert fk.FitOptions is _fit.FitOptions
    # Equal options are one program: compared and hashed by value, numbers made floats.
    same = fk.FitOptions(lm_trust=[0.75, 10], tol=(1e-6, 1e-6))
    assert same == o and hash(same) == hash(o) and same.lm_trust == (0.75, 10.0)
    assert fk.FitOptions(across=False) != o
    with pytest.raises(AttributeError):
        o.across = False   # frozen
    for bad in (dict(across=1), dict(normal_lm="yes"), dict(structured_jacobian=0),
                dict(lm_trust=(1.5, 10.0)),
                dict(lm_trust=(0.5,)), dict(tol=(-1.0, 1e-6)), dict(tol="tight")):
        with pytest.raises(fk.ParameterError, match="FitOptions"):
            fk.FitOptions(**bad)
    with pytest.raises(fk.ParameterError, match="options"):
        fk.fit_hem(np.c_[np.linspace(0, 10, 20), np.sin(np.linspace(0, 10, 20))], n=2,
                   options={"across": False})


def test_no_switch_is_a_module_setting():
    """The switches are fields of `FitOptions` only: no module of the subpackage holds them."""
    import importlib

    for name in _fit._PIPELINE:
        module = importlib.import_module(f"fitkoch._fit.{name}")
        for switch in ("ACROSS", "NORMAL_LM", "LM_TRUST", "TOL", "_switches"):
            assert not hasattr(module, switch), (name, switch)


def test_the_solver_follows_its_options():
    ours = lm._solver("lm", fk.FitOptions())
    assert isinstance(ours, lm._NormalLevenbergMarquardt)
    assert (ours.high_cutoff, ours.high_constant) == (0.75, 10.0)
    assert (ours.rtol, ours.atol) == (1e-6, 1e-6)
    # Without `lm_trust`, and where it does not reach, optimistix's own trust region.
    region = optx.ClassicalTrustRegion()
    default = lm._solver("lm", fk.FitOptions(lm_trust=None))
    assert ((default.high_cutoff, default.high_constant)
            == (region.high_cutoff, region.high_constant))
    assert (lm.LOW_CUTOFF, lm.LOW_CONSTANT) == (region.low_cutoff, region.low_constant)
    plain = lm._solver("lm", fk.FitOptions(normal_lm=False, lm_trust=None, tol=(1e-8, 1e-9)))
    assert isinstance(plain.descent, optx.DampedNewtonDescent)
    default = optx.ClassicalTrustRegion()
    assert ((plain.search.high_cutoff, plain.search.high_constant)
            == (default.high_cutoff, default.high_constant))
    assert (plain.rtol, plain.atol) == (1e-8, 1e-9)


@pytest.fixture(scope="module")
def hem():
    p = fk.KochParams(n=4, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.0, f=0.1)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(2), points=200).points)
    return pts + np.random.default_rng(3).normal(scale=0.05, size=pts.shape)


def test_two_options_trace_two_programs_and_the_same_options_one(hem, monkeypatch):
    """The start costs of a grid (`batch._costs`) under one options object are traced once;
    other options trace anew (the same costs: `across` changes the Jacobian, not the cost);
    with `_traced.FOLDER` set, each gets a program file of its own."""
    target = fk.prepare_target(hem)
    spec = _Spec(capacity=8, samples=64, loss="chamfer", fabric_free=False, turns=0,
                 polyline=True)
    grid = starts._grid(target, spec, [4], 150.0, 0.05)
    traced = []
    real = residuals._residuals

    def counting(*args, **kwargs):   # runs only while JAX traces
        traced.append(args[2].options)
        return real(*args, **kwargs)

    monkeypatch.setattr(batch, "_residuals", counting)

    def costs(spec):
        return batch._start_costs(grid.thetas, grid.per, grid.bases, grid.shared, spec)

    first = costs(spec)
    costs(spec._replace(options=fk.FitOptions()))      # equal options: no new trace
    assert traced == [fk.FitOptions()]
    plain = costs(spec._replace(options=fk.FitOptions(across=False)))
    assert traced == [fk.FitOptions(), fk.FitOptions(across=False)]
    np.testing.assert_allclose(plain, first, rtol=1e-12)


def test_options_name_their_own_exported_programs(hem, tmp_path, monkeypatch):
    """Exported programs (`_traced`, the command line's cache) of fits under other options
    have other names; equal options find the same programs."""
    monkeypatch.setattr(_traced, "FOLDER", tmp_path)
    monkeypatch.setattr(_traced, "_PROGRAMS", {})
    default = fk.fit_hem(hem, n=4, fabric=150.0)
    files = {f.name for f in tmp_path.glob("*.jaxexport")}
    assert any(f.startswith("solve_single-") for f in files)
    again = fk.fit_hem(hem, n=4, fabric=150.0, options=fk.FitOptions())
    assert {f.name for f in tmp_path.glob("*.jaxexport")} == files
    assert (again.h, again.steps) == (default.h, default.steps)
    other = fk.fit_hem(hem, n=4, fabric=150.0, options=fk.FitOptions(lm_trust=None))
    new = {f.name for f in tmp_path.glob("*.jaxexport")} - files
    assert {f.split("-")[0] for f in new} >= {"solve_single", "jacobians"}
    assert other.h == pytest.approx(default.h, abs=1e-3)


def test_the_program_names_cover_the_subpackage_s_sources(monkeypatch):
    """A changed `fitkoch/_fit/*.py` renames every exported program (`_traced._fingerprint`
    digests the subpackage's sources too), so a stale program is never read back."""
    from pathlib import Path

    digest = _traced._fingerprint.__wrapped__   # uncached: this process's names stay
    before = digest()
    real = Path.read_bytes

    def edited(path):
        text = real(path)
        return text + b"# edited" if path.name == "lm.py" and path.parent.name == "_fit" else text

    monkeypatch.setattr(Path, "read_bytes", edited)
    assert digest() != before


def test_fold_search_and_the_fits_pass_their_options_on(hem, monkeypatch):
    """`fold_search` and `fit_hem` solve every problem with their options; `fit_closed`
    hands its options to the staged fit."""
    seen = set()
    real = batch._solve_call

    def recording(thetas, per, shared, spec, max_steps):
        seen.add(spec.options)
        return real(thetas, per, shared, spec, max_steps)

    monkeypatch.setattr(batch, "_solve_call", recording)
    opts = fk.FitOptions(tol=(1e-5, 1e-5))
    fk.fold_search(fk.prepare_target(hem), fabric=150.0, n_range=(3, 5), options=opts)
    assert seen == {opts}
    seen.clear()
    fk.fit_hem(hem, n=4, fabric=150.0, options=opts)
    assert seen == {opts}

    class Stop(Exception):
        pass

    def staged(target, n, fabric, **kwargs):
        seen.add(kwargs["options"])
        raise Stop

    seen.clear()
    monkeypatch.setattr(fits, "_fit_fixed", staged)
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    r = 20 + 1.5 * np.cos(3 * t)
    with pytest.raises(Stop):
        fk.fit_closed(np.c_[r * np.cos(t), r * np.sin(t)], n=6, options=opts)
    assert seen == {opts}
