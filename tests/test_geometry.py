"""Directions, shells and the sample points of view rays, against independent geometry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._geometry import map_elevations
from skyjax._rays import Shells, ray_samples, shell_altitudes

from conftest import alien_atmosphere


def test_direction_convention():
    # Azimuth clockwise from north: 0 = north (+y), 90 = east (+x); elevation 90 = zenith.
    np.testing.assert_allclose(skyjax.sun_direction(0.0, 0.0), [0, 1, 0], atol=1e-7)
    np.testing.assert_allclose(skyjax.sun_direction(90.0, 0.0), [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(skyjax.sun_direction(123.0, 90.0), [0, 0, 1], atol=1e-7)
    az, el = skyjax.azimuth_elevation(skyjax.sun_direction(250.0, -20.0))
    assert np.rad2deg(float(az)) == pytest.approx(250.0, abs=1e-4)
    assert np.rad2deg(float(el)) == pytest.approx(-20.0, abs=1e-4)


def test_map_elevations_cover_range_and_crowd_at_horizon():
    el = np.rad2deg(map_elevations(32))
    assert el[0] == pytest.approx(0.0) and el[-1] == pytest.approx(90.0)
    steps = np.diff(el)
    assert np.all(steps > 0) and steps[0] < 0.2 * steps[-1]
    full = np.rad2deg(map_elevations(33, (-90, 90)))
    assert full[0] == pytest.approx(-90) and full[16] == pytest.approx(0.0, abs=1e-9) and full[-1] == pytest.approx(90)


@pytest.mark.parametrize("placement", ["quadratic", "uniform", "exponential"])
def test_shells_span_ground_to_top(x64, placement):
    atm = alien_atmosphere()
    h = np.asarray(shell_altitudes(atm, Shells(17, placement)))
    assert h[0] == pytest.approx(0.0, abs=1e-9) and h[-1] == pytest.approx(80_000.0, rel=1e-12)
    assert np.all(np.diff(h) > 0)


def _check_samples_on_rays(atm, h0, mu, config):
    s = ray_samples(atm, jnp.asarray(h0), jnp.asarray(mu), config)
    t, h = np.asarray(s.distance_m), np.asarray(s.altitude_m)
    R = float(atm.bottom_radius_m)
    r0 = R + h0
    # Independent geometry: the point at distance t has radius sqrt(r0^2 + 2 r0 mu t + t^2).
    r_geom = np.sqrt(r0**2 + 2 * r0 * np.asarray(mu)[:, None] * t + t**2)
    used = np.diff(t, axis=-1) > 0  # samples that bound a segment of non-zero length
    used = np.concatenate([used, np.zeros_like(used[:, :1])], axis=-1) | np.concatenate([np.zeros_like(used[:, :1]), used], axis=-1)
    np.testing.assert_allclose(np.where(used, r_geom - R, 0), np.where(used, h, 0), atol=1e-4, rtol=1e-9)
    assert np.all(np.diff(t, axis=-1) >= 0)
    return s, t, h


def test_sample_points_lie_on_the_rays(x64):
    atm = alien_atmosphere()
    mu = np.concatenate([np.linspace(-1, 1, 41), [-1e-4, 0.0, 1e-4]])
    for h0 in [0.0, 10.0, 8_000.0, 79_999.0]:
        _check_samples_on_rays(atm, h0, mu, Shells(12))


def test_ground_hit_ends_at_the_ground(x64):
    atm = alien_atmosphere()
    h0, mu = 5_000.0, np.array([-1.0, -0.5, -0.1])
    s, t, h = _check_samples_on_rays(atm, h0, mu, Shells(12))
    R = float(atm.bottom_radius_m)
    r0 = R + h0
    t_ground = -r0 * mu - np.sqrt(r0**2 * (mu**2 - 1) + R**2)  # textbook ray-sphere intersection
    assert np.all(np.asarray(s.hits_ground))
    np.testing.assert_allclose(t[:, -1], t_ground, rtol=1e-9)
    assert np.all(h[:, -1] == 0.0)


def test_ray_below_viewer_crosses_a_shell_twice_and_keeps_its_lowest_point(x64):
    # From 8 km, a ray slightly below the horizon dips to h_min > 0 and rises again: it crosses
    # every shell between h_min and 8 km twice, and the sample list contains h_min itself.
    atm = alien_atmosphere()
    h0, mu = 8_000.0, -0.03
    config = Shells(81, "uniform")  # shells every 1 km
    s, t, h = _check_samples_on_rays(atm, h0, np.array([mu]), config)
    R = float(atm.bottom_radius_m)
    h_min = (R + h0) * np.sqrt(1 - mu**2) - R
    assert 0 < h_min < 7_000.0
    assert not bool(s.hits_ground[0])
    assert np.min(h) == pytest.approx(h_min, abs=1e-3)
    for shell in [h_min + 1.0 - (h_min % 1000.0) + 999.0, 7_000.0]:
        crossings = np.sum(np.isclose(h[0], np.round(shell / 1000.0) * 1000.0, atol=1e-6) & (np.diff(np.concatenate([[-1.0], t[0]])) > 0))
        assert crossings == 2


def test_viewer_in_space_sees_nothing_or_the_limb(x64):
    atm = alien_atmosphere()
    h0 = 1_000_000.0
    R = float(atm.bottom_radius_m)
    r0 = R + h0
    mu_tangent_top = -np.sqrt(1 - (float(atm.top_radius_m) / r0) ** 2)
    mu = np.array([1.0, 0.0, mu_tangent_top + 0.01, mu_tangent_top - 0.005, -1.0])
    s, t, h = _check_samples_on_rays(atm, h0, mu, Shells(12))
    length = t[:, -1] - t[:, 0]
    assert length[0] == 0 and length[1] == 0 and length[2] == 0  # rays that miss the atmosphere
    assert length[3] > 0 and not bool(s.hits_ground[3])  # through the limb
    assert bool(s.hits_ground[4])
    # Entry into the atmosphere at the textbook distance.
    top = float(atm.top_radius_m)
    t_entry = -r0 * mu[4] - np.sqrt(r0**2 * (mu[4] ** 2 - 1) + top**2)
    assert t[4, 0] == pytest.approx(t_entry, rel=1e-9)


def test_sun_elevation_outside_its_range_is_refused():
    # An elevation past the zenith would silently turn the sun to the opposite azimuth.
    with pytest.raises(ValueError, match=r"elevation_deg must be in \[-90, 90\]"):
        skyjax.sun_direction(180.0, 95.0)
    with pytest.raises(ValueError, match="elevation_deg"):
        skyjax.sun_direction(180.0, float("nan"))
    np.testing.assert_allclose(np.asarray(skyjax.sun_direction(0.0, 90.0)), [0.0, 0.0, 1.0], atol=1e-7)


def test_empty_and_non_unit_inputs_are_refused_by_name(alien):
    sun = skyjax.sun_direction(0.0, 30.0)
    with pytest.raises(ValueError, match="view_directions must hold at least one direction"):
        skyjax.radiance(alien, sun, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="sun_direction must be a finite unit ENU vector"):
        skyjax.radiance(alien, np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 1.0]))


def test_traced_non_unit_sun_is_refused_inside_jit(alien):
    # The same rule holds on traced values: a jitted caller's non-unit sun vector is an error, not
    # a finite wrong radiance.
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=4, transmittance_shape=(8, 8))
    render = jax.jit(lambda s: skyjax.radiance(alien, s, jnp.array([0.0, 0.0, 1.0]), config))
    sun = skyjax.sun_direction(0.0, 30.0)
    assert np.all(np.isfinite(np.asarray(render(sun))))
    with pytest.raises(Exception, match="sun_direction must be a finite unit ENU vector"):
        jax.block_until_ready(render(2.0 * sun))
