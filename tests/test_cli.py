"""The command line: `main(argv)` round trips, and one-line errors with status 2."""

from pathlib import Path

import jax
import numpy as np
import pytest

import fitkoch as fk
from _cases import GRID, POINTS, RADIUS, closed_params, open_params
from fitkoch._cli import main

pv = pytest.importorskip("pyvista")

GRID_ARGS = ["--rows", str(GRID["rows"]), "--cols", str(GRID["cols"]),
             "--curves", str(GRID["curves"])]


@pytest.fixture(autouse=True)
def _cache_home(tmp_path_factory, monkeypatch):
    """The CLI turns on JAX's persistent compilation cache under $XDG_CACHE_HOME; keep it in
    pytest's temporary folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def curve_args(p, closed=False):
    args = ["--n", p.n, "--fabric", repr(float(p.fabric)), "--h", repr(float(p.h)),
            "--e1", repr(float(p.e1)), "--k", repr(float(p.k)), "--f", repr(float(p.f))]
    if closed:
        return args + ["--closed", "--radius", repr(RADIUS)]
    return args + ["--chord", repr(float(p.chord))]


def test_help(capsys):
    rc, out, err = run(["--help"], capsys)
    assert rc == 0 and "generate" in out and "demo" in out and err == ""
    rc, out, _ = run(["generate", "curve", "--help"], capsys)
    assert rc == 0 and "--chord" in out
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and fk.__version__ in out


def test_generate_open_curve(tmp_path, capsys):
    p = open_params()
    out_csv = tmp_path / "hem.csv"
    rc, out, err = run(["generate", "curve", *curve_args(p), "--seed", 0, "-o", out_csv], capsys)
    assert rc == 0, err
    assert str(out_csv) in out
    pts = fk.read_curve(out_csv)
    assert pts.shape == (POINTS, 2)
    np.testing.assert_allclose(pts[[0, -1]], [[0.0, 0.0], [100.0, 0.0]], atol=1e-12)
    want = fk.buckling_curve(p, key=jax.random.key(0), points=POINTS).points
    np.testing.assert_array_equal(pts, np.asarray(want))           # same seed, same curve


def test_generate_closed_curve(tmp_path, capsys):
    p = closed_params()
    out_csv = tmp_path / "ring.csv"
    rc, _, err = run(["generate", "curve", *curve_args(p, closed=True), "--seed", 3,
                      "-o", out_csv], capsys)
    assert rc == 0, err
    pts = fk.read_curve(out_csv)
    assert pts.shape == (POINTS, 2)
    want = fk.buckling_curve(p, key=jax.random.key(3), points=POINTS).points
    np.testing.assert_array_equal(pts, np.asarray(want))
    r = np.linalg.norm(pts, axis=1)
    assert r.min() < RADIUS < r.max()


def test_generate_curtain(tmp_path, capsys):
    mesh_path, png = tmp_path / "c.ply", tmp_path / "c.png"
    rc, out, err = run(["generate", "curtain", *GRID_ARGS, "--seed", 0, "-o", mesh_path,
                        "--png", png], capsys)
    assert rc == 0, err
    assert mesh_path.is_file() and png.is_file() and png.stat().st_size > 1000
    back = pv.read(mesh_path)
    assert back.n_points == GRID["rows"] * GRID["cols"]
    want = fk.curtain(fk.CurtainParams(**GRID), key=jax.random.key(0))
    np.testing.assert_allclose(np.asarray(back.points), np.asarray(want.vertices), atol=1e-4)


def test_generate_skirt(tmp_path, capsys):
    mesh_path, form = tmp_path / "s.vtp", tmp_path / "form.obj"
    rc, out, err = run(["generate", "skirt", *GRID_ARGS, "-o", mesh_path, "--form", form],
                       capsys)
    assert rc == 0, err
    back = pv.read(mesh_path)
    assert back.n_points == GRID["rows"] * GRID["cols"]
    assert back.active_texture_coordinates is not None
    want = fk.skirt(fk.SkirtParams(**GRID))
    np.testing.assert_allclose(np.asarray(back.points), np.asarray(want.vertices), atol=1e-4)
    assert pv.read(form).n_points == fk.dress_form().vertices.shape[0]


def test_demo(tmp_path, capsys):
    folder = tmp_path / "demo"
    rc, out, err = run(["demo", "-o", folder], capsys)
    assert rc == 0, err
    listed = [line.strip() for line in out.splitlines()[1:] if line.strip()]
    assert f"wrote {len(listed)} files" in out.splitlines()[0]
    assert len(listed) >= 5
    for name in listed:
        path = folder / name.split("/")[-1]
        assert path.is_file() and path.stat().st_size > 0, name
    for name in ("curtain.png", "skirt.png", "curves.png"):
        assert (folder / name).is_file()
    assert fk.read_curve(folder / "hem.csv").shape[1] == 2


def _bad(tmp_path):
    csv = str(tmp_path / "x.csv")
    good = ["--chord", "100", "--fabric", "150"]
    return {
        "fabric_le_chord": ["generate", "curve", "--chord", "100", "--fabric", "90", "-o", csv],
        "fabric_eq_chord": ["generate", "curve", "--chord", "100", "--fabric", "100", "-o", csv],
        "h_not_number": ["generate", "curve", *good, "--h", "abc", "-o", csv],
        "h_out_of_range": ["generate", "curve", *good, "--h", "1.5", "-o", csv],
        "fabric_nan": ["generate", "curve", "--chord", "100", "--fabric", "nan", "-o", csv],
        "k_too_big": ["generate", "curve", *good, "--k", "50", "-o", csv],
        "n_zero": ["generate", "curve", *good, "--n", "0", "-o", csv],
        "n_not_int": ["generate", "curve", *good, "--n", "2.5", "-o", csv],
        "points_one": ["generate", "curve", *good, "--points", "1", "-o", csv],
        "missing_chord": ["generate", "curve", "--fabric", "150", "-o", csv],
        "missing_fabric": ["generate", "curve", "--chord", "100", "-o", csv],
        "missing_output": ["generate", "curve", *good],
        "closed_no_radius": ["generate", "curve", "--closed", "--fabric", "150", "-o", csv],
        "closed_odd_n": ["generate", "curve", "--closed", "--radius", "20", "--fabric", "200",
                         "--n", "7", "-o", csv],
        "radius_without_closed": ["generate", "curve", *good, "--radius", "3", "-o", csv],
        "unknown_extension": ["generate", "curve", *good, "-o", str(tmp_path / "x.txt")],
        "missing_folder": ["generate", "curve", *good, "-o", str(tmp_path / "no" / "x.csv")],
        "mesh_extension": ["generate", "curtain", *GRID_ARGS, "-o", str(tmp_path / "c.stl")],
        "mesh_folder": ["generate", "curtain", *GRID_ARGS, "-o", str(tmp_path / "no" / "c.vtp")],
        "png_extension": ["generate", "curtain", *GRID_ARGS, "-o", str(tmp_path / "c.vtp"),
                          "--png", str(tmp_path / "c.jpg")],
        "curtain_rows": ["generate", "curtain", "--rows", "1", "-o", str(tmp_path / "c.vtp")],
        "curtain_k": ["generate", "curtain", "--k", "30", "-o", str(tmp_path / "c.vtp")],
        "skirt_odd_n": ["generate", "skirt", "--n", "11", "-o", str(tmp_path / "s.vtp")],
        "unknown_option": ["generate", "curve", *good, "--bogus", "-o", csv],
        "prior_negative": ["fit", csv, "--prior", "-1"],
        "prior_word": ["fit", csv, "--prior", "strong"],
        "unknown_command": ["bogus"],
        "no_command": [],
        "no_subcommand": ["generate"],
    }


BAD = sorted(_bad(Path("/x")))


@pytest.mark.parametrize("case", BAD)
def test_bad_values_one_line_status_2(case, tmp_path, capsys):
    argv = _bad(tmp_path)[case]
    rc, out, err = run(argv, capsys)
    assert rc == 2
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fitkoch") and "error" in lines[0]
    assert "Traceback" not in err + out
    # nothing was written
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_error_names_the_parameter(tmp_path, capsys):
    cases = {"fabric_le_chord": "fabric", "h_not_number": "--h", "k_too_big": "k =",
             "missing_chord": "--chord", "unknown_extension": ".csv",
             "missing_folder": "no such folder", "closed_odd_n": "n = 7"}
    bad = _bad(tmp_path)
    for case, words in cases.items():
        _, _, err = run(bad[case], capsys)
        assert words in err, (case, err)


def test_the_compile_flag_is_added_before_xla_starts_unless_the_user_set_it(monkeypatch):
    import os

    from jax._src import xla_bridge

    from fitkoch._cli import setup as _cli

    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    _cli._compile_flags()
    assert os.environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {_cli.COMPILE_FLAG}"
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    _cli._compile_flags()
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"   # the user's wins
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: True)
    monkeypatch.delenv("XLA_FLAGS")
    _cli._compile_flags()                     # too late for this process: nothing is set
    assert "XLA_FLAGS" not in os.environ


@pytest.mark.parametrize("flag, decisive", [([], "default"), (["--full-search"], None)])
def test_fit_full_search_turns_the_early_stop_off(flag, decisive, tmp_path, capsys,
                                                  monkeypatch):
    """`fitkoch fit` hands an open hem's search the library's early stop, or with
    `--full-search` none (every count fitted)."""
    import json

    from fitkoch import _fit

    seen = {}

    def fake_fit_hem(points, **kwargs):
        seen.update(kwargs)
        raise RuntimeError("stopped here")

    monkeypatch.setattr(_fit, "fit_hem", fake_fit_hem)
    target = tmp_path / "hem.csv"
    fk.write_curve(target, np.c_[np.linspace(0, 100, 50), np.sin(np.linspace(0, 20, 50))])
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1", *flag], capsys)
    assert rc == 1 and json.loads(out)["error"] == "stopped here"
    assert seen.get("decisive", "default") == decisive


def _stub_fit(**fields):
    """A stand-in for `fit_hem`'s result: a good fit of the hem `_stub_hem`, or with
    `fields` changed."""
    from types import SimpleNamespace

    x = np.linspace(0, 100, 800)
    result = dict(n=8, h=0.5, e1=0.2, k=1.0, f=0.2, chord=100.0, fabric=150.0,
                  radius=float("nan"), rms=0.0, converged=True, steps=30,
                  message="converged in 30 steps", stderr={"h": 0.01, "e1": 0.01},
                  criterion={}, curve=np.c_[x, 8 * np.sin(x / 10)], sign=1.0,
                  draws=SimpleNamespace(div=np.full(7, 0.1), turn=np.full((8, 3), 0.1)),
                  turns_fitted=True, fold_height=5.0, second_level=0.4, unidentified=(),
                  at_bound=(), node_check={}, outliers=(), warnings=())
    return SimpleNamespace(**{**result, **fields})


def _stub_hem(tmp_path):
    x = np.linspace(0, 100, 200)
    return fk.write_curve(tmp_path / "hem.csv", np.c_[x, 8 * np.sin(x / 10)])


@pytest.mark.parametrize("fields, codes", [
    ({}, []),
    ({"h": 1.0, "at_bound": ("h",), "f": 1.6}, ["at_bound", "large_turns"]),
    ({"converged": False, "message": "the step limit (200) was reached"}, ["not_converged"]),
    ({"warnings": ("misfit: given by the fit.",), "outliers": (3, 5)}, ["misfit"]),
])
def test_fit_rows_carry_warnings_ok_and_outliers(fields, codes, tmp_path, capsys,
                                                 monkeypatch):
    """Each JSON row has the fit's `warnings` (the stand-in makes them as `fit_hem` does,
    by `fit_warnings`, unless given), `ok` and `outliers`; each warning is a line on
    stderr; the summary has their columns."""
    import csv
    import json

    from fitkoch import _fit

    def fake_fit_hem(points, **kwargs):
        r = _stub_fit(**fields)
        r.warnings = r.warnings or fk.fit_warnings(r, points, closed=False,
                                                   outliers=r.outliers)
        return r

    monkeypatch.setattr(_fit, "fit_hem", fake_fit_hem)
    target, summary = _stub_hem(tmp_path), tmp_path / "summary.csv"
    rc, out, err = run(["fit", target, "--json", "--jobs", "1", "--summary", summary], capsys)
    row = json.loads(out)
    assert rc == 0 and "warning" not in row
    assert [w.split(":")[0] for w in row["warnings"]] == codes
    assert row["ok"] == (not codes)
    count = len(fields.get("outliers", ()))
    assert row["outliers"] == {"count": count, "indices": list(fields.get("outliers", ()))}
    lines = [line for line in err.splitlines() if ": warning: " in line]
    assert lines == [f"fitkoch: {target}: warning: {w}" for w in row["warnings"]]
    if "message" in fields:
        assert "step limit (200)" in row["warnings"][0]
    table = list(csv.DictReader(summary.open()))
    assert table[0]["warnings"] == ";".join(codes) and table[0]["outliers"] == str(count)
    assert table[1]["warnings"] == f"{int(bool(codes))} of 1 warned"
