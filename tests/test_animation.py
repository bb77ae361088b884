"""Tests of vibro_openmm.animation: the trajectory's frames read back as written, and the colours
of a drawn frame are those of the speed and intensity scales at the particles' places."""

from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg

from vibro_openmm.animation import SectionAnimator, choose_format, contour_links, read_frames
from vibro_openmm.errors import UserError
from vibro_openmm.trajectory import TrajectoryWriter


def _system():
    """Two media (radius 1 and 2 mm) and a straight contour of 11 pseudo-particles, body 0."""
    m = 11
    return SimpleNamespace(n_media=2, n_particles=2 + m, radius=np.r_[1.0, 2.0, np.full(m, 30.0)],
                           body=np.r_[-1, -1, np.zeros(m, int)], segment=np.r_[-1, -1, np.arange(m)])


def _frames(path, n_frames=3):
    system = _system()
    writer = TrajectoryWriter(path, system)
    contour = np.column_stack([np.linspace(-10, 10, 11), np.full(11, -8.0)])
    for k in range(n_frames):
        pos = np.vstack([[-4.0 + k, 0.0], [4.0, 2.0], contour + [0.0, 0.1 * k]])
        vel = np.zeros((13, 2))
        vel[0] = (0.6, 0.8)           # |v| = 1 m/s
        vel[2:] = (0.0, 0.1)          # the container moves
        writer.write(0.5 * k, pos, np.full(2, 0.1 * k), vel, np.array([0.01, -0.02 * k]))
    writer.flush()
    writer.close()
    return read_frames(path)


def test_frames_read_back_as_written(tmp_path):
    f = _frames(tmp_path / "trajectory.h5")
    assert f["n_media"] == 2 and f["xy"].shape == (3, 13, 2)
    np.testing.assert_allclose(f["time"], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(f["speed"], [[1.0, 0.0]] * 3, atol=1e-6)
    np.testing.assert_allclose(f["radius"], [1.0, 2.0])
    np.testing.assert_array_equal(f["body"], np.zeros(11))
    np.testing.assert_array_equal(f["segment"], np.arange(11))
    np.testing.assert_allclose(f["xy"][2, 0], [-2.0, 0.0])
    np.testing.assert_allclose(f["velocity"][1, 0], [0.6, 0.8], rtol=1e-6)
    np.testing.assert_allclose(f["angle"][:, 0], [0.0, 0.1, 0.2], rtol=1e-6)
    np.testing.assert_allclose(f["spin"][:, 1], [0.0, -0.02, -0.04], rtol=1e-6)


def _pixel(anim, xy):
    canvas = FigureCanvasAgg(anim.fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba(), dtype=float) / 255.0
    x, y = anim.ax.transData.transform(xy)
    return rgba[int(round(rgba.shape[0] - y)), int(round(x)), :3]


def test_frame_colours_follow_speed_and_intensity(tmp_path):
    f = _frames(tmp_path / "trajectory.h5")
    values = {s: float(s) for s in range(11)}          # intensity rises along the contour
    anim = SectionAnimator(f, values, "impact intensity, W/mm^2", speed_max=2.0)
    anim.draw(1)
    assert anim.title.get_text() == "t = 0.50 ms"
    plasma, viridis = colormaps["plasma"], colormaps["viridis"]
    # the fast ball (1 m/s of 2 m/s: the scale's middle) at its frame-1 place, the resting one
    np.testing.assert_allclose(_pixel(anim, (-3.0, 0.0)), plasma(0.5)[:3], atol=0.02)
    np.testing.assert_allclose(_pixel(anim, (4.0, 2.0)), plasma(0.0)[:3], atol=0.02)
    # the contour, moved up by 0.1 mm, between pseudo-particles 7 and 8 (link 7 of 0..9: 7/9; the open line gets no closing link)
    np.testing.assert_allclose(_pixel(anim, (5.0, -7.9)), viridis(7 / 9)[:3], atol=0.02)


def test_format_choice_and_errors(tmp_path):
    assert choose_format(None, tmp_path / "a.gif") == "gif"
    with pytest.raises(UserError, match="--format 'avi'"):
        choose_format("avi", None)
    with pytest.raises(UserError, match="--trajectory K"):
        read_frames(tmp_path / "missing.h5")


def test_closed_contours_are_closed():
    theta = 2 * np.pi * np.arange(12) / 12
    ring = np.column_stack([np.cos(theta), np.sin(theta)])
    line = np.column_stack([np.linspace(0, 5, 6), np.full(6, 3.0)])
    links = contour_links(np.vstack([ring, line]), np.r_[np.zeros(12, int), np.ones(6, int)],
                          np.r_[np.arange(12), np.arange(20, 26)])
    pairs = {tuple(p) for p in links}
    assert (11, 0) in pairs and (17, 12) not in pairs and len(pairs) == 11 + 1 + 5
