"""Hard cases stay finite, non-negative and differentiable; images have no seams (single scattering
and the views; the multiple-scattering methods are in test_stability_orders.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import skyjax

from helpers import HARD_VIEWS, finite_nonnegative, views_from_zenith_azimuth

VIEWS = HARD_VIEWS
SMALL = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12)
_finite_nonnegative = finite_nonnegative


def _total_small(a, sun, altitude):
    return jnp.sum(skyjax.radiance(a, sun, VIEWS, SMALL, altitude_m=altitude))


# The sun is an argument (as radiance receives it), not a constant of each case's program: one
# compile serves the six elevations (it was one each, 75 s in all).
_GRAD_SMALL = jax.jit(jax.grad(_total_small))


@pytest.mark.parametrize("sun_elevation", [90.0, 0.0, -0.25, -6.0, -12.0, -18.0])
def test_sun_elevations_and_viewer_altitudes(sun_elevation):
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(30.0, sun_elevation)
    for altitude in [0.0, 10.0, 8_000.0, 60_000.0, 100_000.0, 1_000_000.0]:
        assert _finite_nonnegative(skyjax.radiance(atm, sun, VIEWS, SMALL, altitude_m=altitude)), altitude
        g = _GRAD_SMALL(atm, sun, altitude)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g)), altitude


SMALL_MULTIPLE = SMALL.replace(scattering=skyjax.IsotropicMultiple(table_shape=(6, 8), directions=8, shells=6))
# One compiled gradient for every case (an eager jax.grad dispatched its backward pass op by op:
# 65 programs, 44 s).
_GRAD_SMALL_MULTIPLE = jax.jit(jax.grad(lambda a, sun: jnp.sum(skyjax.radiance(a, sun, VIEWS, SMALL_MULTIPLE))))


@pytest.mark.parametrize(
    "change",
    [dict(aerosol_density=0.0), dict(aerosol_density=1e-6), dict(aerosol_density=10.0), dict(aerosol_density=100.0),
     dict(rayleigh_scale_height_m=100.0, mie_scale_height_m=100.0), dict(rayleigh_scale_height_m=5e4, mie_scale_height_m=5e4),
     dict(mie_g=0.0), dict(mie_g=0.99), dict(mie_g=-0.5), dict(ground_albedo=0.0), dict(ground_albedo=1.0)],
)
# The sun at -6 deg is flagged (skyjax.AccuracyWarning): what is tested here is that it stays finite.
@pytest.mark.filterwarnings("ignore::skyjax.AccuracyWarning")
def test_extreme_parameters_with_multiple_scattering(change):
    atm = skyjax.Atmosphere.earth(**change)
    for elevation in [45.0, -0.25, -6.0]:
        sun = skyjax.sun_direction(0.0, elevation)
        assert _finite_nonnegative(skyjax.radiance(atm, sun, VIEWS, SMALL_MULTIPLE))
        g = _GRAD_SMALL_MULTIPLE(atm, sun)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g)), (change, elevation)


@pytest.mark.parametrize("config", [SMALL.replace(shell_count=2), SMALL.replace(shell_count=1000, map_shape=(4, 4)),
                                    SMALL.replace(shell_count=40, map_shape=(4, 4)), SMALL.replace(map_shape=(512, 1024), shell_count=8)])
def test_tiny_and_huge_configurations(config):
    sky = skyjax.sky_map(skyjax.Atmosphere.earth(), skyjax.sun_direction(0.0, 15.0), config)
    assert sky.radiance.shape[:2] == config.map_shape
    assert _finite_nonnegative(sky.radiance) and float(sky.radiance.max()) > 0


def test_no_seam_across_the_horizon_from_altitude():
    # From 2 km the ground's edge is 1.4 degrees below the horizon: across the geometric horizon
    # the sky is smooth (neighbours 0.01 degree apart differ by < 1 %).
    atm = skyjax.Atmosphere.earth()
    elevation = np.deg2rad(np.linspace(-0.3, 0.3, 61))
    views = skyjax.direction(jnp.full(elevation.shape, 1.0), jnp.asarray(elevation))
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, SMALL.replace(shell_count=40), altitude_m=2_000.0))
    assert np.max(np.abs(L[1:] / L[:-1] - 1)) < 0.01


def test_no_seam_when_the_viewer_crosses_a_shell():
    # Shells are at fixed altitudes; moving the viewer through one must not jump the radiance.
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=41, shell_placement="uniform")  # a shell every 1.5 km
    atm = skyjax.Atmosphere.earth()
    views = views_from_zenith_azimuth(np.array([0.0, 60.0, 89.0, 95.0]), np.array([0.0, 90.0, 180.0, 270.0]))
    sun = skyjax.sun_direction(100.0, 20.0)
    around = [skyjax.radiance(atm, sun, views, config, altitude_m=h) for h in (2_999.0, 3_000.0, 3_001.0)]
    ratio = np.asarray(around[2]) / np.asarray(around[0])
    assert np.max(np.abs(ratio - 1)) < 2e-3


@settings(max_examples=8, deadline=None)
@given(
    aerosol=st.floats(0.0, 50.0),
    rayleigh_height=st.floats(500.0, 40_000.0),
    mie_height=st.floats(100.0, 20_000.0),
    g=st.floats(-0.9, 0.95),
    albedo=st.floats(0.0, 1.0),
    sun_elevation=st.floats(-20.0, 90.0),
    altitude=st.floats(0.0, 2e5),
    shells=st.sampled_from([2, 7, 31]),
    placement=st.sampled_from(["quadratic", "uniform", "exponential"]),
)
def test_random_valid_skies_are_finite_and_non_negative(aerosol, rayleigh_height, mie_height, g, albedo,
                                                        sun_elevation, altitude, shells, placement):
    atm = skyjax.Atmosphere.earth(aerosol_density=aerosol, rayleigh_scale_height_m=rayleigh_height,
                                  mie_scale_height_m=mie_height, mie_g=g, ground_albedo=albedo)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=shells, shell_placement=placement)
    L = skyjax.radiance(atm, skyjax.sun_direction(77.0, sun_elevation), VIEWS, config, altitude_m=altitude)
    assert _finite_nonnegative(L)
