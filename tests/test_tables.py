"""Tables computed once, then many suns and views: the same sky as the one-call functions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
import equinox as eqx
from skyjax._sky import radiance_body, radiance_from_tables_body, sky_tables_body

from helpers import views_from_zenith_azimuth

VIEWS = views_from_zenith_azimuth(np.array([0.0, 45.0, 85.0, 100.0])[:, None], np.array([0.0, 90.0, 180.0])[None, :])
SINGLE = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12, map_shape=(6, 8))
ISOTROPIC = SINGLE.replace(scattering=skyjax.IsotropicMultiple(table_shape=(8, 8), directions=16, shells=8))


# sky_tables keeps whatever precompute_tables builds (the exact orders' tables too) and
# radiance_from_tables hands it to the same radiance_for_views; exact orders cost 35 s more here,
# the isotropic table 20 s (slow: the code path is the same as single scattering's).
@pytest.mark.parametrize("config", [SINGLE, pytest.param(ISOTROPIC, marks=pytest.mark.slow)], ids=["single", "isotropic"])
def test_from_tables_equals_one_call(config):
    atm = skyjax.Atmosphere.earth(ground_albedo=0.3)
    tables = skyjax.sky_tables(atm, config)
    for elevation, altitude in [(30.0, 10.0), (2.0, 3000.0), (-3.0, 10.0)]:
        sun = skyjax.sun_direction(120.0, elevation)
        expected = np.asarray(skyjax.radiance(atm, sun, VIEWS, config, altitude_m=altitude, units="absolute"))
        got = np.asarray(skyjax.radiance_from_tables(tables, sun, VIEWS, altitude_m=altitude, units="absolute"))
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=0)


def test_sky_map_from_tables_equals_sky_map():
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 20.0)
    np.testing.assert_allclose(np.asarray(skyjax.sky_map_from_tables(skyjax.sky_tables(atm, SINGLE), sun).radiance),
                               np.asarray(skyjax.sky_map(atm, sun, SINGLE).radiance), rtol=1e-5, atol=0)


def test_tables_are_built_once_and_new_suns_do_not_recompile():
    atm = skyjax.Atmosphere.earth()
    def traces():
        return {f.__name__: eqx.debug.get_num_traces(f) for f in (sky_tables_body, radiance_from_tables_body, radiance_body)}

    before = traces()
    tables = skyjax.sky_tables(atm, ISOTROPIC)
    for elevation in (5.0, 25.0, 60.0):
        jax.block_until_ready(skyjax.radiance_from_tables(tables, skyjax.sun_direction(0.0, elevation), VIEWS, altitude_m=elevation))
    after = traces()
    assert after["sky_tables_body"] - before["sky_tables_body"] <= 1
    assert after["radiance_from_tables_body"] - before["radiance_from_tables_body"] <= 1
    assert after["radiance_body"] == before["radiance_body"]


# 11 s with single scattering, 22 s through the isotropic table: slow. The default run keeps the
# tables' radiance equal to the one call's (test_from_tables_equals_one_call).
@pytest.mark.slow
@pytest.mark.parametrize("config", [SINGLE, ISOTROPIC], ids=["single", "isotropic"])
def test_gradient_through_the_tables_equals_the_one_call_gradient(config):
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 15.0)

    def via_tables(density):
        a = skyjax.Atmosphere.earth(aerosol_density=density)
        return jnp.sum(skyjax.radiance_from_tables(skyjax.sky_tables(a, config), sun, VIEWS))

    def one_call(density):
        return jnp.sum(skyjax.radiance(skyjax.Atmosphere.earth(aerosol_density=density), sun, VIEWS, config))

    g_tables, g_call = jax.grad(via_tables)(1.0), jax.grad(one_call)(1.0)
    assert np.isfinite(g_tables) and g_tables != 0.0
    np.testing.assert_allclose(g_tables, g_call, rtol=1e-4)
    del atm


def test_bad_input_is_named():
    atm = skyjax.Atmosphere.earth()
    tables = skyjax.sky_tables(atm, SINGLE)
    with pytest.raises(TypeError, match="tables must be a skyjax.SkyTables"):
        skyjax.radiance_from_tables(atm, skyjax.sun_direction(0.0, 10.0), VIEWS)
    with pytest.raises(ValueError, match="sun_direction must be a finite unit ENU vector"):
        skyjax.radiance_from_tables(tables, jnp.array([0.0, 0.0, 2.0]), VIEWS)
    with pytest.raises(ValueError, match="altitude_m must be finite and >= 0"):
        skyjax.sky_map_from_tables(tables, skyjax.sun_direction(0.0, 10.0), altitude_m=-5.0)
    with pytest.raises(TypeError, match="config must be a skyjax.SkyConfig"):
        skyjax.sky_tables(atm, "fast")
