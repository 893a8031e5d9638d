"""The command line under faults that testers found: every target gets its own row whatever
another does, bad values are refused at once (one line, status 2, nothing written), outputs
appear whole or not at all, Ctrl-C ends in one line and status 130, and dense targets are
thinned before the fit.

Most tests stand a stub in for the fit (`fk.fit_hem`, where the command looks it up, `--jobs 1`: in this
process), so that they test the command line, not the fit, and take no compiles."""

import csv
import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import fitkoch as fk
from fitkoch._cli import fitcmd, targets
from fitkoch._cli import main


@pytest.fixture(autouse=True)
def _cache_home(tmp_path_factory, monkeypatch):
    """The CLI turns on JAX's persistent compilation cache under $XDG_CACHE_HOME; keep it in
    pytest's temporary folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def stub_result(**fields):
    """A stand-in for `fit_hem`'s result: a good fit of the hem of `hem`."""
    x = np.linspace(0, 100, 400)
    result = dict(n=8, h=0.5, e1=0.2, k=1.0, f=0.2, chord=100.0, fabric=150.0,
                  radius=float("nan"), rms=0.0, converged=True, steps=30,
                  message="converged in 30 steps", stderr={"h": 0.01, "e1": 0.01},
                  criterion={}, curve=np.c_[x, 8 * np.sin(x / 10)], sign=1.0,
                  turns_fitted=True, fold_height=5.0, second_level=0.4, unidentified=(),
                  at_bound=(), node_check={}, outliers=(), warnings=())
    return SimpleNamespace(**{**result, **fields})


def hem(path, points=200):
    x = np.linspace(0, 100, points)
    path.parent.mkdir(parents=True, exist_ok=True)
    return fk.write_curve(path, np.c_[x, 8 * np.sin(x / 10)])


@pytest.fixture
def stub_fit(monkeypatch):
    """`fit_hem` replaced: each call is recorded (`calls`: the points), and `behave`, a
    function of the points, may raise or give fields of the result."""

    state = SimpleNamespace(calls=[], behave=lambda points: {})

    def fake_fit_hem(points, **kwargs):
        state.calls.append(np.asarray(points))
        return stub_result(**(state.behave(points) or {}))

    monkeypatch.setattr(fk, "fit_hem", fake_fit_hem)
    return state


def rows_of(out: str) -> list:
    return [json.loads(line) for line in out.splitlines()]


# ------------------------------------------------------------ 1. one target's failure


def test_a_figure_eight_hem_is_an_error_row_not_a_traceback(tmp_path, capsys):
    """A self-intersecting open hem (its ends meet: the fit's start overflowed in
    `math.expm1`) is that target's error row, one line, status 1."""
    t = np.linspace(0, 2 * np.pi, 200)
    eight = fk.write_curve(tmp_path / "eight.csv", np.c_[50 * np.sin(t), 20 * np.sin(2 * t)])
    rc, out, err = run(["fit", eight, "--json", "--jobs", "1"], capsys)
    assert rc == 1 and "Traceback" not in err
    (row,) = rows_of(out)
    assert row["file"] == str(eight) and "\n" not in row["error"]


def test_any_exception_of_one_target_is_its_row_and_the_others_are_fitted(
        tmp_path, capsys, stub_fit):
    bad, good = hem(tmp_path / "bad.csv", 150), hem(tmp_path / "good.csv")

    def behave(points):
        if len(points) == 150:
            raise ZeroDivisionError("float division\nby zero")
        return {}

    stub_fit.behave = behave
    rc, out, err = run(["fit", bad, good, "--json", "--jobs", "1"], capsys)
    first, second = rows_of(out)
    assert rc == 1 and "Traceback" not in err
    assert first["file"] == str(bad)
    assert first["error"] == ("the fit failed with an internal error (ZeroDivisionError: "
                              "float division by zero); please report it")
    assert second["file"] == str(good) and "error" not in second and second["n"] == 8
    # the input's own problems are said as the library says them
    stub_fit.behave = lambda points: (_ for _ in ()).throw(ValueError("fabric = 3 is short"))
    rc, out, _ = run(["fit", good, "--json", "--jobs", "1"], capsys)
    assert rc == 1 and rows_of(out)[0]["error"] == "fabric = 3 is short"


def test_keyboard_interrupt_is_not_a_row(tmp_path, monkeypatch):
    monkeypatch.setattr(targets, "_fit_one", lambda path, args: (_ for _ in ()).throw(
        KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        targets._fit_or_error(str(tmp_path / "x.csv"), SimpleNamespace())


# ------------------------------------------------------------------ 2. fold counts


@pytest.mark.parametrize("flags, words", [
    (["--n", "0"], "--n: '0': give 1 or more"),
    (["--n", "-3"], "--n: '-3': give 1 or more"),
    (["--n", "1000"], "at most 64"),
    (["--n-max", "1000"], "--n-max: 1000 folds is more than the fit supports (at most 64)"),
    (["--n-min", "0"], "--n-min"),
    (["--n-min", "65"], "at most 64"),
    (["--closed", "--n", "7"], "--n 7: a closed curve has an even fold count"),
    (["--closed", "--n", "2"], "even fold count of 4 or more"),
    (["--n", "8", "--n-max", "4"], "--n fixes the fold count, --n-min and --n-max bound"),
    (["--n", "8", "--n-min", "10"], "give one or the other"),
    (["--closed", "--whole"], "--whole is for open hems"),
    (["--specimen-diameter", "0"], "--specimen-diameter 0 must be > 0"),
])
def test_bad_fold_counts_are_refused_at_once(flags, words, tmp_path, capsys, stub_fit):
    target, summary = hem(tmp_path / "hem.csv"), tmp_path / "s.csv"
    rc, out, err = run(["fit", target, "--jobs", "1", "--summary", summary, *flags], capsys)
    assert rc == 2 and out == "" and words in one_line(err)
    assert stub_fit.calls == [] and sorted(p.name for p in tmp_path.iterdir()) == ["hem.csv"]


def test_the_fold_limit_is_in_the_help(capsys):
    rc, out, _ = run(["fit", "--help"], capsys)
    assert rc == 0 and "1 to 64" in out and "at most 64" in out


@pytest.mark.parametrize("argv", [
    ["generate", "curve", "--chord", "100", "--fabric", "150", "--points", "0"],
    ["generate", "curtain", "--rows", "-1"],
])
def test_positive_counts_of_generate(argv, tmp_path, capsys):
    rc, _, err = run([*argv, "-o", tmp_path / "x.csv"], capsys)
    assert rc == 2 and "give 1 or more" in one_line(err)


# ------------------------------------------------------------- 3. a bad file among others


def truncated_npz(path):
    np.savez(path, x=np.arange(50.0), y=np.arange(50.0))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def test_a_truncated_npz_is_its_own_row_and_the_summary_is_written(tmp_path, capsys,
                                                                  stub_fit):
    a, c = hem(tmp_path / "a.csv"), hem(tmp_path / "c.csv")
    b = truncated_npz(tmp_path / "b.npz")
    summary = tmp_path / "summary.csv"
    summary.write_text("file\nold run\n")
    rc, out, err = run(["fit", a, b, c, "--json", "--jobs", "1", "--summary", summary], capsys)
    rows = rows_of(out)
    assert rc == 1 and "Traceback" not in err
    assert [r["file"] for r in rows] == [str(a), str(b), str(c)]
    assert "error" not in rows[0] and "error" not in rows[2]
    assert rows[1]["error"] == f"{b}: cannot be read (BadZipFile: File is not a zip file)"
    table = list(csv.DictReader(summary.open()))
    assert [r["file"] for r in table] == [str(a), str(b), str(c), str(tmp_path)]
    assert table[1]["error"].startswith(f"{b}: cannot be read") and table[3]["error"] == "1 of 3 failed"
    assert not (tmp_path / "summary.csv.part").exists()


def test_bad_files_each_get_a_row_with_workers(tmp_path, capsys):
    """`--jobs 2`: worker processes; no row is dropped (these fail before any fit)."""
    b = truncated_npz(tmp_path / "b.npz")
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    rc, out, err = run(["fit", b, folder, tmp_path / "missing.csv", "--json", "--jobs", "2"],
                       capsys)
    rows = rows_of(out)
    assert rc == 1 and "Traceback" not in err
    assert [r["error"].split(": ", 1)[1] for r in rows] == [
        "cannot be read (BadZipFile: File is not a zip file)", "a folder, not a file",
        "no such file"]
    # on stderr too, as the warnings are (a --json run piped to a file still shows them)
    assert [line.split(": error: ", 1)[1] for line in err.splitlines()] == [
        "cannot be read (BadZipFile: File is not a zip file)", "a folder, not a file",
        "no such file"]


# --------------------------------------------------------------------- 4. outputs


def test_summary_rows_are_written_as_they_come(tmp_path, capsys, stub_fit):
    targets = [hem(tmp_path / f"h{i}.csv", 200 + i) for i in range(3)]
    summary, part = tmp_path / "s.csv", tmp_path / "s.csv.part"
    summary.write_text("file\nold run\n")
    seen = []

    def behave(points):
        seen.append((summary.exists(), [r["file"] for r in csv.DictReader(part.open())]))
        return {}

    stub_fit.behave = behave
    rc, _, _ = run(["fit", *targets, "--jobs", "1", "--summary", summary], capsys)
    assert rc == 0
    assert seen == [(False, []), (False, [str(targets[0])]),
                    (False, [str(t) for t in targets[:2]])]   # the old summary gone at once
    assert not part.exists()
    assert [r["row"] for r in csv.DictReader(summary.open())] == ["target"] * 3 + ["folder mean"]


def test_ctrl_c_ends_in_one_line_and_status_130(tmp_path, capsys, stub_fit):
    targets = [hem(tmp_path / f"h{i}.csv", 200 + i) for i in range(3)]
    summary = tmp_path / "s.csv"
    summary.write_text("file\nold run\n")

    def behave(points):
        if len(stub_fit.calls) == 2:
            raise KeyboardInterrupt
        return {}

    stub_fit.behave = behave
    rc, out, err = run(["fit", *targets, "--jobs", "1", "--summary", summary, "--json"], capsys)
    assert rc == 130 and len(rows_of(out)) == 1
    line = one_line(err)
    assert line == (f"fitkoch: interrupted after 1 of 3 targets; the summary's rows so far "
                    f"are in {summary}.part")
    assert not summary.exists()          # no summary that looks complete
    assert [r["file"] for r in csv.DictReader(open(f"{summary}.part"))] == [str(targets[0])]


def test_ctrl_c_in_generate(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(fk, "buckling_curve", lambda *a, **k: (_ for _ in ()).throw(
        KeyboardInterrupt()))
    out = tmp_path / "hem.csv"
    rc, _, err = run(["generate", "curve", "--chord", "100", "--fabric", "150", "-o", out],
                     capsys)
    assert rc == 130 and one_line(err) == "fitkoch: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_equal_stems_keep_their_outputs_apart(tmp_path, capsys, stub_fit):
    a, b = hem(tmp_path / "a" / "x.csv", 200), hem(tmp_path / "b" / "x.csv", 210)
    curves, plots = tmp_path / "curves", tmp_path / "plots"
    curves.mkdir(), plots.mkdir()
    stub_fit.behave = lambda points: {"n": 6 if len(points) == 200 else 10}
    rc, _, err = run(["fit", a, b, "--jobs", "1", "--curve-out", curves, "--plot", plots],
                     capsys)
    assert rc == 0, err
    assert sorted(p.name for p in curves.iterdir()) == ["x-2.csv", "x.csv"]
    assert sorted(p.name for p in plots.iterdir()) == ["x-2.png", "x.png"]


def test_missing_output_folders_are_made_once_every_check_has_passed(tmp_path, capsys,
                                                                     stub_fit):
    """The README's `--plot annotated/` had been refused until the user made the folder."""
    target = hem(tmp_path / "hem.csv")
    plots, draws = tmp_path / "annotated", tmp_path / "out" / "draws"
    flags = ["--plot", plots, "--curve-out", tmp_path / "curves"]
    rc, _, err = run(["fit", target, "--jobs", "1", "--fabric", "-1", *flags], capsys)
    assert rc == 2 and not plots.exists() and not (tmp_path / "curves").exists()
    rc, _, err = run(["fit", target, "--jobs", "1", *flags], capsys)
    assert rc == 0, err
    assert [p.name for p in plots.iterdir()] == ["hem.png"]
    assert [p.name for p in (tmp_path / "curves").iterdir()] == ["hem.csv"]
    rc, _, err = run(["fit", target, "--jobs", "1", "--posterior", "40", "--posterior-out",
                      draws, "--n", "0"], capsys)   # refused: nothing made
    assert rc == 2 and not (tmp_path / "out").exists(), err


def test_output_stems():
    stems = targets._output_stems(["a/x.csv", "b/x.csv", "./a/x.csv", "c/x-2.csv", "x.png",
                                "d/y.npz"])
    assert stems == {"a/x.csv": "x", "b/x.csv": "x-3", "c/x-2.csv": "x-2", "x.png": "x-4",
                     "d/y.npz": "y"}


def fit_outputs():
    cases = {"summary_folder": lambda t: ["--summary", _mkdir(t / "s.csv")],
             "summary_no_folder": lambda t: ["--summary", t / "no" / "s.csv"],
             "curve_out_under_a_file": lambda t: ["--curve-out", t / "hem.csv" / "no"],
             "plot_file": lambda t: ["--plot", t / "hem.csv"]}
    if Path("/proc/self").is_dir():
        cases["curve_out_proc"] = lambda t: ["--curve-out", "/proc"]
    return cases


def _mkdir(path):
    path.mkdir()
    return path


@pytest.mark.parametrize("case", sorted(fit_outputs()))
def test_outputs_are_checked_before_the_first_fit(case, tmp_path, capsys, stub_fit):
    target = hem(tmp_path / "hem.csv")
    flags = fit_outputs()[case](tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    rc, out, err = run(["fit", target, "--jobs", "1", *flags], capsys)
    assert rc == 2 and out == "" and one_line(err).startswith("fitkoch: error: ")
    assert stub_fit.calls == [] and sorted(p.name for p in tmp_path.iterdir()) == before
    if case == "plot_file":   # a file where a folder is meant: said so, not "no such folder"
        assert "hem.csv: is a file, not a folder for --plot files" in err


def clobbering():
    """Outputs that would overwrite a target or one another: `(flags, words of the error)`;
    the targets are `{t}/w/h.csv`, `{t}/w/p.png` and `{t}/w/q.npz`."""
    return {"summary_on_target": (["--summary", "{t}/w/h.csv"], "--summary would write"),
            "curve_out_into_targets": (["--curve-out", "{t}/w"], "--curve-out would write"),
            "plot_into_targets": (["--plot", "{t}/w"], "--plot would write"),
            "posterior_into_targets": (["--posterior", "40", "--posterior-out", "{t}/w"],
                                       "--posterior-out would write"),
            "summary_on_a_curve": (["--curve-out", "{t}/c", "--summary", "{t}/c/h.csv"],
                                   "which --summary writes too"),
            "summary_by_link": (["--summary", "{t}/link.csv"], "which is the target")}


@pytest.mark.parametrize("case", sorted(clobbering()))
def test_no_output_overwrites_a_target_or_another_output(case, tmp_path, capsys, stub_fit):
    """Found by a new user's sweep: `--summary x.csv` on the target `x.csv` deleted it, and
    `--curve-out`, `--plot` or `--posterior-out` into the targets' own folder replaced a
    tracing, a photo or an `.npz` with the fit's. Refused before any fit, exit 2, every file
    as it was."""
    import skimage.io

    target = hem(tmp_path / "w" / "h.csv")
    skimage.io.imsave(tmp_path / "w" / "p.png", np.full((8, 8), 255, np.uint8),
                      check_contrast=False)
    np.savez(tmp_path / "w" / "q.npz", points=fk.read_curve(target))
    (tmp_path / "c").mkdir()
    (tmp_path / "link.csv").symlink_to(target)
    flags, words = clobbering()[case]
    files = {p: p.read_bytes() for p in (tmp_path / "w").iterdir()}
    rc, out, err = run(["fit", target, tmp_path / "w" / "p.png", tmp_path / "w" / "q.npz",
                        "--jobs", "1",
                        *[f.format(t=tmp_path) for f in flags]], capsys)
    assert rc == 2 and out == "" and words in one_line(err), err
    assert stub_fit.calls == []
    assert {p: p.read_bytes() for p in (tmp_path / "w").iterdir()} == files
    assert list((tmp_path / "c").iterdir()) == []


@pytest.mark.parametrize("argv", [
    ["generate", "skirt", "--rows", "8", "--cols", "8", "--curves", "3", "-o", "{t}/s.vtp",
     "--form", "{t}/nodir/f.vtp"],
    ["generate", "skirt", "--rows", "8", "--cols", "8", "--curves", "3", "-o", "{t}/s.vtp",
     "--png", "{t}/nodir/s.png"],
    ["generate", "skirt", "--rows", "8", "--cols", "8", "--curves", "3", "-o", "{t}/s.vtp",
     "--form", "{t}/./s.vtp"],   # the form had replaced the skirt
    ["generate", "skirt", "--rows", "8", "--cols", "8", "--curves", "3", "-o", "{t}/s.vtp",
     "--n", "4"],                # through its own form
    ["generate", "curtain", "--rows", "8", "--cols", "8", "--curves", "3", "-o", "{t}/dir.obj"],
    ["generate", "curve", "--chord", "100", "--fabric", "150", "-o", "{t}/dir.csv"],
])
def test_generate_checks_every_output_first(argv, tmp_path, capsys):
    (tmp_path / "dir.obj").mkdir()
    (tmp_path / "dir.csv").mkdir()
    rc, out, err = run([a.format(t=tmp_path) for a in argv], capsys)
    assert rc == 2 and out == "" and one_line(err).startswith("fitkoch: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.csv", "dir.obj"]
    assert list((tmp_path / "dir.obj").iterdir()) == []


# ---------------------------------------------------------------- 5. dense targets


def test_dense_targets_are_thinned_before_the_fit(tmp_path, capsys, stub_fit):
    """100 000 points reach the fit as a few thousand at most (the row's `points_fitted`),
    evenly by index with both ends; the row's outliers are indices into the points given."""
    target = hem(tmp_path / "dense.csv", 100_000)
    stub_fit.behave = lambda points: {"outliers": (0, 3, len(points) - 1)}
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1"], capsys)
    (row,) = rows_of(out)
    (fitted,) = stub_fit.calls
    given = fk.read_curve(target)
    most = len(fitted)
    assert rc == 0 and fitted.shape == (most, 2) and 500 <= most <= 5000
    np.testing.assert_array_equal(fitted[[0, -1]], given[[0, -1]])
    kept = np.linspace(0, len(given) - 1, most).round().astype(int)
    np.testing.assert_array_equal(fitted, given[kept])
    assert row["points"] == 100_000 and row["points_fitted"] == most
    assert row["outliers"] == {"count": 3, "indices": [0, int(kept[3]), 99_999]}


def test_a_densified_polyline_is_fitted_at_its_corners(tmp_path, capsys, stub_fit):
    """A drawing program's export: a noisy 350-point tracing with 500 points interpolated
    along each of its segments. The fit gets its 350 corners (all it holds; an even
    thinning kept few of them, and the warnings' noise estimate came out near zero, a
    false `misfit`); the row's outliers are indices into the points given."""
    rng = np.random.default_rng(3)
    x = np.linspace(0, 100, 350)
    corners = np.c_[x, 8 * np.sin(x / 10)] + rng.normal(0, 0.1, (350, 2))
    t = np.linspace(0, 1, 500, endpoint=False)[None, :, None]
    dense = ((1 - t) * corners[:-1, None] + t * corners[1:, None]).reshape(-1, 2)
    dense = np.vstack([dense, corners[-1:]])
    target = fk.write_curve(tmp_path / "traced.csv", dense)
    given = fk.read_curve(target)
    stub_fit.behave = lambda points: {"outliers": (1,)}
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1"], capsys)
    (row,) = rows_of(out)
    (fitted,) = stub_fit.calls
    np.testing.assert_array_equal(fitted, given[::500])
    assert rc == 0 and row["points"] == len(dense) and row["points_fitted"] == 350
    assert row["outliers"]["indices"] == [500]
    from fitkoch._along import noise_estimate
    assert noise_estimate(given) == noise_estimate(given[::500])
    assert 0.07 < noise_estimate(given) < 0.13


def test_small_targets_are_fitted_whole(tmp_path, capsys, stub_fit):
    target = hem(tmp_path / "hem.csv", 300)
    stub_fit.behave = lambda points: {"outliers": (7,)}
    rc, out, _ = run(["fit", target, "--json", "--jobs", "1"], capsys)
    (row,) = rows_of(out)
    assert rc == 0 and stub_fit.calls[0].shape == (300, 2)
    assert row["points"] == row["points_fitted"] == 300 and row["outliers"]["indices"] == [7]


# ---------------------------------------------------------- 6. what a target is


def test_folders_and_link_loops_are_named_as_such(tmp_path, capsys):
    folder = tmp_path / "folder.png"
    folder.mkdir()
    loop = tmp_path / "loop.csv"
    os.symlink(loop.name, loop)
    broken = tmp_path / "broken.csv"
    os.symlink("nothing.csv", broken)
    rc, out, err = run(["fit", folder, loop, broken, tmp_path / "missing.png", "--json",
                        "--jobs", "1"], capsys)
    assert rc == 1 and "Traceback" not in err
    assert [r["error"] for r in rows_of(out)] == [
        f"{folder}: a folder, not a file", f"{loop}: a symbolic link loop, not a file",
        f"{broken}: a broken symbolic link (to nothing.csv), not a file",
        f"{tmp_path / 'missing.png'}: no such file"]


def test_a_run_that_breaks_off_gives_the_rest_error_rows(tmp_path, capsys, monkeypatch):
    """A worker process that dies breaks the pool (`BrokenProcessPool`): the targets it did
    not give still get their rows."""
    from concurrent.futures.process import BrokenProcessPool

    def rows(args):
        yield dict(file=args.targets[0], error="bad")
        raise BrokenProcessPool("A child process terminated abruptly")

    monkeypatch.setattr(fitcmd, "_fit_rows", rows)
    targets = [tmp_path / f"h{i}.csv" for i in range(3)]
    summary = tmp_path / "s.csv"
    rc, out, err = run(["fit", *targets, "--json", "--summary", summary], capsys)
    assert rc == 1 and "Traceback" not in err
    assert [r["file"] for r in rows_of(out)] == [str(t) for t in targets]
    assert rows_of(out)[2]["error"] == ("not fitted: the run broke off (BrokenProcessPool: A "
                                        "child process terminated abruptly)")
    assert len(list(csv.DictReader(summary.open()))) == 4


def test_a_target_given_twice_is_fitted_once(tmp_path, capsys, stub_fit):
    """`x.csv ./x.csv` (or a link to it): one row, one fit, one line on stderr saying so;
    it was fitted twice and counted twice in the folder's means."""
    target = hem(tmp_path / "x.csv")
    (tmp_path / "link.csv").symlink_to(target)
    again = tmp_path / "." / "x.csv"
    rc, out, err = run(["fit", target, again, tmp_path / "link.csv", "--json", "--jobs", "1"],
                       capsys)
    assert rc == 0 and len(rows_of(out)) == 1 and len(stub_fit.calls) == 1
    assert err.count("given more than once; fitted once") == 2


def test_demo_into_a_file_is_refused_in_one_line(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    rc, out, err = run(["demo", "-o", afile], capsys)
    assert rc == 2 and "is a file; give a folder" in one_line(err)
    assert afile.read_text() == "mine"


def test_text_rows_give_no_standard_error_where_it_says_nothing(tmp_path, capsys, stub_fit):
    """A text row prints `h = … ± …` where `h` is measured, and no `±` where the fit names
    `h` unidentified (the fabric free) or at its bound: there the standard error collapses
    (`h = 1.0000 ± 0.0000` read as a precise measurement)."""
    target = hem(tmp_path / "hem.csv")
    rc, out, err = run(["fit", target, "--jobs", "1"], capsys)
    assert rc == 0 and "h = 0.5000 ± 0.0100, e1 = 0.2000 ± 0.0100" in out, out + err
    for fields in (dict(unidentified=("fabric", "e1", "h")), dict(at_bound=("h", "e1"))):
        stub_fit.behave = lambda points, fields=fields: fields
        rc, out, err = run(["fit", target, "--jobs", "1"], capsys)
        assert rc == 0 and "h = 0.5000, e1 = 0.2000, k = 1.000" in out and "±" not in out, out


def test_a_text_row_names_its_warnings(tmp_path, capsys, stub_fit):
    """The warnings went to stderr alone: a text row read `..., converged (6.6 s)` with
    `large_turns`, and `fitkoch fit x.csv > out.txt` kept no word of them."""
    target = hem(tmp_path / "hem.csv")
    rc, out, err = run(["fit", target, "--jobs", "1"], capsys)
    assert rc == 0 and ", converged (" in out and "warning" not in out, out
    stub_fit.behave = lambda points: dict(warnings=("large_turns: f = 1.4 rad", "misfit: x"))
    rc, out, err = run(["fit", target, "--jobs", "1"], capsys)
    assert rc == 0 and ", converged, 2 warnings (large_turns, misfit): not a measurement (" \
        in out, out
    assert "warning: large_turns: f = 1.4 rad" in err
