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
