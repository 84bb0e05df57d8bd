"""The jit benchmark suite: compile apart from steady state, gradients, batches, scaling, dtypes.

For each case: trace/lower time and ahead-of-time compile time (``jax.jit(f).lower(...).compile()``)
apart from the steady state (warm-up, then the median and IQR of blocked calls). Also: batch
throughput against batch size; how time grows with map resolution, shells and wavelengths (the
exponent of a log-log fit); float32 against float64; XLA's floating-point count against this
CPU's measured matmul peak; and a retrace check. The first row is the seed paper's workload
(its single-scattering part: 32 x 60 map, 40 shells, 3 wavelengths, viewer at 10 m).

Orders: single scattering (order 1), the seed's second order (orders 1 + 2, the paper's full
workload with 15 directions) and all orders through the isotropic multiple-scattering table;
directions: the rays per node of that table.

    python experiments/bench_jit.py [--quick]     # writes experiments/results/bench_jit.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, time_jitted, write_json  # noqa: E402

import skyjax  # noqa: E402
from skyjax._sky import sky_map_body  # noqa: E402

RESULTS = os.path.join(os.path.dirname(__file__), "results", "bench_jit.json")
SEED = skyjax.SkyConfig(scattering=skyjax.SingleScattering())  # 32 x 60, 40 shells: the seed workload's order 1


def _forward(config, atmosphere):
    sun = skyjax.sun_direction(180.0, 10.0)
    return time_jitted(lambda atm, s: skyjax.sky_map(atm, s, config).radiance, atmosphere, sun)


def _exponent(xs, ts):
    slope, _ = np.polyfit(np.log(xs), np.log(ts), 1)
    return float(slope)


def matmul_peak_flops(n=1024, repeats=10):
    """Measured float32 matmul rate of this machine [FLOP/s] (the practical peak for XLA here)."""
    a = jnp.ones((n, n), jnp.float32)
    f = jax.jit(lambda a: a @ a)
    f(a).block_until_ready()
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        f(a).block_until_ready()
        samples.append(time.perf_counter() - t)
    return 2.0 * n**3 / float(np.median(samples))


def main(quick: bool = False):
    atm = skyjax.Atmosphere.earth()
    out = {"environment": environment(), "cases": []}

    def record(kind, label, result, **extra):
        row = {"kind": kind, "label": label, **extra, **result}
        out["cases"].append(row)
        print(f"{kind:10s} {label:34s} lower {result['lower_s']:.2f} s  compile {result['compile_s']:.2f} s  "
              f"steady {1e3 * result['steady_median_s']:8.2f} ms (IQR {1e3 * result['steady_iqr_s']:.2f})", flush=True)
        return row

    # Forward and gradient at the seed workload.
    seed = record("forward", "sky_map, seed workload", _forward(SEED, atm))
    sun = skyjax.sun_direction(180.0, 10.0)

    def loss(params, atm):
        a = eqx.tree_at(lambda a: (a.aerosol_density, a.mie_scale_height_m, a.rayleigh_scale_height_m), atm, params)
        return jnp.sum(skyjax.sky_map(a, sun, SEED).radiance)

    params = (atm.aerosol_density, atm.mie_scale_height_m, atm.rayleigh_scale_height_m)
    record("gradient", "grad wrt aerosol density, H_M, H_R", time_jitted(jax.grad(loss), params, atm))
    record("gradient", "jvp (forward mode), aerosol density",
           time_jitted(lambda p, a: jax.jvp(lambda d: loss((d, *p[1:]), a), (p[0],), (jnp.ones_like(p[0]),))[1], params, atm))

    # Batch throughput against batch size.
    throughput = []
    for count in ([1, 8] if quick else [1, 4, 16, 64]):
        suns = jnp.stack([skyjax.sun_direction(10.0 * i, 5.0 + 80.0 * i / max(count, 1)) for i in range(count)])
        batch_size = min(count, 16)
        r = time_jitted(lambda s: skyjax.sky_map_batch(atm, s, SEED, batch_size=batch_size).radiance, suns,
                        repeats=5 if count >= 16 else 15)
        row = record("batch", f"sky_map_batch, {count} skies (chunks of {batch_size})", r, skies=count,
                     skies_per_second=count / r["steady_median_s"])
        throughput.append(row["skies_per_second"])
    out["batch_skies_per_second"] = throughput

    # Scaling.
    axes = {
        "map pixels": [(dict(map_shape=(16, 30)), 16 * 30), (dict(map_shape=(32, 60)), 32 * 60), (dict(map_shape=(64, 120)), 64 * 120)]
        + ([] if quick else [(dict(map_shape=(128, 240)), 128 * 240)]),
        "shells": [(dict(shell_count=n), n) for n in ([10, 40] if quick else [10, 20, 40, 80, 160])],
    }
    exponents = {}
    for axis, settings in axes.items():
        xs, ts = [], []
        for change, x in settings:
            r = record("scaling", f"{axis} = {x}", _forward(SEED.replace(**change), atm), axis=axis, value=x)
            xs.append(x)
            ts.append(r["steady_median_s"])
        exponents[axis] = _exponent(xs, ts)
    xs, ts = [], []
    for n in ([1, 3] if quick else [1, 3, 8, 16, 32]):
        wl = np.linspace(400.0, 700.0, n) if n > 1 else np.array([550.0])
        r = record("scaling", f"wavelengths = {n}", _forward(SEED, skyjax.Atmosphere.earth(wl)), axis="wavelengths", value=n)
        xs.append(n)
        ts.append(r["steady_median_s"])
    exponents["wavelengths"] = _exponent(xs, ts)
    # Orders and sampling directions (isotropic multiple scattering).
    record("orders", "all orders (isotropic table), seed map", _forward(SEED.replace(scattering=skyjax.IsotropicMultiple()), atm))
    sun2 = skyjax.sun_direction(180.0, 10.0)
    # The paper's workload: 32 x 60, 40 shells, 15 directions, 2 orders.
    config2 = SEED.replace(scattering=skyjax.ExactOrders(orders=2))
    record("orders", "orders 1 + 2 (n_omega = 15), seed workload",
           time_jitted(lambda a, s: skyjax.sky_map(a, s, config2).radiance, atm, sun2, repeats=5, warmup=1))
    xs, ts = [], []
    for n in ([16, 32] if quick else [16, 32, 64, 128]):
        config = SEED.replace(scattering=skyjax.IsotropicMultiple(directions=n))
        r = record("scaling", f"multiple-scattering directions = {n}", _forward(config, atm), axis="directions", value=n)
        xs.append(n)
        ts.append(r["steady_median_s"])
    exponents["multiple-scattering directions"] = _exponent(xs, ts)
    xs, ts = [], []
    for n in ([6, 15] if quick else [6, 15, 36]):
        config = SEED.replace(scattering=skyjax.ExactOrders(orders=2, n_omega=n))
        r = record("scaling", f"second-order n_omega = {n}",
                   time_jitted(lambda a, s: skyjax.sky_map(a, s, config).radiance, atm, sun2, repeats=3, warmup=1),
                   axis="n_omega", value=n)
        xs.append(n)
        ts.append(r["steady_median_s"])
    exponents["second-order n_omega"] = _exponent(xs, ts)
    out["scaling_exponents"] = exponents
    print("time ~ size^k:", {k: round(v, 2) for k, v in exponents.items()})

    # float32 against float64.
    with jax.enable_x64(True):
        record("dtype", "sky_map, seed workload, float64", _forward(SEED, skyjax.Atmosphere.earth()))
    out["float64_over_float32"] = out["cases"][-1]["steady_median_s"] / seed["steady_median_s"]

    # Work and rate.
    peak = matmul_peak_flops()
    out["matmul_peak_flop_per_s"] = peak
    out["seed_flops"] = seed["flops"]
    out["seed_achieved_flop_per_s"] = seed["flops"] / seed["steady_median_s"]
    out["seed_fraction_of_peak"] = out["seed_achieved_flop_per_s"] / peak
    print(f"seed workload: {seed['flops'] / 1e6:.0f} MFLOP, {out['seed_achieved_flop_per_s'] / 1e9:.2f} GFLOP/s, "
          f"{100 * out['seed_fraction_of_peak']:.1f} % of the measured matmul peak ({peak / 1e9:.1f} GFLOP/s)")

    # Retrace check: a new sun angle or aerosol density must not recompile.
    skyjax.sky_map(atm, sun, SEED).radiance.block_until_ready()
    before = eqx.debug.get_num_traces(sky_map_body)
    for el, density in [(33.0, 2.0), (-4.0, 0.1)]:
        new = eqx.tree_at(lambda a: a.aerosol_density, atm, density)
        skyjax.sky_map(new, skyjax.sun_direction(0.0, el), SEED).radiance.block_until_ready()
    out["retraces_for_new_sun_and_density"] = eqx.debug.get_num_traces(sky_map_body) - before
    print("retraces for a new sun angle and aerosol density:", out["retraces_for_new_sun_and_density"])
    write_json(RESULTS, out)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes (a smoke run)")
    main(parser.parse_args().quick)
