"""The command line: `main(argv)` round trips, fits of hems and images (JSON rows, summaries,
`--posterior`, `--prior`), and one-line errors with status 2. Its faults: test_cli_faults.py
(outputs, bad targets, dense inputs) and test_faults.py (caches and processes)."""

import csv
import json
from pathlib import Path

import jax
import numpy as np
import pytest

import fitkoch as fk
from _cases import GRID, POINTS, RADIUS, closed_params, open_params
from _cases import HEM_TRUTH as TRUTH, low_jitter_hem
from _images import SCALE, drape, raster, save as _save, seg_distance as _seg_distance
from fitkoch._cli import main

pv = pytest.importorskip("pyvista")
ROOT = Path(__file__).resolve().parent.parent
A = ROOT / "data_synthetic" / "hems" / "open_n04_low_noise000_even.csv"

GRID_ARGS = ["--rows", str(GRID["rows"]), "--cols", str(GRID["cols"]),
             "--curves", str(GRID["curves"])]


@pytest.fixture(autouse=True)
def _cache_home(tmp_path_factory, monkeypatch):
    """The CLI turns on JAX's persistent compilation cache under $XDG_CACHE_HOME; keep it in
    pytest's temporary folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


@pytest.fixture(scope="module")
def target():
    """An open hem (`_cases.HEM_TRUTH`)."""
    return low_jitter_hem()


@pytest.fixture(scope="module")
def drape_png(tmp_path_factory):
    """A 12-fold drape silhouette drawn into a PNG, and its outline in pixels."""
    _, px = drape()
    path = tmp_path_factory.mktemp("img") / "drape.png"
    return _save(path, raster(px)), px


@pytest.fixture(scope="module")
def jittered_hem():
    """A jittered 6-fold hem with 0.1 cm noise."""
    p = fk.KochParams(n=6, chord=100.0, fabric=150.0, h=0.55, e1=0.2, k=1.5, f=0.15)
    curve = fk.buckling_curve(p, key=jax.random.key(11), points=300, arclength=True)
    return np.asarray(curve.points) + np.random.default_rng(2).normal(scale=0.1, size=(300, 2))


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


def test_constrained_folds_short_of_their_fabric_are_said_so(tmp_path, capsys):
    """At `h = 0.5`, `e1 = 0.2` the constrained subdivision converges at 148.3 cm of the 150
    given, every fold's `reached` false, and nothing had said so; at `h = 0.7` it reaches."""
    base = ["generate", "curve", "--chord", "100", "--fabric", "150", "--mode", "constrained",
            "-o", tmp_path / "c.csv"]
    rc, out, err = run(base, capsys)
    assert rc == 0 and (tmp_path / "c.csv").is_file()
    assert len(err.splitlines()) == 1
    assert err.startswith("fitkoch: note: 8 of 8 folds stopped short of their fabric length "
                          "(the polyline is 148.3 of 150 cm)")
    rc, out, err = run([*base, "--h", "0.7"], capsys)
    assert rc == 0 and err == ""


def test_the_command_line_collects_garbage_lazily(tmp_path, capsys, monkeypatch):
    """A command sets Python's collector to `GC_THRESHOLD` (tracing allocates millions of
    objects, and the default threshold collected hundreds of times a cold fit); here the
    setting is only recorded."""
    import gc

    from fitkoch._cli.setup import GC_THRESHOLD

    monkeypatch.setattr(gc, "set_threshold", lambda *t: calls.append(t))
    calls = []
    rc, _, err = run(["generate", "curve", *curve_args(open_params()), "-o", tmp_path / "c.csv"],
                     capsys)
    assert rc == 0, err
    assert calls == [GC_THRESHOLD] and GC_THRESHOLD[0] >= 10 * 700   # Python's default: 700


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
        # beyond what a loft takes (its binomials had overflowed: a traceback) or memory holds
        "curtain_curves": ["generate", "curtain", "--curves", "10000", "-o",
                           str(tmp_path / "c.vtp")],
        "skirt_curves": ["generate", "skirt", "--curves", "1001", "-o", str(tmp_path / "s.vtp")],
        "curtain_cols": ["generate", "curtain", "--cols", "10000", "-o", str(tmp_path / "c.vtp")],
        "points_huge": ["generate", "curve", *good, "--points", "100000000", "-o", csv],
        "curtain_k": ["generate", "curtain", "--k", "30", "-o", str(tmp_path / "c.vtp")],
        "skirt_odd_n": ["generate", "skirt", "--n", "11", "-o", str(tmp_path / "s.vtp")],
        # beyond a 64-bit seed: had been an OverflowError traceback
        "seed_huge": ["generate", "curve", *good, "--k", "1", "--seed", str(10**20), "-o", csv],
        "max_depth_free": ["generate", "curve", *good, "--max-depth", "3", "-o", csv],
        "unknown_option": ["generate", "curve", *good, "--bogus", "-o", csv],
        "prior_negative": ["fit", csv, "--prior", "-1"],
        # a hem in cm beside photos: --scale would have shrunk it by the photos' scale
        "scale_images_and_points": ["fit", csv, str(tmp_path / "drape.png"), "--scale",
                                    "0.137"],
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


    seen = {}

    def fake_fit_hem(points, **kwargs):
        seen.update(kwargs)
        raise RuntimeError("stopped here")

    monkeypatch.setattr(fk, "fit_hem", fake_fit_hem)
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


    def fake_fit_hem(points, **kwargs):
        r = _stub_fit(**fields)
        r.warnings = r.warnings or fk.fit_warnings(r, points, closed=False,
                                                   outliers=r.outliers)
        return r

    monkeypatch.setattr(fk, "fit_hem", fake_fit_hem)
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


def test_a_row_with_the_turns_held_gives_f_an_upper_limit_and_no_standard_error(
        tmp_path, capsys, monkeypatch):
    """Where the criterion held the turns, `f = 0` is the model chosen, not a measurement:
    the JSON row (strict JSON: no NaN) has `stderr.f` null and the fit's `f_upper`, the
    text row says that the turns were held and bounds `f`, the summary has `f_upper`."""
    import csv
    import json

    def fake_fit_hem(points, **kwargs):
        return _stub_fit(f=0.0, turns_fitted=False, f_upper=0.42,
                         stderr={"h": 0.01, "e1": 0.01, "f": float("nan")})

    def strict(name):
        raise ValueError(f"not strict JSON: {name}")

    monkeypatch.setattr(fk, "fit_hem", fake_fit_hem)
    target, summary = _stub_hem(tmp_path), tmp_path / "summary.csv"
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1", "--summary", summary], capsys)
    row = json.loads(out, parse_constant=strict)
    assert rc == 0 and row["stderr"] == {"h": 0.01, "e1": 0.01, "f": None}
    assert row["f"] == 0.0 and row["f_upper"] == 0.42 and row["turns_fitted"] is False
    assert list(csv.DictReader(summary.open()))[0]["f_upper"] == "0.42"
    rc, out, _ = run(["fit", target, "--jobs", "1"], capsys)
    assert rc == 0 and "f = 0.000 rad (turns held; f < 0.420 at 90 %)" in out
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit())
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1"], capsys)
    assert json.loads(out)["f_upper"] is None
    rc, out, _ = run(["fit", target, "--jobs", "1"], capsys)
    assert "f = 0.200 rad, fabric" in out


def test_json_rows_give_no_stderr_for_unidentified_or_bounded(tmp_path, capsys, monkeypatch):
    """With the fabric free, `h` and `e1` are one point of a line of equal fits, and at a
    bound the Gauss-Newton error collapses towards zero: the JSON row has `null` for them
    (a consumer reading `stderr.h` must not find 6e-6), and keeps the others."""
    import json

    errors = {"h": 6e-6, "e1": 0.01, "fabric": 11.0, "k": 0.08, "fold_height": 0.08}
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit(
        stderr=errors, unidentified=("fabric", "e1", "h"), at_bound=()))
    target = _stub_hem(tmp_path)
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1"], capsys)
    row = json.loads(out)
    assert rc == 0 and row["unidentified"] == ["fabric", "e1", "h"]
    assert row["stderr"] == {"h": None, "e1": None, "fabric": None, "k": 0.08,
                             "fold_height": 0.08}
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit(
        h=1.0, stderr=errors, at_bound=("h",)))
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1", "--fabric", "150"], capsys)
    row = json.loads(out)
    assert row["stderr"]["h"] is None and row["stderr"]["e1"] == 0.01
    assert row["stderr"]["fabric"] == 11.0


def test_a_photo_without_a_suffix_is_an_image_and_a_dat_file_points(drape_png, tmp_path):
    """The command line takes a file as an image by its suffix, or, where it has none of a
    point file's, by its first bytes (a photo saved without a suffix had been read as a
    point file: "not a text file"); a `.dat` of numbers stays a point file."""
    import shutil

    from fitkoch._greys import is_image_file

    path, _ = drape_png
    bare = tmp_path / "photo"
    shutil.copy(path, bare)
    dat = tmp_path / "hem.dat"
    dat.write_text("0 0\n1 1\n2 0\n3 1\n")
    assert is_image_file(path) and is_image_file(bare) and not is_image_file(dat)
    assert not is_image_file(tmp_path / "missing")
    assert fk.outline_from_image(bare).points.shape == fk.image_outline(path).points.shape


def test_flags_that_these_targets_do_not_use_are_said_so(drape_png, tmp_path, capsys,
                                                          monkeypatch):
    """`--closed` with images (point files' flag) and the drape test's diameters without
    `--scale` had been passed over without a word; each now gets one line on stderr, and
    the run goes on."""
    path, _ = drape_png
    seen = []
    monkeypatch.setattr(fk, "fit_image", lambda image, **kw: seen.append(kw) or
                        (_ for _ in ()).throw(fk.ImageError("stopped here")))
    rc, out, err = run(["fit", path, "--closed", "--specimen-diameter", "40", "--jobs", "1"],
                       capsys)
    assert rc == 1 and len(seen) == 1 and seen[0]["specimen_diameter"] == 40.0
    assert "fitkoch: --closed is for point files; the 1 image(s) are fitted by" in err
    assert "fitkoch: --specimen-diameter unused: the drape coefficient needs --scale" in err
    rc, out, err = run(["fit", path, "--scale", "0.1", "--jobs", "1"], capsys)
    assert "unused" not in err and "--closed" not in err and seen[1]["disc_diameter"] == 18.0


def test_whole_and_an_odd_count_on_a_silhouette_are_said_so(drape_png, capsys, monkeypatch):
    """A silhouette has no ends and an even fold count, which is known only once the image
    is traced: `--whole` on one had been passed over without a word (now one line for the
    run, and the library's `UserWarning`), and `--n 7` said "for a closed curve" of a photo
    the user had not called closed (now it names the silhouette)."""
    import fitkoch._fit.image as image_fit

    path, _ = drape_png
    with pytest.raises(fk.ParameterError, match=r"n = 7: the image's outline is a closed "
                                                r"silhouette, whose fold count is an even"):
        fk.fit_image(path, n=7)
    monkeypatch.setattr(image_fit, "fit_closed", lambda *a, **kw: (_ for _ in ()).throw(
        fk.ImageError("stopped here")))
    with pytest.warns(UserWarning, match="whole=True not used: the image's outline is a "
                                         "closed silhouette"), pytest.raises(fk.ImageError):
        fk.fit_image(path, whole=True)
    rc, out, err = run(["fit", path, "--whole", "--jobs", "1"], capsys)
    assert rc == 1 and "stopped here" in err
    assert err.count("--whole unused for 1 image whose outline is a closed silhouette") == 1
    assert "UserWarning" not in err
    rc, out, err = run(["fit", path, "--jobs", "1"], capsys)
    assert "--whole" not in err


def test_a_closed_outline_file_searches_to_its_nodes_and_gives_its_drape_test(
        tmp_path, capsys, monkeypatch):
    """A closed outline exported by another tool: the fold search reaches two nodes past the
    outline's own (a 20-node outline had been searched to 24 folds and fitted with 2 nodes);
    with a drape test's diameters given, the row has the drape metrics and their warnings
    (the diameters had been passed over, and a pixel export without --scale fitted as a
    drape 1.8 m across with no word); open point files say the diameters are unused."""
    import json

    seen = []
    monkeypatch.setattr(fk, "fit_closed", lambda points, **kw: seen.append(kw) or _stub_fit(
        n=40, radius=12.0))
    ang = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    r = 12 + 0.5 * np.cos(20 * ang)       # 20 nodes, 12 cm round, 87 cm long: in cm
    target = fk.write_curve(tmp_path / "t40.csv", np.c_[r * np.cos(ang), r * np.sin(ang)])
    rc, out, err = run(["fit", target, "--closed", "--json", "--jobs", "1"], capsys)
    row = json.loads(out)
    assert rc == 0 and seen[0]["n_range"] == (4, 44) and "drape_coefficient" not in row
    rc, out, err = run(["fit", target, "--closed", "--json", "--jobs", "1",
                        "--specimen-diameter", "30"], capsys)
    row = json.loads(out)
    assert row["outline_nodes"] == 20 and 0 < row["drape_coefficient"] < 1
    assert not any(w.startswith("drape_scale") for w in row["warnings"])
    rc, out, err = run(["fit", target, "--closed", "--json", "--jobs", "1", "--scale", "7.3",
                        "--specimen-diameter", "30"], capsys)   # pixels taken for mm, say
    row = json.loads(out)
    assert row["drape_coefficient"] > 1 and row["ok"] is False
    assert any(w.startswith("drape_scale") for w in row["warnings"])
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit())
    rc, out, err = run(["fit", _stub_hem(tmp_path), "--jobs", "1", "--disc-diameter", "18"],
                       capsys)
    assert "fitkoch: --disc-diameter unused: the drape coefficient is for silhouettes and " \
           "--closed outlines" in err


def test_json_rows_are_strict_json_without_nan(tmp_path, capsys, monkeypatch):
    """A value that is not a number (a drape test with fewer than two nodes has no
    `node_spacing_cv`) is `null` in a JSON row and empty in the summary: Python had
    written `NaN`, which a strict parser (a browser's, jq) refuses with the whole line."""
    import csv
    import json

    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit(
        second_level=float("nan"), fold_height=float("inf")))
    target = _stub_hem(tmp_path)
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1", "--summary", tmp_path / "s.csv"],
                     capsys)
    row = json.loads(out, parse_constant=lambda word: pytest.fail(f"not strict JSON: {word}"))
    assert rc == 0 and row["second_level"] is None and row["fold_height"] is None
    assert row["h"] == 0.5
    first = next(csv.DictReader(open(tmp_path / "s.csv")))
    assert first["second_level"] == first["fold_height"] == "" and first["h"] == "0.5"


def test_posterior_shows_in_text_rows_and_the_summary_not_for_unidentified(tmp_path, capsys,
                                                                            monkeypatch):
    """`--posterior` reached only `--json` rows: a text row and the `--summary` table said
    nothing of it. Now a text row has a second line (medians, 90 % intervals, upper limits,
    the count's probability) and the table `h_lo`, `h_hi`, ..., `p_n`. With the fabric
    free, `h`, `e1` and the fabric are left out there and `null` in JSON, as their
    standard errors are (a chain's interval along the ridge measures nothing)."""
    import csv
    import json

    from fitkoch._fit.posterior import Posterior

    box = lambda m, lo, hi: {"median": m, "lo": lo, "hi": hi}   # noqa: E731
    summary = {"h": box(0.52, 0.47, 0.58), "e1": box(0.21, 0.18, 0.25),
               "fabric": box(140.0, 120.0, 160.0), "k": box(1.1, 0.9, 1.3),
               "f": box(0.05, 0.0, 0.12), "fold_height": box(5.0, 4.8, 5.2),
               "second_level": box(0.41, 0.40, 0.42), "sigma": box(0.1, 0.09, 0.11)}
    post = Posterior(draws={"h": np.zeros((2, 3))}, summary=summary,
                     rhat={q: 1.0 for q in summary}, ess={q: 400.0 for q in summary},
                     n_probabilities={7: 0.1, 8: 0.9}, divergences=0, seconds=1.0,
                     warnings=(), identified=("fold_height", "second_level", "k", "f"),
                     upper_limits={"f": 0.12})
    monkeypatch.setattr(fk, "posterior", lambda result, **kw: post)
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit(
        unidentified=("fabric", "e1", "h")))
    target = _stub_hem(tmp_path)
    rc, out, _ = run(["fit", target, "--jobs", "1", "--posterior", "40",
                      "--summary", tmp_path / "s.csv"], capsys)
    assert rc == 0
    line = out.splitlines()[1]
    assert line.startswith("  posterior, 90 %: ")
    assert "k 1.1 [0.9, 1.3] cm" in line and "f < 0.12 rad" in line
    assert "fold_height 5 [4.8, 5.2] cm" in line and "P(n = 8) = 0.900" in line
    assert not any(f"{q} " in line for q in ("h", "e1", "fabric", "sigma"))
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert rows[0]["k_lo"] == "0.9" and rows[0]["f_lo"] == "0.0" and rows[0]["f_hi"] == "0.12"
    assert rows[0]["h_lo"] == rows[0]["e1_hi"] == rows[0]["fabric_lo"] == ""
    assert float(rows[0]["p_n"]) == 0.9
    assert rows[1]["row"] == "folder mean" and rows[1]["k_lo"] == ""
    # nor a folder mean of what every row names unidentified (a ridge's points)
    assert rows[1]["h"] == rows[1]["e1"] == rows[1]["fabric"] == "" and rows[1]["k"] == "1.0"
    rc, out, _ = run(["fit", target, "--jobs", "1", "--posterior", "40", "--json"], capsys)
    got = json.loads(out)["posterior"]["summary"]
    assert got["h"] is got["e1"] is got["fabric"] is None and got["k"] == summary["k"]
    # The fabric given: every quantity in both; a warned posterior says so on its line.
    monkeypatch.setattr(fk, "posterior", lambda result, **kw: post._replace(
        warnings=("ess: fewer than 100 effective draws for h (down to 12); draw more",)))
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit())
    rc, out, _ = run(["fit", target, "--jobs", "1", "--posterior", "40", "--fabric", "150",
                      "--summary", tmp_path / "s.csv"], capsys)
    line = out.splitlines()[1]
    assert line.startswith("  posterior, 90 % (see its warnings): h 0.52 [0.47, 0.58], ")
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert rows[0]["h_hi"] == "0.58" and rows[1]["h"] == "0.5"
    rc, out, _ = run(["fit", target, "--jobs", "1", "--summary", tmp_path / "s.csv"], capsys)
    assert len(out.splitlines()) == 1
    assert "h_lo" not in next(csv.DictReader(open(tmp_path / "s.csv")))
    # A count given (one probability, 1.0 by construction) is said to be fixed: "P(n = 7)
    # = 1.000" had read like a measurement.
    monkeypatch.setattr(fk, "posterior", lambda result, **kw: post._replace(
        n_probabilities={8: 1.0}))
    rc, out, _ = run(["fit", target, "--jobs", "1", "--posterior", "40", "--n", "8"], capsys)
    line = out.splitlines()[1]
    assert line.endswith(", n = 8 fixed") and "P(n" not in line


def test_posterior_fits_with_the_fitted_prior_unless_told(tmp_path, capsys, monkeypatch):
    """`--posterior` with the fixed prior gave intervals of `f` that held the truth in 70 %
    of 40 synthetic hems; it now fits with `--prior fitted` (92 %), said once, unless
    `--prior` is given. Without `--posterior` the default stays 0.05."""
    from fitkoch._fit.posterior import Posterior

    post = Posterior(draws={"h": np.zeros((4, 10))}, summary={}, rhat={}, ess={},
                     n_probabilities={8: 1.0}, divergences=0, seconds=1.0, warnings=(),
                     identified=(), upper_limits={})
    monkeypatch.setattr(fk, "posterior", lambda result, **kw: post)
    priors = []
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: priors.append(kw["prior"]) or
                        _stub_fit())
    target = _stub_hem(tmp_path)
    rc, out, err = run(["fit", target, "--jobs", "1", "--posterior", "40"], capsys)
    assert rc == 0 and priors == ["fitted"]
    assert err.count("fitkoch: note: --posterior fits with --prior fitted") == 1
    for flags, prior in ((["--posterior", "40", "--prior", "0.05"], 0.05), ([], 0.05)):
        rc, out, err = run(["fit", target, "--jobs", "1", *flags], capsys)
        assert priors[-1] == prior and "note" not in err


@pytest.mark.parametrize("draws, words", [
    ("4", "4 draws: give 40 to 1000000 (10 or more for each of the 4 chains)"),
    ("1000000000000", "give 40 to 1000000"),
    ("{target}", "is a file, not a number of draws: give --posterior after the targets"),
])
def test_posterior_draws_out_of_range_are_refused_before_the_fit(draws, words, tmp_path,
                                                                   capsys, monkeypatch):
    """One draw a chain had ended every fit in an internal error row (exit 1), 10**12 in a
    memory error after the fit; `--posterior hem.csv` took the file as the draws."""
    target = _stub_hem(tmp_path)
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: pytest.fail("fitted"))
    rc, out, err = run(["fit", "--posterior", draws.format(target=target), target], capsys)
    assert rc == 2 and out == "" and words in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------- images (silhouettes) by the CLI


def test_cli_fits_a_silhouette_and_summarises(drape_png, tmp_path, capsys):
    path, truth = drape_png
    bad = path.parent / "blank.png"                        # the same folder: one folder mean
    _save(bad, np.ones((64, 64)))
    curves, plots = tmp_path / "curves", tmp_path / "plots"
    curves.mkdir()
    plots.mkdir()
    summary = tmp_path / "results.csv"
    # In this process (worker processes: test_cli_fit_json_rows_and_errors).
    rc = main(["fit", str(path), str(bad), "--scale", str(SCALE), "--jobs", "1",
               "--json", "--curve-out", str(curves), "--plot", str(plots),
               "--summary", str(summary)])
    out, err = capsys.readouterr()
    assert rc == 1                                          # the blank image failed ...
    rows = [json.loads(line) for line in out.splitlines()]
    assert "no object" in rows[1]["error"]                  # ... on its own line
    r = rows[0]
    assert "error" not in r, r
    assert r["kind"] == "silhouette" and r["units"] == "cm"
    assert r["nodes"] == 6 and r["outline_nodes"] == 6 and r["n"] == 12 and r["trimmed"] == 0
    assert r["node_check"]["6"] == 6                        # the node rule held at 6 nodes
    assert r["iou"] >= 0.98
    assert abs(r["drape_coefficient"] - fk.drape_metrics(truth, scale=SCALE).drape_coefficient) < 0.01
    assert len(r["node_angles"]) == 6 and r["rms"] < 0.1
    for key in ("h", "e1", "k", "f", "fabric", "radius", "converged", "steps", "seconds",
                "stderr", "node_amplitudes", "node_spacing_cv"):
        assert key in r
    fitted = fk.read_curve(curves / "drape.csv")             # pixel coordinates
    assert np.median(_seg_distance(fitted, truth)) < 0.5
    assert (plots / "drape.png").stat().st_size > 10_000
    with open(summary) as fh:
        table = list(csv.DictReader(fh))
    assert [t["row"] for t in table] == ["target", "target", "folder mean"]
    assert table[0]["nodes"] == "6" and "no object" in table[1]["error"]
    assert table[2]["error"] == "1 of 2 failed" and float(table[2]["nodes"]) == 6


def test_fit_image_from_python_is_the_command_line_s_fit(drape_png, tmp_path, capsys):
    """`fk.fit_image` on a file and on its grey levels gives the row that `fitkoch fit`
    prints; a given `n_range` end is kept, the other filled in; bad images say why."""
    path, _ = drape_png
    fit = fk.fit_image(path, scale=SCALE)
    again = fk.fit_image(fk.read_image(path), scale=SCALE)
    assert fit.result.n == again.result.n == 12 and fit.iou == again.iou
    rc = main(["fit", str(path), "--scale", str(SCALE), "--jobs", "1", "--json"])
    row = json.loads(capsys.readouterr().out)
    assert rc == 0 and row["n"] == fit.result.n and row["iou"] == fit.iou
    assert row["h"] == fit.result.h and row["excess_cv"] == fit.result.excess_cv
    px = fk.fit_image(path, n_range=(None, 12))               # pixels, 8..12 searched
    assert px.units == "px" and px.result.n == 12 and max(px.result.criterion) <= 12
    with pytest.raises(fk.ImageError, match="no object"):
        fk.fit_image(np.ones((64, 64)))


def test_a_wrong_scale_is_a_drape_scale_warning(drape_png, capsys):
    """A drape test photographed at 0.137 cm per pixel, given ten times that scale: its
    drape coefficient is far above 1, and the row says so (`drape_scale`, not ok); at its
    own scale the coefficient lies in [0, 1] and no such warning comes."""
    path, _ = drape_png
    rows = {}
    for scale in (SCALE, 10 * SCALE):
        rc = main(["fit", str(path), "--scale", str(scale), "--jobs", "1", "--json"])
        out, err = capsys.readouterr()
        assert rc == 0, err   # a warning is no error
        rows[scale] = json.loads(out)
    good, bad = rows[SCALE], rows[10 * SCALE]
    assert 0 <= good["drape_coefficient"] <= 1
    assert not any(w.startswith("drape_scale") for w in good["warnings"])
    assert bad["drape_coefficient"] > 1 and not bad["ok"]
    assert [w for w in bad["warnings"] if w.startswith("drape_scale: ")]
    assert "warning: drape_scale" in err


def test_cli_image_errors_and_options(drape_png, tmp_path, capsys):
    path, _ = drape_png
    rc = main(["fit", str(path), "--scale", "-1"])
    _, err = capsys.readouterr()
    assert rc == 2 and "--scale" in err and "Traceback" not in err
    rc = main(["fit", str(path), "--silhouette", "--line"])
    _, err = capsys.readouterr()
    assert rc == 2 and "not allowed" in err
    rc = main(["fit", str(path), "--disc-diameter", "40"])
    _, err = capsys.readouterr()
    assert rc == 2 and "disc" in err
    rc = main(["fit", str(path), "--summary", str(tmp_path / "x.txt")])
    _, err = capsys.readouterr()
    assert rc == 2 and ".csv" in err


def test_cli_error_line_names_the_file_once(tmp_path, capsys):
    blank = _save(tmp_path / "blank.png", np.ones((64, 64)))
    rc = main(["fit", str(blank), "--scale", "0.1"])
    out, err = capsys.readouterr()
    assert rc == 1 and out == ""
    assert err == f"{blank}: error: no object: the image is uniform\n"
    # without a scale, first a note that the image is fitted in pixels (its prior a length)
    rc = main(["fit", str(blank)])
    out, err = capsys.readouterr()
    note, error = err.splitlines()
    assert note.startswith("fitkoch: note: no --scale: the 1 image(s) are fitted in pixels")
    assert error == f"{blank}: error: no object: the image is uniform"



# ------------------------------------------------------ hems fitted by the CLI


def test_a_point_file_in_pixels_with_scale_fits_in_cm(target, tmp_path, capsys):
    """`--scale` on a point file (a hem traced on a photo, in pixels): the points are taken
    as `scale` cm a unit, the row is in cm and says so, and `--curve-out` writes the curve
    in the file's own units, as an image's is in its pixels. It was ignored: the same
    tracing with `--fabric 150` was refused ("must exceed the target's chord 730")."""
    cm = fk.write_curve(tmp_path / "cm.csv", target)
    px = fk.write_curve(tmp_path / "px.csv", target / 0.137)
    out = tmp_path / "curves"
    out.mkdir()
    rows = {}
    for path, extra in ((cm, []), (px, ["--scale", "0.137"])):
        assert main(["fit", str(path), "--n", "8", "--fabric", "150", "--json", "--jobs", "1",
                     "--curve-out", str(out), *extra]) == 0
        rows[path.stem] = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert rows["px"]["units"] == "cm" and rows["px"]["scale"] == 0.137
    assert rows["cm"]["scale"] is None
    for key in ("n", "h", "e1", "k", "chord", "rms"):
        assert rows["px"][key] == pytest.approx(rows["cm"][key], rel=1e-6, abs=1e-9), key
    np.testing.assert_allclose(fk.read_curve(out / "px.csv") * 0.137,
                               fk.read_curve(out / "cm.csv"), atol=1e-6)


def test_cli_fit_json_rows_and_errors(target, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    good = fk.write_curve(tmp_path / "hem.csv", target)
    empty = tmp_path / "empty.csv"
    empty.write_text("x,y\n")
    out = tmp_path / "curves"
    out.mkdir()
    status = main(["fit", str(good), str(empty), "--n", "8", "--fabric", "150", "--json",
                   "--curve-out", str(out), "--jobs", "1"])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == 1 and len(lines) == 2
    row = lines[0]
    for key in ("file", "closed", "n", "nodes", "h", "e1", "k", "f", "chord", "fabric", "rms",
                "converged", "steps", "seconds", "stderr", "warnings", "ok", "outliers"):
        assert key in row
    assert row["n"] == 8 and row["nodes"] == 4
    assert row["converged"] or any("step limit" in w for w in row["warnings"])
    assert row["ok"] == (row["converged"] and not row["warnings"])
    assert abs(row["h"] - TRUTH["h"]) <= 0.05
    assert "error" in lines[1] and "empty.csv" in lines[1]["error"]
    fitted = fk.read_curve(out / "hem.csv")
    assert np.sqrt(np.mean(fk.polyline_distance(target, fitted) ** 2)) < 0.2
    # The same targets fitted by two worker processes (spawned, pinned): the same rows, in
    # the order given, the error row included.
    out2 = tmp_path / "curves2"
    out2.mkdir()
    status = main(["fit", str(good), str(empty), "--n", "8", "--fabric", "150", "--json",
                   "--curve-out", str(out2), "--jobs", "2"])
    workers = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == 1 and len(workers) == 2
    np.testing.assert_allclose(fk.read_curve(out2 / "hem.csv"), fitted, rtol=0, atol=1e-9)
    assert workers[1] == lines[1]
    for key in ("n", "steps", "converged", "file"):
        assert workers[0][key] == row[key], key
    for key in ("h", "e1", "k", "f", "fabric", "chord", "rms"):
        assert workers[0][key] == pytest.approx(row[key], rel=1e-9, abs=1e-12), key
    # the standard errors too, to the last digits that BLAS's summation order leaves
    # (docs/design.md: a worker runs on one CPU, the command's own process on several)
    assert workers[0]["stderr"].keys() == row["stderr"].keys()
    for key, value in row["stderr"].items():
        assert workers[0]["stderr"][key] == pytest.approx(value, rel=1e-9, abs=1e-15), key


def test_cli_fit_with_the_fitted_prior(target, tmp_path, capsys, monkeypatch):
    """`--prior fitted` fits with the prior whose scales are `k` and `f`: the same numbers
    as `fit_hem(prior="fitted")`, and the row says which prior it used."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    good = fk.write_curve(tmp_path / "hem.csv", target)
    args = ["fit", str(good), "--n", "8", "--fabric", "150", "--json", "--jobs", "1"]
    assert main(args + ["--prior", "fitted"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert main(args) == 0
    plain = json.loads(capsys.readouterr().out)
    assert row["prior"] == "fitted" and plain["prior"] == 0.05
    r = fk.fit_hem(fk.read_curve(good), n=8, fabric=150.0, prior="fitted")
    for key in ("h", "e1", "k", "f"):
        assert row[key] == pytest.approx(getattr(r, key), rel=1e-9), key
    assert row["steps"] > plain["steps"] and row["f"] != pytest.approx(plain["f"], rel=1e-3)


@pytest.mark.parametrize("suffix", [".npy", ".npz"])
def test_cli_reads_npy_and_npz_targets(target, tmp_path, capsys, monkeypatch, suffix):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    path = tmp_path / f"hem{suffix}"
    if suffix == ".npy":
        np.save(path, target)
    else:
        np.savez(path, points=target)
    assert main(["fit", str(path), "--n", "8", "--fabric", "150", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["n"] == 8 and abs(row["h"] - TRUTH["h"]) <= 0.05 and row["rms"] <= 0.2


@pytest.mark.slow
def test_cli_posterior_adds_its_summary_and_writes_the_draws(jittered_hem, tmp_path, capsys):
    pts = jittered_hem
    hem = fk.write_curve(tmp_path / "hem.csv", pts)
    out = tmp_path / "draws"
    out.mkdir()
    rc = main(["fit", str(hem), "--n", "6", "--fabric", "150", "--json", "--jobs", "1",
                    "--posterior", "200", "--posterior-out", str(out)])
    row = json.loads(capsys.readouterr().out)
    assert rc == 0
    post = row["posterior"]
    assert set(post["summary"]["h"]) == {"median", "lo", "hi"}
    assert post["n_probabilities"] == {"6": 1.0} and "rhat" in post and "ess" in post
    with np.load(out / "hem.npz") as npz:
        assert npz["h"].shape == (4, 50)
    rc = main(["fit", str(hem), "--n", "6", "--fabric", "150", "--json", "--jobs", "1"])
    assert rc == 0 and "posterior" not in json.loads(capsys.readouterr().out)
    assert main(["fit", str(hem), "--posterior-out", str(out)]) == 2
    assert "needs --posterior" in capsys.readouterr().err



# ------------------------------------------------------------------------ --jobs


@pytest.mark.parametrize("value", ["-1", "0", "two"])
def test_jobs_below_one_is_a_usage_error(capsys, value):
    rc = main(["fit", str(A), "--jobs", value])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "--jobs" in err, err


def test_the_help_says_jobs_are_at_most_one_per_cpu(capsys):
    assert main(["fit", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "at most one per usable CPU" in out


def test_the_readme_names_every_field_of_a_row_and_no_other(drape_png, tmp_path, capsys,
                                                             monkeypatch):
    """The README's table of a row's fields against the rows a photo, a hem and a closed
    outline get: a field it does not name, or one it names that no row has, is drift (a
    newcomer's check had found `node_angles` documented as radians and a dozen fields
    undocumented)."""
    import re

    table = (Path(__file__).parents[1] / "README.md").read_text().split(
        "## What a row holds", 1)[1].split("\n## ", 1)[0]
    named = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            named |= set(re.findall(r"`(\w+)`", line.split("|")[1]))
    path, _ = drape_png
    rows = []
    rc, out, err = run(["fit", path, "--scale", SCALE, "--jobs", "1", "--json"], capsys)
    rows.append(json.loads(out))
    monkeypatch.setattr(fk, "fit_hem", lambda points, **kw: _stub_fit())
    rc, out, err = run(["fit", _stub_hem(tmp_path), "--jobs", "1", "--json"], capsys)
    rows.append(json.loads(out))
    fields = set().union(*rows)
    assert fields - named == set(), f"fields the README does not name: {fields - named}"
    # the posterior's: named in the table, not in these rows
    assert named - fields <= {"posterior"}, f"named but in no row: {named - fields - {'posterior'}}"
