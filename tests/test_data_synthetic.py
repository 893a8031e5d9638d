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


@pytest.mark.parametrize("name", [_first(closed=False, sampling="uneven", reversed=True)["file"],
                                  _first(closed=True, sampling="even")["file"]])
def test_regenerates_byte_identical(name, tmp_path):
    e = BY_FILE[name]
    draws = make.write_entry(e, tmp_path)
    assert (tmp_path / name).read_bytes() == (HEMS / name).read_bytes()
    assert draws == e["standard_draws"]


@pytest.mark.parametrize("closed", [False, True])
def test_undone_transform_matches_the_model(closed):
    e = _first(closed=closed, noise=0.0, sampling="even", reversed=True)
    curve = make.untransform(fk.read_curve(HEMS / e["file"]), e)
    d = e["standard_draws"]
    draws = fk.StandardDraws(div=jnp.asarray(d["div"]), turn=jnp.asarray(d["turn"]))
    model = fk.buckling_curve(make.params_of(e), draws=draws, points=e["points"], arclength=True)
    np.testing.assert_allclose(curve, np.asarray(model.points), rtol=0, atol=1e-9)
