"""Sun-disk limb darkening (Neckel & Labs 1994): the data, the profile, and the disk's irradiance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._image import sun_disk_radiance_with_transmittance
from skyjax._limb import (
    limb_darkened_disk,
    limb_darkening,
    limb_darkening_coefficients,
    limb_darkening_table,
    mean_intensity_ratio,
)


def test_table_rows_are_consistent_with_their_disk_averages():
    # Each row's polynomial is 1 at the disk centre, and its disk average 2 sum A_k / (k + 2)
    # reproduces the paper's separately tabulated ratio (4 digits: 1e-4).
    wl, a, tabulated = limb_darkening_table()
    assert len(wl) == 30 and np.all(np.diff(wl) > 0)
    np.testing.assert_allclose(a.sum(axis=1), 1.0, atol=3e-5)
    np.testing.assert_allclose(np.asarray(mean_intensity_ratio(jnp.asarray(a))), tabulated, atol=1e-4)


def test_profile_is_the_darkening_the_sun_shows():
    # Centre 1, limb 0.26 at 550 nm (the linear law's u = 0.6 gives a disk average 1 - u/3 = 0.80,
    # as tabulated at 542 nm), monotone in mu, and darker toward the blue.
    c = limb_darkening_coefficients(jnp.array([450.0, 550.0, 700.0]))
    mu = jnp.linspace(0.0, 1.0, 101)
    profile = np.asarray(limb_darkening(c, mu))  # [101, 3]
    np.testing.assert_allclose(profile[-1], 1.0, rtol=1e-6)
    assert np.all(np.diff(profile, axis=0) > 0)
    assert 0.24 < profile[0, 1] < 0.29 and np.all(np.diff(profile[:50], axis=1) > 0)
    assert float(mean_intensity_ratio(c)[1]) == pytest.approx(0.80, abs=0.01)
    with pytest.raises(ValueError, match=r"wavelengths_nm must lie in \[303.327, 1098.95\] nm"):
        limb_darkening_coefficients(jnp.array([300.0, 550.0]))


@pytest.mark.parametrize("radius", [0.004675, 0.02])
def test_disk_integrates_to_the_transmitted_irradiance(x64, radius):
    # Sum of radiance x solid angle over a fine tangent-plane grid around the sun: the limb-darkened
    # disk carries exactly the uniform disk's irradiance. 401^2 cells over 2.4 a: the disk's edge
    # (where the profile drops from 0.1-0.4 to 0) cuts the cells irregularly, an error measured
    # below 1.3e-4 from 201^2 to 801^2 cells; the solid angle of a cell is dx dy cos^3(theta) (a
    # correction of 1e-4 at 0.02 rad, included). Without the 1 / m normalisation it would be 25 % off.
    sun = np.array([0.3, -0.4, np.sqrt(1 - 0.25)])
    e1 = np.cross(sun, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(sun, e1)
    x = np.linspace(-1.2, 1.2, 401) * radius
    dx = x[1] - x[0]
    X, Y = np.meshgrid(x, x)
    rays = sun + X[..., None] * e1 + Y[..., None] * e2
    norm = np.linalg.norm(rays, axis=-1, keepdims=True)
    solid_angle = dx * dx / norm[..., 0] ** 3
    c = limb_darkening_coefficients(jnp.array([400.0, 550.0, 800.0]))
    disk = np.asarray(limb_darkened_disk(c, jnp.asarray(sun), jnp.asarray(rays / norm), radius))
    np.testing.assert_allclose(np.sum(disk * solid_angle[..., None], axis=(0, 1)), 1.0, rtol=2e-4)
    # At the centre: 1 / (pi a^2 m), brighter than the uniform disk by 1 / m (1.25 at 550 nm).
    centre = np.asarray(limb_darkened_disk(c, jnp.asarray(sun), jnp.asarray(sun), radius))
    np.testing.assert_allclose(centre * np.pi * radius**2, 1.0 / np.asarray(mean_intensity_ratio(c)), rtol=1e-9)
    assert 1.2 < centre[1] * np.pi * radius**2 < 1.3


def test_sun_disk_radiance_option_and_gradient(x64):
    atm = skyjax.Atmosphere.earth([450.0, 550.0, 650.0])
    sun = skyjax.sun_direction(120.0, 35.0)
    near = skyjax.direction(jnp.deg2rad(120.0 + 0.1), jnp.deg2rad(35.0))  # 0.08 deg from the centre
    transmitted = jnp.array([0.7, 0.8, 0.85])
    views = jnp.stack([sun, near])
    uniform = sun_disk_radiance_with_transmittance(atm, sun, views, transmitted)
    darkened = sun_disk_radiance_with_transmittance(atm, sun, views, transmitted, limb_darkening=True)
    assert np.all(np.asarray(darkened[0] > uniform[0])) and np.all(np.asarray(darkened[1] < darkened[0]))
    np.testing.assert_allclose(uniform[0], transmitted / (np.pi * 0.004675**2), rtol=1e-12)
    # Differentiable in the disk's size, also at its very edge (mu = 0.045): equal to a central
    # difference (the profile is smooth inside the disk).
    across = jnp.cross(sun, jnp.array([0.0, 0.0, 1.0]))
    edge = sun + 0.999 * 0.004675 * across / jnp.linalg.norm(across)
    edge = edge / jnp.linalg.norm(edge)
    c = limb_darkening_coefficients(atm.wavelengths_nm)

    @jax.jit
    def f(a):
        return jnp.sum(limb_darkened_disk(c, sun, edge, a))

    grad = jax.jit(jax.grad(f))(0.004675)
    fd = (f(0.004675 + 1e-9) - f(0.004675 - 1e-9)) / 2e-9
    assert np.isfinite(float(grad)) and float(grad) == pytest.approx(float(fd), rel=1e-5)
