"""Single-scattering part of the seed paper's workload: compile time and steady-state time.

Workload: 32 x 60 sky map, 40 shells, 3 wavelengths, viewer at 10 m, sun at 10 and 60 degrees
elevation (the paper took 9.5 s on a Pentium 4 for this with its second order). Also times the
two stages apart (transmittance table; maps and accumulation) and a per-pixel 512 x 256 panorama.

    python experiments/bench_single.py            # writes experiments/results/bench_single.json
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, time_jitted, write_json  # noqa: E402

import skyjax  # noqa: E402
from skyjax._gather import gather  # noqa: E402
from skyjax._sky import map_directions  # noqa: E402
from skyjax._transmittance import transmittance_table  # noqa: E402

RESULTS = os.path.join(os.path.dirname(__file__), "results", "bench_single.json")


def main(repeats: int = 30) -> dict:
    atmosphere = skyjax.Atmosphere.earth()
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering())  # 32 x 60, 40 shells, table 64 x 256, 128 steps
    altitude = jnp.asarray(10.0)
    rows = []
    for elevation in (10.0, 60.0):
        sun = skyjax.sun_direction(180.0, elevation)

        def whole(atm, sun, altitude):
            return skyjax.sky_map(atm, sun, config, altitude_m=altitude).radiance

        result = time_jitted(whole, atmosphere, sun, altitude, repeats=repeats)
        rows.append({"stage": "sky_map (table + maps + accumulation)", "sun_elevation_deg": elevation, **result})
        print(f"sun {elevation:4.0f} deg  sky_map: compile {result['compile_s']:.2f} s, "
              f"steady {1e3 * result['steady_median_s']:.1f} ms (IQR {1e3 * result['steady_iqr_s']:.1f})")

    sun = skyjax.sun_direction(180.0, 10.0)

    def transmittance(atm):
        return transmittance_table(atm, config.transmittance_shape, config.transmittance_steps, config.species)

    table_result = time_jitted(lambda atm: transmittance(atm).log_column, atmosphere, repeats=repeats)
    rows.append({"stage": "transmittance table", "sun_elevation_deg": 10.0, **table_result})
    table = jax.jit(transmittance)(atmosphere)
    _, _, views = map_directions(config, jnp.float32)
    # Single scattering: the method has no tables of its own (None).
    maps_result = time_jitted(
        lambda atm, tab, sun, alt: gather(atm, tab, None, sun, views, alt, config).radiance,
        atmosphere, table, sun, altitude, repeats=repeats,
    )
    rows.append({"stage": "maps + accumulation (table given)", "sun_elevation_deg": 10.0, **maps_result})
    dirs, _ = skyjax.equirectangular_directions(512, 256)
    pixel_result = time_jitted(lambda atm, sun: skyjax.radiance(atm, sun, dirs, config), atmosphere, sun, repeats=5)
    rows.append({"stage": "radiance per pixel, 512 x 256 panorama", "sun_elevation_deg": 10.0, **pixel_result})
    for row in rows[2:]:
        print(f"{row['stage']}: compile {row['compile_s']:.2f} s, steady {1e3 * row['steady_median_s']:.1f} ms")
    payload = {
        "workload": {"map_shape": list(config.map_shape), "shell_count": config.shell_count,
                     "wavelengths_nm": [680.0, 550.0, 440.0], "viewer_altitude_m": 10.0,
                     "transmittance_shape": list(config.transmittance_shape),
                     "transmittance_steps": config.transmittance_steps, "orders": config.scattering.highest_order},
        "environment": environment(),
        "results": rows,
    }
    write_json(RESULTS, payload)
    return payload


if __name__ == "__main__":
    main()
