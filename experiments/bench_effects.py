"""What each effect costs and what it changes, in typical scenes.

For each scene (noon, sunset, twilight, hazy, from orbit at 400 km) and each effect of
``SkyConfig.effects`` that the sky map computes (mie, ozone, multiple, ground, shadow), the sky
map is computed with everything on and with that one effect off (``SkyConfig.without``):

- cost: XLA flops of the compiled program, compile time, steady-state time (median of a few
  repeats, ``block_until_ready``), all relative to the full program;
- change: the median and 95th percentile of the relative radiance change over pixels and
  wavelengths, and the CIELAB colour difference (Delta E 1976) of the sky's colour, with the
  full sky's brightest pixel as the white (Y_n) and the D65 white point (median and max over pixels).

The sun disk, limb darkening and aerial perspective are not part of the sky map (they cost only in
``render_image(sun_disk=True)`` and ``aerial_perspective``) and are not in this table.

Run: ``python experiments/bench_effects.py [--repeats 3]`` -> experiments/results/bench_effects.json.
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench import environment, time_jitted, write_json  # noqa: E402
from update_docs import effects_table  # noqa: E402

import skyjax  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
WAVELENGTHS = (420.0, 470.0, 520.0, 570.0, 620.0, 670.0)  # the visible, inside the ozone table's range
EFFECTS_OFF = ("mie", "ozone", "multiple", "ground", "shadow")
D65_XY = (0.31271, 0.32902)

SCENES = [
    # name, sun elevation [deg], viewer altitude [m], atmosphere maker
    ("noon", 60.0, 10.0, lambda: skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0, ground_albedo=0.3)),
    ("sunset", 2.0, 10.0, lambda: skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0, ground_albedo=0.3)),
    ("twilight", -4.0, 10.0, lambda: skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0, ground_albedo=0.3)),
    ("hazy", 30.0, 10.0, lambda: skyjax.Atmosphere.hazy(WAVELENGTHS, ozone_du=300.0, ground_albedo=0.3)),
    ("orbit 400 km", 30.0, 400_000.0, lambda: skyjax.Atmosphere.earth(WAVELENGTHS, ozone_du=300.0, ground_albedo=0.3)),
]


def base_config(orbit: bool) -> skyjax.SkyConfig:
    """A small but complete configuration: isotropic multiple scattering with a ground."""
    return skyjax.SkyConfig(map_shape=(16, 32), shell_count=20, transmittance_shape=(32, 64),
                            scattering=skyjax.IsotropicMultiple(table_shape=(16, 16), directions=32, shells=16),
                            elevation_range_deg=(-90.0, 90.0) if orbit else (0.0, 90.0))


def cielab(xyz, white_y):
    """CIELAB ``[..., 3]`` of XYZ ``[..., 3]`` with the D65 white scaled to luminance ``white_y``."""
    x, y = D65_XY
    white = white_y * np.array([x / y, 1.0, (1.0 - x - y) / y])
    t = xyz / white
    d = 6.0 / 29.0
    f = np.where(t > d**3, np.cbrt(np.maximum(t, 0.0)), t / (3 * d * d) + 4.0 / 29.0)
    return np.stack([116.0 * f[..., 1] - 16.0, 500.0 * (f[..., 0] - f[..., 1]), 200.0 * (f[..., 1] - f[..., 2])], axis=-1)


def changes(full, pruned):
    """Relative radiance change and Delta E of ``pruned`` against ``full`` (``[H, W, L]``)."""
    lit = full > 1e-12 * full.max()
    rel = np.abs(pruned[lit] / full[lit] - 1.0)
    xyz_full = np.asarray(skyjax.xyz_from_spectrum(full, WAVELENGTHS))
    xyz_pruned = np.asarray(skyjax.xyz_from_spectrum(pruned, WAVELENGTHS))
    white = xyz_full[..., 1].max()
    delta_e = np.linalg.norm(cielab(xyz_full, white) - cielab(xyz_pruned, white), axis=-1)
    return {"relative_change_median": float(np.median(rel)), "relative_change_p95": float(np.quantile(rel, 0.95)),
            "delta_e_median": float(np.median(delta_e)), "delta_e_max": float(delta_e.max())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--table", action="store_true", help="print the docs/effects.md table from the results and exit")
    args = parser.parse_args()
    if args.table:
        print(effects_table())
        return
    results = []
    for name, elevation, altitude, make in SCENES:
        atm = make()
        sun = skyjax.sun_direction(180.0, elevation)
        full_config = base_config(altitude > 100_000.0)
        rows = {}
        for effect in (None,) + EFFECTS_OFF:
            config = full_config if effect is None else full_config.without(effect)

            def fn(a, s, config=config):
                return skyjax.sky_map(a, s, config, altitude_m=altitude).radiance

            timing = time_jitted(fn, atm, sun, repeats=args.repeats, warmup=1)
            radiance = np.asarray(jax.jit(fn)(atm, sun))
            rows[effect or "all"] = (timing, radiance)
            print(name, effect or "all", f"{timing['compile_s']:.1f} s compile, {1e3 * timing['steady_median_s']:.0f} ms,"
                  f" {timing['flops']:.3g} flops", flush=True)
        full_timing, full = rows["all"]
        for effect in EFFECTS_OFF:
            timing, pruned = rows[effect]
            results.append({
                "scene": name, "sun_elevation_deg": elevation, "viewer_altitude_m": altitude, "effect_off": effect,
                "flops": timing["flops"], "flops_full": full_timing["flops"],
                "steady_median_s": timing["steady_median_s"], "steady_median_s_full": full_timing["steady_median_s"],
                "compile_s": timing["compile_s"], "compile_s_full": full_timing["compile_s"],
                "repeats": args.repeats, **changes(full, pruned),
            })
    config = base_config(False)
    write_json(os.path.join(HERE, "results", "bench_effects.json"), {
        "environment": environment(), "wavelengths_nm": WAVELENGTHS,
        "config": {k: v for k, v in config.to_dict().items() if k != "elevation_range_deg"},
        "note": "steady times are medians of few repeats on a shared, loaded machine; flops are XLA's cost analysis",
        "results": results,
    })


if __name__ == "__main__":
    main()
