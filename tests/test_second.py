"""The seed's second order (n_omega sampling directions over a single-scattering table)."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from helpers import thin_limit_growth, views_from_zenith_azimuth
from skyjax._inscatter import inscattering_source
from skyjax._quadrature import sphere_rule

DATA = os.path.join(os.path.dirname(__file__), "data", "multiple_scattering_reference.npz")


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
