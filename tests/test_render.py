"""Off-screen renders are real pictures (small windows, small meshes)."""

import numpy as np
import pytest

import fitkoch as fk

WINDOW = (160, 120)


def assert_picture(img, background=(255, 255, 255)):
    img = np.asarray(img)
    assert img.shape == (WINDOW[1], WINDOW[0], 3) and img.dtype == np.uint8
    assert img.std() > 10
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 50                               # shaded, not flat
    fg = np.any(np.abs(img.astype(int) - np.asarray(background)) > 8, axis=-1).mean()
    assert 0.05 < fg < 0.95                                # the object fills part of the frame


def read_png(path):
    from matplotlib.image import imread

    return imread(path)


def test_render_curtain(curtain_mesh, tmp_path):
    img = fk.render_curtain(curtain_mesh, window_size=WINDOW)
    assert_picture(img)
    path = tmp_path / "curtain.png"
    img2 = fk.render_curtain(curtain_mesh, path, window_size=WINDOW)
    assert path.is_file()
    png = read_png(path)
    assert png.shape[:2] == (WINDOW[1], WINDOW[0])
    np.testing.assert_allclose(png[..., :3] * 255, np.asarray(img2), atol=1)


def test_render_skirt(skirt_mesh, form_mesh, tmp_path):
    path = tmp_path / "skirt.png"
    img = fk.render_skirt(skirt_mesh, form_mesh, path, window_size=WINDOW)
    assert_picture(img)
    assert path.is_file() and read_png(path).shape[:2] == (WINDOW[1], WINDOW[0])
    # the check texture shows: both of its colours are among the pixels (shaded)
    bare = fk.render_skirt(skirt_mesh, window_size=WINDOW)
    assert_picture(bare)
    light = np.asarray(fk.check_texture()[0, 0], int)
    dark = np.asarray(fk.check_texture()[0, -1], int)
    px = np.asarray(bare).reshape(-1, 3).astype(int)
    fg = px[np.any(px != 255, axis=-1)]
    # pixels closer to the dark colour than to the light one, and the other way round
    to_dark = np.linalg.norm(fg - dark, axis=1)
    to_light = np.linalg.norm(fg - light, axis=1)
    assert np.mean(to_dark < to_light) > 0.1 and np.mean(to_light < to_dark) > 0.1


def test_render_missing_folder(curtain_mesh, tmp_path):
    with pytest.raises(FileNotFoundError):
        fk.render_curtain(curtain_mesh, tmp_path / "nope" / "c.png", window_size=WINDOW)


def test_render_skirt_styles(skirt_mesh, form_mesh, tmp_path):
    """Fig. 9's two views: the plain render has none of the texture's dark blue; "both" puts
    the checked and the plain view side by side, as one picture."""
    dark = np.asarray(fk.check_texture()[0, -1], int)
    plain = np.asarray(fk.render_skirt(skirt_mesh, window_size=WINDOW, style="plain"))
    assert_picture(plain)
    px = plain.reshape(-1, 3).astype(int)
    assert np.mean(np.linalg.norm(px - dark, axis=1) < 60) < 0.005
    path = tmp_path / "both.png"
    both = fk.render_skirt(skirt_mesh, form_mesh, path, window_size=WINDOW, style="both")
    assert both.shape == (WINDOW[1], 2 * WINDOW[0], 3)
    checks = fk.render_skirt(skirt_mesh, form_mesh, window_size=WINDOW)
    np.testing.assert_array_equal(both[:, :WINDOW[0]], checks)
    assert read_png(path).shape[:2] == (WINDOW[1], 2 * WINDOW[0])
    with pytest.raises(ValueError, match="style"):
        fk.render_skirt(skirt_mesh, style="wire")


def test_check_texture():
    tex = fk.check_texture(squares=4, pixels=3)
    assert tex.shape == (12, 12, 3) and tex.dtype == np.uint8
    assert len(np.unique(tex.reshape(-1, 3), axis=0)) == 2
    np.testing.assert_array_equal(tex[0, 0], tex[3, 3])
    assert not np.array_equal(tex[0, 0], tex[0, 3])


def test_plot_curves():
    import matplotlib.pyplot as plt

    curves = [np.stack([np.linspace(0, 1, 10), np.sin(np.linspace(0, 3, 10)) + i], -1)
              for i in range(3)]
    ax = fk.plot_curves(curves, offset=2.0, labels=["a", "b", "c"])
    assert len(ax.lines) == 3
    np.testing.assert_allclose(ax.lines[2].get_ydata(), curves[2][:, 1] - 4.0)
    plt.close(ax.figure)
