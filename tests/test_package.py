"""The package's lazy re-exports (`fitkoch/__init__.py`): every public name resolves to its
module's object, and importing fitkoch (or starting its command line) does not import JAX."""

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import fitkoch


def test_every_public_name_is_its_module_s_object():
    for module, names in fitkoch._EXPORTS.items():
        mod = importlib.import_module(f"fitkoch.{module}")
        for name in names:
            assert getattr(fitkoch, name) is getattr(mod, name), name
    assert sorted(fitkoch.__all__) == sorted(n for names in fitkoch._EXPORTS.values()
                                             for n in names)
    assert set(fitkoch.__all__) <= set(dir(fitkoch))
    for module in ("_fit", "_traced", "_cli"):
        assert getattr(fitkoch, module) is importlib.import_module(f"fitkoch.{module}")


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'fit_everything'"):
        fitkoch.fit_everything  # noqa: B018
    with pytest.raises(AttributeError, match="no attribute '_nothing'"):
        fitkoch._nothing  # noqa: B018
    with pytest.raises(ImportError):
        exec("from fitkoch import fit_everything", {})


def test_importing_fitkoch_and_starting_its_command_line_import_no_jax(tmp_path):
    """`import fitkoch`, the parser, `--help` and a bad `fit` option (status 2) stay clear
    of JAX: the command line's worker processes start without waiting for it."""
    code = (
        "import sys, contextlib, io\n"
        "import fitkoch\n"
        "from fitkoch import _cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert _cli.main(['--help']) == 0\n"
        "with contextlib.redirect_stderr(io.StringIO()) as err:\n"
        "    assert _cli.main(['fit', 'a.csv', '--fabric', '-1']) == 2\n"
        "assert '--fabric -1 must be > 0' in err.getvalue(), err.getvalue()\n"
        "assert 'jax' not in sys.modules, 'jax imported'\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_the_fitting_subpackage_imports_no_optimistix_until_a_program_is_traced():
    """`fitkoch._fit` (and a solver name checked) without optimistix and lineax: a command
    whose programs are all cached loads them without importing either (some 0.3 s a start);
    tracing a solve imports them."""
    code = (
        "import sys\n"
        "import fitkoch as fk\n"
        "from fitkoch import _fit\n"
        "from fitkoch._fit.fits import _check_solver\n"
        "_check_solver('dogleg')\n"
        "assert fk.fit_hem is _fit.fit_hem\n"
        "assert 'optimistix' not in sys.modules and 'lineax' not in sys.modules\n"
        "from fitkoch._fit import lm\n"
        "assert set(lm.SOLVERS) == set(_fit.options.SOLVER_NAMES)\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).parent, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_the_fitting_subpackage_imports_down_its_pipeline_only():
    """Each module of `fitkoch._fit` imports (within the subpackage) only modules before it
    in `_PIPELINE`, never the subpackage itself: no cycles, nothing that runs back up."""
    import ast
    from pathlib import Path

    from fitkoch import _fit

    folder = Path(_fit.__file__).parent
    modules = {p.stem for p in folder.glob("*.py")} - {"__init__"}
    assert modules <= set(_fit._PIPELINE), "place each module in _PIPELINE"
    for i, name in enumerate(_fit._PIPELINE):
        if name not in modules:
            continue
        tree = ast.parse((folder / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                assert node.module in _fit._PIPELINE[:i], (name, node.module)
            if isinstance(node, ast.ImportFrom) and node.level == 2:   # fitkoch's modules
                names = [node.module] if node.module else [a.name for a in node.names]
                assert not any(m.split(".")[0] == "_fit" for m in names), (name, names)
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("fitkoch") for a in node.names), name


def test_no_module_is_over_500_lines():
    """The house rule: one topic a file, none over about 500 lines."""
    from pathlib import Path

    root = Path(fitkoch.__file__).parent
    long = {str(p.relative_to(root)): n for p in root.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 500}
    assert not long, long


def _clean_env():
    """This process's environment without a 64-bit switch: as a user's Python starts."""
    import os

    return {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}


def test_the_fits_refuse_32_bit_floats_in_one_line_that_names_the_switch(tmp_path):
    """Without `jax_enable_x64` the generators work (in float32) and every fitting entry
    point raises `FitError` before any work, naming the switch; in 32-bit floats the solves
    turned non-finite and the search failed with a message that said nothing of why."""
    code = (
        "import jax, numpy as np\n"
        "import fitkoch as fk\n"
        "from fitkoch import _fit\n"
        "p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)\n"
        "hem = fk.buckling_curve(p, key=jax.random.key(0))\n"
        "assert hem.points.dtype == np.float32 and np.all(np.isfinite(hem.points))\n"
        "pts = np.asarray(hem.points)\n"
        "calls = {'fit_hem': lambda: fk.fit_hem(pts, fabric=150.0),\n"
        "         'fit_closed': lambda: fk.fit_closed(pts),\n"
        "         'fit_image': lambda: fk.fit_image(np.ones((64, 64))),\n"
        "         'fold_search': lambda: fk.fold_search(pts),\n"
        "         'relaxed_fold_search': lambda: _fit.relaxed_fold_search(pts),\n"
        "         'loss_landscape': lambda: _fit.loss_landscape(pts, 8, h=[0.5], e1=[0.2]),\n"
        "         'posterior': lambda: fk.posterior(None)}\n"
        "for name, call in calls.items():\n"
        "    try:\n"
        "        call()\n"
        "    except fk.FitError as e:\n"
        "        msg = str(e)\n"
        "        assert msg.startswith(name + ' needs 64-bit floats'), msg\n"
        "        assert \"jax.config.update('jax_enable_x64', True)\" in msg and '\\n' not in msg\n"
        "    else:\n"
        "        raise AssertionError(name + ' ran in 32-bit floats')\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300, env=_clean_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


@pytest.mark.slow
def test_the_readme_library_example_runs_as_written(tmp_path):
    """The README's library example, in a fresh Python as a user's (no 64-bit switch but
    its own): its drape photo a synthetic silhouette, its posterior shorter."""
    from _images import drape, raster, save

    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("## The library", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert block.index("jax_enable_x64") < block.index("import fitkoch")
    assert '"drape.jpg"' in block and "draws=1000" in block
    _, px = drape()
    save(tmp_path / "drape.png", raster(px))
    code = block.replace('"drape.jpg"', '"drape.png"').replace("draws=1000", "draws=100")
    code += ("\nassert fit.n == 8 and not fit.warnings, (fit.n, fit.warnings)\n"
             "assert post.summary['h']['lo'] <= 0.5 <= post.summary['h']['hi'] or post.warnings\n"
             "assert drape.result.n == 12 and drape.iou > 0.95, (drape.result.n, drape.iou)\n"
             "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=900, env=_clean_env())
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
    assert (tmp_path / "curtain.obj").stat().st_size > 0


def _wrong_type_cases():
    import jax
    import numpy as np

    import fitkoch as fk

    from types import SimpleNamespace

    arr = np.zeros((10, 2))
    t = np.linspace(0, 1, 40, endpoint=False)
    points = np.c_[100 * t, 5 * np.sin(16 * np.pi * t)]
    ring = np.c_[np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)] * (20 + np.sin(12 * np.pi * t))[:, None]
    p = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
    batch = fk.KochParams(n=8, chord=100.0, fabric=150.0, h=np.array([0.5, 0.6]), e1=0.2)
    key = jax.random.key(0)
    return {
        "plot_fit": (lambda: fk.plot_fit(arr, arr), TypeError,
                     "plot_fit needs a FitResult (with the points) or an ImageFit; got ndarray"),
        "fit_warnings": (lambda: fk.fit_warnings(arr, arr, closed=False), TypeError,
                         "fit_warnings needs a FitResult (or an object with its fields); "
                         "got ndarray"),
        "residuals_along": (lambda: fk.residuals_along(arr, arr), TypeError,
                            "residuals_along needs a FitResult"),
        "buckling_curve of an array": (lambda: fk.buckling_curve(arr), TypeError,
                                       "buckling_curve needs a KochParams; got ndarray"),
        "draws as an array": (lambda: fk.buckling_curve(p, draws=arr), TypeError,
                              "draws must be StandardDraws (or None); got ndarray"),
        "a batch": (lambda: fk.buckling_curve(batch, key=key), fk.ParameterError,
                    "buckling_curve draws one curve, but h has shape (2,)"),
        "under jit": (lambda: jax.jit(fk.buckling_curve)(p, key=key), TypeError,
                      "use generate_curve, its traceable form"),
        "a string": (lambda: fk.KochParams(n=8, chord=100.0, fabric=150.0, h="a", e1=0.2),
                     fk.ParameterError, "h = 'a' must be a number"),
        "to_pyvista": (lambda: fk.to_pyvista(arr), TypeError,
                       "to_pyvista needs a ClothMesh (from fitkoch.curtain or fitkoch.skirt); "
                       "got ndarray"),
        "write_mesh's order": (lambda: fk.write_mesh(arr, "x.vtp"), TypeError,
                               "write_mesh(path, mesh): the path comes first"),
        "render_mesh's pairs": (lambda: fk.render_mesh([arr]), TypeError,
                                "render_mesh takes (ClothMesh, options) pairs"),
        "render_mesh of one mesh": (
            lambda: fk.render_mesh(SimpleNamespace(vertices=arr, faces=arr, uv=arr)), TypeError,
            "render_mesh takes (ClothMesh, options) pairs: render_mesh([(mesh, {})])"),
        "drop beyond the points": (lambda: fk.prepare_target(points[::-1], drop=[40]),
                                   fk.ParameterError,
                                   "drop index 40 is not one of the 40 points (0 to 39)"),
        "a negative drop": (lambda: fk.prepare_closed_target(ring, drop=[-1]),
                            fk.ParameterError, "drop index -1 is not one of the 40 points"),
    }


@pytest.mark.parametrize("case", list(_wrong_type_cases()))
def test_a_wrong_type_is_named_in_one_line(case):
    """An array where a fit's result, a mesh, draws or parameters belong, a batch or a
    tracer where one curve's checks run: one line that names what was given and what is
    needed (each was an AttributeError or a TypeError deep inside, naming an attribute)."""
    call, kind, says = _wrong_type_cases()[case]
    with pytest.raises(kind) as err:
        call()
    assert says in str(err.value) and "\n" not in str(err.value)
