"""The discrete-ordinate method (skyjax.DiscreteOrdinates): its functions against closed forms,
its fluxes and radiances against DISORT and the spherical Monte Carlo, conservation, delta-M,
gradients."""

import dataclasses
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax import _ordinates, _sky

from helpers import HARD_VIEWS, central_difference, finite_nonnegative, views_from_zenith_azimuth

DATA = os.path.join(os.path.dirname(__file__), "data")
DO = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates())


def _plane_parallel(aerosol, wavelengths_nm=(680.0, 550.0, 440.0), **overrides):
    params = dict(bottom_radius_m=1e10, top_radius_m=1e10 + 1e5, aerosol_density=aerosol, ground_albedo=0.0)
    return skyjax.Atmosphere.bruneton2017(list(wavelengths_nm), **(params | overrides))


def _sun_row_values(tables, table, atmosphere, mu_s):
    """A ``[N_sun, L]`` table of the method's ``tables`` at sun zenith cosines ``mu_s``."""
    return np.asarray(_ordinates.lookup_sun_rows(tables, table, atmosphere, jnp.asarray(mu_s)))


def test_legendre_functions_against_closed_forms():
    # m = 0: the Legendre polynomials; and the addition theorem
    # sum_m (2 - delta_m0) Lambda_l^m(a) Lambda_l^m(b) cos(m phi) = P_l(cos Theta).
    rng = np.random.default_rng(0)
    a, b, phi = rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0, np.pi, 50)
    degree = 12
    La = _ordinates.legendre_array(a, degree, reduced=False)
    Lb = _ordinates.legendre_array(b, degree, reduced=False)
    for k in range(degree + 1):
        np.testing.assert_allclose(La[:, 0, k], np.polynomial.legendre.legval(a, np.eye(degree + 1)[k]), atol=1e-12)
    cos_theta = a * b + np.sqrt((1 - a * a) * (1 - b * b)) * np.cos(phi)
    for k in range(degree + 1):
        m = np.arange(degree + 1)
        total = np.sum(np.where(m == 0, 1.0, 2.0) * La[:, :, k] * Lb[:, :, k] * np.cos(m * phi[:, None]), axis=1)
        np.testing.assert_allclose(total, np.polynomial.legendre.legval(cos_theta, np.eye(degree + 1)[k]), atol=1e-11)
    # The reduced functions times sin^m are the full ones.
    reduced = np.asarray(_ordinates.legendre_array(jnp.asarray(a), degree, reduced=True))
    sin_m = (1 - a * a)[:, None, None] ** (0.5 * np.arange(degree + 1)[None, :, None])
    np.testing.assert_allclose(reduced * sin_m, La, atol=1e-5)  # float32 recurrence to degree 12


def test_phase_moments_against_closed_forms(x64):
    # Henyey-Greenstein: chi_l = g^l exactly; Rayleigh: 1, 0, 1/10, then 0; with depolarisation
    # rho, chi_2 = (1 - rho) / (5 (2 + rho)) (Chandrasekhar's phase function).
    atm = skyjax.Atmosphere.bruneton2017(mie_g=0.8)
    chi = np.asarray(_ordinates.phase_moments(atm, ("rayleigh", "aerosol"), 20))
    np.testing.assert_allclose(chi[1], 0.8 ** np.arange(20), atol=1e-9)
    np.testing.assert_allclose(chi[0], [1.0, 0.0, 0.1] + [0.0] * 17, atol=1e-12)
    depolarised = skyjax.Atmosphere.earth()
    rho = float(depolarised.rayleigh_depolarization)
    assert rho > 0.02
    chi = np.asarray(_ordinates.phase_moments(depolarised, ("rayleigh",), 6))
    np.testing.assert_allclose(chi[0], [1.0, 0.0, (1 - rho) / (5 * (2 + rho)), 0.0, 0.0, 0.0], atol=1e-12)


def test_fluxes_against_disort(x64):
    # DISORT's planetary exitance (upward flux at the top) and ground irradiance (direct +
    # diffuse), plane-parallel, black ground: from the method's tables at 10 streams, across its
    # sun rows as the method reads them (lookup_sun_rows). Measured: within 0.02 % (exitance) and
    # 0.021 % (ground; linear across the rows, 0.14 %); a dropped mode-0 factor or a wrong beam
    # attenuation moves them by >= 2 %.
    d = np.load(os.path.join(DATA, "ordinates_reference.npz"))
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        atm = _plane_parallel(aerosol)
        tables = skyjax.sky_tables(atm, DO).method
        mu_s = np.cos(np.deg2rad(d["disort_sun_zenith_deg"][:3]))
        up = _sun_row_values(tables, tables.top_exitance, atm, mu_s).T  # [L, sun]
        ground = _sun_row_values(tables, tables.ground_irradiance, atm, mu_s).T
        np.testing.assert_allclose(up, d[f"{name}_flux_up_toa"][:, :3], rtol=1e-3)
        reference = d[f"{name}_flux_direct_ground"][:, :3] + d[f"{name}_flux_diffuse_down_ground"][:, :3]
        np.testing.assert_allclose(ground, reference, rtol=5e-4)


def test_elimination_without_pivoting_against_lapack(x64):
    # Diagonally dominant and M-matrices (the sweep's kinds) and a block of right-hand sides,
    # against NumPy's pivoted LAPACK solve: equal to rounding (1e-12 allowed); a skipped row
    # update or a row normalised twice is off by O(1).
    rng = np.random.default_rng(3)
    N = rng.uniform(0.0, 1.0, (2, 3, 10, 10))
    N = 0.97 * N / N.sum(axis=-1, keepdims=True)  # row sums 0.97: spectral radius < 1
    signs = np.where(rng.uniform(size=N.shape) < 0.3, -1.0, 1.0)  # a higher mode's signed entries
    A = np.eye(10) - N * signs
    b = rng.normal(size=(2, 3, 10, 6))
    x = np.asarray(_ordinates.solve_without_pivoting(jnp.asarray(A), jnp.asarray(b)))
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=0, atol=1e-12)
    # The elimination's steps kept and replayed on other right sides (the adjoint sweep's solve),
    # and that replay transposed by JAX: A^-T.
    _, factors = _ordinates.eliminate_without_pivoting(jnp.asarray(A), jnp.asarray(b))
    c = rng.normal(size=(2, 3, 10, 2))
    np.testing.assert_allclose(np.asarray(_ordinates.solve_factored(factors, jnp.asarray(c))), np.linalg.solve(A, c), rtol=0, atol=1e-12)
    (transposed,) = jax.linear_transpose(lambda v: _ordinates.solve_factored(factors, v), jnp.asarray(c))(jnp.asarray(c))
    np.testing.assert_allclose(np.asarray(transposed), np.linalg.solve(np.swapaxes(A, -1, -2), c), rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", ["white_ground", "thick_haze", pytest.param("thick_haze_32_streams", marks=pytest.mark.slow)])
def test_sweep_without_pivoting_equals_lapack_on_its_own_systems(x64, case, monkeypatch):
    # The adding sweep's own systems in the hardest cases for elimination without pivoting: no
    # absorption over a white ground (every pivot's margin is the light that leaves at the top)
    # and an aerosol optical depth of 10.7 (thick layers, a strong forward peak, the higher modes'
    # signed matrices; at 32 streams behind `slow`: 74 s). The tables equal those of the pivoted
    # LAPACK solve to 1e-12 of their largest value (measured <= 2.4e-15); growth of an unpivoted
    # elimination would show orders of magnitude more, and a skipped elimination step is off by O(1).
    if case == "white_ground":
        atm = _plane_parallel(1.0, mie_extinction=3.996e-6, mie_scattering=3.996e-6, ground_albedo=1.0)
        config = DO.without("ozone")
    else:
        atm = _plane_parallel(2000.0, ground_albedo=0.3)
        config = DO if case == "thick_haze" else skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=32))

    def tables():  # a new function each time: traced afresh, with the solve in place now
        return jax.jit(lambda a: _sky.sky_tables_pure(a, config))(atm).method

    ours = tables()
    monkeypatch.setattr(_ordinates, "solve_without_pivoting", jnp.linalg.solve)
    lapack = tables()
    for name in ("intensity_moments", "ground_irradiance", "top_exitance"):
        a, b = np.asarray(getattr(ours, name)), np.asarray(getattr(lapack, name))
        assert np.all(np.isfinite(a)), name
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)), err_msg=name)


def test_table_derivatives_forward_against_finite_differences_and_reverse_against_forward(x64):
    # The tables' derivatives come from the implicit function theorem (custom_linear_solve): in
    # forward mode the sweep solves for each tangent, in reverse mode its adjoint (the transposed
    # sweep) runs once. A direction through five fields at once (aerosol, both scale heights, g,
    # the ground albedo, over a bright ground at a low sun): the forward derivative against a
    # central difference (rtol 1e-6: the difference's truncation at this step is ~1e-8), and the
    # reverse one against the forward one by the dot-product test <w, J v> = <J^T w, v> (1e-12:
    # rounding; a wrong transposition of any step of the sweep is off by O(1)).
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=6, layers=8, sun_rows=8), shell_count=12)
    base = skyjax.Atmosphere.earth(ground_albedo=0.6)
    names = ("aerosol_density", "mie_scale_height_m", "rayleigh_scale_height_m", "mie_g", "ground_albedo")
    p0 = jnp.asarray([1.0, 1200.0, 8000.0, 0.75, 0.6])
    scale = jnp.asarray([1.0, 1000.0, 1000.0, 0.1, 0.1])

    def tables(p):
        atm = base
        for name, value in zip(names, p):
            atm = eqx.tree_at(lambda a, name=name: getattr(a, name), atm, value * jnp.ones_like(getattr(base, name)))
        t = _sky.sky_tables_pure(atm, config).method
        return jnp.concatenate([t.intensity_moments.ravel(), t.ground_irradiance.ravel(), t.top_exitance.ravel()])

    v = jnp.asarray([0.3, -0.5, 0.2, 0.4, -0.6]) * scale
    y, jv = jax.jvp(tables, (p0,), (v,))
    step = 1e-4
    fd = (tables(p0 + step * v) - tables(p0 - step * v)) / (2.0 * step)
    np.testing.assert_allclose(jv, fd, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(fd))))
    w = jax.random.normal(jax.random.PRNGKey(0), y.shape, y.dtype)
    (jtw,) = jax.vjp(tables, p0)[1](w)
    np.testing.assert_allclose(float(jnp.dot(jtw, v)), float(jnp.dot(w, jv)), rtol=1e-12)


def test_energy_is_conserved_over_a_white_ground(x64):
    # No absorption anywhere (aerosol albedo 1, no ozone) over a white Lambertian ground in the
    # plane-parallel limit: every photon leaves at the top, so the exitance equals the incident
    # flux mu_s. The beam's attenuation (transmittance table) and the layers' optical depths are
    # two quadratures of the same columns: measured 1e-4 with a high sun, 1e-3 at 6 deg and 440 nm
    # (the slant beam's), hence the tolerance; a lost order or a wrong ground term is >= 1e-2.
    atm = _plane_parallel(1.0, mie_extinction=3.996e-6, mie_scattering=3.996e-6, ground_albedo=1.0)
    # Checked at the table's own sun rows above 5 deg (between rows the interpolation adds its own
    # error, ~1e-3 at mu_s = 0.3).
    tables = skyjax.sky_tables(atm, DO.without("ozone")).method
    mu_s = np.sin(np.asarray(_ordinates.sun_row_elevations(atm, tables.top_exitance.shape[0], tables.twilight_share)))
    lit = mu_s > np.sin(np.deg2rad(5.0))
    exitance = np.asarray(tables.top_exitance)[lit]
    np.testing.assert_allclose(exitance, mu_s[lit, None] * np.ones((1, 3)), rtol=1.5e-3)


@pytest.mark.parametrize("streams, interpolation, median_bound, max_bound",
                         [(10, "linear", 0.003, 0.015), pytest.param(16, "cubic", 3e-4, 7e-4, marks=pytest.mark.slow)])
def test_radiance_against_disort(x64, streams, interpolation, median_bound, max_bound):
    # DISORT's all-orders radiance (96 streams), plane-parallel, black ground, on a subset of its
    # grid (view zenith 0-80, sun zenith 0-60). Measured on the full grid: 10 streams median
    # 0.063 %, max 0.77 %; 16 streams median 0.014 %, max 0.13 % with the sun rows' twilight
    # share (0.074 % without it), 0.056 % on this subset with the cubic across the rows (where the
    # single scattering's own quadrature, 0.05 %, takes over). The bounds are DISORT-8's accuracy
    # and a little above DISORT-16's (0.052 %).
    method = skyjax.DiscreteOrdinates(streams=streams, sun_interpolation=interpolation)
    errors = _disort_subset_errors(skyjax.SkyConfig(scattering=method))
    assert np.median(errors) < median_bound and errors.max() < max_bound, (np.median(errors), errors.max())


def test_cubic_across_the_sun_rows_is_the_linear_at_the_rows():
    # Catmull-Rom weights are (0, 1, 0, 0) at a row: the two interpolations give the same source
    # there and differ between rows (where the field curves with the sun's elevation).
    atm = skyjax.Atmosphere.earth()
    linear = skyjax.sky_tables(atm, skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8))).method
    tables = {"linear": linear, "cubic": dataclasses.replace(linear, sun_interpolation="cubic")}
    rows = np.asarray(_ordinates.sun_row_elevations(atm, 8, linear.twilight_share))
    between = 0.5 * (rows[2:6] + rows[3:7])
    h, mu_v, nu = (jnp.full(4, x) for x in (1500.0, 0.3, 0.2))
    source = eqx.filter_jit(lambda t, a, mu_s: _ordinates.diffuse_source(t, a, h, mu_v, mu_s, nu, streams=4, layers=8, modes=4))

    def at(kind, elevations):
        return np.asarray(source(tables[kind], atm, jnp.sin(jnp.asarray(elevations))))

    np.testing.assert_allclose(at("cubic", rows[2:6]), at("linear", rows[2:6]), rtol=1e-5)
    assert np.max(np.abs(at("cubic", between) / at("linear", between) - 1)) > 1e-3


def _disort_subset_errors(config):
    """|relative error| of ``config`` against DISORT's 96-stream skies on the subset in tests/data
    (plane-parallel, black ground; both atmospheres, every sun zenith, view and wavelength)."""
    d = np.load(os.path.join(DATA, "multiple_scattering_reference.npz"))
    views = views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])
    errors = []
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        atm = _plane_parallel(aerosol)
        for i, sun_zenith in enumerate(d["sun_zenith_deg"]):
            L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 90.0 - sun_zenith), views, config, altitude_m=0.0))
            errors.append(L / d[f"{name}_radiance"][:, i].transpose(1, 2, 0) - 1)
    return np.abs(np.array(errors))


def test_hazy_sky_against_disort_needs_the_forward_peak_light():
    # DISORT (48 streams) on a sky of 8x the aerosol (optical depth 0.043 at 550 nm, Angstrom
    # exponent 1.3; tests/data/README.md), sun zenith 30 and 60 deg, float32, 10 streams.
    # Measured: median 0.064 / 0.063 %, max 0.60 / 0.69 %. Without the light delta-M counts as
    # unscattered in the single scattering (ScatteringMethod.single_segments, the TMS
    # correction) the sky is uniformly 0.5 % too dark: median 0.45 / 0.52 %, max 1.8 / 1.9 %.
    d = np.load(os.path.join(DATA, "disort_haze_reference.npz"))
    atm = skyjax.with_aerosol(_plane_parallel(1.0, wavelengths_nm=d["wavelength_nm"]), aod_550=8 * 4.44e-6 * 1200.0,
                              angstrom_exponent=1.3)
    views = views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])
    for i, sun_zenith in enumerate(d["sun_zenith_deg"]):
        L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 90.0 - sun_zenith), views, DO, altitude_m=0.0))
        errors = np.abs(L / np.moveaxis(d["radiance"][:, i], 0, -1) - 1)
        assert np.median(errors) < 0.002 and errors.max() < 0.012, (sun_zenith, np.median(errors), errors.max())


# 13 s; test_atmosphere checks SkyConfig() is DiscreteOrdinates() and the Monte Carlo test its light: slow.
@pytest.mark.slow
def test_the_default_configuration_computes_every_order():
    # SkyConfig() (and preset "default") is the discrete-ordinate method, not single scattering:
    # its sky's multiply scattered fraction, 1 - single / total, is the Monte Carlo's (1 - order 1
    # tally / all orders; sun at 10 deg, black ground, the 57 views x 3 wavelengths), which runs
    # from 0.03 (toward the sun) to 0.54 (median 0.20). Measured from 1 deg elevation up: within
    # 0.0037 (median) and 0.0088 (max) of it (0.0175 at the horizon itself, where the forward
    # peak's light overshoots, docs/accuracy.md); a single-scattering default has 0 and fails by
    # 0.03 to 0.54.
    assert skyjax.SkyConfig() == skyjax.SkyConfig.preset("default") == DO
    d = np.load(os.path.join(DATA, "multiple_scattering_reference.npz"))
    order1 = np.load(os.path.join(DATA, "single_scattering_reference.npz"))["mc_order1"]
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=0.0)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, 10.0)
    total = np.asarray(skyjax.radiance(atm, sun, views, altitude_m=10.0))  # the default configuration
    single = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig.preset("single"), altitude_m=10.0))
    fraction, reference = 1.0 - single / total, 1.0 - order1 / d["mc_radiance_a000"]
    above = d["mc_view_elevation_deg"] >= 1.0
    assert np.abs(fraction - reference)[above].max() < 0.015, np.abs(fraction - reference)[above].max()


@pytest.mark.parametrize("albedo, key", [(0.0, "a000"), (0.3, "a030")])
def test_radiance_against_spherical_monte_carlo(albedo, key):
    # Sun at 10 deg, spherical planet, views from the horizon up, float32. Measured: median
    # 0.52 % / 0.65 %, p95 1.35 % / 1.36 %, max 2.4 % / 2.2 % (MC 1-sigma 0.1-0.3 %); the largest
    # at the horizon itself (+1.0 to +2.4 %, 0.3-1.4 % at 1 deg), where the forward peak's light
    # along the view (ScatteringMethod.single_segments) assumes the neighbouring directions as
    # bright as the view's while half of them end at the dark ground; without that light the
    # median was 0.28 % / 0.40 %, but DISORT's hazy sky 0.5 % too dark everywhere.
    d = np.load(os.path.join(DATA, "multiple_scattering_reference.npz"))
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=albedo)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, DO, altitude_m=10.0))
    errors = np.abs(L / d[f"mc_radiance_{key}"] - 1)
    assert np.median(errors) < 0.01 and np.percentile(errors, 95) < 0.03, (np.median(errors), np.percentile(errors, 95))


def test_fast_preset_against_disort():
    # The "fast" preset, float32, reaches DISORT-8's accuracy (median 0.32 %, max 1.53 % on the
    # full grid) on DISORT's all-orders skies (96 streams, plane-parallel, black ground; the
    # subset of test_radiance_against_disort). Measured on the full grid: median 0.13 %, max 0.91 %
    # (this subset 0.13 / 0.88 %); with 12 layers, 16 sun rows and 10 shells 0.21 / 1.32 %, with
    # 8 streams, 16 layers and 4 modes 0.36 / 1.48 %. The bounds are DISORT-8's accuracy.
    errors = _disort_subset_errors(skyjax.SkyConfig.preset("fast"))
    assert np.median(errors) < 0.003 and errors.max() < 0.015, (np.median(errors), errors.max())


def test_fast_preset_against_spherical_monte_carlo():
    # The "fast" preset's target (issue of the presets: median <= 2 %, p95 <= 5 % at DISORT-8's
    # time), sun at 10 deg, views from 1 deg up, black ground and albedo 0.3. Measured: median
    # 0.35 / 0.73 %, p95 0.89 / 1.26 %, max 1.45 / 1.80 % (10 streams, 3 modes, 16 layers, 24 sun
    # rows, 20 shells, the single scattering's geometry from the 16 x 13 view grid; with 12
    # layers, 16 rows and 10 shells p95 2.4 / 2.3 %); the bounds are the target.
    d = np.load(os.path.join(DATA, "multiple_scattering_reference.npz"))
    above = d["mc_view_elevation_deg"] >= 1.0
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    for albedo, key in [(0.0, "a000"), (0.3, "a030")]:
        atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"], ground_albedo=albedo)
        L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 10.0), views, skyjax.SkyConfig.preset("fast"), altitude_m=10.0))
        errors = np.abs(L / d[f"mc_radiance_{key}"] - 1)[above]
        assert np.median(errors) < 0.02 and np.percentile(errors, 95) < 0.05, (key, np.median(errors), np.percentile(errors, 95))


def _twilight_errors(config, albedo, key):
    """|relative error| of ``config`` against the Monte Carlo's twilight (sun 3 deg below the
    horizon, Rayleigh, viewer at 10 m) at its views from 1 deg up."""
    d = np.load(os.path.join(DATA, "ordinates_reference.npz"))
    atm = skyjax.Atmosphere.bruneton2017([680.0, 550.0, 440.0], aerosol_density=0.0, ground_albedo=albedo)
    views = skyjax.direction(jnp.deg2rad(d["twilight_view_rel_azimuth_deg"]), jnp.deg2rad(d["twilight_view_elevation_deg"]))
    sun = skyjax.sun_direction(0.0, float(d["twilight_sun_elevation_deg"]))
    L = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=10.0))
    return np.abs(L / d[f"twilight_radiance_{key}"] - 1)[d["twilight_view_elevation_deg"] >= 1.0]


@pytest.mark.parametrize("albedo, key", [(0.0, "a000"), (0.3, "a030")])
def test_twilight_against_spherical_monte_carlo(albedo, key):
    # The sun 3 deg below the horizon, Rayleigh only: the viewer in the planet's shadow, a quarter
    # to all of the light multiply scattered. Measured: median 0.46 / 0.42 %, p95 4.7 / 3.6 %; the
    # worst views look away from the sun at the horizon (4-10 % too dark: their light comes
    # sideways from sunlit air the column approximation does not see). The field between two sun
    # rows falls about exponentially with the sun's depression: without the rows' twilight share
    # (twilight_share=0, the quadratic map alone) the p95 was 6.0 / 4.8 %, with 64 such rows 4.7 /
    # 3.6 %. Before the level and sun-row placement of the method's tables was fitted to twilight,
    # the multiply scattered light was 35 % too bright at 440 nm (median 4.8 %, p95 33 %).
    errors = _twilight_errors(DO, albedo, key)
    assert np.median(errors) < 0.01 and np.percentile(errors, 95) < 0.05, (np.median(errors), np.percentile(errors, 95))


@pytest.mark.parametrize("albedo, key", [(0.0, "a000"), (0.3, "a030")])
def test_fast_preset_in_twilight(albedo, key):
    # The same twilight for the "fast" preset; the bounds are the method's twilight target (median
    # <= 2 %, p95 <= 5 %). Measured: median 0.83 / 0.81 %, p95 3.8 / 3.6 %. Its 20 shells set the
    # median (10 shells: 6.1 %, the sunlit air high up is where the quadratic shells are few) and its
    # 16 layers with the sun rows' twilight share the p95 (12 layers: 7.0 %, 32 layers: 5.9 %, with
    # 40 shells: the blue too bright with few layers and too dark with many, docs/accuracy.md).
    errors = _twilight_errors(skyjax.SkyConfig.preset("fast"), albedo, key)
    assert np.median(errors) < 0.02 and np.percentile(errors, 95) < 0.05, (np.median(errors), np.percentile(errors, 95))


# 25 s (two float64 programs of the default method): slow. The default run keeps delta-M's effect
# on the hazy sky against DISORT (test_hazy_sky_against_disort_needs_the_forward_peak_light).
@pytest.mark.slow
def test_delta_m_limits(x64):
    # g = 0: nothing to truncate, so delta-M changes nothing. g = 0.8: the truncation moves only
    # the multiply scattered light; next to the sun the (exact) single scattering dominates and
    # the two differ by less than 1 %, while 90 deg away the diffuse light differs more.
    views = views_from_zenith_azimuth(np.array([50.0, 52.0, 50.0]), np.array([0.0, 0.0, 90.0]))
    sun = skyjax.sun_direction(0.0, 40.0)
    for g in (0.0, 0.8):
        atm = skyjax.Atmosphere.earth(mie_g=g, aerosol_density=5.0)
        on, off = (np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(delta_m=flag))))
                   for flag in (True, False))
        if g == 0.0:
            np.testing.assert_allclose(on, off, rtol=1e-10)
        else:
            assert np.all(np.abs(on[:2] / off[:2] - 1) < 0.01)


@pytest.mark.parametrize("field, value, step", [("aerosol_density", 1.0, 1e-5),
                                                pytest.param("mie_scale_height_m", 1200.0, 1e-2, marks=pytest.mark.slow),
                                                pytest.param("ground_albedo", 0.3, 1e-6, marks=pytest.mark.slow)])
def test_gradients_match_finite_differences(x64, field, value, step):
    # Through the table solve and the view lookups, for the aerosol's density and scale height
    # and the ground albedo (a small configuration: the derivative of the discrete scheme).
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8), shell_count=12)
    views = views_from_zenith_azimuth(np.array([0.0, 60.0, 85.0]), np.array([0.0, 90.0, 180.0]))
    sun = skyjax.sun_direction(0.0, 25.0)
    base = skyjax.Atmosphere.earth(ground_albedo=0.3)

    def loss(value, field):
        atm = eqx.tree_at(lambda a: getattr(a, field), base, jnp.asarray(value, dtype=jnp.float64) * jnp.ones_like(getattr(base, field)))
        return jnp.sum(skyjax.radiance(atm, sun, views, config))

    grad = float(jax.grad(loss)(value, field))
    fd = float(central_difference(lambda v: loss(v, field), value, step))
    np.testing.assert_allclose(grad, fd, rtol=1e-5, err_msg=field)


# 61 s at -4 deg (the gradient through the view grid and the tables): every case slow; the default run
# keeps the method's gradients against finite differences (test_gradients_match_finite_differences).
@pytest.mark.parametrize("sun_elevation_deg", [pytest.param(-4.0, marks=pytest.mark.slow), pytest.param(90.0, marks=pytest.mark.slow),
                                               pytest.param(0.0, marks=pytest.mark.slow)])
@pytest.mark.filterwarnings("ignore::skyjax.AccuracyWarning")  # -4 deg is flagged; finite is what is tested
def test_hard_views_finite_values_and_gradients(sun_elevation_deg):
    # Float32: the horizon, the zenith and the nadir, and the sun in twilight, at the zenith (where
    # the modes' sin^m factors vanish) and on the horizon.
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8), shell_count=12)
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, sun_elevation_deg)
    L = skyjax.radiance(atm, sun, HARD_VIEWS, config, altitude_m=10.0)
    assert finite_nonnegative(L)
    grads = jax.grad(lambda a: jnp.sum(skyjax.radiance(a, sun, HARD_VIEWS, config, altitude_m=10.0)))(atm)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree_util.tree_leaves(grads))


# 8 s: slow. The default run keeps the same property for the rays (test_single) and the fits
# (test_fit.test_new_data_and_start_values_do_not_recompile).
@pytest.mark.slow
def test_new_parameter_values_do_not_recompile():
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8), shell_count=12)
    views = views_from_zenith_azimuth(np.array([30.0]), np.array([0.0]))
    sun = skyjax.sun_direction(0.0, 30.0)
    skyjax.radiance(skyjax.Atmosphere.earth(), sun, views, config)
    before = eqx.debug.get_num_traces(skyjax._sky.radiance_body)
    changed = skyjax.Atmosphere.earth(aerosol_density=2.0, mie_g=0.7, ground_albedo=0.5)
    skyjax.radiance(changed, skyjax.sun_direction(10.0, 20.0), views, config)
    assert eqx.debug.get_num_traces(skyjax._sky.radiance_body) == before


# 15 s a case: slow. The default run keeps the grid's light against DISORT and the Monte Carlo from
# the ground (above).
@pytest.mark.slow
@pytest.mark.parametrize("altitude, sun_elevation, p95_bound, max_bound",
                         [(10.0, 10.0, 1e-3, 4e-3), (10.0, -3.0, 2e-3, 6e-3), (100e3, 30.0, 6e-3, 1e-2)])
def test_view_grid_interpolates_the_per_ray_diffuse_light(altitude, sun_elevation, p95_bound, max_bound):
    # The diffuse light on the 2 x 32 x 25 grid about the sun, interpolated, against the same
    # light computed along every view ray (the single scattering and the ground are exact in both).
    # Bounds: 2-3x the interpolation error measured with the default fields (10 m: p95 0.04 / 0.07 %,
    # max 0.24 / 0.32 %; 100 km, the sky side ending at the limb: p95 0.45 %, max 0.64 %).
    method = skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8)
    atm = skyjax.Atmosphere.bruneton2017(ground_albedo=0.3)
    elevation = np.concatenate([np.linspace(-89.0, -0.5, 8), [-0.2, -0.05, 0.0, 0.05, 0.2, 0.5, 1.0, 2.0],
                                np.linspace(4.0, 89.5, 10)])
    azimuth = np.linspace(0.0, 360.0, 25)[:-1] + 1.7
    views = views_from_zenith_azimuth(90.0 - np.repeat(elevation, azimuth.size), np.tile(azimuth, elevation.size))
    sun = skyjax.sun_direction(0.0, sun_elevation)
    every_ray = skyjax.SkyConfig(scattering=dataclasses.replace(method, view_grid=None))
    per_ray = np.asarray(skyjax.radiance(atm, sun, views, every_ray, altitude_m=altitude))
    grid = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=method), altitude_m=altitude))
    lit = per_ray > 1e-6 * per_ray.max()  # from 100 km, the views above the limb see no air
    error = np.abs(grid - per_ray)[lit] / per_ray[lit]
    assert np.all(np.isfinite(grid)) and np.percentile(error, 95) < p95_bound and error.max() < max_bound
    assert np.all(np.abs(grid[~lit]) <= 1e-5 * per_ray.max())  # the limb ray itself grazes the top: 3e-6


# 17 s; the fast preset, which uses it, is checked against the Monte Carlo by default: slow.
@pytest.mark.slow
def test_single_scattering_on_the_view_grid():
    # single_on_grid: the single scattering's integral per scatterer (without its phase function)
    # and the ground from the grid, the phase exact per view. Against the exact per-view single
    # scattering, 10 m, sun 10 deg, ground albedo 0.3. Measured: sky side (elevation >= 0.05 deg)
    # max 0.028 %; the ground side from 1 deg below the horizon max 0.14 %, at 0.2-0.5 deg below
    # 0.39 %; closer to the horizon (the ground's rays shorten from 57 to 0.6 km over 0.01-1 deg)
    # up to 15 % at 0.12 deg below it (Earth's aerosol, sun 2 deg), stated in the method's docs.
    method = skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8)
    atm = skyjax.Atmosphere.bruneton2017(ground_albedo=0.3)
    elevation = np.concatenate([np.linspace(-89.0, -1.0, 8), [-0.5, -0.2, 0.05, 0.2, 0.5, 1.0, 2.0], np.linspace(4.0, 89.5, 10)])
    azimuth = np.linspace(0.0, 360.0, 25)[:-1] + 1.7
    views = views_from_zenith_azimuth(90.0 - np.repeat(elevation, azimuth.size), np.tile(azimuth, elevation.size))
    sun = skyjax.sun_direction(0.0, 10.0)
    exact = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=method)))
    grid = np.asarray(skyjax.radiance(atm, sun, views, skyjax.SkyConfig(scattering=dataclasses.replace(method, single_on_grid=True))))
    error = np.abs(grid / exact - 1).reshape(elevation.size, azimuth.size, -1)
    sky, ground = elevation >= 0.05, elevation <= -1.0
    assert error[sky].max() < 1e-3 and error[ground].max() < 5e-3 and error.max() < 1.2e-2, (error[sky].max(), error[ground].max())
    with pytest.raises(ValueError, match="single_on_grid needs a view_grid"):
        skyjax.DiscreteOrdinates(view_grid=None, single_on_grid=True)


# 41 s (the gradient through every input); the hard-views test keeps the grid's gradients in the
# default run (sun -4 deg), this one adds the sun and a view at the zenith: slow.
@pytest.mark.slow
def test_view_grid_gradients_are_finite_at_the_zenith():
    # The grid's coordinates use the sun's and the views' azimuths and elevations: a sun or a view
    # at the zenith (arctan2(0, 0), arcsin(1)) must keep finite derivatives, for every input.
    config = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8), shell_count=12)
    atm = skyjax.Atmosphere.earth()
    views = jnp.asarray(views_from_zenith_azimuth(np.array([0.0, 90.0, 90.6, 135.0]), np.array([0.0, 0.0, 90.0, 180.0])))
    sun = skyjax.sun_direction(0.0, 90.0)
    grads = jax.grad(lambda a, s, v: jnp.sum(skyjax.radiance(a, s, v, config)), argnums=(0, 1, 2))(atm, sun, views)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(grads))


RAY_BATCH_METHOD = skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=8, view_grid=(6, 5))
RAY_BATCH_VIEWS = views_from_zenith_azimuth(np.array([0.0, 40.0, 70.0, 89.0, 100.0]), np.array([0.0, 45.0, 90.0, 135.0, 180.0]))


def _ray_batch_config(batch):
    return skyjax.SkyConfig(scattering=dataclasses.replace(RAY_BATCH_METHOD, ray_batch=batch), shell_count=12)


# 20-26 s (the view grid's program twice): slow. The default run goes through the chunks in every
# comparison with DISORT and the Monte Carlo (16 rays a chunk, 800 grid rays): a chunk dropped or
# misaligned there moves whole grid nodes.
@pytest.mark.slow
def test_ray_batch_changes_only_the_order_of_the_work():
    # The view grid's 60 rays in chunks of 7 (eight chunks and a remainder of 4) and in one: the
    # rays are independent, so the radiance agrees to float32 rounding; a chunk dropped, repeated
    # or misaligned would move whole grid nodes.
    sun = skyjax.sun_direction(0.0, 25.0)
    out = [np.asarray(skyjax.radiance(skyjax.Atmosphere.earth(), sun, RAY_BATCH_VIEWS, _ray_batch_config(b), altitude_m=10.0))
           for b in (7, 1000)]
    np.testing.assert_allclose(out[0], out[1], rtol=1e-5)


# 40 s (two gradients' compilation): slow.
@pytest.mark.slow
def test_ray_batch_changes_only_the_order_of_the_gradient():
    sun = skyjax.sun_direction(0.0, 25.0)
    grads = []
    for batch in (7, 1000):
        config = _ray_batch_config(batch)
        loss = lambda a: jnp.sum(skyjax.radiance(a, sun, RAY_BATCH_VIEWS, config, altitude_m=10.0))  # noqa: E731
        grads.append(float(eqx.filter_jit(eqx.filter_grad(loss))(skyjax.Atmosphere.earth()).aerosol_density))
    assert grads[0] == pytest.approx(grads[1], rel=1e-4) and grads[0] != 0


def test_view_grid_interpolation_in_chunks_of_views_is_the_same(monkeypatch):
    # Views past skyjax._gather.VIEW_CHUNK are interpolated from the grid chunk by chunk (lax.map,
    # a remainder apart): 64 padded views in chunks of 24 (two and a remainder of 16) against all
    # at once. Each view's sum is its own, so they agree to float32 rounding; a chunk misaligned
    # would move views by the grid's own variation (percents).
    from skyjax import _gather

    config = _ray_batch_config(16)
    sun = skyjax.sun_direction(0.0, 25.0)
    views = jnp.asarray(views_from_zenith_azimuth(np.linspace(0.0, 95.0, 40), np.linspace(0.0, 350.0, 40)))
    views = views.reshape(-1, 3)
    views = jnp.concatenate([views, jnp.broadcast_to(views[-1:], (64 - views.shape[0], 3))])
    tables = skyjax.sky_tables(skyjax.Atmosphere.earth(), config)
    out = []
    for chunk in (24, _gather.VIEW_CHUNK):
        monkeypatch.setattr(_gather, "VIEW_CHUNK", chunk)
        # A new function each time: traced afresh with the chunk in place now (the chunk is read
        # when the program is traced), the tables computed once.
        out.append(np.asarray(jax.jit(lambda t: _sky.tables_radiance(t, sun, views, jnp.asarray(10.0)))(tables)))
    np.testing.assert_allclose(out[0], out[1], rtol=1e-5)


def test_refuses_bad_fields():
    with pytest.raises(ValueError, match="ray_batch"):
        skyjax.DiscreteOrdinates(ray_batch=0)
    with pytest.raises(ValueError, match="view_grid"):
        skyjax.DiscreteOrdinates(view_grid=(1, 25))
    with pytest.raises(ValueError, match="streams must be even"):
        skyjax.DiscreteOrdinates(streams=7)
    with pytest.raises(ValueError, match="sun_rows"):
        skyjax.DiscreteOrdinates(sun_rows=1)
    with pytest.raises(ValueError, match="sun_interpolation"):
        skyjax.DiscreteOrdinates(sun_interpolation="spline")
