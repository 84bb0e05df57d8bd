"""Cost of the scattering orders: the paper's workload for orders 1 to 5 (and 2 and 5 with the tables'
horizon sun axis) and the isotropic table.

Workload (the seed paper's): 32 x 60 sky map, 40 shells, ``n_omega`` = 15 directions, 3
wavelengths, viewer at 10 m, sun at 10 and 60 degrees elevation (the paper took 9.5 s on a
Pentium 4 for orders 1 + 2). For each case: trace + lower time, XLA compile time, steady-state
median of repeated calls (each to ``block_until_ready``), XLA's temporary-buffer size (the peak
working memory of the compiled program) and the process's peak resident memory after the case. A
breakdown of orders 1 + 2 into its stages says what limits it. Last, the ``seed`` preset's sky map
as users call it (``skyjax.sky_map`` with a known atmosphere: its own program, min and median of 21
calls).

    python experiments/bench_orders.py      # writes experiments/results/bench_orders.json
"""

from __future__ import annotations

import os
import resource
import statistics
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, time_jitted, write_json  # noqa: E402

import skyjax  # noqa: E402
from skyjax._order_tables import order_tables, single_scattering_table  # noqa: E402
from skyjax._rays import Shells  # noqa: E402
from skyjax._transmittance import transmittance_table  # noqa: E402

RESULTS = os.path.join(os.path.dirname(__file__), "results", "bench_orders.json")
VIEWER_ALTITUDE_M = 10.0
AS_CALLED_REPEATS = 21
# (case, scattering method)
CASES = [("order 1", skyjax.SingleScattering())] + [(f"orders 1-{n}", skyjax.ExactOrders(orders=n)) for n in range(2, 6)] + [
    (f"orders 1-{n}, horizon sun axis", skyjax.ExactOrders(orders=n, sun_axis="horizon")) for n in (2, 5)] + [
    ("all orders, isotropic table", skyjax.IsotropicMultiple())]


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(repeats: int = 5) -> dict:
    atmosphere = skyjax.Atmosphere.earth()
    rows = []
    for label, method in CASES:
        config = skyjax.SkyConfig(scattering=method)
        for elevation in (10.0, 60.0):
            sun = skyjax.sun_direction(180.0, elevation)

            # The whole call jitted, the atmosphere traced: the shell altitudes are then unknown at
            # trace time and the view rays keep the general layout (skyjax.sky_map called with a
            # known atmosphere leaves out a low viewer's unused descending slots; docs/speed.md).
            def whole(atm, sun):
                return skyjax.sky_map(atm, sun, config, altitude_m=VIEWER_ALTITUDE_M).radiance

            result = time_jitted(whole, atmosphere, sun, repeats=repeats, warmup=1)
            result["peak_rss_mb"] = peak_rss_mb()
            rows.append({"case": label, "sun_elevation_deg": elevation, **result})
            print(f"{label:28s} sun {elevation:4.0f}: compile {result['compile_s']:5.2f} s, steady "
                  f"{1e3 * result['steady_median_s']:8.1f} ms, XLA temp {result['temp_bytes'] / 2**20:7.1f} MiB", flush=True)

    # What limits orders 1 + 2 and 1-5: the stages apart.
    stages = []
    base = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2))
    method = base.scattering
    shells = Shells(method.shells, base.shell_placement)  # the table rays' shells
    ground, shadow = base.has("ground"), base.has("shadow")

    def transmittance(a):
        return transmittance_table(a, base.transmittance_shape, base.transmittance_steps, base.species)

    table = jax.jit(transmittance)(atmosphere)
    for label, fn in [
        ("transmittance table", lambda a: transmittance(a).log_column),
        ("single-scattering table (16 x 32 x 16 x 8)",
         lambda a: single_scattering_table(a, table, method.table_shape, shells, base.species, ground, shadow).phaseless),
        ("tables of orders 2..5 (order_tables, orders=5)",
         lambda a: order_tables(a, table, orders=5, shape=method.table_shape, shells=shells, species=base.species,
                                ground=ground, shadow=shadow, rule=method.rule).source),
    ]:
        result = time_jitted(fn, atmosphere, repeats=repeats, warmup=1)
        stages.append({"stage": label, **result})
        print(f"{label:48s}: compile {result['compile_s']:5.2f} s, steady {1e3 * result['steady_median_s']:8.1f} ms", flush=True)
    single = [r for r in rows if r["case"] == "order 1" and r["sun_elevation_deg"] == 10.0][0]
    both = [r for r in rows if r["case"] == "orders 1-2" and r["sun_elevation_deg"] == 10.0][0]
    sst = stages[1]
    stages.append({"stage": "second-order gathering on the view rays (orders 1-2 minus order 1 minus its table)",
                   "steady_median_s": both["steady_median_s"] - single["steady_median_s"] - sst["steady_median_s"]})
    # The seed's workload as users call it: skyjax.sky_map with a known atmosphere and altitude (its
    # own jit, which leaves out a 10 m viewer's unused descending slots: the same radiance); the
    # first call at sun 10 deg compiles, the one at 60 deg reuses the program.
    as_called = []
    seed = skyjax.SkyConfig.preset("seed")
    for elevation in (10.0, 60.0):
        sun = skyjax.sun_direction(180.0, elevation)
        t0 = time.perf_counter()
        jax.block_until_ready(skyjax.sky_map(atmosphere, sun, seed, altitude_m=VIEWER_ALTITUDE_M).radiance)
        first = time.perf_counter() - t0
        samples = []
        for _ in range(AS_CALLED_REPEATS):
            t0 = time.perf_counter()
            jax.block_until_ready(skyjax.sky_map(atmosphere, sun, seed, altitude_m=VIEWER_ALTITUDE_M).radiance)
            samples.append(time.perf_counter() - t0)
        as_called.append({"sun_elevation_deg": elevation, "first_call_s": first, "steady_min_s": min(samples),
                          "steady_median_s": statistics.median(samples), "repeats": AS_CALLED_REPEATS})
        print(f"seed preset as users call it, sun {elevation:4.0f}: first call {first:.2f} s, steady min / median "
              f"{1e3 * min(samples):.1f} / {1e3 * statistics.median(samples):.1f} ms", flush=True)
    payload = {
        "workload": {"map_shape": [32, 60], "shell_count": 40, "n_omega": 15, "wavelengths_nm": [680.0, 550.0, 440.0],
                     "viewer_altitude_m": VIEWER_ALTITUDE_M, "second_order_table_shape": list(method.table_shape)},
        "environment": environment(),
        "results": rows,
        "stages": stages,
        "seed_as_called": as_called,
    }
    write_json(RESULTS, payload)
    return payload


if __name__ == "__main__":
    main()
