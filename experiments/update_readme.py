"""Rewrite the README's speed tables from experiments/results/*.json (run after the benchmarks)."""

from __future__ import annotations

import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
README = os.path.join(HERE, "..", "README.md")


def _load(name):
    with open(os.path.join(HERE, "results", name)) as f:
        return json.load(f)


def single_table():
    rows = _load("bench_single.json")["results"]
    labels = ["`sky_map` (table + maps + accumulation)", "`sky_map`", "transmittance table alone",
              "maps + accumulation (table given)", "`radiance` per pixel, 512 x 256 panorama (131 072 rays)"]
    suns = ["10°", "60°", "—", "10°", "10°"]
    out = ["| stage | sun elevation | compile [s] | steady [ms] (IQR) |", "|---|---|---|---|"]
    for label, sun, r in zip(labels, suns, rows):
        out.append(f"| {label} | {sun} | {r['compile_s']:.2f} | {1e3 * r['steady_median_s']:.1f} ({1e3 * r['steady_iqr_s']:.1f}) |")
    return "\n".join(out) + "\n"


def jit_section():
    b = _load("bench_jit.json")
    rows = {c["label"]: c for c in b["cases"]}

    def r(label):
        c = rows[label]
        return f"{c['lower_s']:.2f} | {c['compile_s']:.2f} | {1e3 * c['steady_median_s']:.1f} ({1e3 * c['steady_iqr_s']:.1f})"

    lines = [
        "| case | lower [s] | compile [s] | steady [ms] (IQR) |",
        "|---|---|---|---|",
        f"| `sky_map`, seed workload (order 1), float32 | {r('sky_map, seed workload')} |",
        f"| same, float64 | {r('sky_map, seed workload, float64')} |",
        f"| the paper's full workload: orders 1 + 2, 15 directions | {r('orders 1 + 2 (n_omega = 15), seed workload')} |",
        f"| all orders (isotropic multiple-scattering table) | {r('all orders (isotropic table), seed map')} |",
        f"| `grad` of the summed sky map w.r.t. aerosol density, H_M, H_R | {r('grad wrt aerosol density, H_M, H_R')} |",
        f"| `jvp` (forward mode) w.r.t. aerosol density | {r('jvp (forward mode), aerosol density')} |",
    ]
    for c in b["cases"]:
        if c["kind"] == "batch":
            noun = "sky" if c["skies"] == 1 else "skies"
            lines.append(f"| `sky_map_batch`, {c['skies']} {noun}: {c['skies_per_second']:.0f} skies/s | {c['lower_s']:.2f} | "
                         f"{c['compile_s']:.2f} | {1e3 * c['steady_median_s']:.0f} ({1e3 * c['steady_iqr_s']:.0f}) |")
    e = b["scaling_exponents"]
    text = "\n".join(lines) + f"""

Time grows as size^k with k = {e['map pixels']:.2f} for map pixels (480 to 30 720), {e['shells']:.2f} for
shells (10 to 160), {e['wavelengths']:.2f} for wavelengths (1 to 32: a fixed cost per sample point is
shared), {e['multiple-scattering directions']:.2f} for the multiple-scattering table's directions (16 to 128, on top of
the view rays' fixed cost) and {e['second-order n_omega']:.2f} for the second order's `n_omega` (6 to 36). XLA counts {b['seed_flops'] / 1e6:.0f} MFLOP for the order-1 seed workload,
{b['seed_achieved_flop_per_s'] / 1e9:.1f} GFLOP/s achieved, {100 * b['seed_fraction_of_peak']:.1f} % of this CPU's measured float32 matmul rate
({b['matmul_peak_flop_per_s'] / 1e9:.0f} GFLOP/s): the work is element-wise (exponentials, gathers from the tables), bound by
memory passes, not by arithmetic. A new sun angle or aerosol density retraced
{b['retraces_for_new_sun_and_density']} times. On two cores a batch gains little over a loop (the table is shared; the maps
are not); the batch API is there to bound memory and to spread skies over several devices.
"""
    return text


def orders_table():
    b = _load("bench_orders.json")
    out = ["| case | sun elevation | lower [s] | compile [s] | steady [ms] (IQR) | XLA working memory [MiB] | GFLOP |",
           "|---|---|---|---|---|---|---|"]
    for r in b["results"]:
        out.append(f"| {r['case']} | {r['sun_elevation_deg']:.0f}° | {r['lower_s']:.2f} | {r['compile_s']:.2f} | "
                   f"{1e3 * r['steady_median_s']:.0f} ({1e3 * r['steady_iqr_s']:.0f}) | {r['temp_bytes'] / 2**20:.0f} | "
                   f"{r['flops'] / 1e9:.2f} |")
    out += ["", "| stage (orders 1-2 unless named) | steady [ms] |", "|---|---|"]
    for st in b["stages"]:
        out.append(f"| {st['stage']} | {1e3 * st['steady_median_s']:.0f} |")
    out.append(f"\nPeak resident memory of the benchmark process: {max(r['peak_rss_mb'] for r in b['results']):.0f} MiB.")
    return "\n".join(out) + "\n"


def replace_between(text, start, end, new):
    i = text.index(start) + len(start)
    j = text.index(end, i)
    return text[:i] + new + text[j:]


def main():
    with open(README) as f:
        text = f.read()
    text = replace_between(text, "<!-- bench_single -->\n", "<!-- /bench_single -->", single_table())
    text = replace_between(text, "<!-- bench_jit -->\n", "<!-- /bench_jit -->", jit_section())
    if "<!-- bench_orders -->" in text:
        text = replace_between(text, "<!-- bench_orders -->\n", "<!-- /bench_orders -->", orders_table())
    with open(README + ".tmp", "w") as f:
        f.write(text)
    os.replace(README + ".tmp", README)


if __name__ == "__main__":
    main()
