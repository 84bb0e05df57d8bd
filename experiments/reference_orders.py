"""What a truncated series of exact orders leaves out, against DISORT over a bright ground, and
what the geometric tail (``ExactOrders(tail="geometric")``) gives back.

The planner's reference (``SkyConfig.preset("reference")``: ``ExactOrders(orders=6, n_omega=64)``)
was validated against DISORT over a black ground at 440-680 nm
(docs/accuracy.md). Over a bright ground and at short wavelengths the orders after the sixth carry
more of the light. Here DISORT-32
(pydisort, 50 layers, the ``bench`` extra; the column of ``experiments/_disort.py``) on a
plane-parallel Rayleigh sky at 380 and 440 nm over a Lambertian ground of albedo 0.3 (and 0), sun
zenith 30 deg, view zenith 0-80 deg every 5 deg, azimuths 0-180 every 15 deg, against skyjax in its
plane-parallel limit (a planet of radius 1e10 m): ``SkyConfig()`` (discrete ordinates, every order)
and ``ExactOrders`` with 6 and 10 orders over 32 directions, and with 4 and 6 orders and the
geometric tail (float32). The relative radiance error's median and max per wavelength. Then, in
spherical geometry, the presets of exact orders (``"reference"``, ``"high"``) with and without the
tail against the spherical Monte Carlo of ``../shared/reference/montecarlo/`` (``--reference``; sun +10 deg with aerosol and
sun -3 deg Rayleigh only, black ground and albedo 0.3, views from 1 deg up; float32 here, the
planner runs the preset in float64): median, 95th percentile and max.

    python experiments/reference_orders.py [--out FILE] [--reference DIR]

Needs the ``bench`` extra (pydisort); about 10 minutes on a 2-core CPU (the DISORT part 2 minutes,
each Monte Carlo configuration 1.5-2 minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import jax.numpy as jnp  # noqa: E402

import _disort  # noqa: E402
import skyjax  # noqa: E402
from _bench import environment, write_json  # noqa: E402
from bench_vs_disort import DEFAULT_REFERENCE, MONTE_CARLO_FILE, TWILIGHT_FILE, montecarlo_errors  # noqa: E402

WAVELENGTHS_NM = (380.0, 440.0)
SUN_ZENITH_DEG = 30.0
VIEW_ZENITH_DEG = np.arange(0.0, 81.0, 5.0)
AZIMUTH_DEG = np.arange(0.0, 181.0, 15.0)
CONFIGS = {
    "SkyConfig() (discrete ordinates)": skyjax.SkyConfig(),
    "ExactOrders(orders=6, n_omega=32)": skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=6, n_omega=32)),
    "ExactOrders(orders=10, n_omega=32)": skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=10, n_omega=32)),
    "ExactOrders(orders=4, n_omega=32, tail='geometric')": skyjax.SkyConfig(
        scattering=skyjax.ExactOrders(orders=4, n_omega=32, tail="geometric")),
    "ExactOrders(orders=6, n_omega=32, tail='geometric')": skyjax.SkyConfig(
        scattering=skyjax.ExactOrders(orders=6, n_omega=32, tail="geometric")),
}


def with_tail(config, tail):
    """``config`` with its exact-orders method's ``tail`` set."""
    return config.replace(scattering=dataclasses.replace(config.scattering, tail=tail))


# The presets of exact orders, each without the tail and with it.
SPHERICAL_CONFIGS = {f'preset("{name}"), tail="{tail}"': with_tail(skyjax.SkyConfig.preset(name), tail)
                     for name in ("reference", "high") for tail in ("none", "geometric")}


def disort_sky(atmosphere, albedo):
    """DISORT-32's diffuse radiance ``[L, view zenith, azimuth]`` of ``atmosphere``'s Rayleigh column."""
    # The same sea-level Rayleigh coefficients on both sides (_disort's lambda^-4 law off its table).
    disort_beta = [_disort.rayleigh_beta(w) for w in WAVELENGTHS_NM]
    if not np.allclose(disort_beta, np.asarray(atmosphere.rayleigh_scattering, dtype=np.float64), rtol=1e-6):
        raise ValueError(f"Rayleigh coefficients differ: DISORT {disort_beta}, skyjax {atmosphere.rayleigh_scattering}")
    sky = _disort.DisortSky(VIEW_ZENITH_DEG, AZIMUTH_DEG, WAVELENGTHS_NM, streams=32, layers=50, aerosol_density=0.0)
    return sky(SUN_ZENITH_DEG, ground_albedo=albedo)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(HERE, "results", "reference_orders.json"))
    parser.add_argument("--reference", default=DEFAULT_REFERENCE, help="folder holding montecarlo/ (default ../shared/reference)")
    args = parser.parse_args(argv)
    for parts in (MONTE_CARLO_FILE, TWILIGHT_FILE):
        if not os.path.isfile(os.path.join(args.reference, *parts)):
            parser.error(f"--reference: no {'/'.join(parts)} under {args.reference}")
    start = time.perf_counter()
    zenith, azimuth = np.deg2rad(VIEW_ZENITH_DEG)[:, None], np.deg2rad(AZIMUTH_DEG)[None, :]
    views = skyjax.direction(jnp.asarray(azimuth + 0 * zenith), jnp.asarray(np.pi / 2 - zenith + 0 * azimuth))
    sun = skyjax.sun_direction(0.0, 90.0 - SUN_ZENITH_DEG)
    rows = []
    for albedo in (0.3, 0.0):
        atmosphere = skyjax.Atmosphere.bruneton2017(WAVELENGTHS_NM, bottom_radius_m=1e10, top_radius_m=1e10 + 1e5,
                                                    aerosol_density=0.0, ground_albedo=albedo)
        reference = disort_sky(atmosphere, albedo)
        for label, config in CONFIGS.items():
            radiance = np.asarray(skyjax.radiance(atmosphere, sun, views, config, altitude_m=0.0)).transpose(2, 0, 1)
            error = np.abs(radiance / reference - 1.0)
            row = {"ground_albedo": albedo, "config": label,
                   "median": {f"{w:g}": float(np.median(e)) for w, e in zip(WAVELENGTHS_NM, error)},
                   "max": {f"{w:g}": float(e.max()) for w, e in zip(WAVELENGTHS_NM, error)},
                   "mean_signed": {f"{w:g}": float(np.mean(radiance[i] / reference[i] - 1.0)) for i, w in enumerate(WAVELENGTHS_NM)}}
            rows.append(row)
            print(f"albedo {albedo}, {label}: " + " | ".join(
                f"{w:g} nm median {100 * row['median'][f'{w:g}']:.2f} % max {100 * row['max'][f'{w:g}']:.2f} % "
                f"(mean signed {100 * row['mean_signed'][f'{w:g}']:+.2f} %)" for w in WAVELENGTHS_NM), flush=True)
    spherical = {}
    for label, config in SPHERICAL_CONFIGS.items():
        spherical[label] = montecarlo_errors(config, args.reference)
        print(f"Monte Carlo, {label}: " + " | ".join(
            f"{key} {100 * v['median']:.2f} / {100 * v['p95']:.2f} / {100 * v['max']:.2f} %" for key, v in spherical[label].items()),
            flush=True)
    write_json(args.out, {
        "description": __doc__.split("\n\n")[1].replace("\n", " "),
        "environment": environment(),
        "sun_zenith_deg": SUN_ZENITH_DEG, "wavelengths_nm": list(WAVELENGTHS_NM),
        "rows": rows,
        "montecarlo": {"description": "montecarlo_errors of experiments/bench_vs_disort.py: keys a000 / a030 (sun +10 deg, "
                                      "aerosol, views >= 1 deg), *_horizon (views at 0 deg), twilight_* (sun -3 deg, Rayleigh); "
                                      "median, p95, max of |L / L_mc - 1|", "configs": spherical},
        "runtime_s": time.perf_counter() - start,
    })
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
