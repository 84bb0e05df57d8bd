"""Gradients with respect to every physical parameter: finite everywhere on a hard grid, and equal
to finite differences where the sky is smooth; float32 agrees with float64."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from conftest import alien_atmosphere
from helpers import views_from_zenith_azimuth

# Views at and around the horizon (from 10 m the ground is hit below -0.1 deg), straight up and
# down, toward and away from the sun.
HARD_VIEWS = views_from_zenith_azimuth(
    np.array([0.0, 45.0, 89.0, 89.99, 90.0, 90.01, 91.0, 135.0, 180.0])[:, None], np.array([0.0, 90.0, 180.0])[None, :]
)
CONFIG = skyjax.SkyConfig(shell_count=16, elevation_range_deg=(-90.0, 90.0), scattering=skyjax.SingleScattering())


def _total(atmosphere, sun_elevation_deg, altitude):
    sun = skyjax.sun_direction(10.0, sun_elevation_deg)
    return jnp.sum(jnp.log(skyjax.radiance(atmosphere, sun, HARD_VIEWS, CONFIG, altitude_m=altitude) + 1e-30))


@pytest.mark.parametrize("sun_elevation, altitude", [(30.0, 10.0), (0.0, 10.0), (-2.0, 10.0), (20.0, 0.0), (5.0, 20_000.0)])
def test_gradients_are_finite_for_every_parameter(x64, sun_elevation, altitude):
    atm = skyjax.Atmosphere.earth(ozone_absorption=[1e-7, 3e-7, 1e-8])
    grads = jax.grad(_total)(atm, sun_elevation, altitude)
    for name, g in zip(skyjax._atmosphere.ARRAY_FIELDS, jax.tree_util.tree_leaves(grads)):
        assert np.all(np.isfinite(np.asarray(g))), name


def test_zero_aerosol_has_finite_gradients(x64):
    atm = skyjax.Atmosphere.earth(aerosol_density=0.0)
    grads = jax.grad(_total)(atm, 10.0, 10.0)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree_util.tree_leaves(grads))
    assert float(grads.aerosol_density) != 0.0


def test_directional_derivative_matches_finite_differences(x64):
    # A JVP along a random direction in the space of all smooth parameters against a central
    # difference of step 1e-5 (relative), on views away from the ground-hit discontinuity. The
    # depolarised Rayleigh and two-term aerosol phase functions put every phase parameter inside
    # its range, so each gets a tangent.
    atm = alien_atmosphere(ozone_absorption=[2e-7, 1e-7, 5e-8], rayleigh_depolarization=0.03,
                           mie_phase_function="two_term_henyey_greenstein", mie_g2=-0.3, mie_lobe_weight=0.8)
    views = views_from_zenith_azimuth(np.array([0.0, 40.0, 75.0, 88.0]), np.array([0.0, 60.0, 170.0, 200.0]))
    sun = skyjax.sun_direction(150.0, 12.0)

    def f(a):
        return skyjax.radiance(a, sun, views, CONFIG, altitude_m=150.0)

    rng = np.random.default_rng(3)
    skip = {"wavelengths_nm", "solar_irradiance"}  # no effect in relative units
    tangent = jax.tree_util.tree_map(lambda x: jnp.asarray(rng.normal(size=np.shape(x))) * jnp.abs(x), atm)
    tangent = eqx.tree_at(lambda a: [getattr(a, n) for n in skip], tangent, [jnp.zeros_like(getattr(atm, n)) for n in skip])
    _, jvp = jax.jvp(f, (atm,), (tangent,))
    eps = 1e-5
    plus = f(jax.tree_util.tree_map(lambda x, t: x + eps * t, atm, tangent))
    minus = f(jax.tree_util.tree_map(lambda x, t: x - eps * t, atm, tangent))
    np.testing.assert_allclose(jvp, (plus - minus) / (2 * eps), rtol=1e-5, atol=1e-12)


def test_sun_direction_gradient_matches_finite_differences(x64):
    atm = skyjax.Atmosphere.earth()
    views = views_from_zenith_azimuth(np.array([0.0, 50.0, 85.0]), np.array([0.0, 100.0, 200.0]))

    def f(elevation):
        return jnp.sum(skyjax.radiance(atm, skyjax.sun_direction(200.0, elevation), views, CONFIG))

    for elevation in [40.0, 3.0, -1.0]:
        g = jax.grad(f)(elevation)
        fd = (f(elevation + 1e-4) - f(elevation - 1e-4)) / 2e-4
        assert float(g) == pytest.approx(float(fd), rel=1e-4)


def test_float32_agrees_with_float64():
    # Ordinary and low-sun skies over the whole sphere. Tolerance 1e-4 relative (median 1e-5):
    # float32 rounding of the ray distances (1e-7 of 1000 km) and optical depths accumulated over
    # ~80 segments.
    config = skyjax.SkyConfig(map_shape=(24, 16), elevation_range_deg=(-90, 90), scattering=skyjax.SingleScattering())
    results = {}
    for x64 in (False, True):
        with jax.enable_x64(x64):
            atm = skyjax.Atmosphere.earth()
            results[x64] = [np.asarray(skyjax.sky_map(atm, skyjax.sun_direction(0.0, el), config).radiance, dtype=np.float64)
                            for el in (45.0, 4.0)]
    for lo, hi in zip(results[False], results[True]):
        rel = np.abs(lo / hi - 1)
        assert np.median(rel) < 1e-5 and rel.max() < 1e-4, (np.median(rel), rel.max())
