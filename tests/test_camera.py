"""The pinhole camera: pointing conventions and pixel <-> direction round trips."""

import numpy as np
import pytest

import skyjax


def test_axis_and_conventions():
    cam = skyjax.PinholeCamera(fov_deg=60.0, yaw_deg=90.0, pitch_deg=0.0, roll_deg=0.0, width=5, height=3)
    dirs, _ = cam.directions()
    np.testing.assert_allclose(dirs[1, 2], [1.0, 0.0, 0.0], atol=1e-6)  # the centre looks east
    assert float(dirs[1, 4, 1]) < 0 and float(dirs[0, 2, 2]) > 0  # right of east is south; top is up
    # The horizontal edges lie at fov / 2 from the axis.
    edge = np.arctan2(np.asarray(dirs[1, -1, 1]) * -1, np.asarray(dirs[1, -1, 0]))
    up = skyjax.PinholeCamera(fov_deg=60.0, yaw_deg=0.0, pitch_deg=90.0, roll_deg=0.0, width=5, height=5)
    np.testing.assert_allclose(up.directions()[0][2, 2], [0.0, 0.0, 1.0], atol=1e-6)
    assert 0 < edge < np.deg2rad(30.0)


def test_roll_turns_the_image():
    level = skyjax.PinholeCamera(fov_deg=40.0, yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, width=9, height=9)
    rolled = skyjax.PinholeCamera(fov_deg=40.0, yaw_deg=0.0, pitch_deg=0.0, roll_deg=90.0, width=9, height=9)
    # Rolled clockwise by 90 degrees (the right edge dips), the image's top looks where the level
    # camera's right edge looked, and its right edge where the level camera's bottom looked.
    np.testing.assert_allclose(rolled.directions()[0][0, 4], level.directions()[0][4, 8], atol=1e-6)
    np.testing.assert_allclose(rolled.directions()[0][4, 8], level.directions()[0][8, 4], atol=1e-6)


def test_pixel_direction_round_trip():
    cam = skyjax.PinholeCamera(fov_deg=75.0, yaw_deg=212.0, pitch_deg=17.0, roll_deg=-8.0, width=64, height=40)
    dirs, _ = cam.directions()
    row, col, inside = cam.pixel_from_direction(dirs)
    rows, cols = np.meshgrid(np.arange(40) + 0.5, np.arange(64) + 0.5, indexing="ij")
    np.testing.assert_allclose(row, rows, atol=1e-3)
    np.testing.assert_allclose(col, cols, atol=1e-3)
    assert bool(np.all(inside))
    _, _, behind = cam.pixel_from_direction(-dirs[20, 32])
    assert not bool(behind)
    with pytest.raises(ValueError, match="fov_deg"):
        skyjax.PinholeCamera(fov_deg=190.0, yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, width=4, height=4)


def test_render_through_a_pinhole_camera():
    cam = skyjax.PinholeCamera(fov_deg=50.0, yaw_deg=180.0, pitch_deg=20.0, roll_deg=0.0, width=13, height=9)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12)
    image = skyjax.render_image(skyjax.Atmosphere.earth(), skyjax.sun_direction(180.0, 20.0), config, camera=cam, sun_disk=True)
    L = np.asarray(image.radiance)
    assert L.shape == (9, 13, 3) and np.all(np.isfinite(L))
    assert L[4, 6].sum() > 100 * np.median(L.sum(axis=-1))  # the sun is in the middle of the frame
