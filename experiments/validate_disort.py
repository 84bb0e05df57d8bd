"""skyjax against the independent references in ../shared/reference/ (full grids).

- DISORT (plane-parallel, 100 km, Rayleigh and Rayleigh + aerosol, black ground, sun zenith
  0-75 deg, view zenith 0-85 deg, every 2 deg of azimuth): skyjax with a 1e10 m planet (the
  plane-parallel limit: at 85 deg a 1e9 m planet still differs by 7e-4), viewer on the ground,
  float64. Single scattering against DISORT's exact single-scattering quadrature; the isotropic
  multiple-scattering approximation against its all-orders radiance.
- The spherical Monte Carlo (sun at 10 deg, horizon views): its order-1 tally for single
  scattering (black ground); its order-2 tally for the second order (n_omega 6 to 128); its
  all-orders radiance, black ground and albedo 0.3, for the approximation and the exact orders.
- Exact orders 1..N against both all-orders references, and the sky's convergence with N.

Single scattering for the default configuration and a fine one. Writes
experiments/results/validate_disort.json and validate_disort.png (single scattering's relative
error against view zenith).

    python experiments/validate_disort.py [--reference ../shared/reference]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _bench import environment, write_json  # noqa: E402

import skyjax  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
# Single scattering: "default" at SkyConfig()'s resolution (40 shells, 64 x 128 table), "fine" finer.
SINGLE = skyjax.SkyConfig(scattering=skyjax.SingleScattering())
CONFIGS = {
    "default": SINGLE,
    "fine": SINGLE.replace(shell_count=300, transmittance_shape=(128, 256), transmittance_steps=256),
}


def _stats(rel):
    a = np.abs(rel)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


MC_FILE = ("montecarlo", "mc_b_rayleigh_mie_top6420km_h10m_sun+10.npz")


def _disort_case(reference, name, aerosol, **overrides):
    """A DISORT file, the matching plane-parallel atmosphere (planet 1e10 m) and its view grid."""
    d = np.load(os.path.join(reference, "disort", f"{name}.npz"))
    atm = skyjax.Atmosphere.bruneton2017(d["wavelength_nm"], bottom_radius_m=1e10, top_radius_m=1e10 + 1e5,
                                         aerosol_density=aerosol, **overrides)
    vz = np.deg2rad(d["view_zenith_deg"])[:, None]
    ra = np.deg2rad(d["rel_azimuth_deg"])[None, :]
    views = skyjax.direction(jnp.asarray(ra + 0 * vz), jnp.asarray(np.pi / 2 - vz + 0 * ra))
    return d, atm, views


def _mc_case(reference):
    """The Monte Carlo file, its sun direction and its view directions."""
    m = np.load(os.path.join(reference, *MC_FILE))
    sun = skyjax.sun_direction(0.0, float(m["sun_elevation_deg"]))
    views = skyjax.direction(jnp.deg2rad(m["view_rel_azimuth_deg"]), jnp.deg2rad(m["view_elevation_deg"]))
    return m, sun, views


def disort(reference, config):
    out = {}
    curves = {}
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        d, atm, views = _disort_case(reference, name, aerosol)
        for i, sz in enumerate(d["sun_zenith_deg"]):
            sun = skyjax.sun_direction(0.0, 90.0 - sz)
            L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=0.0))
            rel = L / d["radiance_ss"][:, i].transpose(1, 2, 0) - 1
            out[f"{name}_sun_zenith_{sz:g}"] = _stats(rel)
            curves[f"{name} sza {sz:g}"] = (d["view_zenith_deg"], np.abs(rel).max(axis=(1, 2)))
    return out, curves


def monte_carlo(reference, config):
    m, sun, views = _mc_case(reference)
    atm = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"])
    L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=float(m["viewer_altitude_m"])))
    rel = L / m["order1_a000"] - 1
    z = (L - m["order1_a000"]) / m["order1_a000_se"]
    horizon = m["view_elevation_deg"] <= 1.0
    return {**_stats(rel), "max_abs_z": float(np.abs(z).max()), "median_abs_z": float(np.median(np.abs(z))),
            "horizon_max": float(np.abs(rel[horizon]).max())}


def multiple(reference):
    """The isotropic multiple-scattering approximation against all-orders references."""
    config = skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple())
    out = {"config": config.to_dict()}
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        d, atm, views = _disort_case(reference, name, aerosol, ground_albedo=0.0)
        for i, sz in enumerate(d["sun_zenith_deg"]):
            sun = skyjax.sun_direction(0.0, 90.0 - sz)
            L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=0.0))
            single = np.asarray(skyjax.radiance(atm, sun, views, SINGLE, altitude_m=0.0))
            ref = d["radiance"][:, i].transpose(1, 2, 0)
            out[f"disort_{name}_sun_zenith_{sz:g}"] = {**_stats(L / ref - 1), "single_scattering_only": _stats(single / ref - 1)}
    m, sun, views = _mc_case(reference)
    for albedo, key in [(0.0, "a000"), (0.3, "a030")]:
        atm = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], ground_albedo=albedo)
        L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=float(m["viewer_altitude_m"])))
        out[f"montecarlo_{key}"] = _stats(L / m[f"radiance_{key}"] - 1)
    worst = max(v["max"] for k, v in out.items() if k.startswith("disort"))
    print(f"isotropic multiple scattering: DISORT worst max {worst:.3f}, worst median "
          f"{max(v['median'] for k, v in out.items() if k.startswith('disort')):.3f}; MC a000 {out['montecarlo_a000']}, "
          f"a030 {out['montecarlo_a030']}")
    return out


def second_order(reference):
    """The second order against the Monte Carlo's order-2 tally, for several n_omega and tables."""
    m, sun, views = _mc_case(reference)
    atm = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], ground_albedo=0.0)
    altitude = float(m["viewer_altitude_m"])
    first = np.asarray(skyjax.radiance(atm, sun, views, SINGLE, altitude_m=altitude))
    high = m["view_elevation_deg"] >= 10
    out = {}
    default_shape = skyjax.ExactOrders().table_shape
    cases = [("fibonacci", 6, default_shape), ("fibonacci", 15, default_shape), ("fibonacci", 36, default_shape),
             ("fibonacci", 64, default_shape), ("fibonacci", 64, (24, 64, 24, 16)), ("fibonacci", 128, default_shape),
             ("gauss", 18, default_shape), ("gauss", 32, default_shape), ("gauss", 72, default_shape),
             ("gauss", 128, default_shape), ("gauss", 72, (24, 64, 24, 16))]
    for direction_set, n, shape in cases:
        config = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2, n_omega=n, table_shape=shape,
                                                                direction_set=direction_set))
        both = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=altitude))
        rel = (both - first) / m["order2_a000"] - 1
        key = f"{direction_set}_n_omega_{n}_table_{'x'.join(map(str, shape))}"
        out[key] = {**_stats(rel), "above_10deg": _stats(rel[high])}
        print(f"second order {key}: median {out[key]['median']:.3f}, max {out[key]['max']:.3f}; above 10 deg: "
              f"median {out[key]['above_10deg']['median']:.3f}, max {out[key]['above_10deg']['max']:.3f}")
    return out


ORDER_CONFIGS = {
    "orders 5, n_omega 32": skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=5, n_omega=32)),
    "orders 6, n_omega 64": skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=6, n_omega=64)),
}


def orders_config(orders, n_omega):
    """Orders 1..``orders``: single scattering for 1, else exact orders with ``n_omega`` directions."""
    if orders == 1:
        return skyjax.SkyConfig(scattering=skyjax.SingleScattering())
    return skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=orders, n_omega=n_omega))


def exact_orders(reference):
    """Exact orders 1..N against DISORT's and the Monte Carlo's all-orders radiance, and the
    convergence of the sky with N for a clear and a hazy (8x aerosol) atmosphere.

    DISORT on every 5 deg of view zenith and 10 deg of azimuth (342 views per sun); the bound
    cases (sun zenith <= 60, view zenith <= 80) reported apart from all four suns and 0-85 deg."""
    out = {}
    for label, config in ORDER_CONFIGS.items():
        start = time.perf_counter()
        res = {"config": config.to_dict()}
        bound, every = [], []
        for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
            d, atm, views = _disort_case(reference, name, aerosol, ground_albedo=0.0)
            views = views[::5, ::5]
            vz = d["view_zenith_deg"][::5]
            for i, sz in enumerate(d["sun_zenith_deg"]):
                L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 90.0 - sz), views, config, altitude_m=0.0))
                rel = L / d["radiance"][:, i, ::5, ::5].transpose(1, 2, 0) - 1
                res[f"disort_{name}_sun_zenith_{sz:g}"] = _stats(rel)
                every.append(np.abs(rel).ravel())
                if sz <= 60:
                    bound.append(np.abs(rel[vz <= 80]).ravel())
        res["disort_bound_cases"] = _stats(np.concatenate(bound))
        res["disort_all_cases"] = _stats(np.concatenate(every))
        m, sun, views = _mc_case(reference)
        for albedo, key in [(0.0, "a000"), (0.3, "a030")]:
            atm = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], ground_albedo=albedo)
            L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=float(m["viewer_altitude_m"])))
            rel = L / m[f"radiance_{key}"] - 1
            above = m["view_elevation_deg"] >= 1
            res[f"montecarlo_{key}"] = {**_stats(rel), "above_1deg": _stats(rel[above])}
        out[label] = res
        print(f"exact {label}: DISORT bound cases {res['disort_bound_cases']}, all {res['disort_all_cases']}; "
              f"MC a000 {res['montecarlo_a000']}, a030 {res['montecarlo_a030']} ({time.perf_counter() - start:.0f} s)", flush=True)

    m, sun, views = _mc_case(reference)
    convergence = {}
    hazy = skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], aerosol_density=8.0, mie_scale_height_m=2_000.0, mie_g=0.75,
                                          ground_albedo=0.3)
    for name, atm in [("clear", skyjax.Atmosphere.bruneton2017(m["wavelengths_nm"], ground_albedo=0.3)),
                      ("hazy (8x aerosol)", hazy)]:
        skies = {n: np.asarray(skyjax.radiance(atm, sun, views, orders_config(n, 32), altitude_m=10.0))
                 for n in range(1, 9)}
        convergence[name] = {str(n): _stats(skies[n] / skies[8] - 1) for n in range(1, 8)}
        print(f"convergence {name}: median |L_N / L_8 - 1| = "
              + ", ".join(f"N={n}: {convergence[name][str(n)]['median']:.1e}" for n in range(1, 8)), flush=True)
    out["convergence_vs_orders_8 (MC views, sun 10 deg, albedo 0.3)"] = convergence
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default=os.path.join(HERE, "..", "..", "shared", "reference"))
    parser.add_argument("--only", nargs="+", choices=["second_order", "exact_orders"],
                        help="run only these sections and update them in the existing results file")
    args = parser.parse_args()
    if args.only:
        path = os.path.join(RESULTS, "validate_disort.json")
        with open(path) as f:
            payload = json.load(f)
        for section in args.only:
            payload[section] = {"second_order": second_order, "exact_orders": exact_orders}[section](args.reference)
            write_json(path, payload)
        return
    payload = {"environment": environment(), "configs": {}, "results": {}}
    curves_by_config = {}
    for label, config in CONFIGS.items():
        start = time.perf_counter()
        d, curves = disort(args.reference, config)
        mc = monte_carlo(args.reference, config)
        payload["configs"][label] = config.to_dict()
        payload["results"][label] = {"disort_single_scattering": d, "montecarlo_order1": mc}
        curves_by_config[label] = curves
        worst = max(v["max"] for v in d.values())
        print(f"{label:8s} DISORT ss: worst max {worst:.2e}, worst median {max(v['median'] for v in d.values()):.2e}; "
              f"MC order 1: median {mc['median']:.2e}, max {mc['max']:.2e}, max |z| {mc['max_abs_z']:.1f} "
              f"({time.perf_counter() - start:.0f} s)")
    payload["multiple_scattering"] = multiple(args.reference)
    payload["second_order"] = second_order(args.reference)
    payload["exact_orders"] = exact_orders(args.reference)
    write_json(os.path.join(RESULTS, "validate_disort.json"), payload)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot")
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, (label, curves) in zip(axes, curves_by_config.items()):
        for name, (x, y) in curves.items():
            ax.semilogy(x, np.maximum(y, 1e-7), label=name, lw=1)
        ax.set_title(f"{label} configuration")
        ax.set_xlabel("view zenith [deg]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("max |relative error| over azimuth, wavelength")
    axes[1].legend(fontsize=6, ncol=2)
    fig.suptitle("Single scattering against DISORT's exact quadrature (plane-parallel)")
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "validate_disort.png"), dpi=90)


if __name__ == "__main__":
    main()
