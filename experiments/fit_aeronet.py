"""An AERONET-style aerosol retrieval from measured almucantar sky radiance alone.

Data: an AERONET Cimel CE318 sun/sky photometer folder laid out like
../shared/reference/measurements/aeronet_pretoria_20160605_morning/ (AERONET Pretoria_CSIR-DPSS,
site PI Derek Griffith, CSIR; AERONET Version 2 products; see that folder's README): the tidy
almucantar table ``aeronet_sky_radiance_tidy.csv`` (calibrated radiance, W m^-2 sr^-1 nm^-1), the
surface albedo AERONET's inversion assumed (the ``albedo_440/675/870`` columns of
``aeronet_v2/*.dubovik``, nothing else of that file), and, only after every fit, the direct-sun
AOD ``aeronet_aod_lev15_tidy.csv`` and AERONET's own inversion (``aeronet_v2/*.ssa``, ``*.pfn``,
``*.asy``) for the comparison.

What is fitted, per almucantar scan, jointly at 440, 675 and 870 nm (the 1020 and 1640 nm columns
are not used): the aerosol as AERONET's inversion describes it (Dubovik and King 2000), a
size distribution and a refractive index, so that Mie theory ties the phase function's shape to
the extinction and absorption: two lognormal modes of the volume size distribution
``dV/dln r`` (volume, median radius, width of a fine and a coarse mode) and one complex refractive
index ``n - i k`` for all three wavelengths: 8 parameters. A per-wavelength optical depth with a
free analytic phase function and a free single-scattering albedo was measured first and does not
determine the optical depth (docs/fitting.md, "AERONET almucantar"): with the phase function's
shape free the sky fixes ``omega tau P`` at the observed angles, while ``tau`` and ``omega``
trade off (single scattering from the almucantar is ``tau exp(-m tau)``, flat where
``m tau ~ 1``, which 440 nm reaches on this day), and two-term Henyey-Greenstein misfits
AERONET's own phase functions by 14-29 % rms (log) at 3-180 deg.

From the fitted parameters, per wavelength: optical depth ``tau = sum_r v(r) 3 Q_ext / (4 r)``,
single-scattering albedo, asymmetry ``g`` and phase function ``P`` (Mie, Bohren and Huffman 1983,
on 48 radii between 0.05 and 15 um; the efficiencies tabulated over a grid of ``n`` and ``log k``
and interpolated bilinearly, so the fit is differentiable). The sky: skyjax's
``DiscreteOrdinates`` for every order, with the aerosol's Henyey-Greenstein phase function of
asymmetry ``g`` in the diffuse field and the exact single scattering of the Mie phase function in
its place (``L = L_DO(HG g) + L_1,aer(HG g) (P / P_HG - 1)``, ``L_1,aer`` the aerosol's single
scattering; the correction of Nakajima and Tanaka 1988 that DISORT applies to a truncated phase
function). The site 1449 m above sea level (its air column after Bodhaine et al. 1999, no measured
pressure), 300 DU of ozone at 440 and 675 nm (none at 870 nm, outside the cross-section table:
0.001 of optical depth), an aerosol scale height of 1.2 km, the Earth-Sun distance of the date,
ASTM G-173 extraterrestrial irradiance averaged over 10 nm. Residuals: log radiance, every
direction alike (AERONET assumes about 5 % error), Levenberg-Marquardt (optimistix).

Data selection, as AERONET's inversion: the two branches of the almucantar (azimuth +phi and
-phi from the sun) averaged where they differ by less than 20 % (else the pair is dropped), and
scattering angles >= 3.2 deg.

Writes experiments/results/fit_aeronet.json (``--out``): a list ``scans``, one record per
almucantar with ``utc``, ``sun_zenith_deg``, ``rms_relative`` and ``aod`` / ``aod_direct_sun``
keyed "440", "675", "870", then uncertainties, the retrieved single-scattering albedo,
asymmetry and phase function beside AERONET's, and timings. Run from the repository root:

    PYTHONPATH=. python experiments/fit_aeronet.py [--data DIR] [--out FILE] [--scans 0 2]
"""

from __future__ import annotations

import csv
import datetime as dt
import glob
import json
import math
import os
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import skyjax
from skyjax._files import atomic_path

from _experiment_cli import InputError, OneLineParser, check_folders_and_steps, report, selected_scans
from skyjax._sky import radiance_body

NAME = "fit_aeronet"
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "reference", "measurements",
                                             "aeronet_pretoria_20160605_morning"))
if not os.path.isdir(DEFAULT_DATA):
    DEFAULT_DATA = "/work/shared/reference/measurements/aeronet_pretoria_20160605_morning"
DEFAULT_OUT = os.path.join(HERE, "results", "fit_aeronet.json")

BANDS = ("440", "675", "870")  # AERONET's names of the bands fitted (centres read from the data)
SITE_ALTITUDE_M = 1449.0
MIN_SCATTERING_ANGLE_DEG = 3.2
SYMMETRY_LIMIT = 0.20  # |left - right| / mean of the two almucantar branches
SCAN_GAP_S = 600.0  # rows more than 10 minutes apart belong to different scans
OZONE_DU = 300.0
OZONE_MAX_NM = 840.0  # skyjax's ozone cross sections end here
# ASTM G-173-03 extraterrestrial irradiance [W m^-2 nm^-1] at 860-881 nm (1 nm steps; the
# standard's table, as pvlib distributes it), for bands beyond skyjax's 360-830 nm solar table.
ASTM_G173_860_881 = (1.0, 0.999, 1.006, 1.012, 0.99006, 0.97354, 0.858, 0.925, 0.969, 0.959, 0.977, 0.96317,
                     0.976, 0.96614, 0.94913, 0.93562, 0.962, 0.965, 0.962, 0.94571, 0.94856, 0.91963)
BANDWIDTH_NM = 10.0
PAD_DIRECTIONS = 16  # directions per band padded to a multiple of this (one compiled fit for every scan)

# Mie kernels: radii, refractive-index grid.
RADII_UM = np.geomspace(0.05, 15.0, 48)
LOG_STEP = math.log(RADII_UM[1] / RADII_UM[0])
REAL_INDEX = np.linspace(1.33, 1.61, 8)
LOG_IMAG_INDEX = np.linspace(math.log(1e-4), math.log(0.1), 13)
# Parameters: name, low, high, start (bounded ones through a logistic map; volumes in log).
PARAMETERS = (
    ("fine_volume_um3_per_um2", None, None, 0.08),
    ("fine_median_radius_um", 0.06, 0.6, 0.15),
    ("fine_width", 0.25, 0.9, 0.5),
    ("coarse_volume_um3_per_um2", None, None, 0.05),
    ("coarse_median_radius_um", 0.8, 8.0, 3.0),
    ("coarse_width", 0.35, 1.0, 0.7),
    ("real_index", float(REAL_INDEX[0]), float(REAL_INDEX[-1]), 1.45),
    ("imaginary_index", 1e-4, 0.1, 0.01),
)
# Each band's 25-27 directions along their own rays: the method's view grid (2 x 32 x 25 rays,
# interpolated) would trace 60 times as many (a scan's fit 93 -> 428 s).
CONFIG_DO = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(view_grid=None))
CONFIG_SS = skyjax.SkyConfig(scattering=skyjax.SingleScattering())


# ---------------------------------------------------------------------------------------------
# Reading the folder.


def _time(text):
    return dt.datetime.fromisoformat(text.replace("Z", "+00:00"))


def load_almucantars(folder):
    """Almucantar scans: ``[{utc, bands: {key: {...}}}]`` from ``aeronet_sky_radiance_tidy.csv``."""
    path = os.path.join(folder, "aeronet_sky_radiance_tidy.csv")
    if not os.path.isfile(path):
        raise InputError("--data", f"{folder} has no aeronet_sky_radiance_tidy.csv")
    rows = [r for r in csv.DictReader(open(path, newline="")) if r["scan"] == "almucantar"]
    if not rows:
        raise InputError("--data", f"{path} has no almucantar rows")
    rows.sort(key=lambda r: r["utc"])
    measurements = {}  # (utc, wavelength) -> rows
    for r in rows:
        measurements.setdefault((r["utc"], r["wavelength_um"]), []).append(r)
    scans, last = [], None
    for (utc, wl), group in sorted(measurements.items()):
        t = _time(utc)
        if last is None or (t - last).total_seconds() > SCAN_GAP_S:
            scans.append({"utc": utc, "measurements": []})
        last = t
        scans[-1]["measurements"].append(group)
    out = []
    for scan in scans:
        bands = {}
        for group in scan["measurements"]:
            wl_nm = 1000.0 * float(group[0]["wavelength_um"])
            key = min(BANDS, key=lambda k: abs(float(k) - wl_nm))
            if abs(float(key) - wl_nm) > 5.0:
                continue
            bands[key] = symmetric_branches(group)
        if set(bands) == set(BANDS):
            out.append({"utc": scan["utc"], "bands": bands})
    return out


def symmetric_branches(group):
    """One wavelength's almucantar: the two branches averaged where they agree (module docstring)."""
    r0 = group[0]
    sun_zenith = float(r0["solar_zenith_deg_aeronet"])
    sun_azimuth = float(r0["solar_azimuth_deg_pvlib"]) if r0["solar_azimuth_deg_pvlib"] else 0.0
    right, left = {}, {}
    for r in group:
        phi = float(r["relative_azimuth_deg"])
        value = float(r["sky_radiance_W_m2_sr_nm"])
        if phi == 0.0 or not value > 0:
            continue
        (right if phi > 0 else left).setdefault(abs(phi), []).append(value)
    kept, values, scattering, dropped = [], [], [], []
    cz, sz = math.cos(math.radians(sun_zenith)), math.sin(math.radians(sun_zenith))
    for phi in sorted(set(right) & set(left)):
        theta = math.degrees(math.acos(min(1.0, cz * cz + sz * sz * math.cos(math.radians(phi)))))
        if theta < MIN_SCATTERING_ANGLE_DEG:
            continue
        a, b = float(np.mean(right[phi])), float(np.mean(left[phi]))
        if abs(a - b) / (0.5 * (a + b)) >= SYMMETRY_LIMIT:
            dropped.append(phi)
            continue
        kept.append(phi)
        values.append(0.5 * (a + b))
        scattering.append(theta)
    return {"utc": r0["utc"], "wavelength_nm": 1000.0 * float(r0["wavelength_um"]), "sun_zenith_deg": sun_zenith,
            "sun_azimuth_deg": sun_azimuth, "relative_azimuth_deg": np.array(kept), "radiance": np.array(values),
            "scattering_angle_deg": np.array(scattering), "dropped_asymmetric_deg": dropped}


def read_ground_albedo(folder):
    """The surface albedo AERONET's inversion assumed at each band (median over its retrievals),
    from the ``albedo_*`` columns of ``aeronet_v2/*.dubovik`` only; None when there is no such file."""
    files = sorted(glob.glob(os.path.join(folder, "aeronet_v2", "*.dubovik")))
    if not files:
        return None
    lines = open(files[0]).read().splitlines()
    header_index = next(i for i, line in enumerate(lines) if line.startswith("Date("))
    header = lines[header_index].split(",")
    albedo = {}
    for key, column in (("440", "albedo_440"), ("675", "albedo_675"), ("870", "albedo_870")):
        j = header.index(column)
        values = [float(line.split(",")[j]) for line in lines[header_index + 1:] if line.strip()]
        albedo[key] = float(np.median(values))
    return albedo


def solar_irradiance_band(wavelength_nm):
    """Extraterrestrial irradiance at 1 au averaged over the 10 nm band [W m^-2 nm^-1]."""
    if wavelength_nm + BANDWIDTH_NM / 2 <= 830.0:
        return float(skyjax.solar_irradiance([wavelength_nm], BANDWIDTH_NM)[0])
    fine = wavelength_nm + np.linspace(-0.5, 0.5, 101) * BANDWIDTH_NM
    return float(np.interp(fine, np.arange(860.0, 882.0), ASTM_G173_860_881).mean())


# ---------------------------------------------------------------------------------------------
# Mie theory (Bohren and Huffman 1983, BHMIE), vectorised over spheres.


def mie_coefficients(m, x, terms):
    """Mie coefficients ``a_n, b_n`` ``[..., terms]`` for refractive indices ``m`` and size
    parameters ``x`` (broadcast); terms past each sphere's ``x + 4 x^(1/3) + 2`` are zero (where
    the upward recurrences would lose precision)."""
    m, x = np.broadcast_arrays(np.asarray(m, complex), np.asarray(x, float))
    mx = m * x
    stop = x + 4.0 * np.cbrt(x) + 2.0
    down = int(max(terms, np.max(np.abs(mx)))) + 16
    d = np.zeros(m.shape + (down + 1,), complex)  # logarithmic derivative D_n(mx), downward recurrence
    for n in range(down, 0, -1):
        d[..., n - 1] = n / mx - 1.0 / (d[..., n] + n / mx)
    a = np.zeros(m.shape + (terms,), complex)
    b = np.zeros_like(a)
    psi0, psi1, chi0, chi1 = np.cos(x), np.sin(x), -np.sin(x), np.cos(x)
    xi1 = psi1 - 1j * chi1
    with np.errstate(all="ignore"):
        for n in range(1, terms + 1):
            psi = (2 * n - 1) / x * psi1 - psi0
            chi = (2 * n - 1) / x * chi1 - chi0
            xi = psi - 1j * chi
            da = d[..., n] / m + n / x
            db = m * d[..., n] + n / x
            keep = n <= stop
            a[..., n - 1] = np.where(keep, (da * psi - psi1) / (da * xi - xi1), 0.0)
            b[..., n - 1] = np.where(keep, (db * psi - psi1) / (db * xi - xi1), 0.0)
            psi0, psi1, chi0, chi1 = psi1, psi, chi1, chi
            xi1 = psi1 - 1j * chi1
    return a, b


def mie(m, x, cos_angles):
    """Efficiencies ``Q_ext, Q_sca``, ``g Q_sca`` ``[...]`` and the phase function ``[..., A]``
    (normalised to 1 over the sphere times 4 pi) at the scattering-angle cosines ``[A]``."""
    x = np.asarray(x, float)
    terms = int(np.max(x + 4.0 * np.cbrt(x) + 2.0)) + 1
    a, b = mie_coefficients(m, x, terms)
    n = np.arange(1, terms + 1)
    q_ext = 2.0 / x**2 * np.sum((2 * n + 1) * (a + b).real, -1)
    q_sca = 2.0 / x**2 * np.sum((2 * n + 1) * (np.abs(a) ** 2 + np.abs(b) ** 2), -1)
    k = n[:-1]
    g_q = 4.0 / x**2 * (np.sum(k * (k + 2) / (k + 1) * (a[..., :-1] * a[..., 1:].conj() + b[..., :-1] * b[..., 1:].conj()).real, -1)
                        + np.sum((2 * n + 1) / (n * (n + 1)) * (a * b.conj()).real, -1))
    mu = np.atleast_1d(np.asarray(cos_angles, float))
    pi_n, tau_n = np.zeros((terms, mu.size)), np.zeros((terms, mu.size))
    p0, p1 = np.zeros(mu.size), np.zeros(mu.size)  # pi_{n-2}, pi_{n-1}
    for j in range(1, terms + 1):
        pj = np.ones(mu.size) if j == 1 else ((2 * j - 1) * mu * p1 - j * p0) / (j - 1)
        pi_n[j - 1], tau_n[j - 1] = pj, j * mu * pj - (j + 1) * p1
        p0, p1 = p1, pj
    c = (2 * n + 1) / (n * (n + 1))
    s1 = (a * c) @ pi_n + (b * c) @ tau_n
    s2 = (a * c) @ tau_n + (b * c) @ pi_n
    phase = 2.0 * (np.abs(s1) ** 2 + np.abs(s2) ** 2) / (x[..., None] ** 2 * q_sca[..., None])
    return q_ext, q_sca, g_q, phase


def mie_kernels(wavelength_nm, scattering_angles_deg):
    """Per unit volume of spheres of each radius, on the refractive-index grid:
    ``[n, log k, radius, 3 + A]``: extinction and scattering cross sections ``3 Q / (4 r)``
    [um^2 per um^3], ``g`` times the scattering one, and the scattering one times the phase
    function at each angle."""
    m = REAL_INDEX[:, None, None] - 1j * np.exp(LOG_IMAG_INDEX)[None, :, None]
    x = 2.0 * math.pi * RADII_UM[None, None, :] / (wavelength_nm / 1000.0)
    q_ext, q_sca, g_q, phase = mie(np.conj(m), x, np.cos(np.radians(scattering_angles_deg)))
    per_volume = 3.0 / (4.0 * RADII_UM)
    return np.concatenate([(q_ext * per_volume)[..., None], (q_sca * per_volume)[..., None],
                           (g_q * per_volume)[..., None], (q_sca * per_volume)[..., None] * phase], axis=-1)


# ---------------------------------------------------------------------------------------------
# The model.


def physical(x):
    """Physical parameter values from the solver's coordinates ``x [8]`` (0 at the start)."""
    out = []
    for xi, (name, low, high, start) in zip(x, PARAMETERS):
        if low is None:
            out.append(start * jnp.exp(xi))
        else:
            log = name == "imaginary_index"
            lo, hi, s = (math.log(low), math.log(high), math.log(start)) if log else (low, high, start)
            u = jax.nn.sigmoid(math.log((s - lo) / (hi - s)) + xi)
            value = lo + (hi - lo) * u
            out.append(jnp.exp(value) if log else value)
    return out


def size_distribution(p):
    """``dV/dln r`` times the bin width at ``RADII_UM`` [um^3 / um^2] of the two modes."""
    ln_r = jnp.log(jnp.asarray(RADII_UM, jnp.result_type(float)))
    v = 0.0
    for volume, radius, width in ((p[0], p[1], p[2]), (p[3], p[4], p[5])):
        v = v + volume / (math.sqrt(2.0 * math.pi) * width) * jnp.exp(-0.5 * ((ln_r - jnp.log(radius)) / width) ** 2)
    return v * LOG_STEP


def interpolate_index(kernels, n, log_k):
    """Bilinear interpolation of ``kernels [N, K, ...]`` at ``(n, log k)``."""
    fn = jnp.clip((n - REAL_INDEX[0]) / (REAL_INDEX[1] - REAL_INDEX[0]), 0.0, len(REAL_INDEX) - 1.0001)
    fk = jnp.clip((log_k - LOG_IMAG_INDEX[0]) / (LOG_IMAG_INDEX[1] - LOG_IMAG_INDEX[0]), 0.0, len(LOG_IMAG_INDEX) - 1.0001)
    i, j = jnp.floor(fn).astype(int), jnp.floor(fk).astype(int)
    u, w = fn - i, fk - j
    return ((1 - u) * (1 - w) * kernels[i, j] + u * (1 - w) * kernels[i + 1, j]
            + (1 - u) * w * kernels[i, j + 1] + u * w * kernels[i + 1, j + 1])


def optics(x, kernels):
    """Optical depth, single-scattering albedo, asymmetry and phase function (4 pi normalised) at
    the kernels' angles, of the aerosol at coordinates ``x``."""
    p = physical(x)
    k = interpolate_index(kernels, p[6], jnp.log(p[7]))  # [R, 3 + A]
    totals = size_distribution(p) @ k
    tau, sca = totals[0], totals[1]
    return tau, sca / tau, totals[2] / sca, totals[3:] / sca


class Band(eqx.Module):
    """One wavelength of one scan: its fixed atmosphere, geometry, data and Mie kernels."""

    atmosphere: skyjax.Atmosphere
    sun: jax.Array
    views: jax.Array
    cos_scattering: jax.Array
    log_measured: jax.Array
    weight: jax.Array  # 1 for a measured direction, 0 for padding
    kernels: jax.Array


def henyey_greenstein_4pi(cos_theta, g):
    return (1.0 - g * g) / (1.0 + g * g - 2.0 * g * cos_theta) ** 1.5


def band_radiance(x, band: Band):
    """Modelled radiance [W m^-2 sr^-1 nm^-1] of one band at coordinates ``x`` (module docstring)."""
    tau, ssa, g, phase = optics(x, band.kernels)
    atm = skyjax.with_aerosol(band.atmosphere, aod_550=tau, angstrom_exponent=0.0, single_scattering_albedo=ssa)
    atm = eqx.tree_at(lambda a: a.mie_g, atm, g)
    no_aerosol_scattering = eqx.tree_at(lambda a: a.mie_scattering, atm, jnp.zeros_like(atm.mie_scattering))
    altitude = jnp.zeros((), band.views.dtype)
    every_order = radiance_body(atm, band.sun, band.views, altitude, CONFIG_DO, "absolute")[:, 0]
    single = radiance_body(atm, band.sun, band.views, altitude, CONFIG_SS, "absolute")[:, 0]
    rayleigh_single = radiance_body(no_aerosol_scattering, band.sun, band.views, altitude, CONFIG_SS, "absolute")[:, 0]
    ratio = phase / henyey_greenstein_4pi(band.cos_scattering, g)
    return every_order + (single - rayleigh_single) * (ratio - 1.0)


def residuals(x, bands):
    return jnp.concatenate([b.weight * (jnp.log(jnp.maximum(band_radiance(x, b), 1e-12)) - b.log_measured)
                            for b in bands])


@eqx.filter_jit
def solve(bands, max_steps):
    x0 = jnp.zeros((len(PARAMETERS),), jnp.result_type(float))
    solver = optx.LevenbergMarquardt(rtol=1e-4, atol=1e-4)
    sol = optx.least_squares(lambda x, args: residuals(x, args), solver, x0, args=bands, max_steps=max_steps, throw=False)
    x = sol.value
    jacobian = jax.jacfwd(residuals)(x, bands)
    aod_gradient = jax.jacfwd(lambda xx: jnp.stack([optics(xx, b.kernels)[0] for b in bands]))(x)
    return x, sol.result, sol.stats["num_steps"], residuals(x, bands), jacobian, aod_gradient


def make_bands(scan, albedo):
    bands = []
    for key in BANDS:
        b = scan["bands"][key]
        wl = b["wavelength_nm"]
        irradiance = solar_irradiance_band(wl) * skyjax.earth_sun_distance_factor(b["utc"])
        atmosphere = skyjax.Atmosphere.earth(
            [wl], aod_550=0.1, angstrom_exponent=0.0, ground_altitude_m=SITE_ALTITUDE_M,
            ozone_du=OZONE_DU if wl <= OZONE_MAX_NM else 0.0, solar_irradiance=[irradiance],
            ground_albedo=albedo[key])
        sun = skyjax.sun_direction(azimuth_deg=b["sun_azimuth_deg"], elevation_deg=90.0 - b["sun_zenith_deg"])
        count = b["radiance"].size
        pad = PAD_DIRECTIONS - count % PAD_DIRECTIONS if count % PAD_DIRECTIONS else 0
        phi = np.concatenate([b["relative_azimuth_deg"], np.full(pad, b["relative_azimuth_deg"][-1])])
        angles = np.concatenate([b["scattering_angle_deg"], np.full(pad, b["scattering_angle_deg"][-1])])
        measured = np.concatenate([b["radiance"], np.full(pad, b["radiance"][-1])])
        weight = np.concatenate([np.ones(count), np.zeros(pad)])
        azimuth = np.radians(b["sun_azimuth_deg"] + phi)
        views = skyjax.direction(azimuth, np.full(azimuth.shape, math.radians(90.0 - b["sun_zenith_deg"])))
        dtype = jnp.result_type(float)
        bands.append(Band(atmosphere=atmosphere, sun=jnp.asarray(sun, dtype), views=jnp.asarray(views, dtype),
                          cos_scattering=jnp.asarray(np.cos(np.radians(angles)), dtype),
                          log_measured=jnp.asarray(np.log(measured), dtype), weight=jnp.asarray(weight, dtype),
                          kernels=jnp.asarray(mie_kernels(wl, angles), dtype)))
    return bands


def fit_scan(scan, albedo, max_steps):
    t0 = time.perf_counter()
    bands = make_bands(scan, albedo)
    t1 = time.perf_counter()
    x, result, steps, r, jacobian, aod_gradient = solve(bands, max_steps)
    x, r, jacobian, aod_gradient = (np.asarray(a, np.float64) for a in (x, r, jacobian, aod_gradient))
    t2 = time.perf_counter()
    valid = np.concatenate([np.asarray(b.weight) > 0 for b in bands])
    r, jacobian = r[valid], jacobian[valid]
    n, k = r.size, x.size
    s2 = float(np.sum(r**2)) / max(n - k, 1)
    jtj = jacobian.T @ jacobian
    covariance = s2 * np.linalg.pinv(jtj, rcond=1e-10)
    aod_sigma = np.sqrt(np.maximum(np.einsum("ik,kl,il->i", aod_gradient, covariance, aod_gradient), 0.0))
    values = [float(v) for v in physical(jnp.asarray(x))]
    derivative = np.asarray(jax.jacfwd(lambda xx: jnp.stack(physical(xx)))(jnp.asarray(x)), np.float64)
    sigma = np.sqrt(np.maximum(np.diag(derivative @ covariance @ derivative.T), 0.0))
    record = {
        "converged": bool(result == optx.RESULTS.successful), "num_steps": int(steps),
        "parameters": {name: v for (name, *_), v in zip(PARAMETERS, values)},
        "parameters_uncertainty": {name: float(s) for (name, *_), s in zip(PARAMETERS, sigma)},
        "coordinates": x.tolist(), "residual_rms_log": float(np.sqrt(np.mean(r**2))),
        "rms_relative": float(np.sqrt(np.mean(np.expm1(r) ** 2))),
        "aod_uncertainty": {key: float(s) for key, s in zip(BANDS, aod_sigma)},
        "setup_s": t1 - t0, "fit_s": t2 - t1,
    }
    return record, x, bands, r


# ---------------------------------------------------------------------------------------------
# After the fit: the direct-sun AOD and AERONET's own inversion.


def direct_sun_aod(folder, utc):
    """Direct-sun AOD at each band, interpolated linearly in time to ``utc`` (None outside the table)."""
    path = os.path.join(folder, "aeronet_aod_lev15_tidy.csv")
    if not os.path.isfile(path):
        return None
    rows = list(csv.DictReader(open(path, newline="")))
    times, values = [], {key: [] for key in BANDS}
    for r in rows:
        day, month, year = r["Date(dd-mm-yy)"].split(":")
        t = dt.datetime(int(year), int(month), int(day), *map(int, r["Time(hh:mm:ss)"].split(":")), tzinfo=dt.timezone.utc)
        times.append(t.timestamp())
        for key in BANDS:
            v = r.get(f"AOT_{key}", "")
            values[key].append(float(v) if v not in ("", "N/A") else float("nan"))
    target = _time(utc).timestamp()
    if not times or target < min(times) - 900 or target > max(times) + 900:
        return None
    order = np.argsort(times)
    return {key: float(np.interp(target, np.asarray(times)[order], np.asarray(values[key])[order])) for key in BANDS}


def aeronet_inversion(folder):
    """AERONET's own retrievals by time label: single-scattering albedo, asymmetry and phase
    function at 439, 675 and 871 nm (its ``.ssa``, ``.asy``, ``.pfn``)."""
    def table(extension):
        # the total-mode table (not the *_fine / *_coarse phase functions beside it)
        files = sorted(f for f in glob.glob(os.path.join(folder, "aeronet_v2", "*" + extension))
                       if not f.endswith(("_fine" + extension, "_coarse" + extension)))
        if not files:
            return None, []
        lines = open(files[0]).read().splitlines()
        i = next(j for j, line in enumerate(lines) if line.startswith("Date("))
        return lines[i].split(","), [line.split(",") for line in lines[i + 1:] if line.strip()]

    out = {}
    for kind in ("ssa", "asy", "pfn"):
        header, rows = table("." + kind)
        for row in rows:
            label = row[1]
            entry = out.setdefault(label, {})
            for key, wl in (("440", "439"), ("675", "675"), ("870", "871")):
                if kind == "ssa":
                    entry.setdefault("ssa", {})[key] = float(row[header.index(f"SSA{wl}-T")])
                elif kind == "asy":
                    entry.setdefault("asymmetry", {})[key] = float(row[header.index(f"ASYM{wl}-T")])
                else:
                    cols = [j for j, h in enumerate(header) if h.endswith(f"[{wl}nm]")]
                    entry.setdefault("phase_angles_deg", [float(header[j].split("[")[0]) for j in cols])
                    entry.setdefault("phase", {})[key] = [float(row[j]) for j in cols]
    return out


# ---------------------------------------------------------------------------------------------


def parse_args(argv):
    parser = OneLineParser(prog=f"{NAME}.py", description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=DEFAULT_DATA, help="AERONET folder laid out like the shared one")
    parser.add_argument("--out", default=DEFAULT_OUT, help="JSON results file")
    parser.add_argument("--scans", type=int, nargs="*", default=None, help="indices of the scans to fit (default all)")
    parser.add_argument("--max-steps", type=int, default=100, help="Levenberg-Marquardt steps per scan")
    return check_folders_and_steps(parser.parse_args(argv))


def main(argv=None):
    try:
        args = parse_args(argv)
        scans = load_almucantars(args.data)
        scans = selected_scans(scans, args.scans, "almucantar scans")
    except InputError as e:
        return report(f"{NAME}.py", e)
    albedo = read_ground_albedo(args.data)
    albedo_source = "AERONET's inversion (.dubovik albedo_440/675/870, median)"
    if albedo is None:
        albedo, albedo_source = {"440": 0.05, "675": 0.1, "870": 0.25}, "assumed (no .dubovik file)"
    start = time.perf_counter()
    records = []
    fitted = []
    for scan in scans:
        record, x, bands, r = fit_scan(scan, albedo, args.max_steps)
        tau, ssa, g = [], [], []
        for band in bands:
            t, s, gg, _ = optics(jnp.asarray(x, jnp.result_type(float)), band.kernels)
            tau.append(float(t)), ssa.append(float(s)), g.append(float(gg))
        b = scan["bands"]
        zeniths = {key: b[key]["sun_zenith_deg"] for key in BANDS}
        record = {"utc": scan["utc"], "sun_zenith_deg": float(np.mean(list(zeniths.values()))),
                  "sun_zenith_deg_per_band": zeniths, "band_utc": {key: b[key]["utc"] for key in BANDS},
                  "wavelength_nm": {key: b[key]["wavelength_nm"] for key in BANDS},
                  "directions": {key: int(b[key]["radiance"].size) for key in BANDS},
                  "dropped_asymmetric_deg": {key: b[key]["dropped_asymmetric_deg"] for key in BANDS},
                  "aod": dict(zip(BANDS, tau)), **{k: v for k, v in record.items() if k != "aod"},
                  "single_scattering_albedo": dict(zip(BANDS, ssa)), "asymmetry": dict(zip(BANDS, g))}
        offset = 0
        record["residual_log_per_band"] = {}
        for key in BANDS:
            count = b[key]["radiance"].size
            record["residual_log_per_band"][key] = {"scattering_angle_deg": b[key]["scattering_angle_deg"].round(3).tolist(),
                                                    "residual": r[offset:offset + count].round(4).tolist()}
            offset += count
        records.append(record)
        fitted.append((record, x))
        print(f"{scan['utc']} sun zenith {record['sun_zenith_deg']:.1f}: " + " ".join(
            f"aod{k}={record['aod'][k]:.3f}+-{record['aod_uncertainty'][k]:.3f}" for k in BANDS)
            + f" ssa {' '.join(f'{v:.3f}' for v in ssa)} rms {record['rms_relative']:.3f} steps {record['num_steps']} "
            f"converged {record['converged']} fit {record['fit_s']:.0f} s", flush=True)

    # Only now: the direct-sun AOD and AERONET's own inversion.
    inversion = aeronet_inversion(args.data)
    for record, x in fitted:
        direct = {}
        for key in BANDS:
            d = direct_sun_aod(args.data, record["band_utc"][key])
            direct[key] = None if d is None else d[key]
        record["aod_direct_sun"] = direct
        record["aod_minus_direct_sun"] = {k: (None if direct[k] is None else record["aod"][k] - direct[k]) for k in BANDS}
        label = _time(record["utc"]).strftime("%H:%M:%S")
        theirs = inversion.get(label)
        if theirs:
            angles = np.asarray(theirs["phase_angles_deg"])
            p = physical(jnp.asarray(x))
            ours = {}
            for key in BANDS:
                wl = record["wavelength_nm"][key]
                m_index = [float(v) for v in p]
                # exact Mie at the fitted index (not the interpolated kernels)
                m = m_index[6] - 1j * m_index[7]
                xs = 2.0 * math.pi * RADII_UM / (wl / 1000.0)
                q_ext, q_sca, _, phase = mie(np.conj(np.full(RADII_UM.shape, m)), xs, np.cos(np.radians(angles)))
                v = np.asarray(size_distribution([jnp.asarray(a) for a in m_index]), np.float64)
                weight = v * q_sca * 3.0 / (4.0 * RADII_UM)
                ours[key] = (weight @ phase / weight.sum()).tolist()
            record["aeronet_inversion"] = {
                "ssa": theirs.get("ssa"), "asymmetry": theirs.get("asymmetry"), "phase_angles_deg": angles.tolist(),
                "phase": theirs.get("phase"), "phase_retrieved": ours}
    out = {
        "data": "AERONET Pretoria_CSIR-DPSS (site PI Derek Griffith, CSIR), Version 2 almucantars; AERONET network",
        "data_folder": os.path.abspath(args.data), "bands": list(BANDS),
        "method": "bimodal lognormal size distribution + one refractive index, Mie; DiscreteOrdinates with the exact "
                  "Mie single scattering; log residuals; direct-sun AOD read only after every fit",
        "site_altitude_m": SITE_ALTITUDE_M, "ozone_du": OZONE_DU, "ground_albedo": albedo,
        "ground_albedo_source": albedo_source, "min_scattering_angle_deg": MIN_SCATTERING_ANGLE_DEG,
        "symmetry_limit": SYMMETRY_LIMIT, "config": CONFIG_DO.to_dict(), "dtype": str(jnp.result_type(float)),
        "runtime_s": time.perf_counter() - start, "scans": records,
    }
    with atomic_path(args.out) as tmp:
        with open(tmp, "w") as f:
            json.dump(out, f, indent=1)
    for record in records:
        print(record["utc"], " ".join(f"{k}: {record['aod'][k]:.3f} vs {record['aod_direct_sun'][k]}" for k in BANDS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
