"""The isotropic multiple-scattering approximation (all orders >= 2) and ground reflection."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from helpers import thin_limit_growth, views_from_zenith_azimuth

DATA = os.path.join(os.path.dirname(__file__), "data", "multiple_scattering_reference.npz")
MS = skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple())


# 11 s: slow. The default run keeps the isotropic table against the spherical Monte Carlo
# (test_against_spherical_monte_carlo) and the default method against DISORT (test_ordinates).
@pytest.mark.slow
def test_against_disort_all_orders(x64):
    # DISORT's full radiance (all orders, plane-parallel, black ground). Single scattering alone is
    # 15 % low in median; the isotropic approximation was measured at 1.8 % median and 4.7 %
    # maximum error. The bounds leave room for the approximation only, not for a broken table
    # (dropping the geometric series or the 1 / 4 pi would fail them).
    d = np.load(DATA)
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        atm = skyjax.Atmosphere.bruneton2017(d["wavelength_nm"], bottom_radius_m=1e10, top_radius_m=1e10 + 1e5,
                                             aerosol_density=aerosol, ground_albedo=0.0)
        errors = []
        for i, sun_zenith in enumerate(d["sun_zenith_deg"]):
            views = views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])
            L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 90.0 - sun_zenith), views, MS, altitude_m=0.0))
            errors.append(L / d[f"{name}_radiance"][:, i].transpose(1, 2, 0) - 1)
        errors = np.abs(np.array(errors))
        assert np.median(errors) < 0.03 and errors.max() < 0.07, (name, np.median(errors), errors.max())


@pytest.mark.parametrize("albedo, key, median_bound, max_bound", [(0.0, "a000", 0.04, 0.12), (0.3, "a030", 0.07, 0.25)])
def test_against_spherical_monte_carlo(x64, albedo, key, median_bound, max_bound):
    # Sun at 10 degrees, horizon views: the hardest case for an isotropic approximation. Measured
    # with the default table: black ground 3.2 % median, 10.7 % max; albedo 0.3: 5.3 % median, 20 % max.
    d = np.load(DATA)
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=albedo)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, MS, altitude_m=10.0))
    errors = np.abs(L / d[f"mc_radiance_{key}"] - 1)
    assert np.median(errors) < median_bound and errors.max() < max_bound, (np.median(errors), errors.max())


# 10 s: slow. The default run keeps the thin-atmosphere limit for the exact second order
# (test_second.test_second_order_grows_as_the_square_of_the_coefficients).
@pytest.mark.slow
def test_multiple_scattering_grows_as_the_square_of_the_coefficients(x64):
    # In the optically thin limit single scattering is linear in the scattering coefficients and
    # every higher order at least quadratic: doubling them multiplies the excess over single
    # scattering by 4 (to O(tau)); with tau ~ 1e-3 here, within 2 %.
    ratio = thin_limit_growth(MS, skyjax.SkyConfig(scattering=skyjax.SingleScattering()))
    np.testing.assert_allclose(ratio, 4.0, rtol=0.02)


def test_ground_albedo_brightens_the_lower_sky_and_the_ground():
    sun = skyjax.sun_direction(0.0, 35.0)
    config = MS.replace(elevation_range_deg=(-90.0, 90.0), map_shape=(17, 8))
    dark = np.asarray(skyjax.sky_map(skyjax.Atmosphere.earth(ground_albedo=0.0), sun, config).radiance)
    bright = np.asarray(skyjax.sky_map(skyjax.Atmosphere.earth(ground_albedo=0.8), sun, config).radiance)
    assert np.all(bright >= dark * (1 - 1e-6))
    below, horizon, zenith = 2, 8, 16  # rows: -74 deg (the ground), 0 deg, 90 deg
    gain = bright / dark
    assert gain[below].min() > 10  # the ground itself now reflects
    assert gain[horizon].mean() > gain[zenith].mean() > 1.0


# 21 s: slow. test_stability keeps gradients through the isotropic table finite in the default run
# (test_extreme_parameters_with_multiple_scattering: 11 atmospheres, suns 45 to -6 deg, horizon
# views; test_higher_orders_at_twilight_and_from_space), and
# test_ground_albedo_brightens_the_lower_sky_and_the_ground that a brighter ground brightens the sky
# (the sign of the albedo gradient checked here).
@pytest.mark.slow
def test_gradients_finite_with_multiple_scattering(x64):
    atm = skyjax.Atmosphere.earth()
    views = views_from_zenith_azimuth(np.array([0.0, 89.9, 90.1, 180.0]), np.array([0.0, 90.0, 180.0, 0.0]))
    config = MS.replace(shell_count=12)

    def total(a, el):
        return jnp.sum(skyjax.radiance(a, skyjax.sun_direction(0.0, el), views, config))

    for el in [30.0, -3.0]:
        grads = jax.grad(total)(atm, el)
        assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree_util.tree_leaves(grads))
    assert float(jax.grad(total)(atm, 30.0).ground_albedo.sum()) > 0


def test_twilight_multiple_scattering_against_the_monte_carlo():
    # Sun 3 deg below the horizon, Rayleigh, black ground (the Monte Carlo subset of
    # tests/data/ordinates_reference.npz, 40 views at >= 1 deg). The table's field falls about
    # tenfold across the twilight band: with sun rows uniform in mu_s and linear interpolation its
    # multiply scattered light came out 1.12 / 1.62 / 2.15 times the Monte Carlo's orders >= 2
    # (total median 16 %). With the twilight-dense rows and log interpolation it is 0.77 / 0.81 /
    # 0.75 (total median 4.5 %): the isotropic approximation's own deficit, 15-25 % in daylight too.
    d = np.load(os.path.join(os.path.dirname(__file__), "data", "ordinates_reference.npz"))
    atm = skyjax.Atmosphere.bruneton2017([680.0, 550.0, 440.0], aerosol_density=0.0, ground_albedo=0.0)
    views = skyjax.direction(jnp.deg2rad(d["twilight_view_rel_azimuth_deg"]), jnp.deg2rad(d["twilight_view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, float(d["twilight_sun_elevation_deg"]))
    total = np.asarray(skyjax.radiance(atm, sun, views, MS, altitude_m=10.0))
    single = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=skyjax.SingleScattering()), altitude_m=10.0))
    above = d["twilight_view_elevation_deg"] >= 1.0
    reference, order1 = d["twilight_radiance_a000"], d["twilight_order1_a000"]
    ratio = np.median(((total - single) / (reference - order1))[above], axis=0)
    assert np.all((ratio > 0.65) & (ratio < 1.0)), ratio
    assert np.median(np.abs(total / reference - 1)[above]) < 0.07
