"""The planner: its choices meet the target on scenes the error model was not built from.

``tests/data/planner_heldout.json`` holds the float64 reference radiance
(``SkyConfig.preset("reference")``, validated against DISORT and Monte Carlo in test_orders and
the README) of five scenes off the model's grid: other sun elevations (-1 to 42 deg), aerosol
amounts (0.2 to 3), viewer altitudes (2 m to 3 km), ground albedos (0.1 to 0.3) and wavelengths
(400 to 720 nm, none on the grid but 440 and 680). The planner's configuration for each scene is
run here, in its dtype, and its error measured against that reference.
"""

import dataclasses
import itertools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._plan import bracket, load_model
from skyjax._sky import map_directions

HERE = os.path.dirname(__file__)


def heldout():
    with open(os.path.join(HERE, "data", "planner_heldout.json")) as f:
        return json.load(f)


def point_scene(s):
    return skyjax.Scene(sun_elevation_deg_range=(s["sun_elevation_deg"],) * 2, viewer_altitude_m=s["viewer_altitude_m"],
                        aerosol_density_range=(s["aerosol_density"],) * 2, wavelengths_nm=tuple(s["wavelengths_nm"]),
                        ground_albedo_max=s["ground_albedo"])


_PROGRAMS = {}


def measured_errors(config, dtype, scenes, ozone_du, map_shape):
    """Per scene: median, p95 and max over the views (worst wavelength) of |L / L_ref - 1|."""
    out = []
    with jax.enable_x64(dtype == "float64"):
        key = (config, dtype)
        if key not in _PROGRAMS:  # one compile per configuration across the cases
            _, _, views = map_directions(skyjax.SkyConfig(map_shape=tuple(map_shape)), jnp.dtype(dtype))
            _PROGRAMS[key] = jax.jit(lambda atm, sun, h: skyjax.radiance(atm, sun, views, config, altitude_m=h, units="absolute"))
        fn = _PROGRAMS[key]
        for s in scenes:
            atm = skyjax.Atmosphere.bruneton2017(tuple(s["wavelengths_nm"]), aerosol_density=s["aerosol_density"],
                                                 ozone_du=ozone_du, ground_albedo=s["ground_albedo"])
            L = fn(atm, jnp.asarray(skyjax.sun_direction(180.0, s["sun_elevation_deg"]), dtype),
                   jnp.asarray(s["viewer_altitude_m"], dtype))
            a = np.abs(np.asarray(L, dtype=np.float64) / np.asarray(s["radiance"]) - 1.0).reshape(-1, L.shape[-1])
            out.append({"median": np.median(a, axis=0).max(), "p95": np.percentile(a, 95, axis=0).max(), "max": a.max()})
    return out


# (metric, target): loose enough that every held-out scene gets a plan (the model's tightest
# bounds at the sunset scene, sun 1.5 deg: max 0.55, p95 0.30, median 0.13), tight enough that the
# scenes call for different configurations (an isotropic table, the fast preset, 16 streams).
# About 30 s each (the held-out scenes' configurations compile): slow; test_model_is_current and
# the planner's choice tests stay in the default run.
CASES = [pytest.param("max", 0.6, marks=pytest.mark.slow), pytest.param("p95", 0.4, marks=pytest.mark.slow),
         pytest.param("median", 0.15, marks=pytest.mark.slow)]


@pytest.mark.parametrize("metric,target", CASES)
def test_plan_meets_target_on_heldout_scenes(metric, target):
    data = heldout()
    by_choice = {}
    for s in data["scenes"]:
        p = skyjax.plan(target, point_scene(s), metric=metric)
        assert p.predicted_error <= target
        by_choice.setdefault((p.name, p.dtype), []).append(s)
    assert len(by_choice) >= 2  # the scenes call for different configurations
    for (name, dtype), scenes in by_choice.items():
        config = skyjax.candidate_config(name)
        for s, err in zip(scenes, measured_errors(config, dtype, scenes, data["ozone_du"], data["map_shape"])):
            assert err[metric] <= target, (s["name"], name, metric, err)


def test_plan_is_not_trivially_the_most_expensive():
    """At a loose target the plan is cheaper than at a tight one, and both meet their targets on
    the model (the planner discriminates)."""
    scene = skyjax.Scene(sun_elevation_deg_range=(20.0, 60.0), aerosol_density_range=(0.0, 1.0))
    loose, tight = skyjax.plan(0.3, scene), skyjax.plan(0.05, scene)
    assert loose.steady_s < tight.steady_s
    assert loose.name != tight.name


def random_scenes(n, seed=0):
    model = load_model()
    g = model["grid"]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        e = np.sort(rng.uniform(g["sun_elevation_deg"][0], g["sun_elevation_deg"][-1], 2))
        a = np.sort(rng.uniform(0.0, g["aerosol_density"][-1], 2) * rng.choice([0.0, 1.0], 2))
        wl = tuple(rng.uniform(g["wavelengths_nm"][0], g["wavelengths_nm"][-1], rng.integers(1, 6)))
        yield skyjax.Scene(sun_elevation_deg_range=tuple(e), aerosol_density_range=tuple(np.sort(a)),
                           viewer_altitude_m=float(rng.uniform(0.0, 10_000.0)), wavelengths_nm=wl,
                           ground_albedo_max=float(rng.uniform(0.0, 0.3)))


TARGETS = (0.003, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.5)


@pytest.mark.parametrize("metric,calls", [("median", None), ("p95", None), ("max", None), ("p95", 100)])
def test_tighter_target_never_cheaper(metric, calls):
    checked = 0
    for scene in random_scenes(40):
        last_cost = None
        for target in sorted(TARGETS, reverse=True):  # loosest first
            try:
                p = skyjax.plan(target, scene, metric=metric, calls=calls)
            except ValueError as e:
                assert "no measured configuration meets" in str(e)
                last_cost = np.inf  # once nothing meets a target, nothing meets a tighter one
                continue
            assert last_cost is not np.inf, "a tighter target was met after a looser one was not"
            cost = p.steady_s if calls is None else p.compile_s + calls * p.steady_s
            chosen = [o for o in p.options if o.name == p.name][0]
            assert chosen.cost_s == pytest.approx(cost)
            # The chosen option is the cheapest that meets the target.
            assert all(o.cost_s >= cost or not o.meets_target for o in p.options)
            if last_cost is not None:
                assert cost >= last_cost
            last_cost = cost
            checked += 1
    assert checked > 100


def test_wider_scene_never_predicts_less():
    """Widening any range of the scene can only add bracketing grid points."""
    for scene, name in itertools.product(random_scenes(15, seed=1), skyjax.planner_candidates()):
        e0 = skyjax.predicted_error(name, scene, "p95")
        low, high = scene.sun_elevation_deg_range
        wider = [dataclasses.replace(scene, sun_elevation_deg_range=(max(low - 5, -4.0), high)),
                 dataclasses.replace(scene, aerosol_density_range=(0.0, min(scene.aerosol_density_range[1] * 2, 8.0))),
                 dataclasses.replace(scene, wavelengths_nm=scene.wavelengths_nm + (380.0,))]
        for w in wider:
            assert skyjax.predicted_error(name, w, "p95") >= e0


def test_bracket():
    grid = [0.0, 1.0, 8.0]
    assert bracket(grid, 0.0, 0.0) == [0]
    assert bracket(grid, 0.5, 0.5) == [0, 1]
    assert bracket(grid, 1.0, 1.0) == [1]
    assert bracket(grid, 0.5, 2.0) == [0, 1, 2]
    assert bracket(grid, 8.0, 8.0) == [2]


def test_on_grid_prediction_is_the_measured_value():
    model = load_model()
    g = model["grid"]
    c = model["candidates"][3]
    scene = skyjax.Scene(sun_elevation_deg_range=(10.0, 10.0), aerosol_density_range=(1.0, 1.0), viewer_altitude_m=10.0,
                         wavelengths_nm=(440.0,), ground_albedo_max=0.3)
    i, j, k, w = (g["sun_elevation_deg"].index(10.0), g["aerosol_density"].index(1.0), g["viewer_altitude_m"].index(10.0),
                  g["wavelengths_nm"].index(440.0))
    assert skyjax.predicted_error(c["name"], scene, "max") == c["errors"]["max"][i][j][k][w]


def test_model_is_current():
    """Each candidate's configuration is still what the model measured (a changed default of
    SkyConfig makes the model stale: rerun experiments/planner_model.py)."""
    def as_json(config):
        return json.loads(json.dumps(config.to_dict()))

    # The model stores what was measured in the configuration dictionaries of its day: they must
    # read back as today's candidates and reference (SkyConfig.from_dict reads older layouts).

    for c in load_model()["candidates"]:
        assert skyjax.candidate_config(c["name"]) == skyjax.SkyConfig.from_dict(c["config"]), c["name"]
    # The model's errors are against the reference preset: a changed preset makes it stale too.
    assert skyjax.SkyConfig.preset("reference") == skyjax.SkyConfig.from_dict(load_model()["reference_config"])
    assert as_json(skyjax.SkyConfig.from_dict(as_json(skyjax.SkyConfig.preset("reference")))) == as_json(
        skyjax.SkyConfig.preset("reference"))


def test_times_grow_with_wavelengths():
    for name in skyjax.planner_candidates():
        steady = [skyjax.predicted_time(name, n)[0] for n in (1, 2, 3, 5, 8, 16, 40)]
        assert all(b >= a * 0.8 for a, b in zip(steady, steady[1:])), (name, steady)


@pytest.mark.parametrize("kwargs,match", [
    (dict(target=0.0), "target must be"),
    (dict(target=1.5), "target must be"),
    (dict(metric="mean"), "metric must be one of"),
    (dict(calls=0), "calls must be"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(-10.0, 30.0))), r"sun_elevation_deg_range must lie in \[-4, 90\]"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(0.0, 90.0), aerosol_density_range=(0.0, 20.0))),
     r"aerosol_density_range must lie in \[0, 8\]"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(0.0, 90.0), wavelengths_nm=(350.0, 550.0))),
     r"wavelengths_nm must lie in \[380, 800\]"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(0.0, 90.0), viewer_altitude_m=20_000.0)), "viewer_altitude_m must lie in"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(0.0, 90.0), ground_albedo_max=0.8)), "ground_albedo_max must be <= 0.3"),
    (dict(scene=skyjax.Scene(sun_elevation_deg_range=(0.0, 90.0), output="irradiance")), "output must be 'sky_image'"),
    (dict(target=1e-6), "no measured configuration meets"),
])
def test_bad_input_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        skyjax.plan(**kwargs)


def test_describe_plan_lists_every_candidate():
    p = skyjax.plan(0.3)
    text = skyjax.describe_plan(p)
    assert all(name in text for name in skyjax.planner_candidates())
    assert f"-> {p.name}".replace(" ", "") in text.replace(" ", "")


def test_cli_plan_prints_the_choice(capsys):
    from skyjax._cli import main

    assert main(["plan", "--target", "0.3", "--sun-elevation", "10:60", "--aerosol-density", "0:2",
                 "--wavelengths", "450,550,650"]) == 0
    out = capsys.readouterr().out
    scene = skyjax.Scene(sun_elevation_deg_range=(10.0, 60.0), aerosol_density_range=(0.0, 2.0), wavelengths_nm=(450.0, 550.0, 650.0))
    assert f"chosen: {skyjax.plan(0.3, scene).name}" in out
    assert "config: skyjax.SkyConfig(" in out


@pytest.mark.parametrize("argv,words", [
    (["plan", "--sun-elevation", "30:10"], "LOW <= HIGH"),
    (["plan", "--target", "2"], "--target must be in"),
    (["plan", "--metric", "mean"], "invalid choice"),
])
def test_cli_plan_bad_input_is_named(argv, words, capsys):
    from skyjax._cli import main

    with pytest.raises(SystemExit):
        main(argv)
    assert words in capsys.readouterr().err


def test_cli_plan_outside_the_model_exits_1(capsys):
    from skyjax._cli import main

    assert main(["plan", "--sun-elevation=-20:10"]) == 1
    assert "sun_elevation_deg_range must lie in" in capsys.readouterr().err
