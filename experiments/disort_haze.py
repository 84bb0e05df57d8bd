"""A hazy plane-parallel sky computed by DISORT, for the aerosol retrieval tests.

The atmosphere of ``../shared/reference/disort/rayleigh_mie.npz`` (``experiments/_disort.py``:
Rayleigh H = 8 km, aerosol H = 1.2 km, Henyey-Greenstein g = 0.8, single-scattering albedo 0.9,
top 100 km, black ground) with eight times its aerosol at 550 nm and a spectrally varying aerosol
(Angstrom exponent 1.3; the reference's aerosol has the same optical depth at every wavelength):
aerosol optical depth 8 x 0.005328 = 0.0426 at 550 nm, ``0.0426 (lambda / 550)^-1.3`` elsewhere.
Diffuse downwelling radiance at the ground on the reference's grid (view zenith 0-80 every 10 deg,
relative azimuth 0-180 every 30, 0 = toward the sun), sun zenith 30 and 60 deg, at 680 / 550 / 440
nm, with DISORT (pydisort) at 48 streams and 200 layers (128 moments of the phase function, the
TMS/IMS intensity correction): its numerical error, from halving both, is printed. (At 64 streams
DISORT is 77 % off at sun zenith 30 deg, view zenith 30 deg, opposite the sun, against the
96-stream reference: a quadrature angle meets the beam's; 48 streams match that reference to 1e-6
at its own aerosol.)

    python experiments/disort_haze.py [--out tests/data/disort_haze_reference.npz]

writes the arrays (``radiance [wavelength, sun_zenith, view_zenith, rel_azimuth]`` and the
axes), the definition as JSON in ``meta``, and the error estimate ``rel_uncertainty``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _disort  # noqa: E402

AEROSOL_FACTOR_550 = 8.0
ANGSTROM_EXPONENT = 1.3
WAVELENGTHS_NM = (680.0, 550.0, 440.0)
SUN_ZENITH_DEG = (30.0, 60.0)
VIEW_ZENITH_DEG = np.arange(0.0, 81.0, 10.0)
REL_AZIMUTH_DEG = np.arange(0.0, 181.0, 30.0)


def aerosol_factor(wavelength_nm: float) -> float:
    """Factor on the reference's aerosol coefficients at one wavelength."""
    return AEROSOL_FACTOR_550 * (wavelength_nm / 550.0) ** -ANGSTROM_EXPONENT


def hazy_sky(streams: int, layers: int, nmom: int = 128) -> np.ndarray:
    """``[wavelength, sun_zenith, view_zenith, rel_azimuth]`` diffuse radiance [1/sr per unit
    solar irradiance normal to the beam]."""
    out = []
    for w in WAVELENGTHS_NM:
        sky = _disort.DisortSky(VIEW_ZENITH_DEG, REL_AZIMUTH_DEG, [w], streams=streams, layers=layers,
                                aerosol_density=aerosol_factor(w), nmom=nmom)
        out.append(np.stack([sky(s)[0] for s in SUN_ZENITH_DEG]))
    return np.stack(out)


def main(argv=None):
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(here, "..", "tests", "data", "disort_haze_reference.npz"))
    args = parser.parse_args(argv)
    radiance = hazy_sky(48, 200)
    coarse = hazy_sky(24, 100)
    rel_uncertainty = np.abs(coarse / radiance - 1.0)
    aod = {f"{w:g}": aerosol_factor(w) * _disort.AEROSOL_EXTINCTION * _disort.AEROSOL_SCALE_HEIGHT_M
           * (1.0 - np.exp(-_disort.TOP_M / _disort.AEROSOL_SCALE_HEIGHT_M)) for w in WAVELENGTHS_NM}
    meta = dict(
        solver="DISORT 2.1.3 (pydisort), 48 streams, 200 layers at equal Rayleigh optical depth, 128 moments, "
               "TMS/IMS intensity correction, delta-M",
        top_of_atmosphere_m=_disort.TOP_M,
        rayleigh=dict(scale_height_m=_disort.RAYLEIGH_SCALE_HEIGHT_M,
                      beta_sca_sea_level_per_m={f"{w:g}nm": _disort.rayleigh_beta(w) for w in WAVELENGTHS_NM},
                      phase="3/(16 pi) (1 + cos^2)"),
        aerosol=dict(scale_height_m=_disort.AEROSOL_SCALE_HEIGHT_M, single_scattering_albedo=0.9,
                     phase=f"Henyey-Greenstein g={_disort.AEROSOL_G}", aod=aod, aod_550=aod["550"],
                     angstrom_exponent=ANGSTROM_EXPONENT),
        surface=dict(albedo=0.0),
        radiance="diffuse downwelling at the ground, 1/sr per unit solar irradiance normal to the beam",
    )
    tmp = args.out + ".tmp.npz"
    np.savez_compressed(tmp, radiance=radiance.astype(np.float64), rel_uncertainty=rel_uncertainty.max(axis=(1, 2, 3)),
                        wavelength_nm=np.array(WAVELENGTHS_NM), sun_zenith_deg=np.array(SUN_ZENITH_DEG),
                        view_zenith_deg=VIEW_ZENITH_DEG, rel_azimuth_deg=REL_AZIMUTH_DEG, meta=json.dumps(meta))
    os.replace(tmp, args.out)
    print(f"wrote {args.out}: aod {aod}; 24 streams / 100 layers differ by at most "
          f"{100 * rel_uncertainty.max():.3f} % (median {100 * np.median(rel_uncertainty):.4f} %)")


if __name__ == "__main__":
    main()
