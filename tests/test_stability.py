"""Hard cases stay finite, non-negative and differentiable; images have no seams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import skyjax

from helpers import views_from_zenith_azimuth, with_method

EPS_RAD = 1e-4
VIEWS = skyjax.direction(
    jnp.array([0.0, 90.0, 180.0, 0.0, 90.0, 180.0, 45.0, 45.0]) * np.pi / 180,
    jnp.array([0.0, EPS_RAD, -EPS_RAD, np.pi / 2, -np.pi / 2, 0.0, 0.3, -0.3]),
)
SMALL = skyjax.SkyConfig(shell_count=12)


def _finite_nonnegative(x):
    x = np.asarray(x)
    return bool(np.all(np.isfinite(x)) and np.all(x >= 0))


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


@pytest.mark.parametrize(
    "change",
    [dict(aerosol_density=0.0), dict(aerosol_density=1e-6), dict(aerosol_density=10.0), dict(aerosol_density=100.0),
     dict(rayleigh_scale_height_m=100.0, mie_scale_height_m=100.0), dict(rayleigh_scale_height_m=5e4, mie_scale_height_m=5e4),
     dict(mie_g=0.0), dict(mie_g=0.99), dict(mie_g=-0.5), dict(ground_albedo=0.0), dict(ground_albedo=1.0)],
)
def test_extreme_parameters_with_multiple_scattering(change):
    atm = skyjax.Atmosphere.earth(**change)
    config = SMALL.replace(scattering=skyjax.IsotropicMultiple(table_shape=(6, 8), directions=8, shells=6))
    for elevation in [45.0, -0.25, -6.0]:
        sun = skyjax.sun_direction(0.0, elevation)
        assert _finite_nonnegative(skyjax.radiance(atm, sun, VIEWS, config))
        g = jax.grad(lambda a: jnp.sum(skyjax.radiance(a, sun, VIEWS, config)))(atm)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g)), (change, elevation)


@pytest.mark.parametrize("config", [skyjax.SkyConfig(shell_count=2), skyjax.SkyConfig(shell_count=1000, map_shape=(4, 4)),
                                    skyjax.SkyConfig(map_shape=(4, 4)), skyjax.SkyConfig(map_shape=(512, 1024), shell_count=8)])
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
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, altitude_m=2_000.0))
    assert np.max(np.abs(L[1:] / L[:-1] - 1)) < 0.01


def test_no_seam_when_the_viewer_crosses_a_shell():
    # Shells are at fixed altitudes; moving the viewer through one must not jump the radiance.
    config = skyjax.SkyConfig(shell_count=41, shell_placement="uniform")  # a shell every 1.5 km
    atm = skyjax.Atmosphere.earth()
    views = views_from_zenith_azimuth(np.array([0.0, 60.0, 89.0, 95.0]), np.array([0.0, 90.0, 180.0, 270.0]))
    sun = skyjax.sun_direction(100.0, 20.0)
    around = [skyjax.radiance(atm, sun, views, config, altitude_m=h) for h in (2_999.0, 3_000.0, 3_001.0)]
    ratio = np.asarray(around[2]) / np.asarray(around[0])
    assert np.max(np.abs(ratio - 1)) < 2e-3


@settings(max_examples=12, deadline=None)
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
    config = skyjax.SkyConfig(shell_count=shells, shell_placement=placement)
    L = skyjax.radiance(atm, skyjax.sun_direction(77.0, sun_elevation), VIEWS, config, altitude_m=altitude)
    assert _finite_nonnegative(L)


SECOND = skyjax.SkyConfig(shell_count=8, scattering=skyjax.ExactOrders(orders=2, n_omega=8, table_shape=(6, 8, 6, 4), shells=6))
ISOTROPIC = SMALL.replace(scattering=skyjax.IsotropicMultiple(table_shape=(6, 8), directions=8, shells=6))


FOURTH = with_method(SECOND, orders=4)


# Four orders (72 s, mostly compiling their gradient) are marked slow.
@pytest.mark.parametrize("config", [SECOND, ISOTROPIC, pytest.param(FOURTH, marks=pytest.mark.slow)])
def test_higher_orders_at_twilight_and_from_space(config):
    atm = skyjax.Atmosphere.earth()

    def total(a, el, altitude):
        return jnp.sum(skyjax.radiance(a, skyjax.sun_direction(30.0, el), VIEWS, config, altitude_m=altitude))

    grad = jax.jit(jax.grad(total))
    # Four orders cost the most to differentiate: the horizon and the deepest twilight only.
    for el in ([0.0, -18.0] if config is FOURTH else [0.0, -6.0, -18.0]):
        for altitude in [10.0, 1_000_000.0]:
            L = skyjax.radiance(atm, skyjax.sun_direction(30.0, el), VIEWS, config, altitude_m=altitude)
            assert _finite_nonnegative(L), (el, altitude)
            g = grad(atm, el, altitude)
            assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g)), (el, altitude)


# Four orders read the same tables and gathering as the second order (test_orders checks their
# float64 physics); in float32 vs float64 the second order and the isotropic table are checked.
# The second order (12 s) is slow: the isotropic table keeps the check in the default run, and the
# exact orders run in float32 there (finite, non-negative) in test_higher_orders_at_twilight_and_from_space
# and test_exact_orders_with_the_sun_near_the_zenith_are_finite.
@pytest.mark.parametrize("config", [pytest.param(SECOND, marks=pytest.mark.slow), ISOTROPIC], ids=["second order", "isotropic"])
def test_higher_orders_float32_agrees_with_float64(config):
    # Same tolerance as single scattering (1e-4 relative): the tables add interpolation, not
    # cancellation.
    views = views_from_zenith_azimuth(np.array([0.0, 45.0, 85.0, 120.0])[:, None], np.array([0.0, 90.0, 180.0])[None, :])
    out = {}
    for x64 in (False, True):
        with jax.enable_x64(x64):
            atm = skyjax.Atmosphere.earth()
            out[x64] = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 20.0), views, config), dtype=np.float64)
    rel = np.abs(out[False] / out[True] - 1)
    assert rel.max() < 1e-4, rel.max()


def test_float32_agrees_with_float64_over_the_hard_grid():
    # Sun from 90 to -18 degrees, viewers from the ground to 1000 km, views at the horizon and
    # +-1e-4 rad around it: measured 1.6e-4 relative at most (median 2e-7) wherever the radiance
    # is above 1e-7 of the grid's maximum; below that, absolute agreement to 1e-7 of the maximum.
    out = {}
    for x64 in (False, True):
        with jax.enable_x64(x64):
            atm = skyjax.Atmosphere.earth()
            out[x64] = np.array([
                np.asarray(skyjax.radiance(atm, skyjax.sun_direction(30.0, el), VIEWS, SMALL, altitude_m=alt), dtype=np.float64)
                for el in (90.0, 0.0, -0.25, -6.0, -12.0, -18.0)
                for alt in (0.0, 10.0, 8_000.0, 60_000.0, 100_000.0, 1_000_000.0)
            ])
    lo, hi = out[False], out[True]
    big = hi > 1e-7 * hi.max()
    assert np.max(np.abs(lo[big] / hi[big] - 1)) < 1e-3
    assert np.max(np.abs(lo - hi)[~big]) < 1e-7 * hi.max()


def test_from_space_the_limb_is_bright_and_empty_space_dark():
    atm = skyjax.Atmosphere.earth()
    R, h0 = 6.36e6, 1.0e6
    r0 = R + h0
    mu_limb = -np.sqrt(1.0 - ((R + 20_000.0) / r0) ** 2)  # grazing 20 km above the ground
    views = jnp.array([[0.0, np.sqrt(1 - mu_limb**2), mu_limb], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 20.0), views, SMALL, altitude_m=h0))
    limb, nadir, space = L
    assert np.all(space == 0.0)
    assert np.all(limb > 3 * nadir) and np.all(nadir > 0)


def test_exact_orders_with_the_sun_near_the_zenith_are_finite():
    # A sun within a fraction of a degree of the zenith leaves sin(sun zenith) ~ 1e-4 in float32:
    # the local frame of the gathered directions must stay a unit vector there (it did not, and
    # the aerosol's phase function of a cosine > 1 was NaN).
    views = skyjax.SkyConfig(map_shape=(16, 32))
    from skyjax._sky import map_directions

    dirs = map_directions(views, jnp.float32)[2]
    config = with_method(SECOND, orders=3, n_omega=6).replace(shell_count=12)
    for aerosol in (0.0,):  # the aerosol's phase is computed (and was NaN) even without aerosol
        atm = skyjax.Atmosphere.earth(aerosol_density=aerosol, ground_albedo=0.3)
        for elevation in (89.99,):
            L = skyjax.radiance(atm, skyjax.sun_direction(180.0, elevation), dirs, config)
            assert _finite_nonnegative(L), (aerosol, elevation)
