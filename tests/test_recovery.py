"""The fitting issue's acceptance set: every committed synthetic target (data_synthetic/)
fitted with its fabric length given and its fold count searched (n = 2..24 open, 4..24
closed): the fold count exact on every low-jitter target, |Δh| <= 0.05 and |Δe1| <= 0.05 on
low-jitter targets, rms <= 1.5·noise + 0.05 cm on all."""

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import fitkoch as fk

ROOT = Path(__file__).resolve().parents[1] / "data_synthetic"
MANIFEST = json.loads((ROOT / "manifest.json").read_text())["files"]
LOW = [e["file"] for e in MANIFEST if e["jitter"] == "low"]


@cache
def fitted(name: str) -> tuple[dict, fk.FitResult]:
    e = next(e for e in MANIFEST if e["file"] == name)
    pts = fk.read_curve(ROOT / "hems" / name)
    fit = fk.fit_closed if e["closed"] else fk.fit_hem
    return e, fit(pts, fabric=e["fabric"])


@pytest.mark.parametrize("name", [e["file"] for e in MANIFEST])
def test_rms_within_the_noise_allowance(name):
    e, r = fitted(name)
    assert np.isfinite(r.rms) and r.rms <= 1.5 * e["noise"] + 0.05, r.message


@pytest.mark.parametrize("name", LOW)
def test_low_jitter_fold_count_exact(name):
    e, r = fitted(name)
    assert r.n == e["n"], r.criterion


@pytest.mark.parametrize("name", LOW)
def test_low_jitter_h_and_e1_within_0_05(name):
    e, r = fitted(name)
    assert abs(r.h - e["h"]) <= 0.05 and abs(r.e1 - e["e1"]) <= 0.05, (r.h, r.e1)
