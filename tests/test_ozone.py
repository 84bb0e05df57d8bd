"""Ozone: cross-section data, the column amount in Dobson units, direct-sun absorption, gradients,
and the twilight zenith colour (Hulburt 1953: ozone's Chappuis band keeps the twilight sky blue)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._ozone import OZONE_CROSS_SECTION_RANGE_NM, ozone_cross_section_table, ozone_profile_area, tent_area
from skyjax._rays import column_to_top

from conftest import alien_atmosphere
from helpers import central_difference

DU = 2.6867e20  # molecules / m^2


def test_cross_section_table_is_the_chappuis_band():
    # Independent facts about ozone in the visible (e.g. Serdyuchenko et al. 2014, Fig. 9): the
    # Chappuis band peaks near 600 nm at about 5e-21 cm^2, the Huggins band falls to a minimum
    # near 380 nm below 1e-23 cm^2, and absorption at 450 nm is ~20 x weaker than at the peak.
    centres, sigma = ozone_cross_section_table()
    assert centres[0] == 365.0 and centres[-1] == 835.0 and len(centres) == 48
    peak = centres[np.argmax(sigma)]
    assert 590.0 <= peak <= 610.0
    assert 4.5e-25 < sigma.max() < 5.5e-25  # m^2
    assert 375.0 <= centres[np.argmin(sigma)] <= 385.0 and sigma.min() < 1e-27
    assert 10 < sigma.max() / float(skyjax.ozone_cross_section(450.0)) < 40


def test_cross_section_interpolates_between_bin_centres():
    centres, sigma = ozone_cross_section_table()
    np.testing.assert_allclose(skyjax.ozone_cross_section(centres), sigma, rtol=1e-6)
    # Halfway between the 600-610 and 610-620 nm bins: the mean of the two.
    np.testing.assert_allclose(skyjax.ozone_cross_section(610.0), 0.5 * (5.019e-25 + 4.305e-25), rtol=1e-6)
    # Held constant in the outer half bins.
    np.testing.assert_allclose(skyjax.ozone_cross_section([360.0, 840.0]), [sigma[0], sigma[-1]], rtol=1e-6)


@pytest.mark.parametrize("wavelength", [359.0, 841.0, np.nan])
def test_cross_section_refuses_wavelengths_outside_the_table(wavelength):
    with pytest.raises(ValueError, match=r"wavelengths_nm must lie in \[360, 840\] nm"):
        skyjax.ozone_cross_section([500.0, wavelength])
    with pytest.raises(ValueError, match="wavelengths_nm"):
        skyjax.Atmosphere.earth([500.0, wavelength], ozone_du=300.0)
    assert OZONE_CROSS_SECTION_RANGE_NM == (360.0, 840.0)


def test_earth_ozone_option_and_defaults():
    # Default: 300 DU; ozone_du=0 leaves it out at any wavelength (outside the table too), where
    # the default is refused rather than silently dropped; Bruneton's reference has none.
    assert np.all(np.asarray(skyjax.Atmosphere.earth([350.0, 900.0], ozone_du=0.0).ozone_absorption) == 0.0)
    assert np.all(np.asarray(skyjax.Atmosphere.bruneton2017([350.0, 900.0]).ozone_absorption) == 0.0)
    with pytest.raises(ValueError, match="ozone_du=0"):
        skyjax.Atmosphere.earth([350.0, 900.0])
    np.testing.assert_allclose(skyjax.ozone_column_du(skyjax.Atmosphere.earth([450.0, 600.0])), 300.0, rtol=1e-5)
    atm = skyjax.Atmosphere.earth([450.0, 600.0, 700.0], ozone_du=300.0)
    # Peak number density 300 DU / 15 km (Bruneton 2017's kMaxOzoneNumberDensity) times sigma.
    expected = skyjax.ozone_cross_section([450.0, 600.0, 700.0]) * 300.0 * DU / 15_000.0
    np.testing.assert_allclose(atm.ozone_absorption, expected, rtol=1e-6)
    np.testing.assert_allclose(skyjax.ozone_column_du(atm), 300.0, rtol=1e-5)
    same = skyjax.with_ozone_column(skyjax.Atmosphere.earth([450.0, 600.0, 700.0], ozone_du=0.0), 300.0)
    np.testing.assert_allclose(same.ozone_absorption, atm.ozone_absorption, rtol=1e-6)
    # Linear in the column, also under vmap (a batch of columns).
    columns = jnp.array([0.0, 150.0, 450.0])
    batch = jax.vmap(lambda d: skyjax.with_ozone_column(skyjax.Atmosphere.earth([450.0, 600.0, 700.0]), d).ozone_absorption)(columns)
    np.testing.assert_allclose(batch, np.asarray(columns)[:, None] / 300.0 * np.asarray(atm.ozone_absorption)[None], rtol=1e-6)
    again = skyjax.Atmosphere.from_dict(atm.to_dict())
    np.testing.assert_allclose(again.ozone_absorption, atm.ozone_absorption, rtol=1e-6)


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf])
def test_bad_column_is_refused(bad):
    with pytest.raises(ValueError, match=r"ozone column must be a finite scalar >= 0 \[DU\]"):
        skyjax.Atmosphere.earth([600.0], ozone_du=bad)
    with pytest.raises(ValueError, match="ozone column"):
        skyjax.with_ozone_column(skyjax.Atmosphere.earth([600.0]), bad)


def test_ozone_du_and_absorption_together_are_refused():
    with pytest.raises(ValueError, match="either ozone_du"):
        skyjax.Atmosphere.earth([600.0], ozone_du=300.0, ozone_absorption=1e-6)


def test_tent_area_closed_forms():
    # Inside the atmosphere the tent's area is its half-width; cut by the ground at h = 0 with the
    # centre at w/3 above it, the lost triangle has area (2/3)^2 w / 2, leaving 7 w / 9.
    assert float(tent_area(25e3, 15e3, 0.0, 60e3)) == pytest.approx(15e3, rel=1e-7)
    assert float(tent_area(5e3, 15e3, 0.0, 60e3)) == pytest.approx(7 / 9 * 15e3, rel=1e-6)
    assert float(tent_area(25e3, 15e3, 0.0, 25e3)) == pytest.approx(7.5e3, rel=1e-7)  # top cuts it in half
    assert float(tent_area(25e3, 15e3, 50e3, 60e3)) == 0.0


@pytest.mark.parametrize("center, expected_area", [(25e3, 15e3), (5e3, 7 / 9 * 15e3)])
def test_vertical_column_is_the_dobson_amount(x64, center, expected_area):
    # The vertical column of relative density from the ground (a radial ray, exact in spherical
    # geometry) by direct quadrature equals the tent's area, so the absorber column is D DU. 4096
    # trapezoid steps leave < 1e-4 relative (the kinks of the tent: measured 2e-6 at 1024 steps).
    atm = skyjax.with_ozone_column(skyjax.Atmosphere.earth([600.0], ozone_center_m=center), 275.0)
    column = jax.jit(column_to_top, static_argnums=3)(atm, jnp.asarray(0.0), jnp.asarray(1.0), 4096)[2]  # [m]
    assert float(ozone_profile_area(atm)) == pytest.approx(expected_area, rel=1e-9)
    assert float(column) == pytest.approx(expected_area, rel=1e-4)
    molecules = float(column * atm.ozone_absorption[0] / skyjax.ozone_cross_section(600.0))
    assert molecules == pytest.approx(275.0 * DU, rel=1e-4)


@pytest.mark.parametrize("elevation_deg", [90.0, 60.0, 40.0])
def test_direct_sun_loses_the_ozone_optical_depth(x64, elevation_deg):
    # The ratio of direct-sun transmittances with and without 300 DU at 600 nm is exp(-tau_O3 m),
    # tau_O3 = sigma D DU (0.039) and m the air mass of a thin layer at the tent's centre c = 25 km
    # on a sphere: m = 1 / sqrt(1 - (R / (R + c))^2 sin^2 z) ~ (1 - (c / R) tan^2 z) / cos z (0.56 %
    # below 1 / cos z at z = 50 deg, measured 0.60 %). Tolerance 1e-3 of tau: the trapezoid rule on
    # 40 shells across the tent's kinks (measured 4.8e-4 straight up) plus the thin-layer model.
    # Without ozone, or with sigma in cm^2 instead of m^2, the ratio would be off by 100 %.
    wl = [600.0]
    with_ozone = skyjax.Atmosphere.earth(wl, ozone_du=300.0)
    sun = skyjax.sun_direction(0.0, elevation_deg)
    ratio = skyjax.sun_transmittance(with_ozone, sun) / skyjax.sun_transmittance(skyjax.Atmosphere.earth(wl, ozone_du=0.0), sun)
    tau = float(skyjax.ozone_cross_section(600.0)) * 300.0 * DU
    zenith = np.deg2rad(90.0 - elevation_deg)
    R, c = 6.36e6, 25e3
    air_mass = 1.0 / np.sqrt(1.0 - (R / (R + c)) ** 2 * np.sin(zenith) ** 2)
    assert -float(np.log(ratio[0])) == pytest.approx(tau * air_mass, rel=1e-3)


def test_transmittance_gradient_in_the_column_matches_finite_differences(x64):
    atm0 = skyjax.Atmosphere.earth([500.0, 600.0, 700.0])
    sun = skyjax.sun_direction(0.0, 35.0)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=16, transmittance_shape=(16, 32))

    def log_t(du):
        return jnp.log(skyjax.sun_transmittance(skyjax.with_ozone_column(atm0, du), sun, config))

    grad = jax.jacfwd(log_t)(jnp.asarray(300.0))
    fd = central_difference(log_t, 300.0, 1e-3)
    np.testing.assert_allclose(grad, fd, rtol=1e-7)
    assert np.all(np.asarray(grad) < 0) and float(grad[1]) < float(grad[0])  # strongest at 600 nm


def test_radiance_gradient_in_the_column_under_jit(x64):
    # A fit takes the column as a traced parameter: no retrace for new values, gradient = FD.
    atm0 = alien_atmosphere(wavelengths_nm=[450.0, 600.0, 750.0])
    views = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.8, 0.6]])
    sun = skyjax.sun_direction(180.0, 3.0)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=16, transmittance_shape=(16, 32))

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def total(du):
        return jnp.sum(skyjax.radiance(skyjax.with_ozone_column(atm0, du), sun, views, config))

    grad = jax.jacfwd(total)(jnp.asarray(250.0))  # forward mode, as the Levenberg-Marquardt fit
    fd = central_difference(total, jnp.asarray(250.0), 1e-2)
    assert float(grad) < 0
    assert float(grad) == pytest.approx(float(fd), rel=1e-6)


def _zenith_chromaticity(atmosphere, sun_elevation_deg, config):
    wl = np.asarray(atmosphere.wavelengths_nm)
    sun = skyjax.sun_direction(180.0, sun_elevation_deg)
    L = skyjax.radiance(atmosphere, sun, jnp.array([0.0, 0.0, 1.0]), config, units="absolute")
    xyz = np.asarray(skyjax.xyz_from_spectrum(L, wl))
    return xyz[:2] / xyz.sum()


def test_ozone_keeps_the_twilight_zenith_blue():
    # Hulburt (1953): at twilight the zenith is lit by sunlight that crossed ~1000 km of air near
    # the tangent point; Rayleigh extinction alone reddens it and the zenith turns white-yellow,
    # while ozone (Chappuis band, 500-700 nm, ~120 times more absorbing at 600 nm than at 420 nm)
    # removes the orange and keeps it blue. Measured (single scattering, 12 wavelengths, 32
    # shells): CIE x at sun -4 deg 0.338 without ozone, 0.267 with 300 DU; D65 white is x 0.3127.
    # In daylight (sun at +10 deg) ozone shifts x by only 0.011. (With the isotropic multiple
    # scattering, measured: x 0.315 without and 0.247 with ozone at -4 deg; not run here, for time.)
    wl = np.linspace(380.0, 780.0, 12)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=32)
    clean = skyjax.Atmosphere.earth(wl, ozone_du=0.0)
    ozone = skyjax.Atmosphere.earth(wl, ozone_du=300.0)
    d65_x = 0.3127
    x_clean, x_ozone = {}, {}
    for elevation in (10.0, 0.0, -4.0, -6.0):
        x_clean[elevation] = _zenith_chromaticity(clean, elevation, config)[0]
        x_ozone[elevation] = _zenith_chromaticity(ozone, elevation, config)[0]
    shift = {e: x_clean[e] - x_ozone[e] for e in x_clean}
    assert shift[-4.0] > 0.05 and shift[-6.0] > 0.05 and shift[0.0] > 0.03, shift
    assert shift[-4.0] > 3.0 * shift[10.0] > 0, shift  # a twilight effect, small in daylight
    assert x_ozone[-4.0] < d65_x - 0.04  # blue with ozone
    # Without ozone the single-scattered twilight zenith is whiter than D65 (yellowish).
    assert x_clean[-4.0] > d65_x + 0.01
