"""The presets from daylight into deep twilight, with ozone, against SkyConfig() and exact orders.

The spherical Monte Carlo's one twilight case has the sun 3 degrees below the horizon and no ozone.
Part 1 compares the ``fast`` preset (and variants of its layer count, and the former preset) with
``SkyConfig()`` (32 layers: not a reference, the more converged of the two) for suns at +10, -1, -3
and -5 degrees. Part 2 (``against_exact_orders``) compares ``SkyConfig()``, ``fast``, ``high`` and
a converged discrete-ordinate solution (16 streams, 64 layers, 64 sun rows, 60 shells) with the
exact orders of the ``reference`` preset plus their geometric tail (6 orders, 64 directions, 100
shells), which follow the light spherically at every order, for suns from +10 to -10 degrees:
what the discrete ordinates' plane-parallel diffuse field (lit by the local sun at each point)
misses as the sun sinks. Both on ``Atmosphere.earth()`` with its ozone: 400 random views from 1
degree elevation up, viewer at 10 m, 680 / 550 / 440 nm; per wavelength the median and 95th
percentile of the absolute relative difference (part 2 also the signed median and the share of
views that come out black). Writes ``experiments/results/fast_twilight.json`` (about 5 minutes).

    python experiments/fast_twilight.py [--out FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench import environment, write_json  # noqa: E402

import skyjax  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, "experiments", "results", "fast_twilight.json")
SUN_ELEVATIONS_DEG = (10.0, -1.0, -3.0, -5.0)
EXACT_SUN_ELEVATIONS_DEG = (10.0, 0.0, -2.0, -3.0, -4.0, -5.0, -6.0, -8.0, -10.0)
WAVELENGTHS_NM = (680.0, 550.0, 440.0)


def configurations():
    fast = skyjax.SkyConfig.preset("fast")

    def method(**changes):
        return fast.replace(scattering=dataclasses.replace(fast.scattering, **changes))

    return [("fast", fast), ("fast, 20 layers", method(layers=20)), ("fast, 24 layers", method(layers=24)),
            ("fast, 32 layers", method(layers=32)),
            ("the former fast (12 layers, 16 sun rows, no twilight share, 10 shells)",
             method(layers=12, sun_rows=16, twilight_share=0.0).replace(shell_count=10))]


def exact_orders():
    """The ``reference`` preset's exact orders with their geometric tail."""
    reference = skyjax.SkyConfig.preset("reference")
    return reference.replace(scattering=dataclasses.replace(reference.scattering, tail="geometric"))


def against_exact_orders(atmosphere, views):
    default = skyjax.SkyConfig()
    converged = default.replace(scattering=dataclasses.replace(default.scattering, streams=16, layers=64, sun_rows=64),
                                shell_count=60)
    candidates = [("SkyConfig()", default), ("fast", skyjax.SkyConfig.preset("fast")),
                  ("high", skyjax.SkyConfig.preset("high")),
                  ("discrete ordinates, 16 streams, 64 layers, 64 sun rows, 60 shells", converged)]
    rows = []
    for elevation in EXACT_SUN_ELEVATIONS_DEG:
        sun = skyjax.sun_direction(0.0, elevation)
        reference = np.asarray(skyjax.radiance(atmosphere, sun, views, exact_orders(), altitude_m=10.0))
        for name, config in candidates:
            value = np.asarray(skyjax.radiance(atmosphere, sun, views, config, altitude_m=10.0))
            r = value / reference - 1.0
            row = {"configuration": name, "sun_elevation_deg": elevation,
                   "signed_median": {f"{w:g}": float(np.median(r[:, k])) for k, w in enumerate(WAVELENGTHS_NM)},
                   "median": {f"{w:g}": float(np.median(np.abs(r[:, k]))) for k, w in enumerate(WAVELENGTHS_NM)},
                   "p95": {f"{w:g}": float(np.percentile(np.abs(r[:, k]), 95)) for k, w in enumerate(WAVELENGTHS_NM)},
                   "black_share": float(np.mean(np.all(value == 0.0, axis=-1)))}
            rows.append(row)
            print(f"sun {elevation:+5.1f} deg  {name:66s} signed median "
                  + " / ".join(f"{100 * v:+.1f}" for v in row["signed_median"].values()) + " %, p95 "
                  + " / ".join(f"{100 * v:.0f}" for v in row["p95"].values()) + f" %, black {100 * row['black_share']:.0f} %",
                  flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=DEFAULT_OUT, help="default experiments/results/fast_twilight.json")
    args = parser.parse_args(argv)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if os.path.exists(out_dir) and not os.access(out_dir, os.W_OK):
        parser.error(f"--out: folder {out_dir} is not writable")
    # The suns below -3 degrees are what this measures: skyjax flags them (AccuracyWarning).
    warnings.simplefilter("ignore", skyjax.AccuracyWarning)
    atmosphere = skyjax.Atmosphere.earth(wavelengths_nm=WAVELENGTHS_NM)
    rng = np.random.default_rng(1)
    views = skyjax.direction(jnp.asarray(rng.uniform(0.0, 2.0 * np.pi, 400)), jnp.asarray(np.deg2rad(rng.uniform(1.0, 90.0, 400))))
    rows = []
    for elevation in SUN_ELEVATIONS_DEG:
        sun = skyjax.sun_direction(0.0, elevation)
        reference = np.asarray(skyjax.radiance(atmosphere, sun, views, skyjax.SkyConfig(), altitude_m=10.0))
        for name, config in configurations():
            r = np.abs(np.asarray(skyjax.radiance(atmosphere, sun, views, config, altitude_m=10.0)) / reference - 1.0)
            row = {"configuration": name, "sun_elevation_deg": elevation,
                   "median": {f"{w:g}": float(np.median(r[:, k])) for k, w in enumerate(WAVELENGTHS_NM)},
                   "p95": {f"{w:g}": float(np.percentile(r[:, k], 95)) for k, w in enumerate(WAVELENGTHS_NM)}}
            rows.append(row)
            print(f"sun {elevation:+5.1f} deg  {name:70s} median " + " / ".join(f"{100 * v:.2f}" for v in row["median"].values())
                  + " %, p95 " + " / ".join(f"{100 * v:.1f}" for v in row["p95"].values()) + " %", flush=True)
    exact = against_exact_orders(atmosphere, views)
    write_json(args.out, {"description": __doc__.splitlines()[0], "environment": environment(),
                          "wavelengths_nm": list(WAVELENGTHS_NM), "viewer_altitude_m": 10.0, "views": 400,
                          "against": "SkyConfig()", "rows": rows,
                          "against_exact_orders": {"reference": exact_orders().scattering.to_dict(), "rows": exact}})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
