"""Aerosol retrieval from skies that skyjax did not compute: DISORT's.

The data are DISORT's diffuse radiance at the ground of a plane-parallel atmosphere (Rayleigh +
Henyey-Greenstein aerosol, black ground; tests/data/README.md): the 96-stream reference sky
(aerosol optical depth 0.005328 at every wavelength, Angstrom exponent 0) and a hazier sky computed
for these tests by ``experiments/disort_haze.py`` (48 streams: 8x the aerosol at 550 nm, optical
depth 0.0426, Angstrom exponent 1.3), 9 view zeniths x 7 azimuths x 3 wavelengths. skyjax fits the
aerosol optical depth at 550 nm and the Angstrom exponent with its accurate multiple scattering
(``DiscreteOrdinates()``, 10 streams, float32) from a wrong start (40 % of the optical depth, the
exponent 0.8 too high), everything else known. What this checks that the self-consistent
retrievals of test_fit_aerosol.py cannot: that skyjax's radiative transfer is close enough to an
independent solver for a retrieval to land within 2 % of the truth.

Measured (one fit per sun zenith): the reference sky at sun zenith 0 / 30 / 60 deg, optical depth
+0.01 / +0.10 / +0.20 %, Angstrom exponent -0.009 / -0.025 / -0.035 (its aerosol is 2-5 % of the
column, so the method's Rayleigh error, up to 0.7 % at 10 streams, moves the exponent); the hazy
sky at 30 / 60 deg, optical depth -0.08 / -0.01 %, exponent -0.009 / -0.017 (1.3 %); residual RMS
0.13-0.26 % of the radiance (the fit traces the 63 views' own rays, fewer than the method's view
grid). Before the method added the forward peak's light to the single scattering
(ScatteringMethod.single_segments) the hazy sky's optical depth came out +1.0 / +1.8 %.
"""

import json
import os

import numpy as np
import pytest

import skyjax

from helpers import views_from_zenith_azimuth

DATA = os.path.join(os.path.dirname(__file__), "data")
CONFIG = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates())
NAMES = ("aod_550", "angstrom_exponent")
# The reference's aerosol: 4.44e-6 /m extinction at the ground, scale height 1.2 km.
REFERENCE_AOD = 4.44e-6 * 1200.0


def _sky(name):
    """(wavelengths, sun zeniths, radiance [sun, view, wavelength], view directions, aod_550, alpha)."""
    if name == "reference":
        d = np.load(os.path.join(DATA, "multiple_scattering_reference.npz"))
        radiance, aod, alpha = d["rayleigh_mie_radiance"], REFERENCE_AOD, 0.0
    else:
        d = np.load(os.path.join(DATA, "disort_haze_reference.npz"))
        radiance, aod, alpha = d["radiance"], 8 * REFERENCE_AOD, 1.3
        meta = json.loads(str(d["meta"]))
        assert meta["aerosol"]["aod_550"] == pytest.approx(aod) and meta["aerosol"]["angstrom_exponent"] == alpha
    views = np.asarray(views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])).reshape(-1, 3)
    # [wavelength, sun, view zenith, azimuth] -> [sun, view, wavelength]
    radiance = np.moveaxis(radiance, 0, -1).reshape(radiance.shape[1], -1, radiance.shape[0])
    return d["wavelength_nm"], d["sun_zenith_deg"], radiance, views, aod, alpha


def _plane_parallel(wavelengths):
    # DISORT's atmosphere (experiments/_disort.py): Bruneton's coefficients, which are its Rayleigh
    # and aerosol profiles, on a planet so large that the 100 km column is flat.
    return skyjax.Atmosphere.bruneton2017(wavelengths, bottom_radius_m=1e10, top_radius_m=1e10 + 1e5, ground_albedo=0.0)


# 53 s a fit (the discrete-ordinate fit's compilation, then its steps): every case slow. The default
# run keeps the pieces: the method's radiance against DISORT (test_ordinates, the hazy sky too) and
# the fits' recovery of the aerosol from a wrong start (test_fit_aerosol).
@pytest.mark.slow
@pytest.mark.parametrize("name, sun_zenith", [("hazy", 60.0), ("reference", 30.0), ("reference", 0.0), ("reference", 60.0),
                                              ("hazy", 30.0)])
def test_aerosol_is_recovered_from_a_disort_sky(name, sun_zenith):
    wavelengths, sun_zeniths, radiance, views, aod, alpha = _sky(name)
    atmosphere = _plane_parallel(wavelengths)
    assert float(skyjax.aerosol_optical_depth_at(atmosphere)) == pytest.approx(REFERENCE_AOD, rel=1e-6)
    start = skyjax.with_aerosol(atmosphere, aod_550=0.4 * aod, angstrom_exponent=alpha + 0.8)
    i = list(sun_zeniths).index(sun_zenith)
    r = skyjax.fit(start, skyjax.sun_direction(0.0, 90.0 - sun_zenith), views, radiance[i], CONFIG, parameters=NAMES,
                   residual="log", exposure="none", altitude_m=0.0)
    assert r.converged
    # The optical depth within 2 % (measured at most 0.2 %; single scattering alone gives +11 %
    # and an exponent 0.7 too low on the hazy sky at 30 deg, the isotropic table -3.2 %).
    assert r.values["aod_550"] == pytest.approx(aod, rel=0.02)
    # The exponent within 0.05 absolute (2 % of the hazy sky's 1.3 is 0.026; measured 0.017 there,
    # up to 0.035 where the aerosol is a few % of the column and 0 is the truth): an exponent off by
    # 0.05 moves the optical depth at 440 and 680 nm by 1.1 %; and that optical depth at every
    # model wavelength within 2 % of the truth's power law.
    assert abs(r.values["angstrom_exponent"] - alpha) < (0.026 if alpha else 0.05)
    for w in wavelengths:
        assert r.aod[f"{w:g}"] == pytest.approx(aod * (w / 550.0) ** -alpha, rel=0.02)
    # The fit explains DISORT's sky to within the method's own error (measured 0.13-0.26 % RMS).
    assert r.rms < 0.01
