"""`fk.plot_fit`: the overlay and, beside it, the residuals along the fitted curve with the
outliers marked and the warnings named; `fk.save_figure` writes a whole PNG."""

from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

import fitkoch as fk

matplotlib.use("Agg")


def _fit_like(closed=False):
    """What `plot_fit` reads of a `FitResult`: a straight "fit" and its warnings."""
    x = np.linspace(0.0, 100.0, 401)
    return SimpleNamespace(curve=np.c_[x, np.zeros_like(x)], radius=np.nan if not closed else 5.0,
                           outliers=(10, 30), warnings=("outliers: 2 points", "misfit: wave"),
                           n=6, rms=0.12)


def test_plot_fit_draws_the_residuals_along_the_curve_and_marks_the_outliers(tmp_path):
    fit = _fit_like()
    x = np.linspace(1.0, 99.0, 50)
    points = np.c_[x, 0.1 * np.sin(x)]
    points[[10, 30], 1] = [3.0, -4.0]
    fig = fk.plot_fit(fit, points, title="hem.csv")
    left, right = fig.axes[:2]
    pos, res = right.lines[0].get_data()
    np.testing.assert_allclose(pos, np.sort(x), atol=1e-9)          # along the curve
    np.testing.assert_allclose(res, points[np.argsort(x), 1], atol=1e-9)   # signed, +y left
    marked = right.lines[1].get_data()
    np.testing.assert_allclose(marked[1], [3.0, -4.0], atol=1e-9)
    assert "outliers (2)" in [t.get_text() for t in left.get_legend().get_texts()]
    assert "outliers, misfit" in fig._suptitle.get_text()
    png = tmp_path / "fit.png"
    fk.save_figure(fig, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not list(tmp_path.glob(".*"))


def test_plot_fit_needs_the_points_of_a_fit_result():
    with pytest.raises(ValueError, match="needs the target's points"):
        fk.plot_fit(_fit_like())
