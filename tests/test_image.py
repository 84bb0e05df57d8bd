"""Cameras and images: projection conventions, the sun disk's energy, map against per-pixel."""

import jax.numpy as jnp
import numpy as np
import pytest

import skyjax


def test_fisheye_orientation():
    dirs, mask = skyjax.fisheye_directions(101)
    dirs = np.asarray(dirs)
    np.testing.assert_allclose(dirs[50, 50], [0, 0, 1], atol=1e-3)  # zenith at the centre
    assert dirs[0, 50, 1] > 0.99  # north at the top edge, on the horizon
    assert dirs[50, 0, 0] > 0.99  # east on the left, seen from below
    assert not bool(mask[0, 0]) and bool(mask[50, 50])


def test_equirectangular_orientation():
    dirs, _ = skyjax.equirectangular_directions(8, 4)
    az, el = skyjax.azimuth_elevation(dirs)
    np.testing.assert_allclose(np.rad2deg(np.asarray(el[:, 0])), [67.5, 22.5, -22.5, -67.5], atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(np.asarray(az[0])), 22.5 + 45 * np.arange(8), atol=1e-4)


def test_sun_disk_carries_the_transmitted_beam():
    # Integrated over solid angle, the disk's radiance is the direct beam's transmittance, for the
    # true disk and for one widened to a pixel.
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 30.0)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering())
    T = np.asarray(skyjax.sun_transmittance(atm, sun, config))
    for radius in [0.0, 0.02]:
        extent = 1.5 * max(radius, 0.004675)
        u = np.linspace(-extent, extent, 801)
        du = u[1] - u[0]
        # Small patch around the sun: tangent-plane offsets.
        e1, e2 = np.array([1.0, 0, 0]), np.cross(np.asarray(sun), [1.0, 0, 0])
        e2 /= np.linalg.norm(e2)
        d = np.asarray(sun) + u[:, None, None] * e1 + u[None, :, None] * e2
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        L = np.asarray(skyjax.sun_disk_radiance(atm, sun, jnp.asarray(d, dtype=jnp.float32), config,
                                                min_angular_radius_rad=radius))
        np.testing.assert_allclose(L.sum(axis=(0, 1)) * du * du, T, rtol=1e-2)
    # Beer-Lambert along a 30-degree slant, against the vertical optical depth (<1 % sphericity)
    # from the viewer at 10 m: the exponential columns above 10 m and the ozone tent's.
    h_r, h_m = float(atm.rayleigh_scale_height_m), float(atm.mie_scale_height_m)
    tau = (np.asarray(atm.rayleigh_scattering) * h_r * (np.exp(-10 / h_r) - np.exp(-60000 / h_r))
           + np.asarray(atm.mie_extinction) * h_m * np.exp(-10 / h_m)
           + np.asarray(skyjax.vertical_optical_depth(atm, ("ozone",))[0]))
    np.testing.assert_allclose(T, np.exp(-tau / 0.5), rtol=1e-2)


def test_map_method_approximates_pixel_method():
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(90.0, 35.0)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), map_shape=(64, 120))
    exact = skyjax.render_image(atm, sun, config, projection="fisheye", height=40, method="pixel")
    fast = skyjax.render_image(atm, sun, config, projection="fisheye", height=40, method="map")
    mask = np.asarray(exact.mask)
    ratio = np.asarray(fast.radiance)[mask] / np.asarray(exact.radiance)[mask]
    assert np.median(np.abs(ratio - 1)) < 0.01 and np.max(np.abs(ratio - 1)) < 0.15


def test_zero_sizes_and_absolute_units_without_a_solar_spectrum_are_refused_by_name():
    atmosphere = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 30.0)
    for kwargs, name in ((dict(height=0), "height"), (dict(width=0), "width"), (dict(width=2.5), "width")):
        with pytest.raises(ValueError, match=rf"{name} must be an integer >= 1 \[pixels\]"):
            skyjax.render_image(atmosphere, sun, **kwargs)
        with pytest.raises(ValueError, match=rf"{name} must be an integer >= 1"):
            skyjax.render_batch(atmosphere, sun[None], **kwargs)
    # 3000 nm is outside the solar table (360-830 nm): absolute units would use a placeholder
    # irradiance of 1, so they are refused unless an irradiance is given; relative units work.
    infrared = skyjax.Atmosphere.earth([3000.0], ozone_du=0.0)
    with pytest.raises(ValueError, match=r"units='absolute' needs the solar irradiance at \[3000.0\] nm"):
        skyjax.radiance(infrared, sun, np.array([0.0, 0.0, 1.0]), units="absolute")
    with pytest.raises(ValueError, match="units='absolute' needs the solar irradiance"):
        skyjax.render_batch(infrared, sun[None], width=4, height=2, units="absolute")
    given = skyjax.Atmosphere.earth([3000.0], ozone_du=0.0, solar_irradiance=[0.002])
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=4, transmittance_shape=(8, 8))
    view = np.array([0.0, 0.0, 1.0])
    relative = np.asarray(skyjax.radiance(given, sun, view, config))
    absolute = np.asarray(skyjax.radiance(given, sun, view, config, units="absolute"))
    np.testing.assert_allclose(absolute, 0.002 * relative, rtol=1e-6)  # the definition of units="absolute"
