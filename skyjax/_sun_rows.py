"""The sun rows of the tables: sun elevations crowded toward the horizon and below it.

A table over the sun's elevation must follow a field that falls exponentially as the sun sinks
below the horizon (the lit air above a point thins out until the top of the atmosphere enters the
planet's shadow). Rows uniform in the sun's zenith cosine leave gaps of 7 degrees there; these rows
run from 2 degrees below the depression at which the top of the atmosphere enters the shadow
(-9.9 deg for the Earth's 60 km) to the zenith, 19 times denser at the lowest row than at the
zenith. Used by the discrete-ordinate tables, the isotropic multiple-scattering table and the exact
orders' tables with ``ExactOrders(sun_axis="horizon")``, which interpolate the field's magnitude
across rows in log (:func:`log_rows`; the exact orders with a monotone cubic, :func:`log_row_slopes`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erf

from ._safe import horizon_dip, safe_sqrt

# Share of the quadratic term in the sun-row map e(x) = e_low + span (a x^2 + (1 - a) x): rows
# 19 times denser at the lowest elevation than at the zenith.
_SUN_MAP_QUADRATIC = 0.9
# Margin below the depression at which the top of the atmosphere leaves the planet's shadow.
_SUN_ROW_MARGIN_RAD = np.deg2rad(2.0)
# Where a table's twilight share of its rows goes (sun_row_elevations): a normal distribution of
# the sun's elevation about 3 degrees below the horizon, 5 degrees wide (civil twilight, where the
# light at a point falls tenfold every few degrees as the sun sinks).
TWILIGHT_CENTRE_RAD = np.deg2rad(-3.0)
TWILIGHT_WIDTH_RAD = np.deg2rad(5.0)
# Bisection steps of the rows' elevations with a twilight share (the interval halves to 1e-12 of
# its width; one Newton step after it carries the derivative).
_BISECTION_STEPS = 40
# Floor of a table's logarithm, relative to its largest value: far below anything it holds where
# any air above a point is lit (the lowest sun row is dark).
LOG_FLOOR = 1e-12


def lowest_sun_elevation(atmosphere):
    """The lowest sun elevation of the tables [rad]: 2 degrees below the depression at which the
    top of the atmosphere enters the planet's shadow, ``-atan(sqrt(r_top^2 - R^2) / R)`` (-7.9 deg
    for the Earth's 60 km): below it no air above a point is lit."""
    R = atmosphere.bottom_radius_m
    top = atmosphere.top_altitude_m
    return -(horizon_dip(R, top) + _SUN_ROW_MARGIN_RAD)


def _quadratic_fraction(atmosphere, elevation):
    """The rows' quadratic map's fraction ``x`` in [0, 1] of sun elevations ``[...]`` [rad] (the
    inverse of ``e = e_low + span (a x^2 + (1 - a) x)``)."""
    low = lowest_sun_elevation(atmosphere)
    y = jnp.clip((elevation - low) / (0.5 * jnp.pi - low), 0.0, 1.0)
    a = _SUN_MAP_QUADRATIC
    # a x^2 + (1 - a) x = y: the root's argument is >= (1 - a)^2 > 0.
    return (jnp.sqrt((1.0 - a) ** 2 + 4.0 * a * y) - (1.0 - a)) / (2.0 * a)


def _twilight_fraction(atmosphere, elevation):
    """The share of the twilight distribution (:data:`TWILIGHT_CENTRE_RAD`,
    :data:`TWILIGHT_WIDTH_RAD`) between the lowest row and sun elevations ``[...]`` [rad], in [0, 1]."""
    low = lowest_sun_elevation(atmosphere)

    def cdf(e):
        return 0.5 * erf((e - TWILIGHT_CENTRE_RAD) / (TWILIGHT_WIDTH_RAD * np.sqrt(2.0)))

    e = jnp.clip(elevation, low, 0.5 * jnp.pi)
    return (cdf(e) - cdf(low)) / (cdf(0.5 * jnp.pi) - cdf(low))


def sun_row_fraction(atmosphere, elevation, twilight_share: float = 0.0):
    """Fraction ``x`` in [0, 1] of the way from the lowest sun row to the highest of sun elevations
    ``[...]`` [rad]: ``(1 - s) x_q + s x_t`` with ``x_q`` the quadratic map (rows 19 times denser at
    the lowest elevation than at the zenith) and ``x_t`` the twilight distribution's share below
    the elevation, ``s = twilight_share`` (static). Increasing; 0 at the lowest row, 1 at the zenith."""
    quadratic = _quadratic_fraction(atmosphere, elevation)
    if not twilight_share:
        return quadratic
    return (1.0 - twilight_share) * quadratic + twilight_share * _twilight_fraction(atmosphere, elevation)


def sun_row_elevations(atmosphere, count: int, twilight_share: float = 0.0):
    """Sun elevations of the tables' sun rows ``[count]`` [rad], from :func:`lowest_sun_elevation`
    to the zenith, at equal steps of :func:`sun_row_fraction`: without a twilight share
    ``e = e_low + span (a x^2 + (1 - a) x)`` with ``x`` uniform in [0, 1]; with one (static), the
    share ``twilight_share`` of the rows drawn toward civil twilight (about 3 degrees below the
    horizon), found by bisection and one Newton step (which carries the derivative in the
    atmosphere's geometry)."""
    low = lowest_sun_elevation(atmosphere)
    x = jnp.linspace(0.0, 1.0, count, dtype=low.dtype)
    if not twilight_share:
        a = _SUN_MAP_QUADRATIC
        return low + (0.5 * jnp.pi - low) * (a * x * x + (1.0 - a) * x)

    def fraction(e):
        return sun_row_fraction(atmosphere, e, twilight_share)

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        below = fraction(mid) < x
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    fixed = jax.lax.stop_gradient(low)
    lo, hi = jax.lax.fori_loop(0, _BISECTION_STEPS, bisect, (jnp.full_like(x, fixed), jnp.full_like(x, 0.5 * jnp.pi)))
    e = jax.lax.stop_gradient(0.5 * (lo + hi))
    # The fraction's slope is > 0 inside (the quadratic map's is >= 1 / (span (1 + a))); at the
    # clipped ends it may not be, and the double where keeps the discarded step's derivative finite.
    value, slope = jax.jvp(fraction, (e,), (jnp.ones_like(e),))
    positive = slope > 0.0
    e = e - jnp.where(positive, (value - x) / jnp.where(positive, slope, 1.0), 0.0)
    return jnp.clip(e, low, 0.5 * jnp.pi).at[0].set(low).at[-1].set(0.5 * jnp.pi)


def sun_row_coordinate(atmosphere, mu_s, count: int, twilight_share: float = 0.0):
    """Fractional sun row ``[...]`` in [0, count - 1] of sun zenith cosines ``mu_s [...]`` (the
    inverse of :func:`sun_row_elevations` with the same static ``twilight_share``; finite gradients
    everywhere)."""
    elevation = jnp.arctan2(mu_s, safe_sqrt((1.0 - mu_s) * (1.0 + mu_s)))
    x = sun_row_fraction(atmosphere, elevation, twilight_share)
    return jnp.clip(x * (count - 1), 0.0, count - 1)


def log_rows(values):
    """A non-negative table in the form interpolated in log across the sun rows:
    ``(log(max(values, 0) + floor), floor)`` with ``floor = LOG_FLOOR`` times its largest value (held
    out of the gradient; at least the dtype's smallest normal number, so that a table of zeros
    stays finite). The field falls about exponentially with the sun's depression: the isotropic
    table interpolates this logarithm linearly across rows (``a^(1 - f) b^f``), the exact orders'
    tables with a monotone cubic (:func:`log_row_slopes`); either less the floor."""
    tiny = jnp.finfo(values.dtype).tiny
    floor = jnp.maximum(LOG_FLOOR * jax.lax.stop_gradient(jnp.max(values)), tiny)
    return jnp.log(jnp.maximum(values, 0.0) + floor), floor


def log_row_slopes(log_values, axis: int):
    """Slopes ``d [...]`` of ``log_values`` along the sun-row ``axis`` (per row) for a monotone
    cubic Hermite interpolation across the rows (PCHIP, Fritsch and Carlson 1980, "Monotone
    piecewise cubic interpolation", SIAM J. Numer. Anal. 17, 238): at an interior row the harmonic
    mean of the two secants where they have the same sign, else 0; at the ends the one-sided
    three-point slope, limited as in Fritsch and Carlson. The interpolant stays between the two rows'
    values on every interval (no overshoot into negative or spurious light) and follows the bend of
    the field's logarithm, which falls ever faster as the sun sinks (linear in log, the twilight
    light between two rows 3.5 degrees apart comes out 20-25 % too dark)."""
    x = jnp.moveaxis(log_values, axis, 0)
    secant = x[1:] - x[:-1]  # [n - 1, ...]
    before, after = secant[:-1], secant[1:]
    same = before * after > 0.0
    # Double where: the discarded branch never divides by zero (no NaN in its gradient).
    total = jnp.where(same, before + after, 1.0)
    interior = jnp.where(same, 2.0 * before * after / total, 0.0)

    def end(s0, s1):
        d = 0.5 * (3.0 * s0 - s1)
        d = jnp.where(d * s0 <= 0.0, 0.0, d)
        return jnp.where((s0 * s1 <= 0.0) & (jnp.abs(d) > 3.0 * jnp.abs(s0)), 3.0 * s0, d)

    if x.shape[0] == 2:
        slopes = jnp.stack([secant[0], secant[0]])
    else:
        slopes = jnp.concatenate([end(secant[0], secant[1])[None], interior, end(secant[-1], secant[-2])[None]])
    return jnp.moveaxis(slopes, 0, axis)


def log_rows_at(stored, floor, slope, coordinate):
    """A table over the sun rows alone in its log form (:func:`log_rows`: ``stored [n, ...]``,
    ``floor``; ``slope`` from :func:`log_row_slopes` along axis 0) at fractional rows
    ``coordinate [...]`` in [0, n - 1] -> ``[..., ...]``: the monotone cubic of the logarithm
    (:func:`hermite_log_rows`), less the floor, never below 0."""
    i0 = jnp.clip(jnp.floor(coordinate).astype(jnp.int32), 0, stored.shape[0] - 2)
    f = (coordinate - i0).reshape(coordinate.shape + (1,) * (stored.ndim - 1))
    return jnp.maximum(hermite_log_rows(stored[i0], stored[i0 + 1], slope[i0], slope[i0 + 1], f) - floor, 0.0)


def hermite_log_rows(low, high, slope_low, slope_high, t):
    """Between two sun rows: ``exp`` of the cubic Hermite interpolant of the logarithms ``low``,
    ``high`` with slopes (per row) ``slope_low``, ``slope_high`` at the fraction ``t`` in [0, 1]."""
    t2 = t * t
    t3 = t2 * t
    return jnp.exp((2.0 * t3 - 3.0 * t2 + 1.0) * low + (t3 - 2.0 * t2 + t) * slope_low
                   + (3.0 * t2 - 2.0 * t3) * high + (t3 - t2) * slope_high)
