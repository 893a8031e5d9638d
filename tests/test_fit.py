"""Fitting hem curves (issue: fitting; in progress): recovery on synthetic open hems."""

import jax
import numpy as np
import pytest

import fitkoch as fk
from fitkoch import _fit

TRUTH = dict(n=8, chord=100.0, fabric=150.0, h=0.6, e1=0.2, k=1.5, f=0.15)


@pytest.fixture(scope="module")
def target():
    """A low-jitter hem with 0.1 cm noise, rotated, shifted and given in reverse order."""
    p = fk.KochParams(**TRUTH)
    pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(3), points=300).points)
    pts = pts + np.random.default_rng(0).normal(scale=0.1, size=pts.shape)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (pts @ rot.T + [30.0, -5.0])[::-1]


def test_alignment_recovers_the_chord(target):
    t = _fit.prepare_target(target)
    assert t.ordered
    assert abs(float(t.chord) - TRUTH["chord"]) < 0.5
    back = np.asarray(t.to_target_frame(t.points))
    assert np.allclose(back, target, atol=1e-9)


def test_fixed_fold_count_recovers_h_and_e1(target):
    r = _fit.fit_hem(target, n=8, fabric=150.0)
    assert r.converged
    assert abs(r.h - TRUTH["h"]) <= 0.05 and abs(r.e1 - TRUTH["e1"]) <= 0.05
    assert r.rms <= 1.5 * 0.1 + 0.05
    assert all(np.isfinite(v) and v > 0 for v in r.stderr.values())
    # The fitted curve is returned in the target's own coordinates.
    d = _fit._distances(target, np.asarray(r.curve))
    assert float(np.sqrt(np.mean(d**2))) == pytest.approx(r.rms, rel=1e-6)


def test_fold_count_chosen_by_the_criterion(target):
    t = _fit.prepare_target(target)
    n, table, _, _ = _fit.fold_search(t, fabric=150.0, n_range=(5, 11))
    assert n == TRUTH["n"]
    assert table[8]["bic"] < min(v["bic"] for m, v in table.items() if m != 8)


def test_bad_targets_raise():
    with pytest.raises(fk.ParameterError, match="at least 4 points"):
        _fit.prepare_target(np.zeros((3, 2)))
    with pytest.raises(fk.ParameterError, match="not finite"):
        _fit.prepare_target(np.array([[0, 0], [1, np.nan], [2, 0], [3, 0.0]]))
    with pytest.raises(fk.ParameterError, match="coincide"):
        _fit.prepare_target(np.array([[0, 0], [1, 1], [2, 0.5], [0, 0.0]]), ordered=True)


def test_cli_fit_json_rows_and_errors(target, tmp_path, capsys, monkeypatch):
    import json

    from fitkoch._cli import main

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    good = fk.write_curve(tmp_path / "hem.csv", target)
    empty = tmp_path / "empty.csv"
    empty.write_text("x,y\n")
    out = tmp_path / "curves"
    out.mkdir()
    status = main(["fit", str(good), str(empty), "--n", "8", "--fabric", "150", "--json",
                   "--curve-out", str(out)])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == 1 and len(lines) == 2
    row = lines[0]
    for key in ("file", "closed", "n", "nodes", "h", "e1", "k", "f", "chord", "fabric", "rms",
                "converged", "steps", "seconds", "stderr"):
        assert key in row
    assert row["n"] == 8 and row["nodes"] == 4 and row["converged"]
    assert abs(row["h"] - TRUTH["h"]) <= 0.05
    assert "error" in lines[1] and "empty.csv" in lines[1]["error"]
    fitted = fk.read_curve(out / "hem.csv")
    assert np.sqrt(np.mean(_fit._distances(target, fitted) ** 2)) < 0.2
