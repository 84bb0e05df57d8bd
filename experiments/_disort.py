"""DISORT (through pydisort) on the plane-parallel atmospheres of the DISORT reference data.

Not a benchmark by itself: the DISORT side of ``bench_vs_disort.py``. It computes the diffuse
downwelling radiance at the ground of ``../shared/reference/disort/`` (README.md there, and each
npz's ``meta``): plane-parallel, ground at 0, top at 100 km, Rayleigh ``beta_R0 exp(-z / 8 km)``
(phase ``3 / (16 pi) (1 + cos^2)``), optionally aerosol ``3.996e-6`` scattering / ``4.44e-6``
extinction ``exp(-z / 1.2 km)`` /m (Henyey-Greenstein ``g = 0.8``), black ground; radiance [1/sr]
per unit solar irradiance normal to the beam, diffuse only, arrays ``[wavelength, view_zenith,
rel_azimuth]``.

Layering: the layers' boundaries are at equal steps of Rayleigh optical depth (the same heights
at every wavelength, since the Rayleigh profile's shape does not depend on it); each layer's
optical depths are the exact integrals of the exponential profiles over it, its single-scattering
albedo and Legendre moments the scattering-weighted mixture of Rayleigh's (``chi_2 = 0.1``) and
Henyey-Greenstein's (``g^l``). A pure-Rayleigh column needs only one layer (constant albedo and
phase function: the transfer equation in optical depth does not see the profile); the mixture's
layering error falls as ``1 / layers^2``.

DISORT's conventions, as used here (DISORT report, Stamnes et al. 2000, section 3):

- ``umu`` is the cosine of the *propagation* direction to the upward vertical: the sky light
  reaching a ground observer who looks at view zenith ``vz`` travels downward, ``umu = -cos(vz)``,
  read at the bottom level through ``usrtau`` with ``utau`` = the column's total optical depth
  (one Disort object per wavelength, since ``utau`` differs).
- ``phi`` and ``phi0`` are azimuths of propagation directions; the beam propagates away from the
  sun and the observer looks against the light, so both carry a 180 degree turn that cancels:
  ``phi - phi0`` (``phi0 = 0``) is the reference's view-minus-sun azimuth, 0 = looking toward the
  sun (forward scattering: ``cos Theta = cos(sza) cos(vz) + sin(sza) sin(vz) cos(dphi)``).
- ``fbeam = 1`` is the beam's irradiance normal to the beam, so the radiance is per unit solar
  irradiance; DISORT's intensities are diffuse only (the beam is reported as a flux apart).
- Moments ``pmom[l]``, ``l = 1..nmom`` (``pmom[0] = 1`` implied) in the property array after
  ``dtau`` and ``ssa``; delta-M is always on in DISORT; the Nakajima-Tanaka TMS/IMS intensity
  correction (flags ``intensity_correction,old_intensity_correction``, as the reference) rebuilds
  the single scattering from all ``nmom`` moments, so ``nmom`` must resolve the aerosol's
  phase function, not only the streams (default 64: ``0.8^64 = 6e-7``).

    python experiments/_disort.py [--reference ../shared/reference] [--layers 25 50 100 200]

runs the validation: DISORT-4/8/16/32 against the 96-stream reference (median / p95 / max
relative error over sun zenith <= 60, view zenith <= 80 deg, both atmospheres, all wavelengths)
and the layer count's convergence, printed (nothing written).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import pydisort
import torch

TOP_M = 1.0e5
RAYLEIGH_SCALE_HEIGHT_M = 8000.0
# Rayleigh scattering at sea level [1/m] at the reference's wavelengths [nm]; others follow
# skyjax's 1.24062e-6 / lambda_um^4 (which gives these three to 4 digits).
RAYLEIGH_BETA = {680.0: 5.802e-6, 550.0: 13.558e-6, 440.0: 33.1e-6}
AEROSOL_SCALE_HEIGHT_M = 1200.0
AEROSOL_SCATTERING = 3.996e-6
AEROSOL_EXTINCTION = 4.440e-6
AEROSOL_G = 0.8
# Rayleigh's only nonzero Legendre moment beyond l = 0: 1 + cos^2 = (4 / 3) (1 + P_2 / 2), so
# (2 l + 1) chi_2 = 1 / 2.
RAYLEIGH_CHI2 = 0.1
CONSERVATIVE_GAP = 1e-10
FLAGS = "usrtau,usrang,lamber,quiet,intensity_correction,old_intensity_correction"
ATMOSPHERES = {"rayleigh": 0.0, "rayleigh_mie": 1.0}  # reference file -> aerosol density factor


def rayleigh_beta(wavelength_nm: float) -> float:
    """Sea-level Rayleigh scattering coefficient [1/m]."""
    return RAYLEIGH_BETA.get(float(wavelength_nm), 1.24062e-6 / (float(wavelength_nm) / 1000.0) ** 4)


def _exp_integral(beta0: float, scale_m: float, z_bottom, z_top):
    """Exact optical depth of ``beta0 exp(-z / H)`` between two heights."""
    return beta0 * scale_m * (np.exp(-np.asarray(z_bottom) / scale_m) - np.exp(-np.asarray(z_top) / scale_m))


def layer_heights(layers: int) -> np.ndarray:
    """Level heights [m] ``[layers + 1]``, top (100 km) first, at equal steps of Rayleigh optical
    depth (the same at every wavelength)."""
    if not isinstance(layers, (int, np.integer)) or layers < 1:
        raise ValueError(f"layers must be an integer >= 1, got {layers!r}")
    H = RAYLEIGH_SCALE_HEIGHT_M
    frac = np.arange(layers + 1) / layers  # share of the column's Rayleigh depth above the level
    e_top, e_ground = np.exp(-TOP_M / H), 1.0
    z = -H * np.log(e_top + frac * (e_ground - e_top))
    z[0], z[-1] = TOP_M, 0.0
    return z


def layer_optics(wavelength_nm: float, aerosol_density: float, layers: int, nmom: int):
    """``(dtau [K], ssa [K], pmom [K, nmom])`` of the column, top layer first (DISORT's order);
    ``pmom[:, l - 1]`` is the mixture's Legendre moment ``chi_l``."""
    z = layer_heights(layers)
    tau_r = _exp_integral(rayleigh_beta(wavelength_nm), RAYLEIGH_SCALE_HEIGHT_M, z[1:], z[:-1])
    tau_a_sca = aerosol_density * _exp_integral(AEROSOL_SCATTERING, AEROSOL_SCALE_HEIGHT_M, z[1:], z[:-1])
    tau_a_ext = aerosol_density * _exp_integral(AEROSOL_EXTINCTION, AEROSOL_SCALE_HEIGHT_M, z[1:], z[:-1])
    dtau = tau_r + tau_a_ext
    sca = tau_r + tau_a_sca
    # Nearly conservative layers (the top's traces of aerosol) made exactly conservative, which
    # DISORT treats apart: with 1 - ssa at rounding level (1e-16, the top layer at 200 layers) its
    # solution turned NaN (4 streams, 440 nm, any sun). The absorption dropped is below
    # CONSERVATIVE_GAP of such a layer's optical depth.
    ssa = np.where(1.0 - sca / dtau < CONSERVATIVE_GAP, 1.0, sca / dtau)
    ell = np.arange(1, nmom + 1)
    rayleigh = np.where(ell == 2, RAYLEIGH_CHI2, 0.0)
    pmom = (tau_r[:, None] * rayleigh[None, :] + tau_a_sca[:, None] * AEROSOL_G ** ell[None, :]) / sca[:, None]
    return dtau, ssa, pmom


class DisortSky:
    """DISORT set up once for a view grid, streams, layers and moments; called per sun zenith.

    One pydisort.Disort per wavelength (its ``utau`` is that wavelength's total optical depth); each
    call solves every view zenith and azimuth at once (DISORT's user angles). ``setup_s`` is the
    time the objects took to build (DISORT's counterpart of a compile).
    """

    def __init__(self, view_zenith_deg, rel_azimuth_deg, wavelengths_nm, *, streams: int, layers: int,
                 aerosol_density: float, nmom: int | None = None):
        if not isinstance(streams, (int, np.integer)) or streams < 2 or streams % 2:
            raise ValueError(f"streams must be an even integer >= 2, got {streams!r}")
        self.view_zenith_deg = np.asarray(view_zenith_deg, dtype=np.float64)
        self.rel_azimuth_deg = np.asarray(rel_azimuth_deg, dtype=np.float64)
        if self.view_zenith_deg.ndim != 1 or np.any(self.view_zenith_deg < 0) or np.any(self.view_zenith_deg >= 90):
            raise ValueError("view_zenith_deg must be a 1-d array in [0, 90) [deg] (downwelling light at the ground)")
        if np.any(np.diff(self.view_zenith_deg) <= 0):
            raise ValueError("view_zenith_deg must be strictly increasing")
        self.wavelengths_nm = [float(w) for w in np.atleast_1d(wavelengths_nm)]
        self.streams, self.layers = int(streams), int(layers)
        self.nmom = max(self.streams, 64) if nmom is None else int(nmom)
        if self.nmom < self.streams:
            raise ValueError(f"nmom must be >= streams ({self.streams}), got {nmom!r}")
        self.aerosol_density = float(aerosol_density)
        start = time.perf_counter()
        # umu ascending (DISORT requires it): view zenith ascending gives -cos ascending.
        umu = -np.cos(np.deg2rad(self.view_zenith_deg))
        self._props, self._solvers = [], []
        for w in self.wavelengths_nm:
            dtau, ssa, pmom = layer_optics(w, self.aerosol_density, self.layers, self.nmom)
            op = pydisort.DisortOptions().flags(FLAGS)
            ds = op.ds()
            ds.nlyr, ds.nstr, ds.nmom, ds.nphase = self.layers, self.streams, self.nmom, self.streams
            op.user_tau(np.array([dtau.sum()]))
            op.user_mu(umu)
            op.user_phi(self.rel_azimuth_deg)
            op.nwave(1)
            op.ncol(1)
            op.accur(0.0)  # sum every azimuthal mode
            prop = np.concatenate([dtau[:, None], ssa[:, None], pmom], axis=1)
            self._props.append(torch.from_numpy(prop[None, None]))
            self._solvers.append(pydisort.Disort(op))
        self.setup_s = time.perf_counter() - start
        self._zero = torch.zeros((1, 1), dtype=torch.float64)
        self._one = torch.ones((1, 1), dtype=torch.float64)

    def __call__(self, sun_zenith_deg: float, ground_albedo: float = 0.0) -> np.ndarray:
        """Diffuse downwelling radiance at the ground ``[wavelength, view_zenith, rel_azimuth]``
        [1/sr per unit solar irradiance normal to the beam], over a Lambertian ground of
        ``ground_albedo`` (black by default, as the reference files)."""
        sza = float(sun_zenith_deg)
        if not 0.0 <= sza < 90.0:
            raise ValueError(f"sun_zenith_deg must be in [0, 90) [deg], got {sun_zenith_deg!r}")
        if not 0.0 <= ground_albedo <= 1.0:
            raise ValueError(f"ground_albedo must be in [0, 1], got {ground_albedo!r}")
        albedo = torch.full((1, 1), float(ground_albedo), dtype=torch.float64)
        umu0 = torch.tensor([np.cos(np.deg2rad(sza))], dtype=torch.float64)
        phi0 = torch.zeros(1, dtype=torch.float64)
        out = []
        for prop, solver in zip(self._props, self._solvers):
            solver.forward(prop, umu0=umu0, phi0=phi0, fbeam=self._one, albedo=albedo, fluor=self._zero, fisot=self._zero)
            rad = solver.gather_rad()[0, 0, :, 0, :]  # [phi, umu]
            out.append(rad.numpy().T)  # [view zenith, phi]
        out = np.stack(out)
        # pydisort reports input errors on stdout and returns zeros: refuse them.
        if not np.all(np.isfinite(out)) or not np.any(out > 0):
            raise RuntimeError(f"DISORT returned no radiance (streams {self.streams}, layers {self.layers}, sun zenith {sza})")
        return out


def load_reference(reference_dir: str, name: str):
    """The reference npz of one atmosphere, after checking that its definition is this module's."""
    d = np.load(os.path.join(reference_dir, "disort", f"{name}.npz"))
    meta = json.loads(str(d["meta"]))
    aerosol = ATMOSPHERES[name]
    checks = [
        (meta["top_of_atmosphere_m"], TOP_M),
        (meta["rayleigh"]["scale_height_m"], RAYLEIGH_SCALE_HEIGHT_M),
        (meta["aerosol"]["scale_height_m"], AEROSOL_SCALE_HEIGHT_M),
        (meta["aerosol"]["beta_sca_sea_level_per_m"], aerosol * AEROSOL_SCATTERING),
        (meta["aerosol"]["beta_ext_sea_level_per_m"], aerosol * AEROSOL_EXTINCTION),
        (meta["surface"]["albedo"], 0.0),
    ] + [(meta["rayleigh"]["beta_sca_sea_level_per_m"][f"{w:g}nm"], rayleigh_beta(w)) for w in d["wavelength_nm"]]
    if aerosol:
        checks.append((float(meta["aerosol"]["phase"].split("g=")[1].split()[0].rstrip(",")), AEROSOL_G))
    for got, want in checks:
        if not np.isclose(got, want, rtol=1e-12, atol=0.0):
            raise ValueError(f"{name}.npz defines {got!r} where this module has {want!r}")
    # The layers' exact integrals must sum to the file's total optical depths.
    for i, w in enumerate(d["wavelength_nm"]):
        dtau, ssa, _ = layer_optics(w, aerosol, 7, 8)
        total = d["tau_rayleigh"][i] + d["tau_aerosol_ext"][i]
        if not np.isclose(dtau.sum(), total, rtol=1e-5):
            raise ValueError(f"{name}.npz: total optical depth {total} at {w} nm, this module {dtau.sum()}")
    return d


def relative_error_stats(rel) -> dict:
    """Median, 95th percentile and maximum of ``|rel|``."""
    a = np.abs(np.asarray(rel)).ravel()
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def _validate(reference_dir: str, layer_counts, streams_list, max_sza=60.0, max_vz=80.0):
    results = {}
    refs = {name: load_reference(reference_dir, name) for name in ATMOSPHERES}
    for layers in layer_counts:
        for streams in streams_list:
            rels, solve_s = [], 0.0
            for name, d in refs.items():
                vz_mask = d["view_zenith_deg"] <= max_vz
                sky = DisortSky(d["view_zenith_deg"][vz_mask], d["rel_azimuth_deg"], d["wavelength_nm"], streams=streams,
                                layers=layers, aerosol_density=ATMOSPHERES[name])
                for i, sza in enumerate(d["sun_zenith_deg"]):
                    if sza > max_sza:
                        continue
                    t0 = time.perf_counter()
                    L = sky(sza)
                    solve_s += time.perf_counter() - t0
                    rels.append(L / d["radiance"][:, i, vz_mask] - 1.0)
            stats = relative_error_stats(np.concatenate([r.ravel() for r in rels]))
            results[(layers, streams)] = stats
            print(f"layers {layers:4d}  streams {streams:3d}:  median {100 * stats['median']:.4f} %  p95 {100 * stats['p95']:.4f} %"
                  f"  max {100 * stats['max']:.4f} %   ({solve_s / len(rels):.3f} s per sky)", flush=True)
    return results


def main(argv=None):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reference", default=os.path.join(root, "..", "shared", "reference"))
    parser.add_argument("--layers", type=int, nargs="+", default=[25, 50, 100, 200])
    parser.add_argument("--streams", type=int, nargs="+", default=[4, 8, 16, 32])
    args = parser.parse_args(argv)
    if not os.path.isdir(os.path.join(args.reference, "disort")):
        parser.error(f"--reference: no disort/ folder in {args.reference}")
    if any(n < 1 for n in args.layers):
        parser.error("--layers: every count must be >= 1")
    if any(n < 2 or n % 2 for n in args.streams):
        parser.error("--streams: every count must be even and >= 2")
    _validate(args.reference, args.layers, args.streams)


if __name__ == "__main__":
    sys.exit(main())
