"""Accuracy against time: float32 configurations against a converged float64 reference.

Scenes (Bruneton's 2017 reference atmosphere, ``Atmosphere.bruneton2017``, as every validated
comparison): clear noon (sun 60 deg), low sun (5 deg), hazy (8x aerosol, 2 km, g 0.75; sun 30 deg); viewer
at 10 m; the 16 x 32 sky map's view directions (``SkyConfig(map_shape=(16, 32))``, passed to
:func:`skyjax.radiance` so every configuration sees the same views); 680, 550 and 440 nm.

Reference: float64, ``ExactOrders(orders=6, n_omega=64)``, ``shell_count=100``, transmittance table
128 x 256 with 128 steps; its own convergence is measured against one step finer
(``ExactOrders(orders=7, n_omega=96)``, ``shell_count=150``) on the same scenes.

Candidates (float32): single scattering and the isotropic table over shell counts and placements,
exact orders 2, 3 and 5 over ``n_omega``, the two direction sets, discrete ordinates (the default,
the ``fast`` preset, 16 streams). Each is timed with
``_bench.time_jitted`` on the clear-noon scene (compile apart, steady state the median of 5 calls);
the cost of a configuration does not depend on the scene. Errors over the views and wavelengths:
relative radiance error (median, 95th percentile, max) and CIELAB Delta E76 of the colour (CIE 1931
XYZ of the absolute spectral radiance, both images scaled by the reference's largest luminance as
white, D65).

Also the seed paper's section 4 study for the second order (``ExactOrders(orders=2)``): error against
``n_omega`` with 36 as the reference and against the shell count with 100 as the reference.

    python experiments/accuracy_vs_time.py [--quick]
    # writes experiments/results/accuracy_vs_time.json and accuracy_vs_time.png
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import tempfile
import time

import jax

# A persistent compilation cache in a fresh folder: the timed compile of each configuration is
# always a miss; evaluating the same program on the other scenes then reuses it.
jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="skyjax_acc_cache_"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, time_jitted, write_json  # noqa: E402

import skyjax  # noqa: E402
from skyjax._sky import map_directions  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
WAVELENGTHS = (680.0, 550.0, 440.0)
ALTITUDE_M = 10.0
VIEW_CONFIG = skyjax.SkyConfig(map_shape=(16, 32))
SCENES = [("clear noon", "earth", 60.0), ("low sun", "earth", 5.0), ("hazy", "hazy", 30.0)]
REFERENCE = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=6, n_omega=64), shell_count=100,
                             transmittance_shape=(128, 256), transmittance_steps=128)
# One step finer; smaller ray batches bound its memory (they do not change the result).
FINER = REFERENCE.replace(scattering=dataclasses.replace(REFERENCE.scattering, orders=7, n_omega=96), shell_count=150,
                          ray_batch_size=64)
D65_WHITE = np.array([0.95047, 1.0, 1.08883])


def atmosphere(kind):
    if kind == "hazy":
        return skyjax.Atmosphere.bruneton2017(WAVELENGTHS, aerosol_density=8.0, mie_scale_height_m=2_000.0, mie_g=0.75)
    return skyjax.Atmosphere.bruneton2017(WAVELENGTHS)


def exact(orders, n_omega, **changes):
    """A configuration of exact orders 1..``orders`` with ``n_omega`` directions (``changes``:
    other SkyConfig fields)."""
    return skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=orders, n_omega=n_omega), **changes)


def candidates(quick=False):
    """(name, family, config) of every float32 candidate."""
    out = []
    shells = (10, 40) if quick else (10, 20, 40, 80)
    for placement in ("quadratic", "uniform"):
        for n in shells:
            out.append((f"single, {n} shells {placement}", "single",
                        skyjax.SkyConfig(shell_count=n, shell_placement=placement, scattering=skyjax.SingleScattering())))
    for placement in ("quadratic", "uniform"):
        for n in shells:
            out.append((f"isotropic, {n} shells {placement}", "isotropic",
                        skyjax.SkyConfig(shell_count=n, shell_placement=placement, scattering=skyjax.IsotropicMultiple())))
    if quick:
        out.append(("orders 2, n_omega 6", "orders 2", exact(2, 6)))
        return out
    # Orders 2 (also the paper's study: n_omega 6/15/36 at 40 shells, shells 10..100 at n_omega 15).
    for n in (10, 20, 40, 80, 100):
        out.append((f"orders 2, n_omega 15, {n} shells", "orders 2", exact(2, 15, shell_count=n)))
    for n in (6, 36):
        out.append((f"orders 2, n_omega {n}", "orders 2", exact(2, n)))
    for direction_set in ("fibonacci", "gauss"):
        out.append((f"orders 2, n_omega 32 {direction_set}", "orders 2",
                    skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2, n_omega=32, direction_set=direction_set))))
    for n in (6, 15, 36):
        out.append((f"orders 3, n_omega {n}", "orders 3", exact(3, n)))
    out.append(("orders 5, n_omega 15", "orders 5", exact(5, 15)))
    # Order 1 at 100 shells: the first order the paper's shell study subtracts.
    out.append(("single, 100 shells quadratic", "single", skyjax.SkyConfig(shell_count=100, scattering=skyjax.SingleScattering())))
    # Every order by discrete ordinates: the default, the fast preset (and with 14 shells), 16 streams.
    out.append(("ordinates, default (SkyConfig())", "ordinates", skyjax.SkyConfig()))
    out.append(("ordinates, preset fast", "ordinates", skyjax.SkyConfig.preset("fast")))
    out.append(("ordinates, preset fast, 14 shells", "ordinates", skyjax.SkyConfig.preset("fast", shell_count=14)))
    fast = skyjax.SkyConfig.preset("fast")
    out.append(("ordinates, the former fast (12 layers, 16 sun rows, no twilight share, 10 shells)", "ordinates",
                fast.replace(shell_count=10, scattering=dataclasses.replace(fast.scattering, layers=12, sun_rows=16, twilight_share=0.0))))
    out.append(("ordinates, 16 streams", "ordinates", skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=16))))
    return out


def rel_stats(value, reference):
    a = np.abs(value / reference - 1.0)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def lab(xyz, white_y):
    t = xyz / white_y / D65_WHITE
    f = np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def delta_e(value, reference):
    """CIELAB Delta E76 per view (median, max), both scaled by the reference's largest luminance."""
    matrix = skyjax.spectrum_to_xyz_matrix(np.asarray(WAVELENGTHS))
    xyz_ref = reference @ matrix
    white = xyz_ref[..., 1].max()
    d = np.linalg.norm(lab(value @ matrix, white) - lab(xyz_ref, white), axis=-1)
    return {"median": float(np.median(d)), "max": float(d.max())}


def compute_references(quick=False):
    out = {}
    pairs = (("reference", REFERENCE), ("finer", FINER))
    if quick:  # a cheap stand-in, only to test the script
        pairs = (("reference", exact(2, 15)), ("finer", exact(2, 36)))
    with jax.enable_x64(True):
        _, _, views = map_directions(VIEW_CONFIG, jnp.float64)
        for label, config in pairs:
            for scene, kind, elevation in SCENES:
                t0 = time.perf_counter()
                L = skyjax.radiance(atmosphere(kind), skyjax.sun_direction(180.0, elevation), views, config,
                                    altitude_m=ALTITUDE_M, units="absolute")
                out[(label, scene)] = np.asarray(jax.block_until_ready(L), dtype=np.float64)
                print(f"{label} {scene}: {time.perf_counter() - t0:.1f} s (float64, with compilation)", flush=True)
    return out


def evaluate(config):
    """Timing on the first scene and float32 radiance [16, 32, 3] on every scene."""
    _, _, views = map_directions(VIEW_CONFIG, jnp.float32)

    def fn(atm, sun):
        return skyjax.radiance(atm, sun, views, config, altitude_m=ALTITUDE_M, units="absolute")

    first = SCENES[0]
    timing = time_jitted(fn, atmosphere(first[1]), skyjax.sun_direction(180.0, first[2]), repeats=5, warmup=1)
    jitted = jax.jit(fn)
    radiance = {scene: np.asarray(jax.block_until_ready(jitted(atmosphere(kind), skyjax.sun_direction(180.0, elevation))),
                                  dtype=np.float64)
                for scene, kind, elevation in SCENES}
    return timing, radiance


def pareto(points):
    """Indices of the non-dominated points (lower time and lower error), by time."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def knees(series):
    """Per step of a (name, time, error) series: error ratio and error reduction per cost doubling."""
    out = []
    for (n0, t0, e0), (n1, t1, e1) in zip(series, series[1:]):
        doublings = math.log2(t1 / t0) if t1 > t0 else float("nan")
        out.append({"from": n0, "to": n1, "time_ratio": t1 / t0, "error_ratio": e0 / e1,
                    "error_halvings_per_cost_doubling": math.log2(e0 / e1) / doublings if doublings > 0 else float("nan")})
    return out


def paper_study(rows, radiance):
    """Second order (ExactOrders(orders=2)): error against n_omega (36 = reference) and shells (100 = reference)."""
    by_name = {r["name"]: r for r in rows}
    study = {}

    def part(name, order1_name, scene):
        return radiance[name][scene] - radiance[order1_name][scene]

    def series(names, reference_name, order1_of):
        result = {"reference": reference_name, "points": []}
        for name in names:
            entry = {"name": name, "steady_s": by_name[name]["timing"]["steady_median_s"], "scenes": {}}
            for scene, _, _ in SCENES:
                total = rel_stats(radiance[name][scene], radiance[reference_name][scene])
                second = rel_stats(part(name, order1_of[name], scene), part(reference_name, order1_of[reference_name], scene))
                entry["scenes"][scene] = {"total": total, "second_order": second}
            # Median over the scenes of the second order's median error.
            entry["second_order_median"] = float(np.median([entry["scenes"][s]["second_order"]["median"] for s, _, _ in SCENES]))
            entry["total_median"] = float(np.median([entry["scenes"][s]["total"]["median"] for s, _, _ in SCENES]))
            result["points"].append(entry)
        pts = [p for p in result["points"] if p["name"] != reference_name]
        result["knees_second_order"] = knees([(p["name"], p["steady_s"], p["second_order_median"]) for p in pts])
        result["knees_total"] = knees([(p["name"], p["steady_s"], p["total_median"]) for p in pts])
        return result

    n_names = ["orders 2, n_omega 6", "orders 2, n_omega 15, 40 shells", "orders 2, n_omega 36"]
    s_names = [f"orders 2, n_omega 15, {n} shells" for n in (10, 20, 40, 80, 100)]
    if all(n in by_name for n in n_names):
        order1 = {n: "single, 40 shells quadratic" for n in n_names}
        study["n_omega"] = series(n_names, "orders 2, n_omega 36", order1)
    if all(n in by_name for n in s_names):
        order1 = {f"orders 2, n_omega 15, {n} shells": f"single, {n} shells quadratic" for n in (10, 20, 40, 80, 100)}
        study["shells"] = series(s_names, "orders 2, n_omega 15, 100 shells", order1)
    return study


def plot(rows, fronts, path):
    try:
        import matplotlib
    except ImportError:
        print("matplotlib is not installed: no plot", file=sys.stderr)
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    markers = {"single": "o", "isotropic": "s", "orders 2": "^", "orders 3": "D", "orders 5": "P", "ordinates": "*"}
    fig, axes = plt.subplots(1, len(SCENES), figsize=(13, 4.2), sharey=True)
    for ax, (scene, _, elevation) in zip(axes, SCENES):
        for family, marker in markers.items():
            pts = [(r["timing"]["steady_median_s"], r["errors"][scene]["relative"]["median"]) for r in rows if r["family"] == family]
            if pts:
                ax.scatter(*zip(*pts), marker=marker, label=family, alpha=0.7)
        front = [(rows[i]["timing"]["steady_median_s"], rows[i]["errors"][scene]["relative"]["median"]) for i in fronts[scene]]
        ax.plot(*zip(*front), "k-", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{scene} (sun {elevation:g} deg)")
        ax.set_xlabel("steady time [s], float32, 2-core CPU")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("median relative error vs float64 reference")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="a few candidates, to test the script")
    args = parser.parse_args()
    start = time.perf_counter()
    refs = compute_references(args.quick)
    convergence = {}
    for scene, _, _ in SCENES:
        convergence[scene] = rel_stats(refs[("reference", scene)], refs[("finer", scene)])
        convergence[scene]["delta_e"] = delta_e(refs[("reference", scene)], refs[("finer", scene)])
        print(f"reference vs finer, {scene}: median {convergence[scene]['median']:.2e}, max {convergence[scene]['max']:.2e}", flush=True)

    rows, radiance = [], {}
    cands = candidates(args.quick)
    for k, (name, family, config) in enumerate(cands):
        timing, L = evaluate(config)
        radiance[name] = L
        errors = {scene: {"relative": rel_stats(L[scene], refs[("reference", scene)]),
                          "delta_e": delta_e(L[scene], refs[("reference", scene)])} for scene, _, _ in SCENES}
        rows.append({"name": name, "family": family, "config": config.to_dict(), "timing": timing, "errors": errors})
        print(f"[{k + 1}/{len(cands)} {time.perf_counter() - start:5.0f} s] {name:36s} compile {timing['compile_s']:5.2f} s, steady "
              f"{1e3 * timing['steady_median_s']:8.1f} ms; median error "
              + ", ".join(f"{e['relative']['median']:.1e}" for e in errors.values())
              + "; dE median " + ", ".join(f"{e['delta_e']['median']:.2f}" for e in errors.values()), flush=True)

    fronts = {scene: pareto([(r["timing"]["steady_median_s"], r["errors"][scene]["relative"]["median"]) for r in rows])
              for scene, _, _ in SCENES}
    study = paper_study(rows, radiance)
    for key, s in study.items():
        for p in s["points"]:
            print(f"study {key}: {p['name']:34s} {1e3 * p['steady_s']:8.1f} ms, second order median {p['second_order_median']:.2e}, "
                  f"total median {p['total_median']:.2e}")
        for kn in s["knees_second_order"]:
            print(f"  {kn['from']} -> {kn['to']}: time x{kn['time_ratio']:.2f}, error /{kn['error_ratio']:.2f}, "
                  f"{kn['error_halvings_per_cost_doubling']:.2f} error halvings per cost doubling")
    for scene, _, _ in SCENES:
        print(f"Pareto front, {scene}: " + "; ".join(rows[i]["name"] for i in fronts[scene]))

    payload = {
        "description": __doc__.split("\n\n")[0],
        "environment": environment(),
        "wavelengths_nm": list(WAVELENGTHS),
        "altitude_m": ALTITUDE_M,
        "views": {"map_shape": list(VIEW_CONFIG.map_shape), "count": VIEW_CONFIG.map_shape[0] * VIEW_CONFIG.map_shape[1]},
        "scenes": [{"name": s, "atmosphere": k, "sun_elevation_deg": e, "sun_azimuth_deg": 180.0} for s, k, e in SCENES],
        "timing_scene": SCENES[0][0],
        "reference": {"config": REFERENCE.to_dict(), "dtype": "float64", "finer_config": FINER.to_dict(),
                      "reference_vs_finer": convergence},
        "candidates": rows,
        "pareto_front": {scene: [rows[i]["name"] for i in idx] for scene, idx in fronts.items()},
        "paper_study_second_order": study,
        "quick": args.quick,
        "runtime_s": time.perf_counter() - start,
    }
    suffix = "_quick" if args.quick else ""
    write_json(os.path.join(RESULTS, f"accuracy_vs_time{suffix}.json"), payload)
    plot(rows, fronts, os.path.join(RESULTS, f"accuracy_vs_time{suffix}.png"))
    print(f"done in {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
