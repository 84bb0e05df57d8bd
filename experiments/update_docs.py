"""Rewrite the measured tables of the docs pages from experiments/results/*.json and the planner's
model (run after the benchmarks).

Each table sits between a pair of markers, ``<!-- name -->`` and ``<!-- /name -->``, in one page:

- docs/speed.md: ``bench_single``, ``bench_orders``, ``bench_jit``
- docs/accuracy.md: ``resolution``, ``reference_orders_disort``, ``reference_orders_mc``
- docs/effects.md: ``bench_effects`` (the table of ``experiments/bench_effects.py --table``)
- docs/cli.md: ``bench_memory``
- docs/planning.md: ``planner`` (needs ``import skyjax``: the planner's model and its predictions; if
  that import or the planner fails, the block is left as it is and a warning is printed)

Only files under docs/ are written: never README.md, never skyjax/. A missing marker is an error.

    python experiments/update_docs.py
"""

from __future__ import annotations

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DOCS = os.path.join(ROOT, "docs")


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
the view rays' fixed cost) and {e['second-order n_omega']:.2f} for the second order's `n_omega` (6 to 36). \
XLA counts {b['seed_flops'] / 1e6:.0f} MFLOP for the order-1 seed workload,
{b['seed_achieved_flop_per_s'] / 1e9:.1f} GFLOP/s achieved, {100 * b['seed_fraction_of_peak']:.1f} % of this CPU's \
measured float32 matmul rate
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
    if "seed_as_called" in b:
        out += ["", "| `skyjax.sky_map(atmosphere, sun, SkyConfig.preset(\"seed\"), altitude_m=10.0)`, as users call it | "
                "first call [s] | steady min / median [ms] |", "|---|---|---|"]
        for r in b["seed_as_called"]:
            out.append(f"| sun {r['sun_elevation_deg']:.0f}° | {r['first_call_s']:.2f} | {1e3 * r['steady_min_s']:.0f} / "
                       f"{1e3 * r['steady_median_s']:.0f} |")
    out.append(f"\nPeak resident memory of the benchmark process: {max(r['peak_rss_mb'] for r in b['results']):.0f} MiB.")
    return "\n".join(out) + "\n"


def effects_table():
    """The table of docs/effects.md from ``results/bench_effects.json`` (``bench_effects.py --table``
    prints it too)."""
    rows = _load("bench_effects.json")["results"]
    out = ["| scene | effect off | flops vs all | steady vs all | compile [s] (all) | median rel. change | "
           "95th pct rel. change | median ΔE | max ΔE |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scene']} | {r['effect_off']} | {r['flops'] / r['flops_full']:.2f} | "
                   f"{r['steady_median_s'] / r['steady_median_s_full']:.2f} | {r['compile_s']:.1f} ({r['compile_s_full']:.1f}) | "
                   f"{r['relative_change_median']:.2g} | {r['relative_change_p95']:.2g} | {r['delta_e_median']:.2g} | "
                   f"{r['delta_e_max']:.2g} |")
    return "\n".join(out) + "\n"


def _pct(x):
    return f"{100 * x:.2g} %" if x < 0.995 else f"{100 * x:.0f} %"


PLAN_SCENES = [
    ("clear day (sun 10-90°, aerosol 0-1)", dict(sun_elevation_deg_range=(10.0, 90.0), aerosol_density_range=(0.0, 1.0))),
    ("low sun (0-10°, aerosol 0-1)", dict(sun_elevation_deg_range=(0.0, 10.0), aerosol_density_range=(0.0, 1.0))),
    ("hazy (sun 10-90°, aerosol 1-8)", dict(sun_elevation_deg_range=(10.0, 90.0), aerosol_density_range=(1.0, 8.0))),
    ("twilight (sun -4-0°, aerosol 0-1)", dict(sun_elevation_deg_range=(-4.0, 0.0), aerosol_density_range=(0.0, 1.0))),
]


def planner_section():
    if ROOT not in sys.path:  # this checkout's skyjax (and its planner_model.json), not another one
        sys.path.insert(0, ROOT)
    import skyjax

    scenes = [(label, skyjax.Scene(**kw)) for label, kw in PLAN_SCENES]
    out = ["| candidate | steady, 1 / 3 / 8 wavelengths [ms] | compile [s] | "
           + " | ".join(f"p95 (max): {label}" for label, _ in scenes) + " |",
           "|---|---|---|" + "---|" * len(scenes)]
    for name in skyjax.planner_candidates():
        times = [skyjax.predicted_time(name, n) for n in (1, 3, 8)]
        errors = [f"{_pct(skyjax.predicted_error(name, sc, 'p95'))} ({_pct(skyjax.predicted_error(name, sc, 'max'))})"
                  for _, sc in scenes]
        out.append(f"| {name} | " + " / ".join(f"{1e3 * t[0]:.0f}" for t in times) + f" | {times[1][1]:.1f} | " + " | ".join(errors) + " |")
    out += ["", "| scene (RGB, viewer at 10 m) | " + " | ".join(f"p95 <= {_pct(t)}" for t in (0.1, 0.05, 0.02, 0.01)) + " |",
            "|---|" + "---|" * 4]
    for label, sc in scenes:
        cells = []
        for t in (0.1, 0.05, 0.02, 0.01):
            try:
                p = skyjax.plan(t, sc)
                cells.append(f"{p.name} ({1e3 * p.steady_s:.0f} ms)")
            except ValueError:
                cells.append("none measured")
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    h = _load("planner_heldout.json")
    r = h["measured_over_predicted"]
    out.append(f"\nHeld-out scenes (5 scenes off the grid, {len(skyjax.planner_candidates())} candidates, 3 metrics): "
               f"{h['underpredicted']} of {h['total']} predictions fall below the measured error; measured / predicted "
               f"median {r['median']:.2f}, max {r['max']:.2f}.")
    return "\n".join(out) + "\n"


def _isotropic_table(changes):
    """(table shape, directions, shells) of the isotropic multiple-scattering table from a sweep's
    recorded changes: the former flat SkyConfig fields (``multiple_scattering_shape``,
    ``multiple_scattering_directions``, ``multiple_scattering_shells``, as results files written
    so far hold them) or the method's fields (``table_shape``, ``directions``, ``shells``), flat or
    under ``"scattering"`` (``IsotropicMultiple.to_dict()``)."""
    if "multiple_scattering_shape" in changes:
        return (changes["multiple_scattering_shape"], changes["multiple_scattering_directions"],
                changes["multiple_scattering_shells"])
    method = changes.get("scattering", changes)
    return method["table_shape"], method["directions"], method["shells"]


def resolution_section():
    b = _load("resolution_study.json")
    ms = lambda t: f"{1e3 * t['steady_median_s']:.0f}"  # noqa: E731
    out = ["| map for a 128 x 256 image | steady [ms] | median | 95th pct. | max |", "|---|---|---|---|---|"]
    for r in b["map_resolution"]:
        if r["map_shape"] == "pixel":
            out.append(f"| none (every pixel's ray) | {ms(r['timing'])} | — | — | — |")
        else:
            e = r["error"]
            out.append(f"| {r['map_shape'][0]} x {r['map_shape'][1]} | {ms(r['timing'])} | "
                       f"{e['median']:.2g} | {e['p95']:.2g} | {e['max']:.2g} |")
    out += ["", "| table (isotropic configuration, 512 views) | steady [ms] | median vs finest | max |", "|---|---|---|---|"]
    for name, rows in b["tables"].items():
        for r in rows:
            c = r["changes"]
            if name == "transmittance":
                label = f"transmittance {c['transmittance_shape'][0]} x {c['transmittance_shape'][1]}, {c['transmittance_steps']} steps"
            else:
                shape, directions, shells = _isotropic_table(c)
                label = f"multiple scattering {shape[0]} x {shape[1]}, {directions} directions, {shells} shells"
            e = r["error_vs_finest"]
            out.append(f"| {label} | {ms(r['timing'])} | {e['median']:.2g} | {e['max']:.2g} |")
    out += ["", "| wavelengths (isotropic, 512 views) | steady [ms] | ΔE76 median / max vs 81 wavelengths | luminance max |",
            "|---|---|---|---|"]
    for r in b["wavelength_count"]:
        out.append(f"| {r['wavelengths']} | {ms(r['timing'])} | {r['delta_e76']['median']:.2f} / {r['delta_e76']['max']:.2f} | "
                   f"{_pct(r['luminance']['max'])} |")
    out += ["", "| dtype (512 views) | float32 [ms] | float64 [ms] | float32 vs float64, max |", "|---|---|---|---|"]
    for r in b["dtype"]:
        out.append(f"| {r['config']} | {ms(r['float32'])} | {ms(r['float64'])} | {r['float32_vs_float64']['max']:.1e} |")
    out += ["", "| tables once (32 x 60 map) | `sky_map` [ms] | `sky_map_from_tables` [ms] | `sky_tables` [ms] |", "|---|---|---|---|"]
    for r in b["tables_once"]:
        out.append(f"| {r['config']} | {ms(r['one_call'])} | {ms(r['from_tables'])} | {ms(r['tables'])} |")
    return "\n".join(out) + "\n"


def memory_table():
    """Peak resident memory of each command (experiments/bench_memory.py)."""
    b = _load("bench_memory.json")
    out = ["| command | peak RSS | wall time (first run: compiling included) | exit code |", "|---|---|---|---|"]
    for row in b["rows"].values():
        out.append(f"| {row['what']} | {row['peak_rss_bytes'] / 1e9:.2f} GB | {row['wall_s']:.0f} s | {row['exit_code']} |")
    return "\n".join(out) + "\n"


def reference_orders_disort_table():
    """Exact orders with and without the tail against DISORT-32 (experiments/reference_orders.py)."""
    b = _load("reference_orders.json")
    waves = [f"{w:g}" for w in b["wavelengths_nm"]]
    head = " | ".join(f"{w} nm, albedo {a:g}" for a in (0.3, 0.0) for w in waves)
    out = [f"| configuration | {head} |", "|---" * (1 + 2 * len(waves)) + "|"]
    for config in dict.fromkeys(r["config"] for r in b["rows"]):
        cells = []
        for a in (0.3, 0.0):
            r = next(r for r in b["rows"] if r["config"] == config and r["ground_albedo"] == a)
            cells += [f"{100 * r['median'][w]:.2f} / {100 * r['max'][w]:.2f} %" for w in waves]
        out.append(f"| `{config}` | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def reference_orders_mc_table():
    """The presets of exact orders, with and without the tail, against the spherical Monte Carlo."""
    configs = _load("reference_orders.json")["montecarlo"]["configs"]
    keys = [("a000", "sun 10°, black"), ("a030", "sun 10°, albedo 0.3"), ("twilight_a000", "sun -3°, black"),
            ("twilight_a030", "sun -3°, albedo 0.3")]
    out = ["| configuration | " + " | ".join(label for _, label in keys) + " |", "|---" * (1 + len(keys)) + "|"]
    for config, stats in configs.items():
        out.append(f"| `{config}` | " + " | ".join(
            f"{100 * stats[k]['median']:.2f} / {100 * stats[k]['p95']:.2f} / {100 * stats[k]['max']:.2f} %" for k, _ in keys) + " |")
    return "\n".join(out) + "\n"


# page (under docs/) -> [(marker, function returning the block's text)]
PAGES = {
    "speed.md": [("bench_single", single_table), ("bench_orders", orders_table), ("bench_jit", jit_section)],
    "accuracy.md": [("resolution", resolution_section), ("reference_orders_disort", reference_orders_disort_table),
                    ("reference_orders_mc", reference_orders_mc_table)],
    "effects.md": [("bench_effects", effects_table)],
    "planning.md": [("planner", planner_section)],
    "cli.md": [("bench_memory", memory_table)],
}
OPTIONAL = {"planner"}  # left as it is (with a warning) when it cannot be generated


def replace_between(text, name, new, page):
    start, end = f"<!-- {name} -->\n", f"<!-- /{name} -->"
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"update_docs: docs/{page} needs exactly one {start.strip()} ... {end} pair")
    i = text.index(start) + len(start)
    j = text.index(end, i)
    return text[:i] + new + text[j:]


def page_path(page):
    """The page's path, refused unless it lies in docs/ (never README.md, never skyjax/)."""
    path = os.path.realpath(os.path.join(DOCS, page))
    if os.path.dirname(path) != os.path.realpath(DOCS):
        raise SystemExit(f"update_docs: refusing to write {path}: only docs/ pages are written")
    return path


def main():
    for page, blocks in PAGES.items():
        path = page_path(page)
        with open(path) as f:
            text = f.read()
        new_text = text
        for name, fn in blocks:
            try:
                block = fn()
            except Exception as e:  # noqa: BLE001 - only the optional planner block
                if name not in OPTIONAL:
                    raise
                print(f"update_docs: warning: {name} block of docs/{page} left unchanged ({type(e).__name__}: {e})",
                      file=sys.stderr)
                replace_between(new_text, name, "", page)  # still check its markers
                continue
            new_text = replace_between(new_text, name, block, page)
        if new_text != text:
            with open(path + ".tmp", "w") as f:
                f.write(new_text)
            os.replace(path + ".tmp", path)
            print(f"update_docs: wrote docs/{page}")
        else:
            print(f"update_docs: docs/{page} unchanged")


if __name__ == "__main__":
    main()
