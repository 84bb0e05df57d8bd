"""Aerial perspective: limits (zero distance, the whole ray), the horizontal-path closed form,
additivity along a ray, monotonicity, gradients, hazing an image, refused input."""

import inspect
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from conftest import alien_atmosphere
from helpers import central_difference, views_from_zenith_azimuth

CONFIG = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=16, transmittance_shape=(32, 64))
# Up, toward the sun, away from it, near and below the horizon (the last two reach the ground).
VIEWS = views_from_zenith_azimuth(np.array([0.0, 60.0, 45.0, 89.0, 95.0, 120.0]), np.array([0.0, 170.0, 0.0, 200.0, 30.0, 250.0]))


def test_zero_distance_sees_no_air():
    atm = skyjax.Atmosphere.earth()
    air = skyjax.aerial_perspective(atm, skyjax.sun_direction(180.0, 20.0), VIEWS, 0.0, CONFIG)
    assert air.transmittance.shape == (6, 3) and air.inscattered.shape == (6, 3)
    np.testing.assert_array_equal(air.transmittance, 1.0)
    np.testing.assert_array_equal(air.inscattered, 0.0)


# The isotropic table's case (9 s) is slow; single scattering's path is the same code.
@pytest.mark.parametrize("multiple_scattering", ["none", pytest.param("isotropic", marks=pytest.mark.slow)])
def test_whole_ray_is_the_sky(multiple_scattering):
    # At infinite distance the path is the whole view ray: the in-scattered light is the sky's
    # radiance (single scattering, or single plus the isotropic term; without the ground's
    # reflection, which the scene supplies). With samples=1 the aerial quadrature adds only the
    # ray's two ends to the sky's shell crossings, so both are the same sum (to float32 rounding,
    # 1e-4). The transmittance is then that of sun_transmittance for a viewer looking along the
    # ray (upward views; the sun's disk made tiny so that none of it is below the horizon).
    atm = skyjax.Atmosphere.earth(ground_albedo=0.0, sun_angular_radius_rad=1e-4)
    sun = skyjax.sun_direction(180.0, 20.0)
    config = CONFIG if multiple_scattering == "none" else CONFIG.replace(
        scattering=skyjax.IsotropicMultiple(table_shape=(8, 8), directions=16, shells=8))
    air = skyjax.aerial_perspective(atm, sun, VIEWS, jnp.inf, config, samples=1)
    sky = skyjax.radiance(atm, sun, VIEWS, config)
    np.testing.assert_allclose(air.inscattered, sky, rtol=1e-4)
    if multiple_scattering == "none":
        for view, t in zip(np.asarray(VIEWS[:4]), np.asarray(air.transmittance[:4])):
            np.testing.assert_allclose(t, skyjax.sun_transmittance(atm, jnp.asarray(view), config), rtol=1e-4)
        # From space (200 km up) the rays enter the atmosphere far from the camera.
        down = -VIEWS
        air = skyjax.aerial_perspective(atm, sun, down, jnp.inf, config, altitude_m=200e3, samples=1)
        np.testing.assert_allclose(air.inscattered, skyjax.radiance(atm, sun, down, config, altitude_m=200e3), rtol=1e-4)
        near = skyjax.aerial_perspective(atm, sun, down, 100e3, config, altitude_m=200e3, samples=1)
        np.testing.assert_array_equal(near.inscattered, 0.0)  # still above the top (60 km)


def test_whole_ray_converges_to_the_sky():
    # With the default 32 uniform samples the whole-ray in-scattering moves toward the converged sky
    # (160 shells): measured at most 3.4e-3 from it on 16 shells (upward views), where the 16-shell
    # sky itself is 1.8e-2 away (at the zenith).
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(180.0, 20.0)
    air = skyjax.aerial_perspective(atm, sun, VIEWS, jnp.inf, CONFIG)
    coarse = np.asarray(skyjax.radiance(atm, sun, VIEWS, CONFIG))[:4]
    fine = np.asarray(skyjax.radiance(atm, sun, VIEWS, CONFIG.replace(shell_count=160)))[:4]
    error_air = np.abs(np.asarray(air.inscattered)[:4] / fine - 1)
    error_sky = np.abs(coarse / fine - 1)
    assert np.max(error_air) < 5e-3 and np.max(error_air) < 0.5 * np.max(error_sky), (error_air, error_sky)


def test_horizontal_path_closed_form(x64):
    # A horizontal ray from altitude h0 rises as h(t) = h0 + t^2 / (2 r0) (to t^4 / r0^3: 1e-4 m at
    # 20 km), so for exponential species the optical depth is exactly
    #   tau = sum_s k_s exp(-h0 / H_s) sqrt(pi r0 H_s / 2) erf(d / sqrt(2 r0 H_s)),
    # and over short paths, where the air is nearly homogeneous, tau = k(h0) d (relative error
    # d^2 / (6 r0 H_M): 2e-5 at 1 km). Tolerances: 1e-5 at 1 km; 1e-4 with the erf form at 20 km
    # (log-quadratic density on 33 log-linear segments). At 20 km the homogeneous form is off by
    # 4e-3, which the erf form resolves.
    atm = skyjax.Atmosphere.earth(ozone_du=0.0)
    h0, r0 = 10.0, 6.36e6 + 10.0
    view = jnp.array([0.0, 1.0, 0.0])
    k = np.stack([np.asarray(atm.rayleigh_scattering), np.asarray(atm.mie_extinction)])
    scale = np.array([float(atm.rayleigh_scale_height_m), float(atm.mie_scale_height_m)])[:, None]
    for d, rtol in [(1000.0, 1e-5), (20_000.0, 1e-4)]:
        air = skyjax.aerial_perspective(atm, skyjax.sun_direction(0.0, 30.0), view, d, CONFIG, altitude_m=h0)
        tau = -np.log(np.asarray(air.transmittance))
        exact = np.sum(k * np.exp(-h0 / scale) * np.sqrt(np.pi * r0 * scale / 2)
                       * np.vectorize(math.erf)(d / np.sqrt(2 * r0 * scale)), axis=0)
        np.testing.assert_allclose(tau, exact, rtol=rtol)
    homogeneous = np.sum(k * np.exp(-h0 / scale), axis=0) * 20_000.0
    assert np.all(np.abs(tau / homogeneous - 1) > 1e-3)


def _local_frame(view, altitude, distance, R):
    """The position at ``distance`` along ``view`` (ENU at the camera) as (altitude [m], the ENU
    basis there expressed in the camera's ENU frame ``[3, 3]``)."""
    position = np.array([0.0, 0.0, R + altitude]) + distance * np.asarray(view)
    up = position / np.linalg.norm(position)
    east = np.cross(np.array([0.0, 1.0, 0.0]), up) if abs(up[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    return np.linalg.norm(position) - R, np.stack([east, north, up])


@pytest.mark.parametrize("elevation_deg", [3.0, -0.5, 30.0])
def test_path_splits_additively(x64, elevation_deg):
    # Split a path at d1: optical depths add, tau(0, d1 + d2) = tau(0, d1) + tau(d1, d1 + d2),
    # and light adds, S(0, d1 + d2) = S(0, d1) + T(0, d1) S(d1, d1 + d2), where the second pieces
    # are seen by a camera at the split point (its own altitude, zenith and sun). Tolerance
    # 2e-4: the two quadratures place their samples differently (measured < 6e-5).
    atm = alien_atmosphere(ozone_absorption=[1e-7, 2e-7, 5e-8])
    R = 3_390_000.0
    view = np.asarray(skyjax.direction(jnp.deg2rad(20.0), jnp.deg2rad(elevation_deg)))
    sun = np.asarray(skyjax.sun_direction(60.0, 15.0))
    h0, d1, d2 = 200.0, 15_000.0, 25_000.0
    whole = skyjax.aerial_perspective(atm, jnp.asarray(sun), jnp.asarray(view), d1 + d2, CONFIG, altitude_m=h0)
    first = skyjax.aerial_perspective(atm, jnp.asarray(sun), jnp.asarray(view), d1, CONFIG, altitude_m=h0)
    h1, basis = _local_frame(view, h0, d1, R)
    second = skyjax.aerial_perspective(atm, jnp.asarray(basis @ sun), jnp.asarray(basis @ view), d2, CONFIG, altitude_m=h1)
    def tau(a):
        return -np.log(np.asarray(a.transmittance))

    np.testing.assert_allclose(tau(whole), tau(first) + tau(second), rtol=2e-4)
    combined = np.asarray(first.inscattered) + np.asarray(first.transmittance) * np.asarray(second.inscattered)
    np.testing.assert_allclose(whole.inscattered, combined, rtol=2e-4)


def test_inscattered_light_grows_and_transmittance_falls_with_distance():
    # Under vmap over two suns (each result equal to its own call).
    atm = skyjax.Atmosphere.earth()
    distances = jnp.array([0.0, 100.0, 1e3, 2e4, 1e5, 1e6])
    view = skyjax.direction(jnp.deg2rad(40.0), jnp.deg2rad(2.0)) * jnp.ones((6, 1))
    suns = jnp.stack([skyjax.sun_direction(180.0, 25.0), skyjax.sun_direction(60.0, 3.0)])
    air = jax.vmap(lambda sun: skyjax.aerial_perspective(atm, sun, view, distances, CONFIG))(suns)
    S, T = np.asarray(air.inscattered), np.asarray(air.transmittance)  # [2, 6, L]
    assert np.all(np.diff(S, axis=1) > 0) and np.all(np.diff(T, axis=1) < 0)
    # Sunlit air: radiance toward the horizon tends to that of a path much longer than a mean free path.
    assert np.all(S[:, -1] > 0.5 * S[:, -2])
    single = skyjax.aerial_perspective(atm, suns[1], view, distances, CONFIG)
    np.testing.assert_allclose(S[1], single.inscattered, rtol=1e-5)


def test_gradients_match_finite_differences(x64):
    # Along the aerosol density and a stretch of the finite distances (the infinite ones stop at the
    # end of the ray, where the derivative in the distance is 0): JVP against central differences.
    atm = alien_atmosphere(ozone_absorption=[1e-7, 2e-7, 5e-8])
    sun = skyjax.sun_direction(100.0, 8.0)
    views = VIEWS
    distances = jnp.array([3e3, 50.0, 1e5, 2e4, 1e4, jnp.inf])
    stretch = jnp.where(jnp.isfinite(distances), distances, 0.0)

    def f(aerosol_density, distances):
        a = eqx.tree_at(lambda m: m.aerosol_density, atm, aerosol_density)
        air = skyjax.aerial_perspective(a, sun, views, distances, CONFIG, altitude_m=100.0)
        return jnp.sum(jnp.log(air.transmittance)) + 1e3 * jnp.sum(air.inscattered)

    # Forward mode (what Levenberg-Marquardt fits use); reverse mode compiles twice as long here.
    _, along_density = jax.jvp(f, (jnp.asarray(1.0), distances), (jnp.asarray(1.0), jnp.zeros_like(distances)))
    _, along_distance = jax.jvp(f, (jnp.asarray(1.0), distances), (jnp.asarray(0.0), stretch))
    _, at_infinity = jax.jvp(f, (jnp.asarray(1.0), distances), (jnp.asarray(0.0), jnp.eye(6)[-1]))
    assert np.isfinite(float(along_distance)) and float(at_infinity) == 0.0
    fd_density = central_difference(lambda x: f(x, distances), 1.0, 1e-5)
    fd_distance = central_difference(lambda x: f(1.0, distances + x * stretch), 0.0, 1e-6)
    np.testing.assert_allclose(along_density, fd_density, rtol=1e-6)
    np.testing.assert_allclose(along_distance, fd_distance, rtol=1e-6)


def test_float32_agrees_with_float64():
    # Same computation in both precisions: 1e-3 relative, as for the sky (test_stability).
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(180.0, 5.0)
    distances = jnp.array([30.0, 2e3, 5e4, 2e5, 1e6, jnp.inf])
    single = skyjax.aerial_perspective(atm, sun, VIEWS, distances, CONFIG)
    with jax.enable_x64(True):
        double = skyjax.aerial_perspective(skyjax.Atmosphere.earth(), skyjax.sun_direction(180.0, 5.0),
                                           jnp.asarray(np.asarray(VIEWS), dtype=jnp.float64),
                                           jnp.asarray(np.asarray(distances), dtype=jnp.float64), CONFIG)
        double = jax.tree_util.tree_map(np.asarray, double)
    np.testing.assert_allclose(single.transmittance, double.transmittance, rtol=1e-3)
    np.testing.assert_allclose(single.inscattered, double.inscattered, rtol=1e-3)


def test_haze_image_and_refused_input():
    atm = skyjax.Atmosphere.earth()
    sun = skyjax.sun_direction(180.0, 20.0)
    # Rows at elevations +16, 0 and -16 deg from 1 km up (the lowest row reaches the ground at 3.6 km).
    camera = skyjax.PinholeCamera(fov_deg=60.0, yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, width=2, height=3)
    views, _ = camera.directions()
    depth = jnp.array([[jnp.inf] * 2, [5e3, 3e4], [500.0, 3000.0]])
    image = jnp.full((3, 2, 3), 0.05).at[0].set(0.0)  # a grey landscape under a black "sky"
    hazed = skyjax.haze_image(image, depth, views, atm, sun, CONFIG, altitude_m=1000.0)
    air = skyjax.aerial_perspective(atm, sun, views, depth, CONFIG, altitude_m=1000.0)
    np.testing.assert_allclose(hazed, image * air.transmittance + air.inscattered, rtol=1e-6)
    # Far pixels fade into the air light: less of the ground's radiance, more in-scattered light.
    for row in (1, 2):
        assert np.all(np.asarray(air.transmittance[row, 1] < air.transmittance[row, 0]))
        assert np.all(np.asarray(air.inscattered[row, 1] > air.inscattered[row, 0]))
    np.testing.assert_array_equal(hazed[0], air.inscattered[0])
    with pytest.raises(ValueError, match=r"distances_m must be >= 0"):
        skyjax.aerial_perspective(atm, sun, views, -depth, CONFIG)
    with pytest.raises(ValueError, match=r"must broadcast"):
        skyjax.aerial_perspective(atm, sun, views, jnp.ones(5), CONFIG)
    with pytest.raises(ValueError, match=r"image_radiance must have shape \[\.\.\., 3\]"):
        skyjax.haze_image(image[..., :2], depth, views, atm, sun, CONFIG)
    with pytest.raises(ValueError, match=r"samples must be an integer >= 1"):
        skyjax.aerial_perspective(atm, sun, views, depth, CONFIG, samples=0)
    with pytest.raises(NotImplementedError, match=r"ExactOrders\(orders=2\) is refused"):
        skyjax.aerial_perspective(atm, sun, views, depth, CONFIG.replace(scattering=skyjax.ExactOrders(orders=2)))
    # SkyConfig()'s method, DiscreteOrdinates, has no source along a path ending at a scene point:
    # refused by name; the aerial perspective's own default is the isotropic multiple scattering.
    with pytest.raises(NotImplementedError, match="DiscreteOrdinates is refused"):
        skyjax.aerial_perspective(atm, sun, views, depth, skyjax.SkyConfig())
    for function in (skyjax.aerial_perspective, skyjax.haze_image):
        assert inspect.signature(function).parameters["config"].default.scattering == skyjax.IsotropicMultiple()
