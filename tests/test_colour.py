"""Colour: CIE 1931 integrals and the sRGB matrix against published constants."""

import numpy as np
import pytest

import skyjax
from skyjax._colour import colour_matching_functions


def test_equal_energy_spectrum_has_equal_tristimulus_values():
    # The CIE 1931 functions are normalised so that illuminant E has X = Y = Z; int y_bar = 106.857
    # (CIE 015:2018, 5 nm table summed).
    wl = np.linspace(360, 830, 95)
    xyz = np.asarray(skyjax.xyz_from_spectrum(np.ones(wl.size), wl))
    assert xyz[1] == pytest.approx(106.857, rel=2e-3)
    np.testing.assert_allclose(xyz / xyz.sum(), [1 / 3, 1 / 3, 1 / 3], atol=1e-3)
    assert float(skyjax.luminance(np.ones(wl.size), wl)) == pytest.approx(683.002 * 106.857, rel=2e-3)


def test_matrix_is_exact_for_piecewise_linear_spectra():
    cmf_wl, cmf = colour_matching_functions()
    samples = np.array([420.0, 480.0, 560.0, 650.0])
    values = np.array([0.3, 1.0, 0.2, 0.7])
    spectrum = np.interp(cmf_wl, samples, values)  # constant beyond the ends, as documented
    step = np.gradient(cmf_wl)
    direct = (spectrum * step) @ cmf
    np.testing.assert_allclose(skyjax.xyz_from_spectrum(values, samples), direct, rtol=1e-5)
    # Sample order does not matter.
    np.testing.assert_allclose(skyjax.xyz_from_spectrum(values[::-1], samples[::-1]), direct, rtol=1e-5)


def test_d65_white_maps_to_srgb_white():
    # XYZ of D65 (Y = 1) is (0.95047, 1, 1.08883) and is sRGB white (IEC 61966-2-1).
    rgb = np.asarray(skyjax.linear_srgb_from_xyz(np.array([0.95047, 1.0, 1.08883])))
    np.testing.assert_allclose(rgb, [1.0, 1.0, 1.0], atol=2e-4)


def test_solar_spectrum_values():
    # ASTM G-173 ETR: about 1.86 W m^-2 nm^-1 at 550 nm and 1.5 at 680 nm; refused outside its range.
    e = skyjax.solar_irradiance([550.0, 680.0])
    assert 1.8 < e[0] < 1.95 and 1.4 < e[1] < 1.6
    with pytest.raises(ValueError, match="wavelengths_nm"):
        skyjax.solar_irradiance([300.0])
