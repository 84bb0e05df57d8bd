"""The tables' sun rows (skyjax._sun_rows): the quadratic map, the twilight share and their inverse."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax import _sun_rows


def test_without_a_share_the_rows_are_the_quadratic_map():
    # e = e_low + span (a x^2 + (1 - a) x), a = 0.9, from 2 deg below the depression at which the
    # top of the atmosphere enters the shadow (acos(R / r_top), -7.84 deg for 6360 / 6420 km).
    atm = skyjax.Atmosphere.bruneton2017([550.0])
    low = -math.acos(6360.0 / 6420.0) - math.radians(2.0)
    x = np.linspace(0.0, 1.0, 32)
    expected = low + (math.pi / 2 - low) * (0.9 * x * x + 0.1 * x)
    np.testing.assert_allclose(np.asarray(_sun_rows.sun_row_elevations(atm, 32)), expected, atol=2e-6)


@pytest.mark.parametrize("share", [0.0, 0.45, 0.9])
def test_rows_rise_from_the_lowest_to_the_zenith_and_the_coordinate_inverts_them(share):
    atm = skyjax.Atmosphere.bruneton2017([550.0])
    rows = np.asarray(_sun_rows.sun_row_elevations(atm, 32, share))
    assert rows[0] == pytest.approx(float(_sun_rows.lowest_sun_elevation(atm))) and rows[-1] == pytest.approx(math.pi / 2)
    assert np.all(np.diff(rows) > 0)
    coordinate = np.asarray(_sun_rows.sun_row_coordinate(atm, jnp.sin(jnp.asarray(rows)), 32, share))
    np.testing.assert_allclose(coordinate, np.arange(32), atol=2e-3)


def test_the_share_puts_that_fraction_of_the_rows_under_the_twilight_distribution():
    # Between two elevations, the rows' fraction is (1 - s) times the quadratic map's plus s
    # times the normal distribution's (mean -3 deg, sigma 5 deg, cut at the lowest row and the
    # zenith), in closed form: here from -3 deg to the horizon.
    atm = skyjax.Atmosphere.bruneton2017([550.0])
    low = float(_sun_rows.lowest_sun_elevation(atm))

    def quadratic(e):
        y = (e - low) / (math.pi / 2 - low)
        return (math.sqrt(0.01 + 3.6 * y) - 0.1) / 1.8

    def normal(e):
        cdf = lambda v: 0.5 * math.erf((v - math.radians(-3.0)) / (math.radians(5.0) * math.sqrt(2.0)))  # noqa: E731
        return (cdf(e) - cdf(low)) / (cdf(math.pi / 2) - cdf(low))

    a, b = math.radians(-3.0), 0.0
    for share in (0.0, 0.45):
        count = 1001
        rows = np.asarray(_sun_rows.sun_row_elevations(atm, count, share))
        inside = np.count_nonzero((rows >= a) & (rows < b)) / (count - 1)
        expected = (1 - share) * (quadratic(b) - quadratic(a)) + share * (normal(b) - normal(a))
        assert inside == pytest.approx(expected, abs=2e-3), share
    # (With 32 rows, 0.45 puts 9 of them between -6 deg and the horizon, against 4 without.)


def test_the_rows_derivative_in_the_planet_radius_matches_finite_differences():
    # Found by bisection: the Newton step after it carries the derivative (a bisection alone has none).
    def total(radius):
        return jnp.sum(_sun_rows.sun_row_elevations(eqx.tree_at(lambda a: a.bottom_radius_m, atm, radius), 32, 0.45))

    with jax.enable_x64(True):
        atm = skyjax.Atmosphere.bruneton2017([550.0])
        radius = jnp.asarray(6_360_000.0, jnp.float64)
        grad = float(jax.grad(total)(radius))
        fd = float((total(radius + 100.0) - total(radius - 100.0)) / 200.0)
    assert grad == pytest.approx(fd, rel=1e-5) and grad != 0.0


def test_refuses_a_share_out_of_range():
    for share in (-0.1, 1.0, True, "half"):
        with pytest.raises(ValueError, match="twilight_share"):
            skyjax.DiscreteOrdinates(twilight_share=share)
