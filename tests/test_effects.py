"""The static set of effects (SkyConfig.effects) and the scene chooser (skyjax.choose_config).

Small configurations (8 x 16 map, 12 shells): every test compares two programs of the same
resolution, so the resolution's own error cancels. The ozone effect's physics (the twilight zenith
stays blue) is tested in tests/test_ozone.py; here its removal is tested.
"""

import dataclasses
import functools

import jax
import numpy as np
import pytest

import skyjax
from skyjax._scene import OUTPUTS, shadow_free_elevation_deg
from skyjax._transmittance import transmittance_table


def table_of(atm, config):
    return transmittance_table(atm, config.transmittance_shape, config.transmittance_steps, config.species)

jax.config.update("jax_enable_x64", False)  # the library's default precision, float32

SMALL = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), map_shape=(8, 16), shell_count=12, transmittance_shape=(32, 64))
WAVELENGTHS = (680.0, 550.0, 440.0)


@functools.lru_cache(maxsize=None)
def compiled_map(config, measure="flops"):
    """The sky map's radiance as one compiled program of (atmosphere, sun), and its XLA cost
    ``measure`` ("flops" or "transcendentals": the exp, log, sqrt and asin it evaluates)."""
    atm = skyjax.Atmosphere.earth(WAVELENGTHS)
    sun = skyjax.sun_direction(180.0, 30.0)
    compiled = jax.jit(lambda a, s: skyjax.sky_map(a, s, config).radiance).lower(atm, sun).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return compiled, float(cost[measure])


def sky(config, atm, elevation_deg):
    return np.asarray(compiled_map(config)[0](atm, skyjax.sun_direction(180.0, elevation_deg)))


def test_effects_are_validated_by_name():
    with pytest.raises(ValueError, match="effects has unknown names.*valid names"):
        skyjax.SkyConfig(effects={"rayleigh", "fog"})
    with pytest.raises(ValueError, match="'rayleigh' or 'mie'"):
        skyjax.SkyConfig(effects={"ozone"})
    with pytest.raises(ValueError, match="lacks 'multiple'"):
        skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2), effects=set(skyjax.EFFECTS) - {"multiple"})
    assert skyjax.SkyConfig().effects == frozenset(skyjax.EFFECTS)  # default: everything on
    assert skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple()).without("multiple").scattering == skyjax.SingleScattering()
    with pytest.raises(ValueError, match="output must be one of"):
        skyjax.Scene(output="panorama")
    with pytest.raises(ValueError, match="aerosol_density_range"):
        skyjax.Scene(aerosol_density_range=(1.0, 0.5))
    with pytest.raises(ValueError, match="tolerance"):
        skyjax.choose_config(skyjax.Scene(), tolerance=0.0)


def test_a_dropped_species_leaves_the_arrays():
    atm = skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0)
    full = jax.jit(lambda a: table_of(a, SMALL).log_column)(atm)
    no_mie = table_of(atm, SMALL.without("mie"))
    no_both = table_of(atm, SMALL.without("mie", "ozone"))
    assert full.shape[0] == 3 and no_mie.log_column.shape[0] == 2 and no_both.log_column.shape[0] == 1
    assert no_mie.species == ("rayleigh", "ozone")
    # The remaining species' columns are the same numbers (same quadrature, fewer rows), up to
    # float32 rounding of differently fused programs (a few ulps of log N ~ 10: 2e-5 relative).
    np.testing.assert_allclose(np.asarray(no_mie.log_column), np.asarray(full)[[0, 2]], rtol=2e-5)


def test_pruned_program_does_less_work_and_stays_within_tolerance():
    # Sun 30-70 degrees, Earth's aerosol and 300 DU of ozone, at a 10% tolerance: the shadow goes
    # (the sun is above every sample's horizon) and so does ozone (estimate tau_O3 (m + 1) = 0.08 at
    # 550 nm), the aerosol stays.
    scene = skyjax.Scene(sun_elevation_deg_range=(30.0, 70.0), aerosol_density_range=(0.0, 1.0),
                         ozone_column_du=300.0, sun_in_view=False)
    pruned = skyjax.choose_config(scene, tolerance=0.1, base=SMALL)
    assert {"mie", "rayleigh"} <= pruned.effects and not {"ozone", "shadow", "sun_disk"} & pruned.effects
    # Work as XLA's count of transcendental operations (measured: 0.94 of the full program's). Its
    # flop count is no measure here: it counts a contraction over 2 species as element-wise
    # multiply-adds but one over 3 as a dot, and so reports 1.007 of the full program's flops.
    transcendentals = [compiled_map(c, "transcendentals")[1] for c in (pruned, SMALL)]
    assert transcendentals[0] < 0.96 * transcendentals[1], transcendentals
    atm = skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0)
    for elevation in (30.0, 70.0):  # both ends of the scene's range
        full, cheap = sky(SMALL, atm, elevation), sky(pruned, atm, elevation)
        assert np.max(np.abs(cheap / full - 1.0)) < 0.1
    # At 1% the same scene keeps ozone (its estimate, 0.08, is above), and the sky does change by more.
    assert "ozone" in skyjax.choose_config(scene, tolerance=0.01, base=SMALL).effects
    assert np.max(np.abs(sky(pruned, atm, 30.0) / sky(SMALL, atm, 30.0) - 1.0)) > 0.01


def test_no_aerosol_drops_mie_and_changes_nothing():
    scene = skyjax.Scene(sun_elevation_deg_range=(20.0, 60.0), aerosol_density_range=(0.0, 0.0), ozone_column_du=0.0)
    pruned = skyjax.choose_config(scene, base=SMALL)
    assert "mie" not in pruned.effects and "ozone" not in pruned.effects
    assert compiled_map(pruned)[1] < 0.8 * compiled_map(SMALL)[1]  # measured: 0.63
    atm = skyjax.Atmosphere.earth(WAVELENGTHS, aerosol_density=0.0, ozone_du=0.0)
    np.testing.assert_allclose(sky(pruned, atm, 20.0), sky(SMALL, atm, 20.0), rtol=1e-4)


@pytest.mark.parametrize("aerosol", [0.05, 1.0, 8.0])
@pytest.mark.parametrize("elevations", [(-10.0, 5.0), (-2.0, 60.0), (15.0, 90.0)])
@pytest.mark.parametrize("output", OUTPUTS)
@pytest.mark.filterwarnings("ignore::skyjax.AccuracyWarning")  # the suns down to -10 deg are flagged
def test_needed_effects_are_never_dropped(aerosol, elevations, output):
    for tolerance in (0.001, 0.01, 0.05):
        scene = skyjax.Scene(sun_elevation_deg_range=elevations, aerosol_density_range=(0.0, aerosol), output=output,
                             sun_in_view=True)
        chosen = skyjax.choose_config(scene, tolerance, base=skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple()))
        assert "rayleigh" in chosen.effects
        # 5% of Earth's aerosol adds about 5% x 40-250% near the sun (test below): above these tolerances.
        assert "mie" in chosen.effects
        if elevations[0] < 8.0:  # the sun can set: shadow, ozone and multiple scattering matter
            assert {"shadow", "ozone", "multiple"} <= chosen.effects
        assert ("aerial_perspective" in chosen.effects) == (output == "aerial_perspective")
        assert ("sun_disk" in chosen.effects) == (output != "irradiance")
    no_sun = skyjax.choose_config(skyjax.Scene(sun_in_view=False))
    assert not {"sun_disk", "limb_darkening"} & no_sun.effects


def test_the_default_base_keeps_its_method_or_one_the_output_computes():
    # choose_config's default base is SkyConfig() (discrete ordinates): kept while the scene needs
    # multiple scattering; for the aerial perspective, which it does not compute, the isotropic
    # table takes its place (and explain_choice says so); without multiple scattering, single.
    scene = skyjax.Scene(sun_elevation_deg_range=(5.0, 30.0))
    assert skyjax.choose_config(scene).scattering == skyjax.DiscreteOrdinates()
    aerial = dataclasses.replace(scene, output="aerial_perspective")
    assert skyjax.choose_config(aerial).scattering == skyjax.IsotropicMultiple()
    assert "IsotropicMultiple() in place of DiscreteOrdinates" in skyjax.explain_choice(aerial)["multiple"][1]
    thin = skyjax.Scene(sun_elevation_deg_range=(30.0, 60.0), wavelengths_nm=(2000.0,), aerosol_density_range=(0.0, 0.0),
                        ground_albedo_max=0.0)
    assert skyjax.choose_config(thin, 0.05).scattering == skyjax.SingleScattering()


def test_thinner_skies_keep_fewer_orders():
    base = SMALL.replace(scattering=skyjax.ExactOrders(orders=5))
    chosen = [skyjax.choose_config(skyjax.Scene(sun_elevation_deg_range=(20.0, 60.0), wavelengths_nm=wl,
                                                aerosol_density_range=(0.0, 0.0), ground_albedo_max=0.0),
                                   0.01, base).scattering.highest_order for wl in ((440.0,), (680.0,), (840.0,), (2000.0,))]
    assert chosen == sorted(chosen, reverse=True) and chosen[0] == 5 and chosen[-1] < 5


def test_aerosol_brightens_the_sky_around_the_sun_most():
    atm = skyjax.Atmosphere.earth(WAVELENGTHS)
    air = SMALL.replace(effects={"rayleigh"})
    hazy = SMALL.replace(effects={"rayleigh", "mie"})
    sun = skyjax.sun_direction(180.0, 30.0)
    # Views 5, 90 and 60 degrees from the sun (azimuth, elevation [deg]).
    views = np.stack([skyjax.sun_direction(180.0, 35.0), skyjax.sun_direction(90.0, 0.0),
                      skyjax.sun_direction(180.0, 90.0)])
    gain = np.asarray(skyjax.radiance(atm, sun, views, hazy)) / np.asarray(skyjax.radiance(atm, sun, views, air))
    # Henyey-Greenstein g = 0.8 is ~40 times Rayleigh's phase 5 degrees from the sun and below it at
    # 90 degrees: with aerosol optical depths of 0.005 against Rayleigh's 0.05-0.24, the aerosol adds
    # 40-250% 5 degrees from the sun (measured 41% at 440 nm to 246% at 680 nm); at 90 degrees (the
    # horizon) its extinction wins (measured -9 to -17%), at the zenith (60 degrees) +0.2 to +4%.
    assert np.all(gain[0] > 1.3)
    assert np.all(gain[0] - 1.0 > 3.0 * (gain[1] - 1.0)) and np.all(gain[0] > gain[2])


def test_ground_reflection_brightens_the_lower_sky_and_is_removed_with_its_effect():
    config = SMALL.replace(scattering=skyjax.IsotropicMultiple(table_shape=(8, 8), directions=16, shells=8))
    black = config.without("ground")
    bright = sky(config, skyjax.Atmosphere.earth(WAVELENGTHS, ground_albedo=0.8), 30.0)
    no_ground = sky(black, skyjax.Atmosphere.earth(WAVELENGTHS, ground_albedo=0.8), 30.0)
    albedo_zero = sky(config, skyjax.Atmosphere.earth(WAVELENGTHS, ground_albedo=0.0), 30.0)
    # Without the effect the ground is black: the same sky as an albedo of 0 (same tables otherwise).
    np.testing.assert_allclose(no_ground, albedo_zero, rtol=1e-5)
    assert compiled_map(black)[1] < compiled_map(config)[1]
    gain = (bright / no_ground).mean(axis=1)  # [elevation rows, L], ascending elevation
    assert np.all(gain > 1.0)
    assert np.all(gain[0] > gain[-1])  # the horizon row brightens more than the zenith row


def test_planet_shadow_darkens_the_twilight_sky_and_nothing_in_daylight():
    air = SMALL.replace(effects={"rayleigh", "shadow"})
    no_shadow = air.without("shadow")
    atm = skyjax.Atmosphere.earth(WAVELENGTHS)
    twilight, lit = sky(air, atm, -4.0), sky(no_shadow, atm, -4.0)
    # Without the shadow, points below the sun's horizon are lit through the horizon's transmittance:
    # the twilight sky is brighter everywhere, and its red zenith (where the horizon path's optical
    # depth, ~1.7 at 680 nm, still lets light through) more than twice as bright; at 440 nm that
    # path is opaque (optical depth ~9) and the shadow changes little (measured: 2.5x, 1.15x, 1.0x).
    assert np.all(twilight <= lit * (1 + 1e-6)) and np.all(lit[-1, :, 0] > 2.0 * twilight[-1, :, 0])
    assert np.all(lit.sum(axis=(0, 1)) > twilight.sum(axis=(0, 1)))
    # Above the shadow-free elevation (8.7 deg from 10 m) every sample sees the whole sun: equal skies.
    assert shadow_free_elevation_deg(10.0) < 10.0
    np.testing.assert_allclose(sky(no_shadow, atm, 10.0), sky(air, atm, 10.0), rtol=1e-6)


def test_ozone_effect_off_is_an_ozone_free_sky_and_sun_disk_follows_the_config():
    atm = skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0)
    no_ozone = SMALL.without("ozone")
    np.testing.assert_allclose(sky(no_ozone, atm, 30.0), sky(SMALL, skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=0.0), 30.0),
                               rtol=1e-5)
    sun = skyjax.sun_direction(180.0, 30.0)
    kwargs = dict(width=16, height=8, method="map", sun_disk=True)
    with_disk = skyjax.render_image(atm, sun, SMALL, **kwargs).radiance
    without = skyjax.render_image(atm, sun, SMALL.without("sun_disk"), **kwargs).radiance
    assert float(with_disk.max()) > 10.0 * float(without.max())
    with pytest.raises(ValueError, match="aerial_perspective"):
        skyjax.aerial_perspective(atm, sun, [[0.0, 1.0, 0.0]], [1000.0], SMALL.without("aerial_perspective"))
