"""What resolution costs: map, tables, wavelength count and dtype, with repeated timings.

The axes of the accuracy-time study that ``accuracy_vs_time.py`` and ``planner_model.py`` do not
sweep, each against a fine version of itself on the clear-noon scene (Earth, sun 30 deg, viewer at
10 m), with the isotropic multiple-scattering configuration (``SkyConfig(scattering=IsotropicMultiple())``,
40 shells) unless named:

- map resolution: a 128 x 256 equirectangular image (upper hemisphere) from ``render_image(...,
  method="map")`` at map sizes 8 x 16 .. 128 x 256, against ``method="pixel"`` (every pixel's own
  ray); relative error over the sky pixels (median, 95th percentile, max) and time.
- table resolutions: the transmittance table (``transmittance_shape``, ``transmittance_steps``) and
  the isotropic multiple-scattering table (``IsotropicMultiple``'s ``table_shape``, ``directions``
  and ``shells``), each swept with the rest fixed, against the finest value of the sweep.
- wavelength count: the CIE 1931 colour (CIELAB Delta E76, the reference's largest luminance as
  white, D65) of the sky from N wavelengths (3: 680/550/440 nm, the RGB default; N evenly in
  380-780 nm) against 81 wavelengths (5 nm), and the time.
- dtype: float32 against float64 for the same configuration (difference and time).
- tables once: ``sky_map`` (tables and view rays in one call) against ``sky_map_from_tables`` (the
  view rays of a new sun from tables built once by ``sky_tables``), 32 x 60 map.

Times: ``_bench.time_jitted``, compile apart, median (and interquartile range) of 15 calls, the
whole sweep repeated ``--rounds`` times (default 3) with the median over the rounds reported.

    python experiments/resolution_study.py [--rounds 3]
    # writes experiments/results/resolution_study.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, time_jitted, write_json  # noqa: E402

import skyjax  # noqa: E402
from skyjax._sky import map_directions  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
BASE = skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple())
SUN = skyjax.sun_direction(180.0, 30.0)
ALTITUDE_M = 10.0
D65_WHITE = np.array([0.95047, 1.0, 1.08883])
VIEW_CONFIG = skyjax.SkyConfig(map_shape=(16, 32))


def rel_stats(value, reference, mask=None):
    a = np.abs(np.asarray(value, np.float64) / np.asarray(reference, np.float64) - 1.0)
    if mask is not None:
        a = a[np.asarray(mask)]
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def lab(xyz, white_y):
    t = xyz / white_y / D65_WHITE
    f = np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def timed(fn, *args, rounds):
    runs = [time_jitted(fn, *args, repeats=15, warmup=2) for _ in range(rounds)]
    return {"compile_s": statistics.median(r["compile_s"] for r in runs),
            "steady_median_s": statistics.median(r["steady_median_s"] for r in runs),
            "steady_iqr_s": statistics.median(r["steady_iqr_s"] for r in runs),
            "steady_round_medians_s": [r["steady_median_s"] for r in runs], "repeats": 15, "rounds": rounds}


def map_resolution(rounds):
    atm = skyjax.Atmosphere.bruneton2017()
    width, height = 256, 128

    def image(config, method):
        return lambda a, s: skyjax.render_image(a, s, config, width=width, height=height, method=method,
                                                altitude_m=ALTITUDE_M).radiance

    config = BASE.replace(elevation_range_deg=(0.0, 90.0))
    exact = np.asarray(jax.jit(image(config, "pixel"))(atm, SUN))
    _, mask = skyjax.equirectangular_directions(width, height)
    mask = np.asarray(mask)
    # The upper hemisphere (the map's elevations), sky pixels only.
    rows = np.arange(height)[:, None] < height // 2
    sky = mask & rows & (exact[..., 1] > 0)
    out = [{"map_shape": "pixel", "timing": timed(image(config, "pixel"), atm, SUN, rounds=rounds)}]
    for shape in ((8, 16), (16, 32), (32, 60), (64, 128), (128, 256)):
        c = config.replace(map_shape=shape)
        value = np.asarray(jax.jit(image(c, "map"))(atm, SUN))
        out.append({"map_shape": list(shape), "error": rel_stats(value[sky], exact[sky]),
                    "timing": timed(image(c, "map"), atm, SUN, rounds=rounds)})
        print(f"map {shape}: median {out[-1]['error']['median']:.2e}, max {out[-1]['error']['max']:.2e}, "
              f"{1e3 * out[-1]['timing']['steady_median_s']:.1f} ms", flush=True)
    return out


def views_radiance(config, dtype=jnp.float32, units="relative"):
    """(atmosphere, sun) -> radiance on the 512 views of a 16 x 32 sky map."""
    _, _, views = map_directions(VIEW_CONFIG, dtype)
    return lambda a, s: skyjax.radiance(a, s, views, config, altitude_m=ALTITUDE_M, units=units)


def table_sweeps(rounds):
    atm = skyjax.Atmosphere.bruneton2017()
    # (the changes as recorded in the results file, the SkyConfig fields they set); the isotropic
    # table's are recorded under the names of the former SkyConfig fields (multiple_scattering_*),
    # which experiments/update_docs.py reads.
    sweeps = {
        "transmittance": [(dict(transmittance_shape=s, transmittance_steps=n), dict(transmittance_shape=s, transmittance_steps=n))
                          for s, n in (((16, 32), 16), ((32, 64), 16), ((64, 128), 32), ((128, 256), 64), ((256, 512), 128))],
        "multiple_scattering_table": [(dict(multiple_scattering_shape=s, multiple_scattering_directions=d, multiple_scattering_shells=n),
                                       dict(scattering=skyjax.IsotropicMultiple(table_shape=s, directions=d, shells=n)))
                                      for s, d, n in (((8, 8), 16, 8), ((16, 16), 32, 16), ((32, 32), 64, 32), ((48, 48), 96, 48))],
    }
    out = {}
    for name, changes in sweeps.items():
        finest = np.asarray(jax.jit(views_radiance(BASE.replace(**changes[-1][1])))(atm, SUN))
        rows = []
        for c, fields in changes:
            config = BASE.replace(**fields)
            fn = views_radiance(config)
            value = np.asarray(jax.jit(fn)(atm, SUN))
            rows.append({"changes": {k: list(v) if isinstance(v, tuple) else v for k, v in c.items()},
                         "error_vs_finest": rel_stats(value, finest), "timing": timed(fn, atm, SUN, rounds=rounds)})
            print(f"{name} {c}: median {rows[-1]['error_vs_finest']['median']:.2e}, max {rows[-1]['error_vs_finest']['max']:.2e}, "
                  f"{1e3 * rows[-1]['timing']['steady_median_s']:.1f} ms", flush=True)
        out[name] = rows
    return out


def wavelength_count(rounds):
    def sky(wl):
        atm = skyjax.Atmosphere.bruneton2017(wl)
        fn = views_radiance(BASE, units="absolute")
        L = np.asarray(jax.jit(fn)(atm, SUN), np.float64)
        return L @ skyjax.spectrum_to_xyz_matrix(np.asarray(wl)), fn, atm

    ref_xyz, _, _ = sky(tuple(np.linspace(380.0, 780.0, 81)))
    white = ref_xyz[..., 1].max()
    ref_lab = lab(ref_xyz, white)
    out = []
    for label, wl in [("rgb 680/550/440", (680.0, 550.0, 440.0))] + [(f"{n} in 380-780", tuple(np.linspace(380.0, 780.0, n)))
                                                                    for n in (4, 6, 8, 12, 16, 24, 41)]:
        xyz, fn, atm = sky(wl)
        d = np.linalg.norm(lab(xyz, white) - ref_lab, axis=-1)
        out.append({"wavelengths": label, "count": len(wl), "delta_e76": {"median": float(np.median(d)), "max": float(d.max())},
                    "luminance": rel_stats(xyz[..., 1], ref_xyz[..., 1]), "timing": timed(fn, atm, SUN, rounds=rounds)})
        print(f"wavelengths {label}: dE median {np.median(d):.2f}, max {d.max():.2f}, "
              f"{1e3 * out[-1]['timing']['steady_median_s']:.1f} ms", flush=True)
    return out


def dtype_axis(rounds):
    out = []
    for name, config in (("fast (isotropic, 10 shells)", skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple(), shell_count=10)),
                         ("isotropic, 40 shells", BASE), ("single, 40 shells", skyjax.SkyConfig(scattering=skyjax.SingleScattering()))):
        atm32 = skyjax.Atmosphere.bruneton2017()
        fn32 = views_radiance(config)
        v32 = np.asarray(jax.jit(fn32)(atm32, SUN))
        t32 = timed(fn32, atm32, SUN, rounds=rounds)
        with jax.enable_x64(True):
            atm64 = skyjax.Atmosphere.bruneton2017()
            sun64 = jnp.asarray(SUN, jnp.float64)
            fn64 = views_radiance(config, jnp.float64)
            v64 = np.asarray(jax.jit(fn64)(atm64, sun64))
            t64 = timed(fn64, atm64, sun64, rounds=rounds)
        out.append({"config": name, "float32_vs_float64": rel_stats(v32, v64), "float32": t32, "float64": t64})
        print(f"dtype {name}: f32 vs f64 max {out[-1]['float32_vs_float64']['max']:.2e}; {1e3 * t32['steady_median_s']:.1f} ms "
              f"vs {1e3 * t64['steady_median_s']:.1f} ms", flush=True)
    return out


def tables_once():
    """One call (tables and view rays) against a render from tables built once (new sun only)."""
    atm = skyjax.Atmosphere.bruneton2017()
    out = []
    for name, config in (("isotropic, 40 shells", BASE),
                         ("orders 5, n_omega 15, normalized (preset high)", skyjax.SkyConfig.preset("high"))):
        slow = isinstance(config.scattering, skyjax.ExactOrders)
        one = time_jitted(lambda a, s: skyjax.sky_map(a, s, config).radiance, atm, SUN, repeats=3 if slow else 15, warmup=1)
        tables = skyjax.sky_tables(atm, config)
        reuse = time_jitted(lambda t, s: skyjax.sky_map_from_tables(t, s).radiance, tables, SUN, repeats=3 if slow else 15, warmup=1)
        build = time_jitted(lambda a: skyjax.sky_tables(a, config), atm, repeats=3 if slow else 15, warmup=1)
        out.append({"config": name, "map_shape": list(config.map_shape), "one_call": one, "from_tables": reuse, "tables": build})
        print(f"tables once, {name}: one call {one['steady_median_s']:.3f} s, from tables {reuse['steady_median_s']:.3f} s, "
              f"tables {build['steady_median_s']:.3f} s", flush=True)
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=3, help="repeats of each timing (15 calls each)")
    args = parser.parse_args()
    start = time.perf_counter()
    payload = {"description": __doc__.split("\n\n")[0], "environment": environment(), "base_config": BASE.to_dict(),
               "scene": {"atmosphere": "earth", "sun_elevation_deg": 30.0, "altitude_m": ALTITUDE_M}}
    payload["map_resolution"] = map_resolution(args.rounds)
    payload["tables"] = table_sweeps(args.rounds)
    payload["wavelength_count"] = wavelength_count(args.rounds)
    payload["dtype"] = dtype_axis(args.rounds)
    payload["tables_once"] = tables_once()
    payload["runtime_s"] = time.perf_counter() - start
    write_json(os.path.join(RESULTS, "resolution_study.json"), payload)
    print(f"done in {payload['runtime_s']:.0f} s")


if __name__ == "__main__":
    main()
