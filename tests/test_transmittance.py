"""Transmittance: closed forms for vertical paths, table round trips and lookups."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._atmosphere import extinction_per_species
from skyjax._rays import column_to_top
from skyjax._transmittance import (
    altitude_mu_from_uv,
    lookup_column_to_top,
    transmittance_table,
    uv_from_altitude_mu,
)

from conftest import alien_atmosphere


def _vertical_column(h, H, top):
    # integral_h^top exp(-z / H) dz
    return H * (np.exp(-h / H) - np.exp(-top / H))


def test_vertical_column_closed_form_direct(x64):
    atm = alien_atmosphere(ozone_center_m=30_000.0, ozone_half_width_m=10_000.0)
    h = jnp.array([0.0, 1_500.0, 20_000.0, 79_000.0])
    column = np.asarray(column_to_top(atm, h, jnp.ones_like(h), 64))
    top = 80_000.0
    np.testing.assert_allclose(column[:, 0], _vertical_column(np.asarray(h), 11_000.0, top), rtol=1e-10)
    np.testing.assert_allclose(column[:, 1], _vertical_column(np.asarray(h), 2_000.0, top), rtol=1e-10)
    # Tent profile of half-width w above the ground: its vertical column from the ground is w.
    assert column[0, 2] == pytest.approx(10_000.0, rel=1e-3)


@pytest.mark.parametrize("dtype64", [False, True])
def test_vertical_transmittance_from_table(dtype64):
    # The table is interpolated linearly between altitude rows; for exp(-h/H) the relative error of
    # linear interpolation over a row spacing dh is about dh^2 / (8 H^2): 64 rows in
    # x_r = rho / H_horizon put dh = 1.6 km at 33 km altitude, hence 2.7e-3 for H = 11 km.
    with jax.enable_x64(dtype64):
        atm = alien_atmosphere()
        config = skyjax.SkyConfig(scattering=skyjax.SingleScattering())
        table = transmittance_table(atm, config.transmittance_shape, config.transmittance_steps)
        h = jnp.array([0.0, 700.0, 5_000.0, 33_333.0])
        column = np.asarray(lookup_column_to_top(table, atm, h, jnp.ones_like(h)))
        top = 80_000.0
        expected_r = _vertical_column(np.asarray(h), 11_000.0, top)
        expected_m = _vertical_column(np.asarray(h), 2_000.0, top)
        np.testing.assert_allclose(column[:, 0], expected_r, rtol=3e-3)
        np.testing.assert_allclose(column[:, 1], expected_m, rtol=3e-3, atol=1e-3)


def test_zenith_attenuation_map_closed_form(x64):
    # The attenuation map's last sample on a zenith view is the transmittance to the top.
    atm = alien_atmosphere()
    h0 = 250.0
    maps = skyjax.scattering_maps(atm, skyjax.sun_direction(0, 45), skyjax.SkyConfig(scattering=skyjax.SingleScattering()), altitude_m=h0,
                                  view_directions=jnp.array([0.0, 0.0, 1.0]))
    top = 80_000.0
    tau = (np.asarray(atm.rayleigh_scattering) * _vertical_column(h0, 11_000.0, top)
           + np.asarray(atm.mie_extinction) * _vertical_column(h0, 2_000.0, top))
    np.testing.assert_allclose(np.asarray(maps.attenuation[-1]), np.exp(-tau), rtol=1e-10)


def test_uv_round_trip(x64):
    atm = alien_atmosphere()
    x_r, x_mu = np.meshgrid(np.linspace(0, 1, 17), np.linspace(0, 1, 19), indexing="ij")
    h, mu = altitude_mu_from_uv(atm, jnp.asarray(x_r), jnp.asarray(x_mu))
    x_r2, x_mu2 = uv_from_altitude_mu(atm, h, mu)
    np.testing.assert_allclose(x_r2, x_r, atol=1e-9)
    ok = x_r > 0  # at the ground every x_mu is the horizontal ray, except mu = 1
    np.testing.assert_allclose(np.asarray(x_mu2)[ok], x_mu[ok], atol=1e-6)


@pytest.mark.parametrize("jit", [False, True])
def test_table_lookup_matches_direct_integration(x64, jit):
    # Includes the top row and the upward rays there (mu = 1 at the top must give a zero column).
    # Bruneton's atmosphere (no ozone) for the exponential species; the ozone tent separately below.
    atm = skyjax.Atmosphere.bruneton2017(bottom_radius_m=1e9, top_radius_m=1e9 + 1e5)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering())
    rng = np.random.default_rng(0)
    h = np.concatenate([rng.uniform(0, 1e5, 200), [1e5, 1e5, 99_999.0]])
    mu = np.concatenate([rng.uniform(0.05, 1, 200), [1.0, 0.5, 0.8]])

    def both(atm, h, mu):
        table = transmittance_table(atm, config.transmittance_shape, config.transmittance_steps)
        return lookup_column_to_top(table, atm, h, mu), column_to_top(atm, h, mu, 512)

    f = jax.jit(both) if jit else both
    looked, direct = (np.asarray(x) for x in f(atm, jnp.asarray(h), jnp.asarray(mu)))
    tau_l = looked @ np.asarray(extinction_per_species(atm))
    tau_d = direct @ np.asarray(extinction_per_species(atm))
    # Same interpolation error as above (up to 3e-3 of the optical depth), at most 3e-4 in transmittance.
    np.testing.assert_allclose(np.exp(-tau_l), np.exp(-tau_d), atol=3e-4)
    assert np.all(looked[-3:] < 1.0)
    # With 300 DU of ozone (Atmosphere.earth) the tent's kinks at 10, 25 and 40 km are not smooth in
    # the table's coordinates: measured up to 5.8e-4 in transmittance (7 of 609 values above 3e-4).
    ozone = skyjax.Atmosphere.earth(bottom_radius_m=1e9, top_radius_m=1e9 + 1e5)
    looked, direct = (np.asarray(x) for x in f(ozone, jnp.asarray(h), jnp.asarray(mu)))
    k = np.asarray(extinction_per_species(ozone))
    np.testing.assert_allclose(np.exp(-looked @ k), np.exp(-direct @ k), atol=1e-3)
