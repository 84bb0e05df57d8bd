"""skyjax.fit: parameters recovered from synthetic skies, degeneracies reported, failures said.

Synthetic data: the alien planet's sky rendered with known parameters, times an unknown exposure
per channel, with 1 % multiplicative Gaussian noise. Multiplicative noise is homoscedastic in
log radiance, so these fits use ``residual="log"`` (with linear residuals the bright aureole
pixels carry most of the noise and most of the weight). All fits of one setup share one
compilation (module-scoped data, same padded sizes), which keeps this file fast.
"""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
import skyjax._fit as _fit
from skyjax._fit import residual_function, solve_body

from conftest import alien_atmosphere
from helpers import views_from_zenith_azimuth

CONFIG = skyjax.SkyConfig(map_shape=(8, 16), shell_count=12, transmittance_shape=(32, 64), scattering=skyjax.SingleScattering())
SUN = skyjax.sun_direction(150.0, 20.0)
VIEWS = np.asarray(skyjax.equirectangular_directions(32, 16)[0])  # the whole sphere, 16 x 32
SKY = VIEWS[..., 2] > 0  # the upper half: what a camera on the ground sees of the sky
EXPOSURE = np.array([3.7, 2.1, 5.0])  # unknown to the fit
TRUTH = dict(aerosol_density=2.0, mie_scale_height_m=1500.0, rayleigh_scale_height_m=11_000.0)
START = dict(aerosol_density=3.0, mie_scale_height_m=1050.0, rayleigh_scale_height_m=16_500.0)  # x1.5, x0.7, x1.5
NAMES = ("aerosol_density", "mie_scale_height_m", "rayleigh_scale_height_m")


def synthetic(altitude_m, seed, atmosphere=None):
    atmosphere = atmosphere or alien_atmosphere(**TRUTH)
    clean = np.asarray(skyjax.radiance(atmosphere, SUN, VIEWS, CONFIG, altitude_m=altitude_m))
    noise = 1.0 + 0.01 * np.random.default_rng(seed).standard_normal(clean.shape)
    return clean * EXPOSURE * noise


def fit3(measured, altitude_m, mask=None, **start):
    return skyjax.fit(alien_atmosphere(**{**START, **start}), SUN, VIEWS, measured, CONFIG, parameters=NAMES,
                      mask=mask, altitude_m=altitude_m, residual="log", exposure="per_channel")


@pytest.fixture(scope="module")
def from_altitude():
    """A viewer at 1000 m sees the aerosol layer from inside: above and below the horizon."""
    return fit3(synthetic(1000.0, seed=0), 1000.0)


def test_recovers_parameters_and_exposure_from_altitude(from_altitude):
    r = from_altitude
    assert r.converged and r.message == "" and r.undetermined == {} and r.determined
    # Tolerances of the issue (2 % density, 5 % scale heights); the reported 1-sigma uncertainties
    # are 0.2 % and below, so these bounds are loose for 1 % noise on 1536 values.
    assert r.values["aerosol_density"] == pytest.approx(TRUTH["aerosol_density"], rel=0.02)
    assert r.values["mie_scale_height_m"] == pytest.approx(TRUTH["mie_scale_height_m"], rel=0.05)
    assert r.values["rayleigh_scale_height_m"] == pytest.approx(TRUTH["rayleigh_scale_height_m"], rel=0.05)
    np.testing.assert_allclose(r.exposure, EXPOSURE, rtol=0.02)
    # The uncertainty is honest: the truth lies within 4 sigma of every fitted value.
    for name in NAMES:
        assert abs(r.values[name] - TRUTH[name]) < 4 * r.uncertainty[name], name
    # The noise is 1 % in log radiance: the RMS residual says so (within 10 %).
    assert r.rms == pytest.approx(0.01, rel=0.1)
    assert not r.degenerate_pairs[:1] or "aerosol_density" not in r.degenerate_pairs[0][:2]
    assert 1 <= r.num_steps < 64 and np.isfinite(r.condition_number)
    assert r.residuals.shape == r.model.shape == VIEWS.shape[:2] + (3,)


# 15 s: slow. The default run keeps chunks of rays equal to the one call
# (test_chunked_model_with_a_view_grid_equals_the_one_call).
@pytest.mark.slow
def test_fit_in_chunks_of_rays_is_the_same_fit(from_altitude):
    # 512 valid rays in chunks of 100 (padded to 600), which bound the solver's memory: the rays
    # are independent, so only float32 rounding of the fused
    # programs may differ (the fit's own uncertainty is 0.2 % and above: 1e-4 is far below it).
    chunked = skyjax.fit(alien_atmosphere(**START), SUN, VIEWS, synthetic(1000.0, seed=0),
                         CONFIG.replace(ray_batch_size=100), parameters=NAMES, altitude_m=1000.0, residual="log",
                         exposure="per_channel")
    assert chunked.converged
    for name in NAMES:
        assert chunked.values[name] == pytest.approx(from_altitude.values[name], rel=1e-4), name
        assert chunked.uncertainty[name] == pytest.approx(from_altitude.uncertainty[name], rel=1e-3), name


# 13 s: slow. The default run keeps undetermined parameters flagged through the degenerate pair
# (test_density_and_scale_height_are_degenerate_from_the_ground).
@pytest.mark.slow
def test_a_parameter_without_effect_is_reported_undetermined_not_converged():
    # Without aerosol the aerosol's asymmetry changes no residual: its column of the Jacobian is
    # zero, and the fit must say that the data do not determine it (while the scale height is).
    clear = dict(TRUTH, aerosol_density=0.0)
    measured = synthetic(1000.0, seed=0, atmosphere=alien_atmosphere(**clear))
    r = skyjax.fit(alien_atmosphere(**dict(START, aerosol_density=0.0)), SUN, VIEWS, measured, CONFIG,
                   parameters=("rayleigh_scale_height_m", "mie_g"), altitude_m=1000.0, residual="log",
                   exposure="per_channel")
    assert set(r.undetermined) == {"mie_g"} and "singular" in r.undetermined["mie_g"]
    assert not r.determined and r.uncertainty["mie_g"] == np.inf
    table = r.table()
    assert "UNDETERMINED" in table and "undetermined: mie_g" in table
    assert r.to_dict()["undetermined"] == r.undetermined


def test_density_and_scale_height_are_degenerate_from_the_ground():
    # From the ground, the sky alone fixes the aerosol column (density x scale height) but hardly
    # how it is split: the fit must say so (a flagged pair, large uncertainties) and still cover
    # the truth with its uncertainty rather than wander off.
    measured = synthetic(10.0, seed=1)
    measured[~SKY] = np.nan  # masked values may hold anything: they never reach the solver
    r = fit3(measured, 10.0, mask=SKY)
    assert r.converged and np.all(r.residuals[~SKY] == 0)
    pairs = {(a, b): c for a, b, c in r.degenerate_pairs}
    assert pairs[("aerosol_density", "mie_scale_height_m")] < -0.95
    assert r.uncertainty["aerosol_density"] / r.values["aerosol_density"] > 0.03  # vs 0.2 % from 1000 m
    for name in NAMES:
        assert abs(r.values[name] - TRUTH[name]) < 4 * r.uncertainty[name], name
    column = r.values["aerosol_density"] * r.values["mie_scale_height_m"]
    assert column == pytest.approx(TRUTH["aerosol_density"] * TRUTH["mie_scale_height_m"], rel=0.02)
    # The column is reported as what is determined: the aerosol optical depth at every wavelength,
    # with a 1-sigma that covers the truth and is small, while the split is flagged.
    assert {"aerosol_density", "mie_scale_height_m"} <= set(r.undetermined)
    truth = np.asarray(skyjax.aerosol_optical_depth(alien_atmosphere(**TRUTH)))
    for key, value in zip(("450", "600", "750"), truth):
        assert abs(r.aod[key] - value) < 4 * r.aod_uncertainty[key] and r.aod_uncertainty[key] < 0.02 * value, key
        assert r.aod_uncertainty[key] / r.aod[key] < 0.5 * r.uncertainty["aerosol_density"] / r.values["aerosol_density"]
    assert "not determined alone" in r.table() and "aerosol optical depth 450 nm" in r.table()
    # The Rayleigh scale height trades off against the per-channel exposure (both set the
    # brightness per wavelength; only the horizon's shape tells them apart).
    assert any("rayleigh_scale_height_m" in (a, b) and b.startswith("exposure") for a, b in pairs)


def test_new_data_and_start_values_do_not_recompile(from_altitude):
    # from_altitude compiled this setup; new data, a new mask (352 samples above -30 deg) and new
    # start values of the same padded size (512 samples) must reuse it.
    def traces():
        return {"solve": eqx.debug.get_num_traces(solve_body), "residual": eqx.debug.get_num_traces(residual_function)}

    before = traces()
    r = fit3(synthetic(1000.0, seed=5), 1000.0, mask=VIEWS[..., 2] > -0.5, aerosol_density=1.3)
    fit3(synthetic(1000.0, seed=6), 1000.0, mie_scale_height_m=2000.0)
    assert traces() == before
    assert before["solve"] >= 1 and before["residual"] >= 1 and r.converged


def test_free_exposure_is_degenerate_with_air_density():
    # With the exposure of each channel free, a denser atmosphere (air and aerosol together) is
    # nearly a brighter exposure (the sky is optically thin away from the horizon): reported as
    # large correlations. (Air density alone against free exposures: -0.91 to -0.95 here.)
    truth = alien_atmosphere(**TRUTH)
    start = eqx.tree_at(lambda a: a.rayleigh_density, truth, 1.5)
    r = skyjax.fit(start, SUN, VIEWS, synthetic(10.0, seed=2, atmosphere=truth), CONFIG,
                   parameters=["rayleigh_density", "aerosol_density"], mask=SKY, residual="log",
                   exposure="per_channel", fit_exposure=True)
    assert r.converged
    correlations = [c for a, b, c in r.degenerate_pairs if a == "rayleigh_density" and b.startswith("exposure")]
    assert len(correlations) == 3 and all(c < -0.95 for c in correlations)
    assert r.condition_number > 1e3
    assert abs(r.values["rayleigh_density"] - 1.0) < 4 * r.uncertainty["rayleigh_density"]
    assert abs(r.values["aerosol_density"] - TRUTH["aerosol_density"]) < 4 * r.uncertainty["aerosol_density"]


def test_too_few_steps_is_reported_not_converged():
    measured = synthetic(10.0, seed=3)
    with pytest.warns(skyjax.FitWarning, match="did not converge"):
        r = skyjax.fit(alien_atmosphere(aerosol_density=4.0), SUN, VIEWS, measured / EXPOSURE, CONFIG,
                       parameters="aerosol_density", mask=SKY, exposure="none", max_steps=1, solver="dogleg")
    assert not r.converged and r.num_steps == 1 and "maximum number of steps" in r.message
    with pytest.raises(skyjax.FitError, match="did not converge"):
        skyjax.fit(alien_atmosphere(aerosol_density=4.0), SUN, VIEWS, measured / EXPOSURE, CONFIG,
                   parameters="aerosol_density", mask=SKY, exposure="none", max_steps=1, solver="dogleg",
                   on_failure="raise")


def _fit_args(**changes):
    args = dict(atmosphere=alien_atmosphere(), sun_direction=SUN, view_directions=VIEWS,
                measured=np.ones(VIEWS.shape[:2] + (3,)), config=CONFIG)
    args.update(changes)
    return args


@pytest.mark.parametrize(
    "changes, words",
    [
        (dict(parameters=["aerosol_densty"]), ["aerosol_densty", "mie_scale_height_m", "sun_azimuth_offset_deg"]),
        (dict(parameters="mie_g,mie_g"), ["distinct"]),
        (dict(measured=np.full(VIEWS.shape[:2] + (3,), np.nan)), ["non-finite", "mask"]),
        (dict(measured=-np.ones(VIEWS.shape[:2] + (3,)), residual="log"), ["positive"]),
        (dict(measured=np.ones(VIEWS.shape[:2] + (2,))), ["channel_matrix"]),
        (dict(mask=np.ones((3, 3), bool)), ["mask must have shape"]),
        (dict(atmosphere=alien_atmosphere(aerosol_density=0.0)), ["aerosol_density", "> 0"]),
        (dict(parameters="ground_albedo"), ["ground_albedo", "IsotropicMultiple"]),
        (dict(exposure="auto"), ["exposure", "per_channel"]),
        (dict(solver="newton"), ["solver", "dogleg"]),
        (dict(mask=np.zeros(VIEWS.shape[:2], bool)), ["valid values"]),
        (dict(sun_direction=[0.0, 0.0, 2.0]), ["sun_direction"]),
    ],
)
def test_bad_input_is_refused_by_name(changes, words):
    with pytest.raises(ValueError) as info:
        skyjax.fit(**_fit_args(**changes))
    for word in words:
        assert word in str(info.value)


# 32 s; the radiance's gradients against finite differences stay in the default run (test_gradients, test_ordinates): slow.
@pytest.mark.slow
def test_residual_jacobian_matches_finite_differences(x64):
    # The solver's forward-mode Jacobian of the residuals (through the isotropic multiple
    # scattering, the sun's direction and the closed-form exposure) against central differences
    # of step 1e-6 in float64, for every fittable parameter. Views at 5 to 80 deg elevation, away
    # from the ground-hit discontinuity; tolerance 1e-5 relative to the column's largest entry
    # (central-difference truncation ~ step^2, rounding ~ 1e-16 / 1e-6).
    config = skyjax.SkyConfig(shell_count=8, transmittance_shape=(16, 32),
                              scattering=skyjax.IsotropicMultiple(table_shape=(6, 6), directions=8, shells=6))
    # The two-term phase function, so that its second lobe and weight act on the sky.
    atmosphere = alien_atmosphere(mie_phase_function="two_term_henyey_greenstein", mie_g2=-0.3, mie_lobe_weight=0.8)
    views = np.asarray(skyjax.direction(np.deg2rad([0.0, 70.0, 140.0, 200.0, 300.0]), np.deg2rad([5.0, 20.0, 45.0, 80.0, 10.0])))
    measured = np.asarray(skyjax.radiance(eqx.tree_at(lambda a: a.aerosol_density, atmosphere, 1.3), SUN, views, config)) * 2.0
    starts = {"aerosol_density": 1.0, "mie_scale_height_m": 2000.0, "rayleigh_scale_height_m": 11000.0, "rayleigh_density": 1.0,
              "aod_550": float(skyjax.aerosol_optical_depth_at(atmosphere)), "mie_g": 0.6, "mie_g2": -0.3,
              "mie_lobe_weight": 0.8, "ground_albedo": 0.25, "angstrom_exponent": float(skyjax.aerosol_angstrom_exponent(atmosphere)),
              "single_scattering_albedo": 0.76, "sun_azimuth_offset_deg": 0.0, "sun_elevation_deg": 20.0}
    assert set(starts) == set(_fit.FIT_PARAMETERS)
    # Every parameter once; the aerosol's amount as a density, then as an optical depth (one at a time:
    # the optical depth sets the density to 1).
    for names in (tuple(n for n in _fit.FIT_PARAMETERS if n != "aod_550"), ("aod_550", "mie_scale_height_m")):
        setup = _fit.FitSetup(names=names, config=config, units="relative", exposure="per_channel", fit_exposure=False,
                              residual="log", huber_delta=None)
        data = _fit.FitData(atmosphere=atmosphere, starts=jnp.asarray([starts[n] for n in names]),
                            sun_azimuth_rad=jnp.asarray(np.deg2rad(150.0)),
                            sun_elevation_rad=jnp.asarray(np.deg2rad(20.0)), altitude_m=jnp.asarray(10.0),
                            views=jnp.asarray(views), measured=jnp.asarray(measured),
                            weights=jnp.ones_like(measured), channel_matrix=jnp.eye(3),
                            channel_scale=jnp.ones(3), log_floor=jnp.full(3, 1e-12),
                            log_exposure_start=jnp.zeros(3))

        @jax.jit
        def f(z):
            return _fit.residual_function(z, (setup, data))[0]

        z = jnp.asarray(np.random.default_rng(0).uniform(-0.2, 0.2, len(names)))
        jac = np.asarray(jax.jit(jax.jacfwd(f))(z))
        assert np.all(np.isfinite(jac))
        step = 1e-6
        for i, name in enumerate(names):
            e = np.zeros(len(names))
            e[i] = step
            fd = (np.asarray(f(z + e)) - np.asarray(f(z - e))) / (2 * step)
            assert np.abs(jac[:, i]).max() > 0, name
            np.testing.assert_allclose(jac[:, i], fd, atol=1e-5 * np.abs(fd).max(), err_msg=name)



def test_the_solvers_model_carries_its_own_jacobian():
    # The solver's model computes its Jacobian in one forward-mode pass (_linearised_model) and
    # gives it as its derivative: in the coordinates and, through the sky itself, in the data
    # (views moved) it equals the derivative of the plain model, and the final Jacobian built from
    # it (the exposure explicit) equals the one differentiated through the sky. Float32; the
    # tolerance 1e-4 is rounding of the differently fused programs.
    names = ("aerosol_density", "mie_scale_height_m", "mie_g", "sun_azimuth_offset_deg")
    atmosphere = alien_atmosphere(**TRUTH)
    views = jnp.asarray(VIEWS[SKY][::7])
    measured = jnp.asarray(np.asarray(skyjax.radiance(atmosphere, SUN, views, CONFIG)) * 1.7)
    setup = _fit.FitSetup(names=names, config=CONFIG, units="relative", exposure="per_channel", fit_exposure=False,
                          residual="log", huber_delta=None)
    data = _fit.FitData(atmosphere=atmosphere, starts=jnp.asarray([2.5, 1200.0, 0.7, 0.0]),
                        sun_azimuth_rad=jnp.asarray(np.deg2rad(150.0)), sun_elevation_rad=jnp.asarray(np.deg2rad(20.0)),
                        altitude_m=jnp.asarray(10.0), views=views, measured=measured, weights=jnp.ones_like(measured),
                        channel_matrix=jnp.eye(3), channel_scale=jnp.ones(3), log_floor=jnp.full(3, 1e-12),
                        log_exposure_start=jnp.zeros(3))
    x = jnp.asarray([0.1, -0.2, 0.05, 1.0])
    def plain(d, xx):
        return _fit._model(setup, d, xx)

    def carried(d, xx):
        return _fit._linearised_model(setup, d, xx)[0]

    dx = jnp.asarray(np.random.default_rng(1).normal(size=len(names)))
    d_views = eqx.tree_at(lambda d: d.views, jax.tree_util.tree_map(jnp.zeros_like, data), jnp.full_like(data.views, 0.01))

    @jax.jit
    def derivatives(data, x):
        in_x = [jax.jvp(lambda xx, f=f: f(data, xx), (x,), (dx,))[1] for f in (plain, carried)]
        in_both = [jax.jvp(f, (data, x), (d_views, dx))[1] for f in (plain, carried)]
        model, jacobian = _fit._model_and_jacobian(setup, data, x)
        log_k = _fit._optimal_log_exposure(setup, data, model)
        r, full = _fit._full_jacobian(setup, data, x, log_k, model, jacobian)

        def through_the_sky(z_full):
            return _fit._residuals(setup, data, _fit._model(setup, data, z_full[: len(names)]), z_full[len(names):])

        z_full = jnp.concatenate([x, log_k])
        return in_x, in_both, (r, through_the_sky(z_full)), (full, jax.jacfwd(through_the_sky)(z_full))

    in_x, in_both, (r, r_want), (full, want) = jax.tree_util.tree_map(np.asarray, derivatives(data, x))
    for want_dot, got_dot in (in_x, in_both):
        assert np.abs(want_dot).max() > 0
        np.testing.assert_allclose(got_dot, want_dot, rtol=1e-4, atol=1e-4 * np.abs(want_dot).max())
    assert np.abs(in_both[0] - in_x[0]).max() > 1e-3 * np.abs(in_x[0]).max()  # the views' part counts
    np.testing.assert_allclose(r, r_want, rtol=1e-5, atol=1e-6)
    assert full.shape == want.shape == (measured.size, len(names) + 3)
    np.testing.assert_allclose(np.asarray(full), want, rtol=1e-4, atol=1e-4 * np.abs(want).max())


def test_map_model_recovers_the_aerosol_from_traced_data():
    # Data traced ray by ray, the model interpolated from a sky map over the whole sphere
    # (model="map", 48 x 96 nodes; 24 x 48 biases the density by 4 %): the fit still recovers the
    # aerosol density within the 2 %, with the map's interpolation error (about 1 % near
    # the sun) in the residual.
    measured = synthetic(1000.0, seed=3)
    config = CONFIG.replace(map_shape=(48, 96), elevation_range_deg=(-90.0, 90.0))
    r = skyjax.fit(alien_atmosphere(**{**TRUTH, "aerosol_density": 3.0}), SUN, VIEWS, measured, config,
                   parameters=("aerosol_density",), altitude_m=1000.0, residual="log", model="map")
    assert r.converged
    assert r.values["aerosol_density"] == pytest.approx(TRUTH["aerosol_density"], rel=0.02)
    with pytest.raises(ValueError, match="model"):
        skyjax.fit(alien_atmosphere(**TRUTH), SUN, VIEWS, measured, config, model="pixels")


def test_chunked_model_with_a_view_grid_equals_the_one_call():
    # A fit computes its views in chunks; a method with a view grid (DiscreteOrdinates)
    # computes the grid's diffuse light once for all chunks. The chunked model equals the one call.
    from skyjax._fit import _chunked_radiance
    from skyjax._sky import sky_tables_pure, tables_radiance

    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8), shell_count=12)
    atm = skyjax.Atmosphere.earth(aod_550=0.1)
    views = jnp.asarray(views_from_zenith_azimuth(np.linspace(0.0, 89.0, 23), np.linspace(0.0, 330.0, 23)))
    sun = skyjax.sun_direction(40.0, 25.0)

    @jax.jit
    def both(atmosphere):
        tables = sky_tables_pure(atmosphere, config)
        return (_chunked_radiance(tables, sun, views, jnp.asarray(10.0), 5),
                tables_radiance(tables, sun, views, jnp.asarray(10.0)))

    chunked, whole = both(atm)
    np.testing.assert_allclose(np.asarray(chunked), np.asarray(whole), rtol=2e-6)


def test_a_fit_of_few_samples_traces_their_own_rays():
    # A view grid of 2 x 32 x 25 = 1600 rays costs more than the rays of 128 samples: the fit's
    # model traces the samples' own rays then (exact), and keeps the grid for more samples than
    # the grid has rays; the map model counts its sky map's cells (32 x 60 by default).
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(single_on_grid=True))
    few = _fit._model_config(config, 128, "rays")
    assert few.scattering.view_grid is None and not few.scattering.single_on_grid
    assert few.replace(scattering=config.scattering) == config  # nothing else changed
    assert _fit._model_config(config, 2048, "rays") == config
    assert _fit._model_config(config, 128, "map") == config
    small_map = config.replace(map_shape=(24, 48))
    assert _fit._model_config(small_map, 1_000_000, "map").scattering.view_grid is None
    isotropic = skyjax.SkyConfig(scattering=skyjax.IsotropicMultiple())
    assert _fit._model_config(isotropic, 128, "rays") == isotropic


def test_the_model_leaves_out_the_descending_slots_where_no_fitted_value_moves_the_shells(monkeypatch):
    # A fit computes the shells its rays cross on their way down from the start atmosphere and
    # the data's altitude (skyjax._sky.view_shell_bound), unless a fitted value moves the shells
    # (the scale height of exponential shells, the radii). The model with that bound equals the
    # model with every slot (float32 rounding of differently fused programs: 1e-5), for rays and
    # for the sky-map model, and the bound is 2 for a viewer at 10 m.
    seen = []
    real_solve = _fit._solve
    monkeypatch.setattr(_fit, "_solve", lambda setup, *args: seen.append(setup) or real_solve(setup, *args))
    measured = synthetic(10.0, seed=3)
    for names in (("aerosol_density",), ("aerosol_density", "rayleigh_scale_height_m")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", skyjax.FitWarning)  # two steps do not converge: only the setup is looked at
            skyjax.fit(alien_atmosphere(**START), SUN, VIEWS, measured, CONFIG, parameters=names, altitude_m=10.0,
                       residual="log", max_steps=2)
    assert seen[0].descending_shells == 2 and seen[1].descending_shells is None
    atmosphere = alien_atmosphere(**TRUTH)
    views = jnp.asarray(VIEWS.reshape(-1, 3)[::5])
    data = _fit.FitData(atmosphere=atmosphere, starts=jnp.asarray([2.0]), sun_azimuth_rad=jnp.asarray(np.deg2rad(150.0)),
                        sun_elevation_rad=jnp.asarray(np.deg2rad(20.0)), altitude_m=jnp.asarray(10.0), views=views,
                        measured=jnp.ones((views.shape[0], 3)), weights=jnp.ones((views.shape[0], 3)), channel_matrix=jnp.eye(3),
                        channel_scale=jnp.ones(3), log_floor=jnp.full(3, 1e-12), log_exposure_start=jnp.zeros(3))
    for model in ("rays", "map"):
        setups = [_fit.FitSetup(names=("aerosol_density",), config=CONFIG, units="relative", exposure="per_channel",
                                fit_exposure=False, residual="log", huber_delta=None, model=model, descending_shells=bound)
                  for bound in (None, 2)]
        every, bounded = (np.asarray(jax.jit(lambda d, s=s: _fit._model(s, d, jnp.asarray([0.1])))(data)) for s in setups)
        assert np.all(every > 0)
        np.testing.assert_allclose(bounded, every, rtol=1e-5)
