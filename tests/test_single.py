"""Single scattering: closed forms, limits, convergence, symmetry, colour, shadow, references."""

import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._sky import padded_view_count, radiance_body, sky_map_body

from conftest import alien_atmosphere
from helpers import central_difference, views_from_zenith_azimuth

DATA = os.path.join(os.path.dirname(__file__), "data", "single_scattering_reference.npz")
SINGLE = skyjax.SkyConfig(scattering=skyjax.SingleScattering())  # 40 shells: "the default configuration" below


def _column(h0, H, top):
    return H * (np.exp(-h0 / H) - np.exp(-top / H))


def test_optically_thin_limit_zenith(x64):
    # With coefficients 1e-6 of normal, T_sun = T_view = 1 to 1e-7 and the zenith radiance is the
    # column integral: L = sum_s beta_s P_s(nu) H_s (exp(-h0/H_s) - exp(-top/H_s)). The zenith
    # ray is radial, so this holds exactly in spherical geometry; the log-linear quadrature is exact
    # for exp(-h/H) along a radial ray, so the tolerance is set by the neglected attenuation.
    thin = 1e-6
    atm = alien_atmosphere(rayleigh_scattering=np.array([4.0e-6, 1.3e-6, 0.53e-6]) * thin,
                           mie_scattering=np.array([2.0e-6, 1.9e-6, 1.8e-6]) * thin,
                           mie_extinction=np.array([2.6e-6, 2.5e-6, 2.4e-6]) * thin)
    h0 = 300.0
    sun = skyjax.sun_direction(30.0, 40.0)
    L = np.asarray(skyjax.radiance(atm, sun, jnp.array([0.0, 0.0, 1.0]), SINGLE, altitude_m=h0))
    nu = float(sun[2])
    top = 80_000.0
    expected = (np.asarray(atm.rayleigh_scattering) * np.asarray(skyjax.rayleigh_phase(nu)) * _column(h0, 11_000.0, top)
                + np.asarray(atm.mie_scattering) * np.asarray(skyjax.henyey_greenstein_phase(nu, 0.6)) * _column(h0, 2_000.0, top))
    np.testing.assert_allclose(L, expected, rtol=1e-5)


@pytest.mark.parametrize("sun_zenith, view_zenith", [(30.0, 0.0), (60.0, 20.0), (10.0, 70.0), (45.0, 60.0)])
def test_plane_parallel_closed_form_with_attenuation(x64, sun_zenith, view_zenith):
    # One exponential species in a plane-parallel atmosphere (planet radius 1e9 m) seen from the
    # ground: substituting u = tau(z) gives exactly, for a finite top,
    #   L = P(nu) mu_s / (mu_v - mu_s) (exp(-tau0 / mu_v) - exp(-tau0 / mu_s)),
    # tau0 = beta H (1 - exp(-top / H)). Tolerance 1.5e-3: the measured error of 40 shells against
    # 400 (up to 8e-4) plus the sphericity of a 1e9 m planet (below 1e-4 at 70 degrees).
    beta = np.array([5.8e-6, 13.6e-6, 33.1e-6])
    atm = skyjax.Atmosphere(wavelengths_nm=[680, 550, 440], bottom_radius_m=1e9, top_radius_m=1e9 + 1e5,
                            rayleigh_scattering=beta, mie_scattering=0.0, mie_extinction=0.0,
                            solar_irradiance=1.0)
    sun = np.array([0.0, np.sin(np.deg2rad(sun_zenith)), np.cos(np.deg2rad(sun_zenith))])
    view = np.array([np.sin(np.deg2rad(view_zenith)), 0.0, np.cos(np.deg2rad(view_zenith))])
    L = np.asarray(skyjax.radiance(atm, jnp.asarray(sun), jnp.asarray(view), SINGLE, altitude_m=0.0))
    mu_s, mu_v, nu = sun[2], view[2], sun @ view
    tau0 = beta * 8000.0 * (1 - np.exp(-1e5 / 8000.0))
    expected = 3 / (16 * np.pi) * (1 + nu**2) * mu_s / (mu_v - mu_s) * (np.exp(-tau0 / mu_v) - np.exp(-tau0 / mu_s))
    np.testing.assert_allclose(L, expected, rtol=1.5e-3)


# 12 s: slow. The default shells' accuracy is checked in the default run against DISORT
# (test_single_scattering_matches_disort_plane_parallel) and the Monte Carlo.
@pytest.mark.slow
def test_sky_converges_as_shells_are_added(x64):
    # The error against a 400-shell sky falls steadily as shells double, over views from the
    # horizon to the zenith and a low sun.
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(180.0, 8.0)
    views = views_from_zenith_azimuth(np.array([0, 30, 60, 80, 85, 88, 89.5, 90])[:, None], np.array([0, 90, 180])[None, :])
    reference = np.asarray(skyjax.radiance(atm, sun, views, SINGLE.replace(shell_count=400)))
    errors = []
    for n in [5, 10, 20, 40, 80, 160]:
        L = np.asarray(skyjax.radiance(atm, sun, views, SINGLE.replace(shell_count=n)))
        errors.append(np.max(np.abs(L / reference - 1)))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 2e-3 and errors[0] > 5 * errors[-1], errors


def test_symmetry_about_the_suns_vertical_plane():
    atm = skyjax.Atmosphere.earth()
    sun_az = 37.0
    sun = skyjax.sun_direction(sun_az, 25.0)
    zen = np.array([0.0, 20, 50, 75, 89, 90, 95])[:, None]
    offset = np.array([5.0, 30, 90, 150, 175])[None, :]
    left = skyjax.radiance(atm, sun, views_from_zenith_azimuth(zen, sun_az - offset), SINGLE.replace(elevation_range_deg=(-90, 90)))
    right = skyjax.radiance(atm, sun, views_from_zenith_azimuth(zen, sun_az + offset), SINGLE.replace(elevation_range_deg=(-90, 90)))
    np.testing.assert_allclose(left, right, rtol=2e-5)


def test_blue_zenith_and_redder_horizon_at_low_sun():
    wl = np.linspace(400, 700, 13)
    atm = skyjax.Atmosphere.earth(wl)
    sun = skyjax.sun_direction(180.0, 4.0)
    views = views_from_zenith_azimuth(np.array([0.0, 89.0]), np.array([180.0, 180.0]))
    rgb = np.asarray(skyjax.linear_srgb_from_spectrum(skyjax.radiance(atm, sun, views, SINGLE, units="absolute"), wl))
    zenith, horizon = rgb
    assert zenith[2] > zenith[1] > zenith[0]  # blue zenith
    assert horizon[0] / horizon[2] > 3 * zenith[0] / zenith[2]  # the horizon toward the sun is far redder
    assert horizon[0] > horizon[2]


def test_sun_below_horizon_gives_dark_shadow_and_finite_sky(x64):
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(90.0, -5.0)
    config = SINGLE.replace(map_shape=(16, 24))
    sky = skyjax.sky_map(atm, sun, config)
    L = np.asarray(sky.radiance)
    assert np.all(np.isfinite(L)) and np.all(L >= 0) and L.max() > 0
    maps = skyjax.scattering_maps(atm, sun, config)
    t = np.asarray(maps.samples.distance_m)
    h = np.asarray(maps.samples.altitude_m)
    views = np.asarray(skyjax.direction(jnp.asarray(np.asarray(sky.azimuth))[None, :], jnp.asarray(np.asarray(sky.elevation))[:, None]))
    R = 6.36e6
    # Independent shadow test: the sun ray from each sample point hits the planet (with a margin of
    # the sun's radius, so the soft edge is excluded).
    points = np.array([0.0, 0.0, R + 10.0]) + t[..., None] * views[:, :, None, :]
    s = np.asarray(sun)
    along = points @ s
    closest = np.linalg.norm(points - along[..., None] * s, axis=-1)
    shadowed = (along < 0) & (closest < R - 0.005 * (R + h))
    lit = (along > 0) | (closest > R + 0.005 * (R + h))
    illumination = np.asarray(maps.illumination)
    assert shadowed.sum() > 100 and lit.sum() > 100
    assert np.all(illumination[shadowed] == 0.0)
    assert np.all(illumination[lit] > 0.0)


def test_new_sun_or_aerosol_density_does_not_retrace():
    atm = skyjax.Atmosphere.earth()
    config = SINGLE.replace(map_shape=(8, 12), shell_count=10)
    skyjax.sky_map(atm, skyjax.sun_direction(0.0, 30.0), config).radiance.block_until_ready()
    before = eqx.debug.get_num_traces(sky_map_body)
    for elevation, density in [(10.0, 1.0), (-3.0, 2.0), (60.0, 0.0)]:
        new = eqx.tree_at(lambda a: a.aerosol_density, atm, jnp.asarray(density))
        skyjax.sky_map(new, skyjax.sun_direction(123.0, elevation), config, altitude_m=500.0 + elevation).radiance.block_until_ready()
    assert eqx.debug.get_num_traces(sky_map_body) == before
    skyjax.sky_map(atm, skyjax.sun_direction(0.0, 30.0), config.replace(shell_count=11))
    assert eqx.debug.get_num_traces(sky_map_body) == before + 1  # a new static config does compile


def test_a_new_number_of_views_seldom_compiles_and_the_padding_changes_no_view():
    # 33..64 views are one program (padded to 64 with copies of the last view); each view's
    # radiance is its own ray's whatever the views around it.
    assert [padded_view_count(n) for n in (1, 16, 17, 64, 65, 512, 513, 7371)] == [16, 16, 32, 64, 128, 512, 1024, 7680]
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(30.0, 20.0)
    config = SINGLE.replace(shell_count=10)
    views = views_from_zenith_azimuth(np.linspace(0.0, 95.0, 64), np.linspace(0.0, 350.0, 64))
    full = np.asarray(skyjax.radiance(atm, sun, views, config))
    before = eqx.debug.get_num_traces(radiance_body)
    for count in (33, 50, 64):
        part = skyjax.radiance(atm, sun, views[:count].reshape(-1, 1, 3), config)
        assert part.shape == (count, 1, 3)
        np.testing.assert_allclose(np.asarray(part)[:, 0], full[:count], rtol=1e-6)
    assert eqx.debug.get_num_traces(radiance_body) == before


# 13 s: slow. The default run keeps sky_map against the pixel-exact image (test_image) and against
# its own batch (test_batch).
@pytest.mark.slow
def test_radiance_equals_sky_map_on_its_grid():
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(200.0, 15.0)
    config = SINGLE.replace(map_shape=(9, 16), ray_batch_size=50)  # chunked: 144 rays in 3 chunks
    sky = skyjax.sky_map(atm, sun, config)
    views = skyjax.direction(sky.azimuth[None, :], sky.elevation[:, None])
    np.testing.assert_allclose(skyjax.radiance(atm, sun, views, config), sky.radiance, rtol=1e-5, atol=1e-9)
    # And interpolating the map at its own nodes returns the nodes.
    np.testing.assert_allclose(skyjax.sample_sky_map(sky, views), sky.radiance, rtol=1e-5, atol=1e-9)


def test_jit_grad_and_vmap(x64):
    atm = skyjax.Atmosphere.earth()
    config = SINGLE.replace(shell_count=20)
    views = views_from_zenith_azimuth(np.array([0.0, 60.0, 85.0]), np.array([0.0, 90.0, 170.0]))

    def total(atm, density, mie_height, sun_el):
        a = eqx.tree_at(lambda a: (a.aerosol_density, a.mie_scale_height_m), atm, (density, mie_height))
        sun = skyjax.sun_direction(180.0, sun_el)
        return jnp.sum(skyjax.radiance(a, sun, views, config))

    args = (jnp.asarray(1.3), jnp.asarray(1500.0), jnp.asarray(12.0))
    grads = jax.jit(jax.grad(total, argnums=(1, 2, 3)))(atm, *args)
    numeric = [
        central_difference(lambda x: total(atm, x, args[1], args[2]), args[0], 1e-4),
        central_difference(lambda x: total(atm, args[0], x, args[2]), args[1], 1e-1),
        central_difference(lambda x: total(atm, args[0], args[1], x), args[2], 1e-4),
    ]
    for g, n in zip(grads, numeric):
        assert np.isfinite(float(g))
        assert float(g) == pytest.approx(float(n), rel=1e-5)
    # vmap over sun elevations equals a loop.
    elevations = jnp.array([5.0, 30.0, 70.0])
    batched = jax.vmap(lambda el: total(atm, *args[:2], el))(elevations)
    looped = [total(atm, *args[:2], el) for el in elevations]
    np.testing.assert_allclose(batched, looped, rtol=1e-10)


def test_altitudes_from_ground_to_space_are_finite():
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(0.0, 20.0)
    config = SINGLE.replace(map_shape=(16, 8), elevation_range_deg=(-90, 90))
    for altitude in [0.0, 8_000.0, 60_000.0, 1_000_000.0]:
        L = np.asarray(skyjax.sky_map(atm, sun, config, altitude_m=altitude).radiance)
        assert np.all(np.isfinite(L)) and np.all(L >= 0)
    # From 1000 km, rays that miss the atmosphere (straight up) see nothing; the limb is bright.
    up = skyjax.radiance(atm, sun, jnp.array([0.0, 0.0, 1.0]), SINGLE, altitude_m=1e6)
    assert np.all(np.asarray(up) == 0.0)


# --- independent references (copied subsets; see tests/data/README.md) -----------------------


def test_single_scattering_matches_disort_plane_parallel(x64):
    # DISORT's exact single-scattering quadrature (reference error < 1e-5) for a plane-parallel
    # 100 km atmosphere; planet radius 1e10 m here (the plane-parallel limit to 6e-5). Tolerances: the default configuration's
    # quadrature error, measured at up to 8e-4 (against 400 shells), median 1e-4.
    d = np.load(DATA)
    for name, aerosol in [("rayleigh", 0.0), ("rayleigh_mie", 1.0)]:
        atm = skyjax.Atmosphere.bruneton2017(d["wavelength_nm"], bottom_radius_m=1e10, top_radius_m=1e10 + 1e5,
                                             aerosol_density=aerosol)
        errors = []
        for i, sun_zenith in enumerate(d["sun_zenith_deg"]):
            sun = skyjax.sun_direction(0.0, 90.0 - sun_zenith)
            views = views_from_zenith_azimuth(d["view_zenith_deg"][:, None], d["rel_azimuth_deg"][None, :])
            L = np.asarray(skyjax.radiance(atm, sun, views, SINGLE, altitude_m=0.0))
            errors.append(L / d[f"{name}_radiance_ss"][:, i].transpose(1, 2, 0) - 1)
        errors = np.abs(np.array(errors))
        assert np.median(errors) < 2e-4 and errors.max() < 1.5e-3, (name, np.median(errors), errors.max())


def test_single_scattering_matches_spherical_monte_carlo(x64):
    # Independent spherical Monte Carlo, order-1 tally (1-sigma 0.1-0.3 %), sun at 10 degrees,
    # horizon views included. Default configuration: within 0.5 % everywhere (measured 0.35 %,
    # the 40-shell quadrature near the horizon) and 0.1 % in median.
    d = np.load(DATA)
    atm = skyjax.Atmosphere.bruneton2017(d["mc_wavelengths_nm"])
    sun = skyjax.sun_direction(0.0, 10.0)
    views = skyjax.direction(jnp.deg2rad(d["mc_view_rel_azimuth_deg"]), jnp.deg2rad(d["mc_view_elevation_deg"]))
    L = np.asarray(skyjax.radiance(atm, sun, views, SINGLE, altitude_m=10.0))
    errors = np.abs(L / d["mc_order1"] - 1)
    assert np.median(errors) < 1e-3 and errors.max() < 5e-3, (np.median(errors), errors.max())
    # A fine configuration agrees within the Monte Carlo noise (4 sigma, over 171 values).
    fine = SINGLE.replace(shell_count=300, transmittance_shape=(128, 256), transmittance_steps=256)
    L = np.asarray(skyjax.radiance(atm, sun, views, fine, altitude_m=10.0))
    z = np.abs(L - d["mc_order1"]) / d["mc_order1_se"]
    assert z.max() < 4.0, z.max()


# 15 s with single scattering, 12 and 20 s with the isotropic table and ExactOrders' turned
# direction sets: slow. The default run keeps low viewers against the Monte Carlo (at 10 m,
# test_single_scattering_matches_spherical_monte_carlo) and their finiteness up to space.
@pytest.mark.slow
@pytest.mark.parametrize("scattering", [skyjax.SingleScattering(), skyjax.IsotropicMultiple(table_shape=(16, 8), directions=8),
                                        skyjax.ExactOrders(orders=2, n_omega=6, table_shape=(6, 8, 6, 4), shells=6)],
                         ids=["single", "isotropic", "exact-orders"])
def test_fewer_descending_slots_for_a_low_viewer_change_no_radiance(scattering):
    # A viewer below shell k crosses only shells 0..k-1 on the way down; the entry points trace its
    # rays without the other descending slots (collapsed onto the start, zero-length segments). The
    # radiance must be that of the full layout, to float32 rounding (different summation lengths);
    # for ExactOrders, whose Fibonacci set turns from slot to slot, each point keeps its turn.
    from skyjax._rays import Shells, ray_samples
    from skyjax._sky import _radiance, check_inputs, view_shell_bound

    atm = skyjax.Atmosphere.earth(ground_albedo=0.3)
    config = skyjax.SkyConfig(scattering=scattering, shell_count=16)
    elevation = np.array([-30.0, -2.0, -0.3, -0.02, 0.0, 0.02, 0.3, 2.0, 30.0, 89.0])
    views = views_from_zenith_azimuth(90.0 - np.repeat(elevation, 3), np.tile([0.0, 90.0, 180.0], elevation.size))
    for altitude in (10.0, 5000.0):
        for sun_elevation in (20.0, -3.0):
            sun = skyjax.sun_direction(0.0, sun_elevation)
            a, s, h = check_inputs(atm, sun, altitude, config, "relative")
            fast = np.asarray(skyjax.radiance(atm, sun, views, config, altitude_m=altitude))
            full = np.asarray(_radiance(a, s, jnp.asarray(views, s.dtype), h, config, "relative", None))
            np.testing.assert_allclose(fast, full, rtol=5e-6, atol=0)
    # 16 quadratic shells over 60 km: 0, 267 m, 1.07 km, 2.4 km, 4.3 km, 6.7 km, ...: the shells
    # below the viewer, plus one, rounded up to a power of two; None beyond half the shells.
    bounds = {h: view_shell_bound(atm, jnp.asarray(h), config) for h in (0.0, 10.0, 300.0, 5000.0, 30e3)}
    assert bounds == {0.0: 2, 10.0: 2, 300.0: 4, 5000.0: 8, 30e3: None}
    mu = jnp.linspace(-1.0, 1.0, 5)
    assert ray_samples(atm, 10.0, mu, Shells(16), 2).distance_m.shape == (5, 2 + 2 + 16 + 2)
    assert ray_samples(atm, 10.0, mu, Shells(16)).distance_m.shape == (5, 2 * 16 + 4)
