"""The committed synthetic hem targets (data_synthetic/): manifest, files, reproducibility."""

import importlib.util
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import fitkoch as fk

ROOT = Path(__file__).resolve().parents[1] / "data_synthetic"
HEMS = ROOT / "hems"


def _load_make():
    spec = importlib.util.spec_from_file_location("data_synthetic_make", ROOT / "make.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


make = _load_make()
MANIFEST = json.loads((ROOT / "manifest.json").read_text())["files"]
BY_FILE = {e["file"]: e for e in MANIFEST}


def _first(**want):
    return next(e for e in MANIFEST if all(e[k] == v for k, v in want.items()))


def test_manifest_lists_exactly_the_files():
    assert len(BY_FILE) == len(MANIFEST)
    assert sorted(BY_FILE) == sorted(p.name for p in HEMS.glob("*.csv"))
    assert sorted(p.name for p in HEMS.iterdir()) == sorted(BY_FILE)


def test_manifest_matches_the_generator_table():
    table = make.specs()
    assert [s["file"] for s in table] == [e["file"] for e in MANIFEST]
    for s, e in zip(table, MANIFEST):
        assert {k: v for k, v in e.items() if k not in ("seed", "standard_draws")} == \
            {k: v for k, v in s.items() if k != "seed"}


@pytest.mark.parametrize("name", sorted(BY_FILE))
def test_file_reads_with_its_point_count(name):
    e = BY_FILE[name]
    pts = fk.read_curve(HEMS / name)
    assert pts.shape == (e["points"], 2)
    assert e["nodes"] == (e["n"] // 2 if e["closed"] else -(-e["n"] // 2))
    assert len(e["standard_draws"]["div"]) == e["n"] - 1
    assert np.asarray(e["standard_draws"]["turn"]).shape == (e["n"], 3)
    make.params_of(e)  # valid parameters


def _same_curve(made: Path, kept: Path):
    """A regenerated file against the kept one: byte-identical on a CPU like the one that
    made them; elsewhere XLA's last digits differ, and the curves agree to 1e-9 cm."""
    if made.read_bytes() != kept.read_bytes():
        np.testing.assert_allclose(fk.read_curve(made), fk.read_curve(kept), rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", [_first(closed=False, sampling="uneven", reversed=True)["file"],
                                  _first(closed=True, sampling="even")["file"]])
def test_regenerates_byte_identical(name, tmp_path):
    e = BY_FILE[name]
    draws = make.write_entry(e, tmp_path)
    _same_curve(tmp_path / name, HEMS / name)
    assert draws == e["standard_draws"]


@pytest.mark.parametrize("closed", [False, True])
def test_undone_transform_matches_the_model(closed):
    e = _first(closed=closed, noise=0.0, sampling="even", reversed=True)
    curve = make.untransform(fk.read_curve(HEMS / e["file"]), e)
    d = e["standard_draws"]
    draws = fk.StandardDraws(div=jnp.asarray(d["div"]), turn=jnp.asarray(d["turn"]))
    model = fk.buckling_curve(make.params_of(e), draws=draws, points=e["points"], arclength=True)
    np.testing.assert_allclose(curve, np.asarray(model.points), rtol=0, atol=1e-9)


# ------------------------------------------------------------------ the defects set

DEFECTS = ROOT / "defects"
DEFECT_MANIFEST = json.loads((DEFECTS / "manifest.json").read_text())["files"]
DEFECT_BY_FILE = {e["file"]: e for e in DEFECT_MANIFEST}
ADDED = ("points", "inliers", "defects", "standard_draws")


def _defect_first(**want):
    return next(e for e in DEFECT_MANIFEST if all(e[k] == v for k, v in want.items()))


def test_defects_manifest_lists_exactly_the_files():
    assert len(DEFECT_BY_FILE) == len(DEFECT_MANIFEST)
    assert sorted(p.name for p in DEFECTS.iterdir()) == sorted([*DEFECT_BY_FILE, "manifest.json"])


def test_defects_manifest_matches_the_generator_table():
    table = make.defect_specs()
    assert [s["file"] for s in table] == [e["file"] for e in DEFECT_MANIFEST]
    for s, e in zip(table, DEFECT_MANIFEST):
        assert {k: v for k, v in e.items() if k not in ("seed", *ADDED)} == \
            {k: v for k, v in s.items() if k != "seed"}


def test_defects_design_covers_every_kind_with_and_without_jitter():
    kinds = {(e["closed"], e["jitter"] == "free", tuple(make.defect_kinds(e["defect"])))
             for e in DEFECT_MANIFEST}
    for combo in [(), ("cut",), ("gap",), ("stray",), ("cut", "gap"), ("cut", "stray"),
                  ("gap", "stray"), ("cut", "gap", "stray")]:
        assert (False, True, combo) in kinds and (False, False, combo) in kinds, combo
    closed = [e for e in DEFECT_MANIFEST if e["closed"]]
    assert len(closed) == 8 and all(12 <= e["n"] <= 16 for e in closed)
    for combo in [("stray",), ("gap",), ("gap", "stray")]:   # a closed outline: no ends to cut
        assert (True, True, combo) in kinds, combo
    assert (True, False, ("gap",)) in kinds and (True, False, ("stray",)) in kinds
    free = [e for e in DEFECT_MANIFEST if e["jitter"] == "free"]
    assert all(e["k"] == 0.0 and e["f"] == 0.0 for e in free)


@pytest.mark.parametrize("name", sorted(DEFECT_BY_FILE))
def test_defect_file_matches_its_manifest(name):
    e = DEFECT_BY_FILE[name]
    pts = fk.read_curve(DEFECTS / name)
    d = e["defects"]
    m = e["curve_points"]
    assert sorted(d) == sorted(make.defect_kinds(e["defect"]))
    cut = d.get("cut", {"start": 0, "end": 0})
    gap = d.get("gap", {"start": 0, "stop": 0})
    stray = d.get("stray", {"rows": []})
    if "cut" in d:
        for end in ("start", "end"):
            want = end in e["defect"] or "cut-both" in e["defect"]
            assert (0.01 * m - 1 <= cut[end] <= 0.03 * m + 1) if want else cut[end] == 0
    if "gap" in d:
        assert 0.05 * m - 1 <= gap["stop"] - gap["start"] <= 0.15 * m + 1
        assert cut["start"] < 0.1 * m <= gap["start"] and gap["stop"] <= 0.9 * m < m - cut["end"]
    removed = cut["start"] + cut["end"] + gap["stop"] - gap["start"]
    assert e["points"] == pts.shape[0] == m - removed
    rows = stray["rows"]
    assert e["inliers"] == e["points"] - len(rows)
    if "stray" in d:
        assert rows == sorted(set(rows)) and 0 < rows[0] and rows[-1] < e["points"] - 1
        assert 0.01 * e["points"] - 1 <= len(rows) <= 0.02 * e["points"] + 1
        assert len(stray["index"]) == len(stray["displacement"]) == len(rows)
        size = np.hypot(*np.asarray(stray["displacement"]).T)
        lo, hi = (1.0, 3.0) if e["closed"] else (2.0, 5.0)
        assert np.all((size >= lo) & (size <= hi))
    assert len(e["standard_draws"]["div"]) == e["n"] - 1
    make.params_of(e)  # valid parameters


@pytest.mark.parametrize("name", sorted(n for n, e in DEFECT_BY_FILE.items()
                                        if "stray" in e["defects"]))
def test_stray_rows_lie_off_the_clean_curve(name):
    """The stray rows lie 2-5 cm (closed: 1-3 cm) off the clean curve made again from the
    manifest's parameters and seed, the inliers within a few noise levels of it, and the
    rows are the full curve's points (`index`) less the cut and the gap."""
    e = DEFECT_BY_FILE[name]
    pts = fk.read_curve(DEFECTS / name)
    clean = make.clean_curve(e)
    dist = fk.polyline_distance(pts, clean, closed=e["closed"])
    rows = e["defects"]["stray"]["rows"]
    lo, hi = (1.0, 3.0) if e["closed"] else (2.0, 5.0)
    assert np.all((dist[rows] >= lo) & (dist[rows] <= hi))
    np.testing.assert_allclose(dist[rows], e["defects"]["stray"]["distance"], atol=1e-4)
    inliers = np.delete(dist, rows)
    assert inliers.max() <= 5 * e["noise"] + 1e-9
    index = np.asarray(e["defects"]["stray"]["index"])
    moved = pts[rows] - np.asarray(e["defects"]["stray"]["displacement"])
    assert np.all(np.hypot(*(moved - clean[index]).T) <= 5 * e["noise"] + 1e-9)


@pytest.mark.parametrize("name", [_defect_first(defect="cut-both+gap+stray", jitter="high")["file"],
                                  _defect_first(closed=True, jitter="free")["file"]])
def test_defects_regenerate_byte_identical(name, tmp_path):
    e = DEFECT_BY_FILE[name]
    made = make.write_defect_entry(e, tmp_path)
    _same_curve(tmp_path / name, DEFECTS / name)
    _same_entry(json.loads(json.dumps(made)), e)


def _same_entry(made, kept):
    """Manifest entries equal, their numbers to 1e-9 (the last digits of XLA's CPU)."""
    if isinstance(kept, dict):
        assert made.keys() == kept.keys()
        for key in kept:
            _same_entry(made[key], kept[key])
    elif isinstance(kept, list):
        assert len(made) == len(kept)
        for a, b in zip(made, kept):
            _same_entry(a, b)
    elif isinstance(kept, float):
        assert made == pytest.approx(kept, rel=1e-9, abs=1e-9)
    else:
        assert made == kept
