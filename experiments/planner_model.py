"""The planner's error model: measured error of each candidate configuration over a grid of scenes.

:func:`skyjax.plan` picks the cheapest candidate whose measured error meets an accuracy target over
a scene (sun elevations, viewer altitude, aerosol amounts, wavelengths). This script measures what
it reads, and writes it to ``skyjax/data/planner_model.json``:

- errors: each candidate (float32 unless named float64) against the float64 reference
  configuration (``SkyConfig.preset("reference")``: orders 6, n_omega 64, 100 shells, fine
  transmittance table; validated against DISORT and Monte Carlo, docs/accuracy.md "Validation against
  DISORT and Monte Carlo") on
  every scene of the grid: sun elevation x aerosol density x viewer altitude, Earth's sky with
  300 DU of ozone and a ground albedo of 0.3 (the largest albedo the model covers: more ground
  light means more multiple scattering, the larger error of every truncated treatment). Per
  wavelength of the grid, the relative radiance error ``|L / L_ref - 1|`` over the views of the
  16 x 32 sky map (elevation 0-90 deg above the astronomical horizon, every azimuth): median,
  95th percentile and maximum.
- times: steady-state time (median of 15 calls, 3 for programs over a second; ``block_until_ready``)
  and compile time of each
  candidate for 1, 3 and 8 wavelengths on the 512 views (``--part timing``; run it on a quiet
  machine: it is the only part whose numbers depend on the load).
- held-out scenes: scenes off the grid (other sun elevations, altitudes, aerosol amounts, albedos
  and wavelengths), with their float64 reference radiance written to
  ``tests/data/planner_heldout.json`` so that the tests can check the planner's choices on scenes
  the model was not built from, and with every candidate's measured error on them
  (``experiments/results/planner_heldout.json``) to compare with the model's prediction.

    python experiments/planner_model.py --part errors    # about 2.5 h on 2 CPU cores
    python experiments/planner_model.py --part timing    # about 20 min, quiet machine
    python experiments/planner_model.py --part build     # writes skyjax/data/planner_model.json
    python experiments/planner_model.py --part retime    # the model's times from a new timing part, its errors kept

``--part retime`` is for a change that moves the candidates' times and leaves their values (and the
reference's) the same, as a new layout of the same arithmetic does: it replaces the timing of every
candidate in ``skyjax/data/planner_model.json`` with the cache's ``timing.json`` (run ``--part
timing`` first) and keeps the measured errors, without the 2.5 h of the errors part.

Each part checkpoints what it has measured (``--cache``, default ``~/.cache/skyjax/planner``)
and resumes after an interruption.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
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
ROOT = os.path.dirname(HERE)
MODEL_PATH = os.path.join(ROOT, "skyjax", "data", "planner_model.json")
HELDOUT_TEST_PATH = os.path.join(ROOT, "tests", "data", "planner_heldout.json")
HELDOUT_RESULTS_PATH = os.path.join(HERE, "results", "planner_heldout.json")

GRID = {
    "sun_elevation_deg": [-4.0, -2.0, 0.0, 3.0, 10.0, 30.0, 60.0, 90.0],
    "aerosol_density": [0.0, 1.0, 8.0],
    "viewer_altitude_m": [10.0, 10_000.0],
    "wavelengths_nm": [380.0, 440.0, 500.0, 580.0, 680.0, 800.0],
}
GROUND_ALBEDO = 0.3
OZONE_DU = 300.0
VIEW_CONFIG = skyjax.SkyConfig(map_shape=(16, 32))
REFERENCE = skyjax.SkyConfig.preset("reference")
TIMING_WAVELENGTH_COUNTS = (1, 3, 8)

# (name, SkyConfig changes, dtype). Ordered roughly by cost. The changes are in the flat layout of
# the former SkyConfig fields (orders, n_omega, multiple_scattering, ...): the model stores them so
# (each candidate's "changes") and skyjax._plan.candidate_config reads them with SkyConfig.from_dict,
# which maps them onto the scattering method (ExactOrders, IsotropicMultiple) without a warning, and
# reads the changes that name no method ("single, ...") as SingleScattering(), whatever
# SkyConfig()'s default; candidate_config below builds the configurations the same way.
CANDIDATES = [
    ("single, 10 shells uniform", dict(shell_count=10, shell_placement="uniform"), "float32"),
    ("single, 40 shells", dict(shell_count=40), "float32"),
    ("isotropic, 10 shells", dict(shell_count=10, multiple_scattering="isotropic"), "float32"),
    ("isotropic, 20 shells", dict(shell_count=20, multiple_scattering="isotropic"), "float32"),
    ("isotropic, 40 shells", dict(shell_count=40, multiple_scattering="isotropic"), "float32"),
    ("isotropic, 40 shells, fine table", dict(shell_count=40, multiple_scattering="isotropic", multiple_scattering_shape=(32, 32),
                                              multiple_scattering_directions=64, multiple_scattering_shells=32), "float32"),
    ("orders 3, n_omega 6", dict(orders=3, n_omega=6), "float32"),
    ("orders 4, n_omega 15", dict(orders=4, n_omega=15), "float32"),
    ("orders 5, n_omega 15", dict(orders=5, n_omega=15), "float32"),
    ("orders 6, n_omega 32", dict(orders=6, n_omega=32), "float32"),
    # The gathered phase functions normalized to conserve energy (ExactOrders.phase_normalization).
    ("orders 3, n_omega 15, normalized", dict(orders=3, n_omega=15, phase_normalization=True), "float32"),
    ("orders 5, n_omega 15, normalized", dict(orders=5, n_omega=15, phase_normalization=True), "float32"),
    ("orders 6, n_omega 32, normalized", dict(orders=6, n_omega=32, phase_normalization=True), "float32"),
    # Every order by discrete ordinates: the fast preset, the default (SkyConfig()), 16 streams.
    ("ordinates, fast preset", skyjax.SkyConfig.preset("fast").to_dict(), "float32"),
    ("ordinates, default", dict(scattering=dict(method="DiscreteOrdinates")), "float32"),
    ("ordinates, 16 streams", dict(scattering=dict(method="DiscreteOrdinates", streams=16)), "float32"),
]
# float64 is not a candidate: float32 differs from it by 3e-6 (resolution_study.json, "dtype"), far
# below every candidate's error, for 1.2-2x the time.

# Off the grid: (name, sun elevation [deg], aerosol density, viewer altitude [m], ground albedo, wavelengths [nm]).
HELDOUT = [
    ("low sun, thin haze, 500 m", 6.0, 0.5, 500.0, 0.1, (450.0, 550.0, 650.0)),
    ("morning, hazy, sea level", 18.0, 3.0, 2.0, 0.3, (420.0, 520.0, 620.0)),
    ("afternoon, mountain", 42.0, 2.0, 3_000.0, 0.2, (480.0, 600.0, 720.0)),
    ("sunset, clear", 1.5, 0.2, 10.0, 0.3, (400.0, 550.0, 700.0)),
    ("dusk", -1.0, 1.0, 50.0, 0.1, (440.0, 550.0, 680.0)),
]


def candidate_config(changes):
    """The configuration of a candidate's ``changes`` (the former flat SkyConfig fields), as the
    planner builds it (``SkyConfig.from_dict``)."""
    return skyjax.SkyConfig.from_dict(changes)


def grid_scenes():
    g = GRID
    for i, j, k in itertools.product(range(len(g["sun_elevation_deg"])), range(len(g["aerosol_density"])),
                                     range(len(g["viewer_altitude_m"]))):
        yield (i, j, k), dict(elevation=g["sun_elevation_deg"][i], aerosol=g["aerosol_density"][j],
                              altitude=g["viewer_altitude_m"][k], albedo=GROUND_ALBEDO, wavelengths=tuple(g["wavelengths_nm"]))


def heldout_scenes():
    for name, elevation, aerosol, altitude, albedo, wavelengths in HELDOUT:
        yield name, dict(elevation=elevation, aerosol=aerosol, altitude=altitude, albedo=albedo, wavelengths=wavelengths)


def atmosphere(scene):
    return skyjax.Atmosphere.bruneton2017(scene["wavelengths"], aerosol_density=scene["aerosol"], ozone_du=OZONE_DU,
                                          ground_albedo=scene["albedo"])


def scene_key(scene):
    return "e{elevation:g}_a{aerosol:g}_h{altitude:g}_g{albedo:g}_".format(**scene) + "_".join(f"{w:g}" for w in scene["wavelengths"])


def program(config, dtype):
    """A jitted (atmosphere, sun, altitude) -> absolute radiance [16, 32, L] on the map's views."""
    _, _, views = map_directions(VIEW_CONFIG, jnp.dtype(dtype))

    def fn(atm, sun, altitude):
        return skyjax.radiance(atm, sun, views, config, altitude_m=altitude, units="absolute")

    return jax.jit(fn)


def run(fn, scene, dtype):
    sun = skyjax.sun_direction(180.0, scene["elevation"])
    out = fn(atmosphere(scene), jnp.asarray(sun, dtype), jnp.asarray(scene["altitude"], dtype))
    return np.asarray(jax.block_until_ready(out), dtype=np.float64)


def rel_stats(value, reference):
    """Per wavelength: median, 95th percentile and max over the views of |value / reference - 1|."""
    a = np.abs(value / reference - 1.0).reshape(-1, value.shape[-1])
    return {"median": np.median(a, axis=0).tolist(), "p95": np.percentile(a, 95, axis=0).tolist(), "max": a.max(axis=0).tolist()}


class Checkpoint:
    """A JSON file of measured results, rewritten atomically after every entry."""

    def __init__(self, path):
        self.path = path
        self.data = json.load(open(path)) if os.path.exists(path) else {}

    def __contains__(self, key):
        return key in self.data

    def __getitem__(self, key):
        return self.data[key]

    def __setitem__(self, key, value):
        self.data[key] = value
        write_json(self.path, self.data)


def references(cache, scenes):
    """float64 reference radiance of each scene, cached as .npy files."""
    out = {}
    pending = [(label, s) for label, s in scenes if not os.path.exists(os.path.join(cache, f"ref_{scene_key(s)}.npy"))]
    start = time.perf_counter()
    with jax.enable_x64(True):
        fn = program(REFERENCE, "float64") if pending else None
        for n, (label, scene) in enumerate(pending):
            t0 = time.perf_counter()
            L = run(fn, scene, "float64")
            tmp = os.path.join(cache, f"ref_{scene_key(scene)}.tmp.npy")
            np.save(tmp, L)
            os.replace(tmp, os.path.join(cache, f"ref_{scene_key(scene)}.npy"))
            print(f"[reference {n + 1}/{len(pending)}, {time.perf_counter() - start:5.0f} s] {label}: {time.perf_counter() - t0:.1f} s",
                  flush=True)
    for label, scene in scenes:
        out[label] = np.load(os.path.join(cache, f"ref_{scene_key(scene)}.npy"))
    return out


def part_errors(cache):
    grid = [(str(index), s) for index, s in grid_scenes()]
    held = list(heldout_scenes())
    refs = references(cache, grid + held)
    checkpoint = Checkpoint(os.path.join(cache, "errors.json"))
    start = time.perf_counter()
    for n, (name, changes, dtype) in enumerate(CANDIDATES):
        # Resumes scene by scene: a candidate measured on part of the grid is completed.
        entry = checkpoint[name] if name in checkpoint else {"grid": {}, "heldout": {}}
        todo_grid = [(label, s) for label, s in grid if label not in entry["grid"]]
        todo_held = [(label, s) for label, s in held if label not in entry["heldout"]]
        if not todo_grid and not todo_held:
            continue
        config = candidate_config(changes)
        t0 = time.perf_counter()
        with jax.enable_x64(dtype == "float64"):
            fn = program(config, dtype)
            for label, scene in todo_grid:
                entry["grid"][label] = rel_stats(run(fn, scene, dtype), refs[label])
            for label, scene in todo_held:
                entry["heldout"][label] = rel_stats(run(fn, scene, dtype), refs[label])
        checkpoint[name] = entry
        jax.clear_caches()
        worst = max(max(entry["grid"][label]["p95"]) for label, _ in grid)
        print(f"[candidate {n + 1}/{len(CANDIDATES)}, {time.perf_counter() - start:5.0f} s] {name}: {time.perf_counter() - t0:.0f} s "
              f"for {len(todo_grid) + len(todo_held)} scenes, worst p95 over the grid {worst:.3g}", flush=True)
    # The held-out references, for the tests (6 significant digits: 1e-6 relative, far below any target).
    payload = {
        "description": ("float64 reference radiance (skyjax.SkyConfig.preset('reference'), units='absolute', "
                        "W m^-2 sr^-1 nm^-1) on the 16 x 32 sky map's views (SkyConfig(map_shape=(16, 32))) of scenes "
                        "that the planner's error model (skyjax/data/planner_model.json) was not built from; "
                        "Atmosphere.bruneton2017(wavelengths, aerosol_density=..., ozone_du=300, ground_albedo=...), sun at "
                        "azimuth 180 deg. Written by experiments/planner_model.py --part errors."),
        "reference_config": REFERENCE.to_dict(),
        "ozone_du": OZONE_DU,
        "map_shape": list(VIEW_CONFIG.map_shape),
        "scenes": [{"name": label, "sun_elevation_deg": s["elevation"], "aerosol_density": s["aerosol"],
                    "viewer_altitude_m": s["altitude"], "ground_albedo": s["albedo"], "wavelengths_nm": list(s["wavelengths"]),
                    "radiance": [[[float(f"{v:.6g}") for v in px] for px in row] for row in refs[label]]}
                   for label, s in held],
    }
    write_json(HELDOUT_TEST_PATH, payload)
    print(f"wrote {HELDOUT_TEST_PATH}", flush=True)


def time_candidate(config, dtype, n_wavelengths, repeats):
    """``_bench.time_jitted`` of the candidate on the 512 views at ``n_wavelengths`` in 400-700 nm."""
    wl = tuple(np.linspace(400.0, 700.0, n_wavelengths)) if n_wavelengths > 1 else (550.0,)
    scene = dict(elevation=30.0, aerosol=1.0, altitude=10.0, albedo=GROUND_ALBEDO, wavelengths=wl)
    with jax.enable_x64(dtype == "float64"):
        _, _, views = map_directions(VIEW_CONFIG, jnp.dtype(dtype))

        def fn(atm, sun, altitude):
            return skyjax.radiance(atm, sun, views, config, altitude_m=altitude, units="absolute")

        args = (atmosphere(scene), jnp.asarray(skyjax.sun_direction(180.0, 30.0), dtype), jnp.asarray(10.0, dtype))
        return time_jitted(fn, *args, repeats=repeats, warmup=1)


def part_timing(cache):
    checkpoint = Checkpoint(os.path.join(cache, "timing.json"))
    start = time.perf_counter()
    for name, changes, dtype in CANDIDATES:
        for n in TIMING_WAVELENGTH_COUNTS:
            key = f"{name} | {n}"
            if key in checkpoint:
                continue
            config = candidate_config(changes)
            # Repeats: 3 calls, and 15 for the programs under a second.
            result = time_candidate(config, dtype, n, repeats=3)
            if result["steady_median_s"] < 1.0:
                fast = time_candidate(config, dtype, n, repeats=15)
                fast["compile_s"] = min(fast["compile_s"], result["compile_s"])
                result = fast
            checkpoint[key] = result
            jax.clear_caches()
            print(f"[{time.perf_counter() - start:5.0f} s] {name}, {n} wavelengths: compile {result['compile_s']:.2f} s, "
                  f"steady {1e3 * result['steady_median_s']:.1f} ms ({result['repeats']} repeats)", flush=True)
    # The reference preset itself (float64), at 3 wavelengths: what the last step of accuracy costs.
    if "reference | 3" not in checkpoint:
        checkpoint["reference | 3"] = time_candidate(REFERENCE, "float64", 3, repeats=3)
        print(f"reference, 3 wavelengths: {checkpoint['reference | 3']}", flush=True)


def sig(x, digits=3):
    return float(f"{x:.{digits}g}")


def part_build(cache):
    errors = json.load(open(os.path.join(cache, "errors.json")))
    timing = json.load(open(os.path.join(cache, "timing.json")))
    g = GRID
    shape = (len(g["sun_elevation_deg"]), len(g["aerosol_density"]), len(g["viewer_altitude_m"]), len(g["wavelengths_nm"]))
    candidates = []
    for name, changes, dtype in CANDIDATES:
        arrays = {m: np.zeros(shape) for m in ("median", "p95", "max")}
        for index, _ in grid_scenes():
            for m in arrays:
                arrays[m][index] = errors[name]["grid"][str(index)][m]
        times = [timing[f"{name} | {n}"] for n in TIMING_WAVELENGTH_COUNTS]
        config = candidate_config(changes)
        candidates.append({
            "name": name,
            "changes": {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()},
            "dtype": dtype,
            "config": config.to_dict(),
            "errors": {m: np.vectorize(sig)(a).tolist() for m, a in arrays.items()},
            "timing": {"wavelength_counts": list(TIMING_WAVELENGTH_COUNTS),
                       "steady_s": [sig(t["steady_median_s"]) for t in times],
                       "compile_s": [sig(t["compile_s"]) for t in times]},
        })
    model = {
        "description": ("Measured error and time of skyjax.plan's candidate configurations; written by "
                        "experiments/planner_model.py (its docstring says how it was measured)."),
        "environment": environment(),
        "reference_config": REFERENCE.to_dict(),
        "grid": g,
        "errors_axes": ["sun_elevation_deg", "aerosol_density", "viewer_altitude_m", "wavelengths_nm"],
        "ground_albedo": GROUND_ALBEDO,
        "ozone_du": OZONE_DU,
        "views": {"map_shape": list(VIEW_CONFIG.map_shape), "elevation_range_deg": [0.0, 90.0]},
        "timing_views": VIEW_CONFIG.map_shape[0] * VIEW_CONFIG.map_shape[1],
        "candidates": candidates,
        "reference_timing_3_wavelengths": {k: sig(v) for k, v in timing["reference | 3"].items()},
    }
    write_json(MODEL_PATH, model)
    print(f"wrote {MODEL_PATH} ({os.path.getsize(MODEL_PATH) / 1024:.0f} kB)")
    # Prediction against measurement on the held-out scenes.
    import skyjax._plan as plan_module

    plan_module.load_model.cache_clear()
    rows = []
    for name, s in heldout_scenes():
        scene = skyjax.Scene(sun_elevation_deg_range=(s["elevation"],) * 2, viewer_altitude_m=s["altitude"],
                             aerosol_density_range=(s["aerosol"],) * 2, wavelengths_nm=s["wavelengths"], ground_albedo_max=s["albedo"])
        for cand, _, _ in CANDIDATES:
            measured = errors[cand]["heldout"][name]
            for m in ("median", "p95", "max"):
                predicted = plan_module.predicted_error(cand, scene, m)
                rows.append({"scene": name, "candidate": cand, "metric": m, "predicted": predicted, "measured": max(measured[m])})
    under = [r for r in rows if r["measured"] > r["predicted"]]
    ratio = [r["measured"] / r["predicted"] for r in rows if r["predicted"] > 0]
    write_json(HELDOUT_RESULTS_PATH, {
        "description": "Planner prediction (max over the bracketing grid scenes) against the measured error on held-out scenes.",
        "rows": rows,
        "underpredicted": len(under), "total": len(rows),
        "measured_over_predicted": {"median": float(np.median(ratio)), "max": float(np.max(ratio))},
    })
    print(f"held-out: {len(under)} of {len(rows)} predictions below the measured error; measured/predicted median "
          f"{np.median(ratio):.2f}, max {np.max(ratio):.2f}")
    for r in sorted(under, key=lambda r: -r["measured"] / r["predicted"])[:10]:
        print(f"  {r['scene']:28s} {r['candidate']:34s} {r['metric']:6s} predicted {r['predicted']:.3g} measured {r['measured']:.3g}")


def part_retime(cache):
    timing = json.load(open(os.path.join(cache, "timing.json")))
    model = json.load(open(MODEL_PATH))
    names = [name for name, _, _ in CANDIDATES]
    if [c["name"] for c in model["candidates"]] != names:
        raise SystemExit("--part retime: the model's candidates are not this script's; run --part errors and --part build")
    missing = [f"{name} | {n}" for name in names for n in TIMING_WAVELENGTH_COUNTS if f"{name} | {n}" not in timing]
    if missing or "reference | 3" not in timing:
        raise SystemExit(f"--part retime: {os.path.join(cache, 'timing.json')} lacks {missing[:3] or ['reference | 3']}; run --part timing")
    for candidate in model["candidates"]:
        times = [timing[f"{candidate['name']} | {n}"] for n in TIMING_WAVELENGTH_COUNTS]
        old = candidate["timing"]["steady_s"]
        candidate["timing"] = {"wavelength_counts": list(TIMING_WAVELENGTH_COUNTS),
                               "steady_s": [sig(t["steady_median_s"]) for t in times],
                               "compile_s": [sig(t["compile_s"]) for t in times]}
        print(f"{candidate['name']:60s} steady {old} -> {candidate['timing']['steady_s']} s")
    model["reference_timing_3_wavelengths"] = {k: sig(v) for k, v in timing["reference | 3"].items()}
    model["timing_environment"] = environment()
    write_json(MODEL_PATH, model)
    print(f"wrote {MODEL_PATH} (times replaced, errors kept)")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--part", choices=("errors", "timing", "build", "retime"), required=True)
    parser.add_argument("--cache", default=os.path.expanduser("~/.cache/skyjax/planner"))
    args = parser.parse_args()
    os.makedirs(args.cache, exist_ok=True)
    {"errors": part_errors, "timing": part_timing, "build": part_build, "retime": part_retime}[args.part](args.cache)


if __name__ == "__main__":
    main()
