"""skyjax against DISORT (pydisort) on the same skies, in the same run: time and error.

The skies are the plane-parallel ones of ``../shared/reference/disort/`` (100 km, Rayleigh and
Rayleigh + aerosol, black ground; README.md there): sun zenith 0, 30 and 60 degrees, both
atmospheres, 3 wavelengths (680, 550, 440 nm), the reference's own view grid up to 80 degrees of
view zenith (81 view zeniths x 91 azimuths, 0..180 every 2 degrees: 7371 views) for both solvers.
One "sky" is one sun zenith, every view, 3 wavelengths.

- DISORT-N (N = 4, 8, 16, 32 streams; ``experiments/_disort.py``): every view in one call per
  wavelength (DISORT's user angles), layers per stream count from ``DISORT_LAYERS`` (few enough to
  be fast, enough that the error is the streams', as ``python experiments/_disort.py`` measures).
  Its "compile" is the set-up of the Disort objects.
- skyjax (float32, the default) for each ``(label, SkyConfig)`` of ``CONFIGS`` (``SkyConfig()``,
  the first, and the preset ``fast`` among them): the plane-parallel limit (planet radius 1e10 m,
  top 1e10 + 1e5 m), viewer at altitude 0, sun at azimuth 0, views
  ``direction(relative azimuth, 90 deg - view zenith)``. ``skyjax.radiance`` is diffuse only (the
  direct beam is ``sun_transmittance``, apart), as DISORT's intensities are. Its compile time is
  the first call's time less the steady median.

Timing is interleaved: each repeat runs every solver once on every sky, the solvers' order rotated
from repeat to repeat; a solver's sample is its mean time per sky in that repeat; min and median
over repeats. The machine is shared: ratios within one run hold, absolute times do not.
Errors: median / p95 / max of the relative error against the 96-stream DISORT reference over all
skies, views and wavelengths above. Also the gradient of ``sum(radiance)`` with respect to the
whole Atmosphere (``eqx.filter_grad``) for the DiscreteOrdinates configurations with a view grid, as a ratio to
their forward time (interleaved, one sky: sun zenith 30, Rayleigh + aerosol). And, for each skyjax
configuration, what DISORT's plane-parallel skies cannot show: its error against the spherical
Monte Carlo of ``../shared/reference/montecarlo/`` (sun at 10 degrees, viewer at 10 m, 57 views
from the horizon up, 3 wavelengths; black ground and albedo 0.3; its 1-sigma 0.1-0.3 %) and in
twilight (Rayleigh only, the sun 3 degrees below the horizon, the views from 1 degree up).

    python experiments/bench_vs_disort.py [--quick] [--candidates] [--repeats 5] [--out FILE] [--reference DIR]

``--quick``: 2 repeats, DISORT-32 left out, one gradient repeat instead of 2 (a smoke run).
``--candidates``: the configurations ``FAST_CANDIDATES`` measured for the ``fast`` preset in place
of ``CONFIGS`` (no gradients; default output ``bench_vs_disort_candidates.json``). Writes
experiments/results/bench_vs_disort.json (atomically) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import os
import statistics
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _bench import environment, write_json  # noqa: E402
from _disort import ATMOSPHERES, DisortSky, load_reference, relative_error_stats  # noqa: E402

import skyjax  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, "experiments", "results", "bench_vs_disort.json")
DEFAULT_REFERENCE = os.path.join(ROOT, "..", "shared", "reference")

FAST_PRESET = skyjax.SkyConfig.preset("fast")
CONFIGS = [
    ("DiscreteOrdinates()", skyjax.SkyConfig()),
    ("DiscreteOrdinates(streams=16)", skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=16))),
    # Catmull-Rom across the sun rows: the finer setting.
    ("DiscreteOrdinates(streams=16, sun_interpolation='cubic')",
     skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=16, sun_interpolation="cubic"))),
    ("DiscreteOrdinates(sun_interpolation='cubic')", skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(sun_interpolation="cubic"))),
    ("DiscreteOrdinates(single_on_grid=True)", skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(single_on_grid=True))),
    ("DiscreteOrdinates(view_grid=None)", skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(view_grid=None))),
    ("preset fast", FAST_PRESET),
    # The preset takes its grid's 416 rays in one chunk; here in 26 chunks of 16, as the other rows.
    ("preset fast, ray_batch=16", FAST_PRESET.replace(scattering=dataclasses.replace(FAST_PRESET.scattering, ray_batch=16))),
    ("DiscreteOrdinates(single_on_grid=True, ray_batch=2048)",
     skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(single_on_grid=True, ray_batch=2048))),
    ("IsotropicMultiple(), 10 shells", skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple(), shell_count=10)),
]
# The configurations tried for SkyConfig.preset("fast") (its docstring has what they reached), with
# SkyConfig() and the exact single scattering at the same resolution: the floor of their time.
_FAST = dict(shell_count=10, transmittance_shape=(32, 64))
FAST_CANDIDATES = [
    ("DiscreteOrdinates()", skyjax.SkyConfig()),
    ("streams 4, layers 16, sun rows 16, grid 16 x 13", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=4, layers=16, sun_rows=16, view_grid=(16, 13)), **_FAST)),
    ("streams 6, layers 16, sun rows 16, grid 16 x 13", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=6, layers=16, sun_rows=16, view_grid=(16, 13)), **_FAST)),
    ("streams 6, layers 16, sun rows 16, modes 4, grid 12 x 9", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=6, layers=16, sun_rows=16, modes=4, view_grid=(12, 9)), **_FAST)),
    ("streams 8, layers 16, sun rows 16, modes 4, grid 16 x 13", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=8, layers=16, sun_rows=16, modes=4, view_grid=(16, 13)), **_FAST)),
    ("streams 8, layers 16, sun rows 16, grid 16 x 13", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=8, layers=16, sun_rows=16, view_grid=(16, 13)), **_FAST)),
    ("streams 8, layers 16, sun rows 16, modes 4, grid 16 x 13, single on grid", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=8, layers=16, sun_rows=16, modes=4, view_grid=(16, 13), single_on_grid=True),
        **_FAST)),
    ("streams 8, layers 16, sun rows 16, modes 4, grid 24 x 19, single on grid", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=8, layers=16, sun_rows=16, modes=4, view_grid=(24, 19), single_on_grid=True),
        **_FAST)),
    ("streams 10, layers 16, sun rows 16, modes 4, grid 16 x 13, single on grid", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=10, layers=16, sun_rows=16, modes=4, view_grid=(16, 13), single_on_grid=True),
        **_FAST)),
    ("streams 10, layers 12, sun rows 12, modes 3, grid 16 x 13, single on grid", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=10, layers=12, sun_rows=12, modes=3, view_grid=(16, 13), single_on_grid=True),
        **_FAST)),
    ("streams 10, layers 12, sun rows 16, modes 2, grid 16 x 13, single on grid", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=10, layers=12, sun_rows=16, modes=2, view_grid=(16, 13), single_on_grid=True),
        **_FAST)),
    ("streams 10, layers 12, sun rows 16, modes 3, grid 16 x 13, single on grid (the former fast)", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=10, layers=12, sun_rows=16, modes=3, view_grid=(16, 13), single_on_grid=True),
        **_FAST)),
    ("streams 10, layers 12, sun rows 16, modes 3, grid 16 x 13, single on grid, 14 shells", skyjax.SkyConfig(
        scattering=skyjax.DiscreteOrdinates(streams=10, layers=12, sun_rows=16, modes=3, view_grid=(16, 13), single_on_grid=True),
        shell_count=14, transmittance_shape=(32, 64))),
    ("SingleScattering(), 10 shells", skyjax.SkyConfig(scattering=skyjax.SingleScattering(), **_FAST)),
    ("IsotropicMultiple(), 10 shells", skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple(), shell_count=10)),
]
# The candidates above have the quadratic map's sun rows alone, as when they were measured:
# DiscreteOrdinates' twilight share came later.
FAST_CANDIDATES = [(label, config.replace(scattering=dataclasses.replace(config.scattering, twilight_share=0.0)))
                   if label != "DiscreteOrdinates()" and isinstance(config.scattering, skyjax.DiscreteOrdinates) else (label, config)
                   for label, config in FAST_CANDIDATES]
# With the sun rows' twilight share (0.45) and more shells: what the twilight needs (the fast preset among them).
FAST_CANDIDATES[-2:-2] = [
    (f"streams 10, layers {layers}, sun rows {rows}, modes 3, grid 16 x 13, single on grid, twilight share 0.45, {shells} shells"
     + (" (preset fast)" if (layers, rows, shells) == (16, 24, 20) else ""), skyjax.SkyConfig(
         scattering=skyjax.DiscreteOrdinates(streams=10, layers=layers, sun_rows=rows, modes=3, view_grid=(16, 13), single_on_grid=True,
                                             twilight_share=0.45), shell_count=shells, transmittance_shape=(32, 64)))
    for layers, rows, shells in ((12, 16, 10), (12, 24, 40), (16, 24, 16), (16, 24, 20), (16, 24, 24), (16, 24, 32), (16, 24, 40),
                                 (16, 20, 40), (24, 24, 40), (32, 24, 40))]
assert dict(FAST_CANDIDATES)["streams 10, layers 16, sun rows 24, modes 3, grid 16 x 13, single on grid, twilight share 0.45, "
                             "20 shells (preset fast)"] == FAST_PRESET.replace(
    scattering=dataclasses.replace(FAST_PRESET.scattering, ray_batch=16))
MONTE_CARLO_FILE = ("montecarlo", "mc_b_rayleigh_mie_top6420km_h10m_sun+10.npz")
TWILIGHT_FILE = ("montecarlo", "mc_a_rayleigh_top6420km_h10m_sun-3.npz")  # Rayleigh only, sun 3 deg below the horizon
# DISORT's layers per stream count. `python experiments/_disort.py` (12, 25, 50, 100, 200 layers):
# with 4 and 8 streams the median error is unchanged to 4 digits from 12 layers on and the max within
# 0.4 % of its 200-layer value; with 16 streams the max is within 1.5 % at 12 layers, 0.2 % at 25;
# 32 streams reach the reference's own level (max 1.7e-5, 1.6e-5 at 200 layers) at 50 layers.
DISORT_LAYERS = {4: 16, 8: 16, 16: 25, 32: 50}
SUN_ZENITHS_DEG = (0.0, 30.0, 60.0)
MAX_VIEW_ZENITH_DEG = 80.0
GRADIENT_SKY = ("rayleigh_mie", 30.0)


class SkyjaxSolver:
    """A skyjax configuration on the benchmark's skies (one Atmosphere per reference file)."""

    def __init__(self, label, config, atmospheres, views):
        self.label, self.config, self.atmospheres, self.views = label, config, atmospheres, views
        self.first_call_s = None

    def __call__(self, name, sun_zenith_deg):
        sun = skyjax.sun_direction(0.0, 90.0 - sun_zenith_deg)
        t0 = time.perf_counter()
        out = jax.block_until_ready(skyjax.radiance(self.atmospheres[name], sun, self.views, self.config, altitude_m=0.0))
        if self.first_call_s is None:
            self.first_call_s = time.perf_counter() - t0
        return np.asarray(out).transpose(2, 0, 1)  # [wavelength, view zenith, azimuth]


class DisortSolver:
    """DISORT-N on the benchmark's skies (its Disort objects built once per atmosphere)."""

    def __init__(self, streams, view_zenith_deg, rel_azimuth_deg, wavelengths_nm):
        self.label = f"DISORT-{streams}"
        self.streams, self.layers = streams, DISORT_LAYERS[streams]
        self.skies = {name: DisortSky(view_zenith_deg, rel_azimuth_deg, wavelengths_nm, streams=streams, layers=self.layers,
                                      aerosol_density=aerosol) for name, aerosol in ATMOSPHERES.items()}
        self.setup_s = sum(sky.setup_s for sky in self.skies.values())
        self.nmom = self.skies["rayleigh"].nmom

    def __call__(self, name, sun_zenith_deg):
        return self.skies[name](sun_zenith_deg)


def _summary(samples):
    return {"steady_min_s": min(samples), "steady_median_s": statistics.median(samples), "samples_s": samples}


def gradient_timing(solver, repeats):
    """Forward and gradient (w.r.t. the whole Atmosphere) of ``sum(radiance)``, interleaved."""
    name, sza = GRADIENT_SKY
    atm, views, config = solver.atmospheres[name], solver.views, solver.config
    sun = skyjax.sun_direction(0.0, 90.0 - sza)

    def loss(atmosphere):
        return jnp.sum(skyjax.radiance(atmosphere, sun, views, config, altitude_m=0.0))

    # The caller's own jit holds the program, so it takes skyjax's compiler options (skyjax._xla).
    forward = eqx.filter_jit(loss, compiler_options=skyjax.compiler_options())
    grad = eqx.filter_jit(eqx.filter_grad(loss), compiler_options=skyjax.compiler_options())
    t0 = time.perf_counter()
    g = jax.block_until_ready(grad(atm))
    first = time.perf_counter() - t0
    jax.block_until_ready(forward(atm))
    leaves = [x for x in jax.tree_util.tree_leaves(g) if isinstance(x, jax.Array)]
    finite = all(bool(jnp.all(jnp.isfinite(x))) for x in leaves)
    fwd, bwd = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(forward(atm))
        fwd.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        jax.block_until_ready(grad(atm))
        bwd.append(time.perf_counter() - t0)
    out = {"sky": {"atmosphere": name, "sun_zenith_deg": sza}, "first_call_s": first, "finite": finite,
           "forward": _summary(fwd), "gradient": _summary(bwd)}
    out["ratio_median"] = out["gradient"]["steady_median_s"] / out["forward"]["steady_median_s"]
    out["ratio_min"] = out["gradient"]["steady_min_s"] / out["forward"]["steady_min_s"]
    return out


def montecarlo_errors(config, reference_dir):
    """Relative error statistics of ``config`` against the spherical Monte Carlo, black ground and
    albedo 0.3: keys ``a000``, ``a030`` (sun at 10 degrees, views from 1 degree up), ``a000_horizon``,
    ``a030_horizon`` (the same, views at elevation 0) and ``twilight_a000``, ``twilight_a030``
    (Rayleigh only, sun 3 degrees below the horizon, views from 1 degree up, as
    tests/test_ordinates.py)."""
    out = {}
    for prefix, parts, aerosol in (("", MONTE_CARLO_FILE, 1.0), ("twilight_", TWILIGHT_FILE, 0.0)):
        m = np.load(os.path.join(reference_dir, *parts))
        views = skyjax.direction(jnp.deg2rad(m["view_rel_azimuth_deg"]), jnp.deg2rad(m["view_elevation_deg"]))
        sun = skyjax.sun_direction(0.0, float(m["sun_elevation_deg"]))
        kept = m["view_elevation_deg"] >= 1.0
        for key, albedo in (("a000", 0.0), ("a030", 0.3)):
            atm = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], aerosol_density=aerosol, ground_albedo=albedo)
            L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=float(m["viewer_altitude_m"])))
            out[prefix + key] = relative_error_stats((L / m[f"radiance_{key}"] - 1.0)[kept])
            if not prefix:
                out[key + "_horizon"] = relative_error_stats((L / m[f"radiance_{key}"] - 1.0)[m["view_elevation_deg"] == 0.0])
    return out


def table(rows):
    lines = ["| solver | compile / set-up s | steady min / median s per sky | error median / p95 / max % | "
             "Monte Carlo median / p95 %, albedo 0 · 0.3 | twilight |", "|---|---|---|---|---|---|"]
    for r in rows:
        e = r["error"]
        mc = r.get("montecarlo")

        def stats(keys):
            return "" if mc is None else " · ".join(f"{100 * mc[k]['median']:.2g} / {100 * mc[k]['p95']:.2g}" for k in keys)

        lines.append(f"| {r['solver']} | {r['compile_s']:.2f} | {r['steady_min_s']:.3f} / {r['steady_median_s']:.3f} | "
                     f"{100 * e['median']:.3g} / {100 * e['p95']:.3g} / {100 * e['max']:.3g} | {stats(('a000', 'a030'))} | "
                     f"{stats(('twilight_a000', 'twilight_a030'))} |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 repeats, no DISORT-32, one gradient repeat")
    parser.add_argument("--candidates", action="store_true", help="the fast preset's candidate configurations, no gradients")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 5; --quick 2)")
    parser.add_argument("--out", default=None, help="default experiments/results/bench_vs_disort.json (--candidates: "
                                                    "bench_vs_disort_candidates.json)")
    parser.add_argument("--reference", default=DEFAULT_REFERENCE, help="folder holding disort/ (default ../shared/reference)")
    args = parser.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 5)
    if args.out is None:
        args.out = DEFAULT_OUT.replace(".json", "_candidates.json") if args.candidates else DEFAULT_OUT
    if repeats < 1:
        parser.error(f"--repeats must be >= 1, got {repeats}")
    if not os.path.isfile(os.path.join(args.reference, "disort", "rayleigh.npz")):
        parser.error(f"--reference: no disort/rayleigh.npz under {args.reference}")
    for parts in (MONTE_CARLO_FILE, TWILIGHT_FILE):
        if not os.path.isfile(os.path.join(args.reference, *parts)):
            parser.error(f"--reference: no {'/'.join(parts)} under {args.reference}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if os.path.exists(out_dir) and not os.access(out_dir, os.W_OK):
        parser.error(f"--out: folder {out_dir} is not writable")
    streams_list = (4, 8, 16) if args.quick else (4, 8, 16, 32)
    started = time.perf_counter()

    refs = {name: load_reference(args.reference, name) for name in ATMOSPHERES}
    d = refs["rayleigh"]
    vz_mask = d["view_zenith_deg"] <= MAX_VIEW_ZENITH_DEG
    vz, az, wl = d["view_zenith_deg"][vz_mask], d["rel_azimuth_deg"], d["wavelength_nm"]
    sza_index = {float(s): i for i, s in enumerate(d["sun_zenith_deg"])}
    reference = {(name, s): r["radiance"][:, sza_index[s], vz_mask] for name, r in refs.items() for s in SUN_ZENITHS_DEG}
    skies = [(name, s) for name in ATMOSPHERES for s in SUN_ZENITHS_DEG]

    atmospheres = {name: skyjax.Atmosphere.bruneton2017(wl, bottom_radius_m=1e10, top_radius_m=1e10 + 1e5, aerosol_density=aerosol,
                                                 ground_albedo=0.0) for name, aerosol in ATMOSPHERES.items()}
    vzr, azr = np.deg2rad(vz)[:, None], np.deg2rad(az)[None, :]
    views = skyjax.direction(jnp.asarray(azr + 0 * vzr), jnp.asarray(np.pi / 2 - vzr + 0 * azr))
    solvers = [DisortSolver(n, vz, az, wl) for n in streams_list]
    solvers += [SkyjaxSolver(label, config, atmospheres, views) for label, config in (FAST_CANDIDATES if args.candidates else CONFIGS)]

    # First calls (compile) and the errors, one solver at a time.
    errors, sun_pixel, montecarlo = {}, {}, {}
    for solver in solvers:
        t0 = time.perf_counter()
        rel = [solver(name, s) / reference[(name, s)] - 1.0 for name, s in skies]
        errors[solver.label] = relative_error_stats(np.concatenate([r.ravel() for r in rel]))
        # The view at the sun (sun zenith 30 and 60, azimuth 0): a solver counting the direct beam would be off by ~1e4.
        sun_pixel[solver.label] = max(float(np.abs(r[:, int(np.argmin(np.abs(vz - s))), 0]).max())
                                      for r, (_, s) in zip(rel, skies) if s > 0)
        e = errors[solver.label]
        print(f"{solver.label}: first pass {time.perf_counter() - t0:.1f} s; error median {100 * e['median']:.4f} % "
              f"p95 {100 * e['p95']:.4f} % max {100 * e['max']:.4f} %", flush=True)
        if isinstance(solver, SkyjaxSolver):
            mc = montecarlo[solver.label] = montecarlo_errors(solver.config, args.reference)
            print(f"{solver.label}: Monte Carlo median / p95 / max " + ", ".join(
                f"{k} {100 * v['median']:.2f} / {100 * v['p95']:.2f} / {100 * v['max']:.2f} %" for k, v in mc.items()), flush=True)

    samples = {s.label: [] for s in solvers}
    for rep in range(repeats):
        order = solvers[rep % len(solvers):] + solvers[:rep % len(solvers)]
        for solver in order:
            t0 = time.perf_counter()
            for name, s in skies:
                solver(name, s)
            samples[solver.label].append((time.perf_counter() - t0) / len(skies))
        print(f"repeat {rep + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.3f} s" for k, v in samples.items()), flush=True)

    rows = []
    for solver in solvers:
        row = {"solver": solver.label, **_summary(samples[solver.label]), "error": errors[solver.label],
               "sun_pixel_max_rel_error": sun_pixel[solver.label]}
        if isinstance(solver, DisortSolver):
            row.update(kind="disort", streams=solver.streams, layers=solver.layers, nmom=solver.nmom, compile_s=solver.setup_s)
        else:
            row.update(kind="skyjax", config=solver.config.to_dict(), first_call_s=solver.first_call_s,
                       compile_s=max(solver.first_call_s - row["steady_median_s"], 0.0), montecarlo=montecarlo[solver.label])
        rows.append(row)

    payload = {
        "description": "skyjax against DISORT (pydisort) on the plane-parallel reference skies, interleaved; "
                       "times per sky (one sun zenith, 81 x 91 views, 3 wavelengths), errors against the 96-stream reference",
        "environment": {**environment(), "pydisort": importlib.metadata.version("pydisort"), "torch": torch.__version__,
                        "torch_threads": torch.get_num_threads()},
        "skies": {"atmospheres": list(ATMOSPHERES), "sun_zenith_deg": list(SUN_ZENITHS_DEG), "wavelengths_nm": wl.tolist(),
                  "view_zenith_deg": [float(vz[0]), float(vz[-1]), len(vz)], "rel_azimuth_deg": [float(az[0]), float(az[-1]), len(az)]},
        "repeats": repeats,
        "quick": args.quick,
        "candidates": args.candidates,
        "disort_layers": {str(k): v for k, v in DISORT_LAYERS.items()},
        "rows": rows,
        "gradient": {},
        "runtime_s": time.perf_counter() - started,
    }
    write_json(args.out, payload)  # the timings kept even if the gradients are interrupted
    print()
    print(table(rows), flush=True)

    # Gradients of the discrete-ordinate rows with a view grid (through every one of the 7371 rays,
    # view_grid=None, reverse mode keeps each ray's samples: over 9 GB and 20 min of compiling here).
    for solver in solvers:
        method = solver.config.scattering if isinstance(solver, SkyjaxSolver) else None
        if isinstance(method, skyjax.DiscreteOrdinates) and method.view_grid is not None and not args.candidates:
            g = payload["gradient"][solver.label] = gradient_timing(solver, 1 if args.quick else 2)
            print(f"{solver.label}: gradient / forward {g['ratio_median']:.2f} (median; min {g['ratio_min']:.2f}), "
                  f"first gradient call {g['first_call_s']:.1f} s, finite {g['finite']}", flush=True)
            payload["runtime_s"] = time.perf_counter() - started
            write_json(args.out, payload)
    print(f"\nwrote {args.out} ({payload['runtime_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
