"""Any number of exact scattering orders, each order's table feeding the next, with ground reflection."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._order_tables import GEOMETRIC_TAIL_MAX_RATIO, geometric_tail

from helpers import thin_limit_growth, views_from_zenith_azimuth, with_method

DATA = os.path.join(os.path.dirname(__file__), "data", "multiple_scattering_reference.npz")
# Five orders carry all but ~0.1 % of the clear sky's radiance (measured: orders 5 -> 8 change the
# DISORT comparison's median by 0.1 %); 32 directions, turned from sample to sample along each ray.
ORDERS = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=5, n_omega=32))
SMALL = skyjax.SkyConfig(shell_count=16, scattering=skyjax.ExactOrders(orders=3, n_omega=16, table_shape=(8, 16, 8, 8),
                                                                      shells=12))


def test_geometric_tail_sums_a_geometric_series_and_stays_finite():
    # A geometric series a r^k: given its terms N-1 and N, the tail is the closed-form sum of the
    # terms after N, a r^(N+1) / (1 - r). Where the ratio exceeds the clip, the tail is the clip's
    # (9 times the last term); a zero or negative term before gives no tail, with finite gradients.
    a, n = 2.0, 6
    for r in (0.0, 0.1, 0.45, 0.8):
        np.testing.assert_allclose(float(geometric_tail(jnp.float32(a * r ** n), jnp.float32(a * r ** (n - 1)))),
                                   a * r ** (n + 1) / (1.0 - r), rtol=1e-5, atol=1e-30)
    r_max = GEOMETRIC_TAIL_MAX_RATIO
    assert float(geometric_tail(jnp.float32(1.0), jnp.float32(1.0))) == pytest.approx(r_max / (1.0 - r_max), rel=1e-6)
    last = jnp.array([1.0, 1.0, 0.0, 0.5])
    before = jnp.array([0.0, -1.0, 0.0, 1.0])
    np.testing.assert_array_equal(np.asarray(geometric_tail(last, before))[:3], 0.0)
    grads = jax.grad(lambda x, y: jnp.sum(geometric_tail(x, y)), argnums=(0, 1))(last, before)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in grads), grads
    # At r = 0.5 (last 0.5, before 1): d/dlast of last^2 / (before - last) = 3, d/dbefore = -1.
    np.testing.assert_allclose([float(grads[0][3]), float(grads[1][3])], [3.0, -1.0], rtol=1e-6)
    with pytest.raises(ValueError, match="tail='geometric' needs orders >= 4"):
        skyjax.ExactOrders(orders=3, tail="geometric")
    with pytest.raises(ValueError, match="ExactOrders.tail must be one of"):
        skyjax.ExactOrders(orders=5, tail="linear")
    # At most 3 orders (a render's --orders 3) computes none of the tail's extrapolated orders.
    assert skyjax.ExactOrders(orders=5, tail="geometric").truncated(3) == skyjax.ExactOrders(orders=3)


# 41 s in the default run: slow. The default run keeps the exact orders' thin-atmosphere limit
# (test_second) and this file's small-table checks, the default method's every order against
# DISORT and the Monte Carlo (test_ordinates), and the DISORT data against single scattering
# (test_single).
@pytest.mark.slow
def test_all_orders_match_disort_in_the_plane_parallel_limit(x64):
    # DISORT (96 streams, all orders, black ground) for sun zenith 0-60 and view zenith 0-80 deg.
    # The bounds are the 1 % (median) and 3 % (maximum) that the method must reach; measured with
    # this configuration: see the assertion message (about 0.1 % median, 1 % maximum).
    d = np.load(DATA)
    views = views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        atm = skyjax.Atmosphere.bruneton2017(d["wavelength_nm"], bottom_radius_m=1e10, top_radius_m=1e10 + 1e5,
                                             aerosol_density=aerosol, ground_albedo=0.0)
        errors = []
        for i, sun_zenith in enumerate(d["sun_zenith_deg"]):
            L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 90.0 - sun_zenith), views, ORDERS, altitude_m=0.0))
            errors.append(L / d[f"{name}_radiance"][:, i].transpose(1, 2, 0) - 1)
        errors = np.abs(np.array(errors))
        assert np.median(errors) < 0.01 and errors.max() < 0.03, (name, np.median(errors), errors.max())


# 72 s for the two grounds (64 directions, five orders' tables in float64): slow, for the same
# reasons as the DISORT comparison above.
@pytest.mark.slow
@pytest.mark.parametrize("albedo, key", [(0.0, "a000"), (0.3, "a030")])
def test_all_orders_match_spherical_monte_carlo(x64, albedo, key):
    # Spherical Earth, sun at 10 deg, views from the horizon up, black and Lambertian 0.3 ground
    # (a ground reflection is one order, as in the Monte Carlo). The median bound is the 1 % the
    # method must reach. The maximum, 5 %, is above the 3 % aimed at: the views at 0 deg elevation
    # (second and higher orders through a 300 km horizontal path) were measured at 2.9-3.5 %,
    # every view at 1 deg and above within 1.5 %, so those are held to 3 %.
    d = np.load(DATA)
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=albedo)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    config = with_method(ORDERS, n_omega=64)  # 32 directions: 6 % at the horizon, 3.2 % above it
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, config, altitude_m=10.0))
    errors = np.abs(L / d[f"mc_radiance_{key}"] - 1)
    above = d["mc_view_elevation_deg"] >= 1
    assert np.median(errors) < 0.01 and errors.max() < 0.05 and errors[above].max() < 0.03, (
        np.median(errors), errors.max(), errors[above].max())


# 40-80 s (five orders' tables, twice): slow. The default run keeps the horizon sun axis in
# twilight through the second order against the Monte Carlo's order-2 tally (test_second).
@pytest.mark.slow
@pytest.mark.parametrize("albedo, key", [(0.0, "a000"), (0.3, "a030")])
def test_high_preset_in_twilight_against_the_monte_carlo(x64, albedo, key):
    # Sun 3 deg below the horizon, Rayleigh, the 40 views at >= 1 deg (tests/data/ordinates_reference.npz;
    # the Monte Carlo's order 1 does not depend on the ground). The "high" preset (five orders, the
    # horizon sun axis) measured: multiply scattered light 0.99 / 1.04 / 1.01 (black ground) and
    # 0.99 / 1.03 / 0.98 (albedo 0.3) of the Monte Carlo's orders >= 2 (median ratio, 680 / 550 /
    # 440 nm); total radiance median error 0.53 / 0.73 %, max 7.8 / 6.6 %. With the uniform sun
    # axis: 1.49 / 1.55 / 1.52 and 1.50 / 1.55 / 1.48, total median 11 / 12 %, max 109 / 110 %.
    d = np.load(os.path.join(os.path.dirname(__file__), "data", "ordinates_reference.npz"))
    atm = skyjax.Atmosphere.bruneton2017([680.0, 550.0, 440.0], aerosol_density=0.0, ground_albedo=albedo)
    views = skyjax.direction(jnp.deg2rad(d["twilight_view_rel_azimuth_deg"]), jnp.deg2rad(d["twilight_view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, float(d["twilight_sun_elevation_deg"]))
    config = skyjax.SkyConfig.preset("high")
    total = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=10.0))
    single = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig.preset("single"), altitude_m=10.0))
    above = d["twilight_view_elevation_deg"] >= 1.0
    reference = d[f"twilight_radiance_{key}"]
    ratio = np.median(((total - single) / (reference - d["twilight_order1_a000"]))[above], axis=0)
    errors = np.abs(total / reference - 1)[above]
    assert np.all((ratio > 0.93) & (ratio < 1.1)), ratio
    assert np.median(errors) < 0.015 and errors.max() < 0.12, (np.median(errors), errors.max())


def _white_ground_upward_views():
    """A conservative plane-parallel atmosphere (no absorption: aerosol extinction = scattering,
    no ozone) over a white Lambertian ground, and the views looking down from its top with their
    Gauss-Legendre flux weights (8 cosines x 8 azimuths)."""
    atm = skyjax.Atmosphere.earth((550.0, 680.0), bottom_radius_m=1e10, top_radius_m=1e10 + 1e5, ozone_du=0.0,
                                  mie_scattering=4.44e-6, mie_extinction=4.44e-6, ground_albedo=1.0)
    x, w = np.polynomial.legendre.leggauss(8)
    mu, w_mu = 0.5 * (x + 1.0), 0.5 * w
    phi = (np.arange(8) + 0.5) * 2.0 * np.pi / 8
    m, p = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1.0 - m * m)
    down = np.stack([s * np.sin(p), s * np.cos(p), -m], axis=-1)
    return atm, down, w_mu[:, None] * m * (2.0 * np.pi / 8)


# 39 s; the same conservation law is checked on DiscreteOrdinates in the default run (test_ordinates): slow.
@pytest.mark.slow
def test_energy_is_conserved_over_a_white_ground(x64):
    # Conservative scattering (no absorption: aerosol extinction = scattering, no ozone) over a
    # Lambertian ground of albedo 1 absorbs nothing, so in the plane-parallel limit all of the
    # incident mu_s F0 leaves through the top: F_up(top) = mu_s (per unit solar irradiance). The
    # upward flux is the radiance seen looking down from the top, integrated by Gauss-Legendre
    # (8 cosines x 8 azimuths). Measured: 8 orders leave +6.6e-4 / +7.1e-4 at 550 / 680 nm (the
    # tables' interpolation, less the tail beyond order 8); 2 orders miss 5-12 %. Tolerance 1e-3.
    atm, down, weights = _white_ground_upward_views()
    sun_elevation = 60.0
    config = skyjax.SkyConfig(shell_count=24, scattering=skyjax.ExactOrders(orders=8, n_omega=32, table_shape=(12, 24, 12, 8),
                                                                            shells=16))
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, sun_elevation), down, config, altitude_m=1e5))
    flux = np.einsum("ijl,ij->l", L, weights) / np.sin(np.deg2rad(sun_elevation))
    np.testing.assert_allclose(flux, 1.0, atol=1e-3)
    L2 = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, sun_elevation), down, with_method(config, orders=2), altitude_m=1e5))
    assert np.all(np.einsum("ijl,ij->l", L2, weights) / np.sin(np.deg2rad(sun_elevation)) < 0.97)  # the test can fail


# 40 s (four orders' tables, twice): slow. The tail's closed form is in the default run above.
@pytest.mark.slow
def test_geometric_tail_completes_the_orders_over_a_white_ground(x64):
    # The conservation law above, with four orders: without the tail 1.2 % (550 nm) of the
    # escaping flux is missing; with it the flux is within 1.5e-3 of the incident (measured
    # +1.4e-3 / +1.2e-3 at 550 / 680 nm; eight orders without the tail leave +7e-4, the tables'
    # interpolation). Tolerance 2.5e-3: the tail's own error (a ratio that is still settling at the
    # fourth order) on top of the tables'.
    atm, down, weights = _white_ground_upward_views()
    sun_elevation = 60.0

    def escaping(tail):
        config = skyjax.SkyConfig(shell_count=24, scattering=skyjax.ExactOrders(
            orders=4, n_omega=32, table_shape=(12, 24, 12, 8), shells=16, tail=tail))
        L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, sun_elevation), down, config, altitude_m=1e5))
        return np.einsum("ijl,ij->l", L, weights) / np.sin(np.deg2rad(sun_elevation))

    np.testing.assert_allclose(escaping("geometric"), 1.0, atol=2.5e-3)
    assert escaping("none")[0] < 0.99  # the test can fail: four orders alone miss more than 1 %


# 17 s: slow. The thin-limit growth stays in the default run for order 2 (test_second) and the
# isotropic table (test_multiple); order 3's accuracy through the all-orders Monte Carlo above.
@pytest.mark.slow
def test_third_order_grows_as_the_cube_of_the_coefficients(x64):
    # In the optically thin limit order k is proportional to the k-th power of the scattering
    # coefficients: doubling them multiplies order 3 (orders 1-3 minus orders 1-2) by 8, to O(tau)
    # (tau ~ 1e-3 here: within 2 %). The ground is black, so no reflection adds a lower power.
    np.testing.assert_allclose(thin_limit_growth(SMALL, with_method(SMALL, orders=2)), 8.0, rtol=0.02)


# 17 s: slow. The ground's reflection is checked in the default run against the Monte Carlo with
# albedo 0.3 (test_all_orders_match_spherical_monte_carlo) and by energy over a white ground.
@pytest.mark.slow
def test_ground_reflection_brightens_the_sky_in_proportion_to_the_albedo(x64):
    # Up to order 3 a view of the sky meets at most one ground reflection (the ground cannot see
    # itself: two reflections need a scattering between them and a last one toward the viewer), so
    # the sky's gain is linear in the albedo; a view of the ground meets two at order 3
    # (sun -> ground -> air -> ground), so it gains more than linearly.
    views = views_from_zenith_azimuth(np.array([0.0, 60.0, 85.0, 120.0])[:, None], np.array([0.0, 180.0])[None, :])
    sun = skyjax.sun_direction(0.0, 30.0)

    def sky(albedo, orders):
        atm = skyjax.Atmosphere.earth(ground_albedo=albedo)
        return np.asarray(skyjax.radiance(atm, sun, views, with_method(SMALL, orders=orders)))

    for orders in (2, 3):
        gain = [sky(a, orders) - sky(0.0, orders) for a in (0.2, 0.4)]
        assert np.all(gain[0] > 0)
        np.testing.assert_allclose(gain[1][:3], 2.0 * gain[0][:3], rtol=1e-6)
        if orders == 3:
            assert np.all(gain[1][3] > 2.0 * (1 + 1e-4) * gain[0][3])
        else:
            np.testing.assert_allclose(gain[1][3], 2.0 * gain[0][3], rtol=1e-6)


# 14 s: slow. The default run keeps the orders' convergence in test_energy_is_conserved_over_a_white_ground
# (8 orders conserve energy to 1e-3, 2 orders miss by more than 3 %) and the all-orders Monte Carlo.
@pytest.mark.slow
def test_orders_converge_faster_for_a_clear_sky_than_a_hazy_one(x64):
    # The contribution of each order falls geometrically (each order is the previous one scattered
    # again, a fraction ~ the optical depth); the hazy sky (8x aerosol) has the larger ratio.
    views = views_from_zenith_azimuth(np.array([0.0, 45.0, 80.0]), np.array([0.0, 90.0, 180.0]))
    sun = skyjax.sun_direction(0.0, 30.0)
    ratios = {}
    for name, atm in [("clear", skyjax.Atmosphere.earth(ground_albedo=0.0)), ("hazy", skyjax.Atmosphere.hazy(ground_albedo=0.0))]:
        total = [np.asarray(skyjax.radiance(atm, sun, views, with_method(SMALL, orders=n))) for n in (1, 2, 3, 4)]
        increments = [np.median(np.abs(b - a) / total[-1]) for a, b in zip(total, total[1:])]
        assert increments[0] > increments[1] > increments[2] > 0, (name, increments)
        ratios[name] = increments[2] / increments[1]
    assert 0 < ratios["clear"] < ratios["hazy"] < 1, ratios
