"""The Atmosphere module and SkyConfig: presets, explicit construction, refused input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from conftest import alien_atmosphere


def test_bruneton2017_reference_values():
    # The reference atmosphere of every validated comparison (DESIGN.md's default Earth).
    atm = skyjax.Atmosphere.bruneton2017()
    np.testing.assert_allclose(atm.rayleigh_scattering, [5.802e-6, 13.558e-6, 33.1e-6], rtol=1e-3)
    np.testing.assert_allclose(atm.mie_scattering, 3.996e-6, rtol=1e-6)
    np.testing.assert_allclose(atm.mie_extinction, 4.44e-6, rtol=1e-6)
    assert float(atm.rayleigh_scale_height_m) == 8000.0 and float(atm.mie_scale_height_m) == 1200.0
    assert float(atm.mie_g) == pytest.approx(0.8)
    assert float(atm.bottom_radius_m) == 6.36e6 and float(atm.top_radius_m) == 6.42e6
    # ASTM G-173 extraterrestrial irradiance near 550 nm is about 1.86 W m^-2 nm^-1.
    assert 1.75 < float(atm.solar_irradiance[1]) < 1.95
    assert float(atm.rayleigh_depolarization) == 0.0 and np.all(np.asarray(atm.ozone_absorption) == 0.0)


def test_spectral_preset_and_hazy():
    wl = np.linspace(400, 700, 16)
    atm = skyjax.Atmosphere.bruneton2017(wl)
    assert atm.rayleigh_scattering.shape == (16,)
    ratio = np.asarray(atm.rayleigh_scattering[0] / atm.rayleigh_scattering[-1])
    assert ratio == pytest.approx((700 / 400) ** 4, rel=1e-5)
    # Bodhaine's air scatters more steeply than lambda^-4 (the refractive index and the King factor
    # both grow toward the blue): Table 3's sigma 1.6738e-26 / 1.6926e-27 cm^2 at 400 / 700 nm is
    # (7/4)^4.094.
    earth = skyjax.Atmosphere.earth(wl)
    exponent = np.log(float(earth.rayleigh_scattering[0] / earth.rayleigh_scattering[-1])) / np.log(700 / 400)
    assert exponent == pytest.approx(np.log(1.6738e-26 / 1.6926e-27) / np.log(700 / 400), abs=1e-3)
    assert float(skyjax.Atmosphere.hazy().aerosol_density) > 1.0


def test_explicit_arrays_and_broadcasting(alien):
    assert alien.num_wavelengths == 3
    assert alien.ground_albedo.shape == (3,) and alien.ozone_absorption.shape == (3,)
    d = alien.to_dict()
    again = skyjax.Atmosphere.from_dict(d)
    for name in ("rayleigh_scattering", "mie_g", "bottom_radius_m"):
        np.testing.assert_array_equal(getattr(again, name), getattr(alien, name))


@pytest.mark.parametrize(
    "change, name",
    [
        (dict(aerosol_density=-1.0), "aerosol_density"),
        (dict(aerosol_density=float("nan")), "aerosol_density"),
        (dict(mie_g=1.0), "mie_g"),
        (dict(mie_g=-1.5), "mie_g"),
        (dict(top_radius_m=3_390_000.0), "top_radius_m"),
        (dict(wavelengths_nm=[]), "wavelengths_nm"),
        (dict(rayleigh_scattering=[1e-6, 2e-6]), "rayleigh_scattering"),
        (dict(mie_extinction=[1e-6, 1e-6, 1e-6]), "mie_extinction"),
        (dict(ground_albedo=1.5), "ground_albedo"),
        (dict(mie_phase_function="rayleigh"), "mie_phase_function"),
    ],
)
def test_invalid_atmosphere_is_refused_naming_the_parameter(change, name):
    with pytest.raises(ValueError, match=name):
        alien_atmosphere(**change)


def test_invalid_config_is_refused():
    with pytest.raises(ValueError, match="shell_count"):
        skyjax.SkyConfig(shell_count=1)
    with pytest.raises(ValueError, match="elevation_range_deg"):
        skyjax.SkyConfig(elevation_range_deg=(10, 5))
    with pytest.raises(ValueError, match="orders"):
        skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=0))
    assert hash(skyjax.SkyConfig()) == hash(skyjax.SkyConfig())


def test_invalid_call_arguments_are_refused(alien):
    sun = skyjax.sun_direction(0, 30)
    with pytest.raises(ValueError, match="altitude_m"):
        skyjax.sky_map(alien, sun, altitude_m=-5.0)
    with pytest.raises(ValueError, match="sun_direction"):
        skyjax.sky_map(alien, jnp.array([0.0, 0.0, 2.0]))
    with pytest.raises(ValueError, match="view_directions"):
        skyjax.radiance(alien, sun, jnp.ones((4, 2)))
    with pytest.raises(ValueError, match="units"):
        skyjax.sky_map(alien, sun, units="lumens")


def test_atmosphere_is_a_pytree_of_arrays(alien):
    leaves = jax.tree_util.tree_leaves(alien)
    assert len(leaves) == 20 and all(eqx.is_array(x) for x in leaves)
    changed = eqx.tree_at(lambda a: a.aerosol_density, alien, jnp.asarray(2.0))
    assert float(changed.aerosol_density) == 2.0 and changed.mie_phase_function == alien.mie_phase_function


def test_invalid_values_are_refused_inside_jit():
    # Values swapped in with tree_at bypass the constructor; the jitted render checks them.
    atm = skyjax.Atmosphere.earth()
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), map_shape=(4, 4), shell_count=4)
    sun = skyjax.sun_direction(0.0, 30.0)
    for name, value in [("aerosol_density", -0.5), ("mie_g", 1.0), ("top_radius_m", 6.0e6)]:
        bad = eqx.tree_at(lambda a: getattr(a, name), atm, jnp.asarray(value))
        with pytest.raises(Exception, match=name):
            skyjax.sky_map(bad, sun, config).radiance.block_until_ready()

    @jax.jit
    def zenith(density):
        a = eqx.tree_at(lambda a: a.aerosol_density, atm, density)
        return skyjax.radiance(a, sun, jnp.array([0.0, 0.0, 1.0]), config)

    assert np.all(np.isfinite(np.asarray(zenith(1.0))))
    with pytest.raises(Exception, match="aerosol_density"):
        zenith(-1.0).block_until_ready()

    # Every rule of the Atmosphere is one runtime check when traced: it names the broken field,
    # the first in the rules' order where several are broken.
    @jax.jit
    def zenith_with(g, albedo):
        a = eqx.tree_at(lambda a: (a.mie_g, a.ground_albedo), atm, (g, albedo))
        return skyjax.radiance(a, sun, jnp.array([0.0, 0.0, 1.0]), config)

    assert np.all(np.isfinite(np.asarray(zenith_with(0.7, 0.3))))
    with pytest.raises(Exception, match="ground_albedo must be in"):
        zenith_with(0.7, 1.5).block_until_ready()
    with pytest.raises(Exception, match="mie_g must be in"):
        zenith_with(1.2, 1.5).block_until_ready()


def test_quality_presets():
    # The presets are measured points of accuracy against time (SkyConfig.preset's docstring);
    # here: they build valid configurations, take overrides, and unknown names are refused.
    default = skyjax.SkyConfig.preset("default")
    assert default == skyjax.SkyConfig() and default.scattering == skyjax.DiscreteOrdinates()
    fast = skyjax.SkyConfig.preset("fast")
    assert isinstance(fast.scattering, skyjax.DiscreteOrdinates) and fast.shell_count == 20
    assert skyjax.SkyConfig.preset("single") == skyjax.SkyConfig(scattering=skyjax.SingleScattering())
    seed = skyjax.SkyConfig.preset("seed")
    assert seed.scattering == skyjax.ExactOrders(orders=2, n_omega=15) and seed.shell_count == 40 and seed.map_shape == (32, 60)
    high = skyjax.SkyConfig.preset("high").scattering
    assert high.orders == 5 and high.phase_normalization
    assert skyjax.SkyConfig.preset("reference", map_shape=(8, 16)).map_shape == (8, 16)
    assert skyjax.SkyConfig.preset("draft").scattering == skyjax.SingleScattering()
    with pytest.raises(ValueError, match="draft"):
        skyjax.SkyConfig.preset("ultra")


def test_a_dictionary_without_a_method_is_single_scattering():
    # SkyConfig() is DiscreteOrdinates now; the versions whose default was single scattering wrote
    # dictionaries (file headers, plans, the planner's candidates) without a "scattering" key, and
    # they must read back as what they meant, not as the new default.
    old = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12).to_dict()
    del old["scattering"]
    assert skyjax.SkyConfig.from_dict(old).scattering == skyjax.SingleScattering()
    assert skyjax.SkyConfig.from_dict({"shell_count": 10}) == skyjax.SkyConfig(shell_count=10, scattering=skyjax.SingleScattering())
    # What this version writes names its method, the default's included.
    assert skyjax.SkyConfig.from_dict(skyjax.SkyConfig().to_dict()) == skyjax.SkyConfig()
    # Without the "multiple" effect the only method allowed, single scattering, is the default.
    assert skyjax.SkyConfig(effects={"rayleigh", "mie"}).scattering == skyjax.SingleScattering()
