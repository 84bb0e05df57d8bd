"""The seed's second order (n_omega sampling directions over a single-scattering table)."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from helpers import thin_limit_growth, views_from_zenith_azimuth
from scipy.interpolate import PchipInterpolator

from skyjax._direction_table import (
    direction_table,
    lookup_direction_table,
    lookup_sun_table,
    mu_from_fraction,
    sun_coordinate,
    table_altitudes,
    table_sun_cosines,
)
from skyjax._inscatter import inscattering_source
from skyjax._quadrature import sphere_rule
from skyjax._sun_rows import hermite_log_rows, log_row_slopes

DATA = os.path.join(os.path.dirname(__file__), "data", "multiple_scattering_reference.npz")
TWILIGHT = os.path.join(os.path.dirname(__file__), "data", "twilight_order2_reference.npz")


# 37 s (64 directions, a 24 x 64 x 24 x 16 table, float64): slow. The default run keeps the
# second order's thin-atmosphere limit (test_second_order_grows_as_the_square_of_the_coefficients)
# and every order of the default method against the Monte Carlo (test_ordinates).
@pytest.mark.slow
def test_second_order_matches_the_monte_carlo_order_two_tally(x64):
    # Order 2 = (orders 1 + 2) - (order 1). With 64 directions (turned from sample to sample) and a
    # 24 x 64 x 24 x 16 table the measured error is 1.0 % in median and 10.9 % at most above 10
    # degrees of elevation (the aerosol's forward peak, sampled by 64 directions).
    d = np.load(DATA)
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=0.0)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, 10.0)
    config = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2, n_omega=64, table_shape=(24, 64, 24, 16)))
    first = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=skyjax.SingleScattering()), altitude_m=10.0))
    both = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=10.0))
    errors = np.abs((both - first) / d["mc_order2_a000"] - 1)
    high = d["mc_view_elevation_deg"] >= 10
    assert np.median(errors) < 0.02 and errors[high].max() < 0.13, (np.median(errors), errors[high].max())


# 16 s: slow. The default run keeps twilight against the Monte Carlo with the default method
# (test_ordinates.test_twilight_against_spherical_monte_carlo) and the horizon rows' lookup.
@pytest.mark.slow
def test_twilight_second_order_against_the_monte_carlo_order_two_tally(x64):
    # Sun 3 deg below the horizon, Rayleigh, black ground, the 40 views at >= 1 deg (the Monte
    # Carlo's order-2 tally, 1-sigma 1-3 % per view). Light at a point falls about tenfold over the
    # 7 degrees between two rows of the uniform sun axis: there the second order came out 1.40 /
    # 1.42 / 1.41 times the tally (median ratio at 680 / 550 / 440 nm; 95th percentile 1.83 / 1.75
    # / 1.65), and interpolated linearly in log across the horizon rows 0.74 / 0.77 / 0.79. With
    # the horizon rows and the monotone cubic in log: 0.90 / 0.95 / 0.98 (95th percentile 0.94 /
    # 0.98 / 1.03), against 0.97 for either axis with 192 sun rows (the rest of the gap is the 16
    # altitudes, 15 directions and 20 shells). Both bounds fail the uniform axis and the
    # log-linear interpolation.
    d = np.load(TWILIGHT)
    atm = skyjax.Atmosphere.bruneton2017(d["wavelengths_nm"], aerosol_density=0.0, ground_albedo=0.0)
    views = skyjax.direction(jnp.deg2rad(d["view_rel_azimuth_deg"]), jnp.deg2rad(d["view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, float(d["sun_elevation_deg"]))
    config = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2, sun_axis="horizon"))
    both = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=10.0))
    first = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig.preset("single"), altitude_m=10.0))
    above = d["view_elevation_deg"] >= 1.0
    ratio = ((both - first) / d["order2_a000"])[above]
    median, p95 = np.median(ratio, axis=0), np.percentile(ratio, 95, axis=0)
    assert np.all((median > 0.85) & (median < 1.05)) and np.all(p95 < 1.1), (median, p95)


def test_horizon_sun_axis_interpolates_in_log_with_a_monotone_cubic(x64):
    # The slopes are PCHIP's (Fritsch and Carlson; scipy's PchipInterpolator on equal steps, its end
    # conditions included), here on the logarithm of rows that rise from a dark floor, bend, level
    # off and fall again, and on two rows.
    rows = np.log(np.array([1e-12, 1e-12, 1e-12, 3e-8, 2e-5, 6e-4, 3e-3, 8e-3, 1e-2, 9e-3, 9e-3, 4e-3]))
    x = np.linspace(0.0, rows.size - 1, 10 * (rows.size - 1) + 1)
    for y in (rows, rows[:2]):
        d = np.asarray(log_row_slopes(jnp.asarray(y), axis=0))
        i = np.minimum(np.floor(x[x <= y.size - 1]).astype(int), y.size - 2)
        t = x[x <= y.size - 1] - i
        ours = np.log(np.asarray(hermite_log_rows(y[i], y[i + 1], d[i], d[i + 1], t)))
        np.testing.assert_allclose(ours, PchipInterpolator(np.arange(y.size), y)(x[x <= y.size - 1]), rtol=0, atol=1e-10)
        # Monotone: never outside its two rows (no spurious light past a dark row).
        assert np.all(ours <= np.maximum(y[i], y[i + 1]) + 1e-12) and np.all(ours >= np.minimum(y[i], y[i + 1]) - 1e-12)


@pytest.mark.parametrize("sun_axis", ["uniform", "horizon"])
def test_direction_table_nodes_round_trip(x64, sun_axis):
    # The sun axis' inverse map gives back each row's index, and a lookup at the nodes gives back
    # the nodes' values (both axes; on the horizon rows through the logarithm and the floor).
    atm = skyjax.Atmosphere.earth()
    shape = (4, 8, 12, 5)
    mu_s = table_sun_cosines(atm, shape[2], sun_axis)
    np.testing.assert_allclose(np.asarray(sun_coordinate(atm, mu_s, shape[2], sun_axis)), np.arange(shape[2]), atol=1e-9)
    values = np.random.default_rng(0).uniform(0.0, 1.0, shape + (2,))
    values[:, :, :3] *= 1e-9  # dark rows below the horizon
    table = direction_table(jnp.asarray(values), sun_axis)
    ih, imu, isun, inu = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    h = np.asarray(table_altitudes(atm, shape[0]))[ih]
    u = np.linspace(0.0, 1.0, shape[1] // 2)[imu % (shape[1] // 2)]
    mu = np.asarray(mu_from_fraction(atm, jnp.asarray(h), jnp.asarray(u), jnp.asarray(imu // (shape[1] // 2))))
    nu = np.linspace(-1.0, 1.0, shape[3])[inu]
    got = np.asarray(lookup_direction_table(table, atm, *(jnp.asarray(a) for a in (h, mu, np.asarray(mu_s)[isun], nu))))
    # 1e-5: at the first node of each half (u = 0) the zenith-cosine map's square root turns the
    # rounding of mu into ~1e-8 of a cell (measured 1.6e-6 relative on either sun axis).
    np.testing.assert_allclose(got, values, rtol=1e-5, atol=1e-12 * values.max())
    sun_only = direction_table(jnp.asarray(values[0, 0, :, 0]), sun_axis, sun_dim=0)
    np.testing.assert_allclose(np.asarray(lookup_sun_table(sun_only, atm, mu_s)), values[0, 0, :, 0], rtol=1e-7,
                               atol=1e-12 * values.max())


def test_horizon_sun_axis_lookup_gradient(x64):
    # Through the logarithm, its floor and the cubic's slopes (double where where two secants
    # differ in sign or vanish), the lookup's derivative with respect to the table is finite, with
    # dark rows of exact zeros and with two equal rows, and equals the central difference where the
    # slopes are differentiable (two equal rows are a kink of PCHIP's slope, continuous but one-sided
    # there). Relative 1e-7: the difference's own error at a step of 1e-6, measured 8e-9.
    atm = skyjax.Atmosphere.earth()
    rng = np.random.default_rng(1)
    values = rng.uniform(0.5, 1.0, (3, 8, 10, 4, 2)) * np.exp(np.linspace(-12.0, 0.0, 10))[:, None, None]
    values[:, :, :2] = 0.0  # dark rows
    direction = rng.normal(size=values.shape)
    direction.flat[np.argmax(values)] = 0.0  # the floor (1e-12 of the largest value) is held out of the gradient
    points = [jnp.asarray(a) for a in (rng.uniform(0.0, 6e4, 50), rng.uniform(-1.0, 1.0, 50), rng.uniform(-0.3, 1.0, 50),
                                       rng.uniform(-1.0, 1.0, 50))]

    def lookups(values):
        def f(s):
            table = direction_table(jnp.asarray(values) * (1.0 + s * jnp.asarray(direction)), "horizon")
            return jnp.sum(lookup_direction_table(table, atm, *points))
        return jax.jit(f)

    f = lookups(values)
    derivative = jax.jit(jax.grad(f))(0.0)
    assert np.isfinite(derivative) and derivative != 0.0
    np.testing.assert_allclose(derivative, (f(1e-6) - f(-1e-6)) / 2e-6, rtol=1e-7)
    values[:, :, 7:9] = values[:, :, 7:8]  # two equal rows
    assert np.isfinite(jax.jit(jax.grad(lookups(values)))(0.0))


def test_second_order_grows_as_the_square_of_the_coefficients(x64):
    # Order 2 is exactly quadratic in the scattering coefficients in the thin limit.
    config = skyjax.SkyConfig(shell_count=16, scattering=skyjax.ExactOrders(orders=2, table_shape=(8, 16, 8, 8)))
    np.testing.assert_allclose(thin_limit_growth(config, config.replace(scattering=skyjax.SingleScattering())), 4.0, rtol=0.02)


# 27 s (five direction counts compiled): slow. The default run keeps the second order's accuracy at
# 64 directions against the Monte Carlo order-two tally (above).
@pytest.mark.slow
def test_error_falls_with_the_number_of_sampling_directions(x64):
    # The paper's study: the error of the second order against a high direction count (here 256)
    # falls as n_omega grows.
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 30.0)
    views = views_from_zenith_azimuth(np.array([0.0, 30.0, 60.0, 80.0])[:, None], np.array([0.0, 90.0, 180.0])[None, :])
    method = skyjax.ExactOrders(orders=2, table_shape=(8, 16, 8, 8))
    base = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=16)
    first = np.asarray(skyjax.radiance(atm, sun, views, base))

    def second(n):
        config = base.replace(scattering=dataclasses.replace(method, n_omega=n))
        return np.asarray(skyjax.radiance(atm, sun, views, config)) - first

    reference = second(256)
    errors = [np.median(np.abs(second(n) / reference - 1)) for n in (6, 24, 96)]
    assert errors[0] > errors[1] > errors[2], errors


# 32 s: slow. test_stability's test_higher_orders_at_twilight_and_from_space keeps gradients of the
# second order finite in the default run, at harder suns (0 to -18 deg) with the same horizon views.
@pytest.mark.slow
def test_second_order_gradients_are_finite(x64):
    atm = skyjax.Atmosphere.earth()
    views = views_from_zenith_azimuth(np.array([0.0, 89.5, 90.5]), np.array([0.0, 90.0, 180.0]))
    config = skyjax.SkyConfig(shell_count=8, scattering=skyjax.ExactOrders(orders=2, table_shape=(6, 8, 6, 4), n_omega=8))
    grads = jax.grad(lambda a: jnp.sum(skyjax.radiance(a, skyjax.sun_direction(0.0, 5.0), views, config)))(atm)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree_util.tree_leaves(grads))


def test_former_fields_name_the_new_spelling():
    # Configurations of earlier versions keep working, with a warning that names the method object.
    with pytest.warns(FutureWarning, match=r"SkyConfig\(scattering=skyjax.ExactOrders\(orders=4, n_omega=32\)\)"):
        legacy = skyjax.SkyConfig(orders=4, n_omega=32, shell_count=12)
    assert legacy == skyjax.SkyConfig(shell_count=12, scattering=skyjax.ExactOrders(orders=4, n_omega=32))
    with pytest.warns(FutureWarning, match="IsotropicMultiple"):
        assert skyjax.SkyConfig(multiple_scattering="isotropic").scattering == skyjax.IsotropicMultiple()
    # ... and the two methods, or a field of one method given to the other, are refused.
    with pytest.raises(ValueError, match="multiple_scattering"):
        skyjax.SkyConfig(orders=2, multiple_scattering="isotropic")
    with pytest.raises(ValueError, match="n_omega=8 belongs to ExactOrders"):
        skyjax.SkyConfig(n_omega=8, multiple_scattering="isotropic")
    with pytest.raises(ValueError, match="not also"):
        skyjax.SkyConfig(scattering=skyjax.ExactOrders(), orders=3)
    with pytest.raises(TypeError, match="scattering method"):
        skyjax.SkyConfig(scattering="isotropic")
    # Files written before the method objects read back as the same configuration.
    old = {"shell_count": 12, "orders": 4, "n_omega": 32, "second_order_table_shape": [8, 16, 8, 8]}
    assert skyjax.SkyConfig.from_dict(old) == skyjax.SkyConfig(
        shell_count=12, scattering=skyjax.ExactOrders(orders=4, n_omega=32, table_shape=(8, 16, 8, 8)))
    config = skyjax.SkyConfig.preset("high")
    assert skyjax.SkyConfig.from_dict(config.to_dict()) == config and hash(config) == hash(skyjax.SkyConfig.preset("high"))
    assert config.scattering.sun_axis == "horizon" and config.to_dict()["scattering"]["sun_axis"] == "horizon"
    # The sun axis has a flat name too (the planner's candidates are written flat).
    flat = {"orders": 5, "n_omega": 15, "phase_normalization": True, "second_order_sun_axis": "horizon"}
    assert skyjax.SkyConfig.from_dict(flat) == config
    with pytest.raises(ValueError, match="second_order_sun_axis='horizon' belongs to ExactOrders"):
        skyjax.SkyConfig.from_dict({"multiple_scattering": "isotropic", "second_order_sun_axis": "horizon"})


def test_direction_sets_integrate_the_sphere():
    # Closed forms: int dOmega = 4 pi, int x^2 = 4 pi / 3, int z^4 = 4 pi / 5, int x^2 y^2 = 4 pi / 15.
    for direction_set, n in [("gauss", 32), ("gauss", 72), ("fibonacci", 4000)]:
        d, w = sphere_rule(direction_set, n)
        x, y, z = d.T
        tol = 1e-12 if direction_set == "gauss" else 2e-3  # Fibonacci: a quasi-Monte Carlo rule
        assert np.sum(w) == pytest.approx(4 * np.pi, rel=1e-12)
        assert np.sum(w * x**2) == pytest.approx(4 * np.pi / 3, rel=tol)
        assert np.sum(w * z**4) == pytest.approx(4 * np.pi / 5, rel=tol)
        assert np.sum(w * x**2 * y**2) == pytest.approx(4 * np.pi / 15, rel=tol)


def test_normalized_phase_conserves_energy_under_uniform_radiance():
    # Under a uniform radiance I = 1 from every direction, the scattered source of each species is
    # the phase function's integral, exactly 1 (phase functions are normalized over the sphere).
    # With 15 Fibonacci directions the plain sum misses the aerosol's forward peak (g = 0.8) or
    # catches it, by tens of per cent; normalized, it is 1 at every point.
    atm = skyjax.Atmosphere.earth(mie_g=0.8)
    rng = np.random.default_rng(3)
    mu_v, mu_s = rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200)
    # nu from an azimuth between the view and the sun: consistent with mu_v and mu_s.
    nu = mu_v * mu_s + np.sqrt((1 - mu_v**2) * (1 - mu_s**2)) * np.cos(rng.uniform(0, np.pi, 200))
    h = np.full(200, 1000.0)

    def uniform(h, mu, mu_s, nu):
        return jnp.ones(jnp.broadcast_shapes(h.shape, mu.shape, mu_s.shape, nu.shape) + (atm.wavelengths_nm.shape[0],))

    for normalized in (False, True):
        q = np.asarray(inscattering_source(uniform, atm, *(jnp.asarray(v) for v in (h, mu_v, mu_s, nu)),
                                           scatterers=("rayleigh", "aerosol"), n_omega=15,
                                           phase_normalization=normalized))  # [200, L, 2]
        if normalized:
            np.testing.assert_allclose(q, 1.0, rtol=1e-5)
        else:
            assert np.abs(q[..., 1] - 1).max() > 0.3  # the aerosol's plain 15-direction sum
            np.testing.assert_allclose(q[..., 0], 1.0, rtol=0.1)  # Rayleigh's smooth phase: within 10 %


def test_phase_normalization_option_is_checked():
    with pytest.raises(ValueError, match="phase_normalization must be True or False"):
        skyjax.ExactOrders(phase_normalization="yes")
    with pytest.raises(ValueError, match=r"ExactOrders.orders must be an integer >= 2"):
        skyjax.ExactOrders(orders=1)
    with pytest.raises(ValueError, match=r"table_shape\[1\]"):
        skyjax.ExactOrders(table_shape=(8, 7, 8, 8))
    with pytest.raises(ValueError, match=r"sun_axis must be one of \('uniform', 'horizon'\)"):
        skyjax.ExactOrders(sun_axis="twilight")
