"""The direction tables' grid: radiance over the spherically symmetric variables of a point.

The order tables (:mod:`skyjax._order_tables`) hold light arriving at, or scattered at, a point
as a function of four variables: the point's altitude ``h``, the zenith cosine ``mu`` of the
direction, the sun's zenith cosine ``mu_s`` and the cosine ``nu`` between the direction and the
sun. Layout of a table ``[n_h, n_mu, n_mus, n_nu, ...]``:

- altitude ``h = top x^2`` with ``x`` uniform in [0, 1] (:func:`table_altitudes`);
- zenith cosine split at the horizon of each altitude into directions that hit the ground (the
  first half of the axis) and directions that do not (the second half), each half quadratic in its
  coordinate with nodes crowding toward the horizon, where the radiance changes fastest
  (``mu - mu_horizon`` proportional to ``u^2``); never interpolated across the horizon;
- the sun axis, one of ``SUN_AXES``: ``"uniform"``, sun zenith cosines uniform in [``MU_S_MIN``, 1]
  (a sun further below the horizon lights nothing), interpolated linearly (the seed's); or
  ``"horizon"``, the sun rows of :mod:`skyjax._sun_rows` (from 2 degrees below the depression at
  which the top of the atmosphere enters the planet's shadow to the zenith, crowded toward the
  horizon and below it), interpolated across rows by a monotone cubic in log
  (:func:`skyjax._sun_rows.log_row_slopes`): in twilight the light at a point falls about tenfold
  over the 5 degrees between two uniform rows, ever faster as the sun sinks, which linear
  interpolation overestimates and linear interpolation in log underestimates;
- ``nu`` uniform in [-1, 1].

:func:`node_directions` is the coordinate map (the directions of the nodes);
:func:`table_coordinates` its inverse (the fractional node indices of any point and direction),
used by :func:`lookup_direction_table`. Ground irradiance tables are over the same sun axis
(:func:`lookup_sun_table`). A :class:`DirectionTable` holds a table in the form its sun axis is
interpolated in.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._safe import safe_divide, safe_sqrt
from ._sun_rows import hermite_log_rows, log_row_slopes, log_rows, log_rows_at, sun_row_coordinate, sun_row_elevations

MU_S_MIN = -0.3
SUN_AXES = ("uniform", "horizon")
_HORIZON_GAP = 1e-5  # nodes on either side of the horizon, just off the grazing ray


def horizon_mu(atmosphere, altitude_m):
    """Zenith cosine of the horizon seen from altitude ``h`` (the ray tangent to the ground)."""
    R = atmosphere.bottom_radius_m
    return -safe_sqrt(altitude_m * (2.0 * R + altitude_m)) / (R + altitude_m)


def mu_from_fraction(atmosphere, altitude_m, u, half):
    """Zenith cosine of column fraction ``u`` in [0, 1] of the ground (``half == 0``) or the sky
    (``half == 1``) half of the zenith-cosine axis."""
    mu_h = horizon_mu(atmosphere, altitude_m)
    ground = mu_h - _HORIZON_GAP - (mu_h - _HORIZON_GAP + 1.0) * (1.0 - u) ** 2
    sky = mu_h + _HORIZON_GAP + (1.0 - mu_h - _HORIZON_GAP) * u**2
    return jnp.where(half == 0, ground, sky)


def table_altitudes(atmosphere, n_h):
    """Altitudes of a direction table's rows, ``h = top x^2`` with ``x`` uniform in [0, 1] [m]."""
    x = jnp.linspace(0.0, 1.0, n_h, dtype=atmosphere.bottom_radius_m.dtype)
    return atmosphere.top_altitude_m * x * x


class DirectionTable(eqx.Module):
    """A table over the direction grid ``[n_h, n_mu, n_mus, n_nu, *C]``, or over the sun axis alone
    ``[n_mus, *C]``, in the form its sun axis is interpolated in: ``stored`` is the values (``sun_axis
    == "uniform"``; ``floor`` and ``slope`` None) or ``log(values + floor)`` (``"horizon"``,
    :func:`log_rows`) with ``slope`` its monotone cubic's slopes across the sun rows, per row
    (:func:`log_row_slopes`; same shape)."""

    stored: jax.Array
    floor: jax.Array | None
    slope: jax.Array | None
    sun_axis: str = eqx.field(static=True, default="uniform")


def direction_table(values, sun_axis: str, sun_dim: int = 2) -> DirectionTable:
    """The :class:`DirectionTable` of non-negative ``values`` on the grid of ``sun_axis``, whose
    sun axis is ``values``' dimension ``sun_dim`` (2 for a direction table, 0 for a table over the
    sun axis alone)."""
    if sun_axis == "uniform":
        return DirectionTable(stored=values, floor=None, slope=None, sun_axis=sun_axis)
    stored, floor = log_rows(values)
    return DirectionTable(stored=stored, floor=floor, slope=log_row_slopes(stored, sun_dim), sun_axis=sun_axis)


def table_sun_cosines(atmosphere, n_mus, sun_axis: str = "uniform"):
    """Sun zenith cosines of the tables' sun axis ``[n_mus]``."""
    if sun_axis == "uniform":
        return jnp.linspace(MU_S_MIN, 1.0, n_mus, dtype=atmosphere.bottom_radius_m.dtype)
    return jnp.sin(sun_row_elevations(atmosphere, n_mus))


def sun_coordinate(atmosphere, mu_s, n_mus, sun_axis: str = "uniform"):
    """Fractional sun column ``[...]`` in [0, n_mus - 1] of sun zenith cosines ``mu_s [...]`` (the
    inverse of :func:`table_sun_cosines`; held at the ends)."""
    if sun_axis == "uniform":
        return jnp.clip((mu_s - MU_S_MIN) / (1.0 - MU_S_MIN), 0.0, 1.0) * (n_mus - 1)
    return sun_row_coordinate(atmosphere, mu_s, n_mus)


def node_directions(atmosphere, altitude_m, shape, sun_axis: str = "uniform"):
    """View ``[n_mu, 1, 1, 3]`` and sun ``[n_mu, n_mus, n_nu, 3]`` unit vectors of the table nodes
    at one altitude (the view depends on the zenith cosine alone: it broadcasts against the sun).

    The view lies in the x-z plane; where a grid ``nu`` is out of reach of its ``(mu, mu_s)``
    (``|nu - mu mu_s| > sin sin``) the sun is put at the nearest reachable azimuth.
    """
    _, n_mu, n_mus, n_nu = shape
    half = n_mu // 2
    dtype = atmosphere.bottom_radius_m.dtype
    u = jnp.linspace(0.0, 1.0, half, dtype=dtype)
    halves = jnp.concatenate([jnp.zeros(half, jnp.int32), jnp.ones(half, jnp.int32)])
    mu = mu_from_fraction(atmosphere, altitude_m, jnp.concatenate([u, u]), halves)[:, None, None]  # [n_mu, 1, 1]
    ms = table_sun_cosines(atmosphere, n_mus, sun_axis)[None, :, None]
    nu = jnp.linspace(-1.0, 1.0, n_nu, dtype=dtype)[None, None, :]
    sin_v = safe_sqrt((1.0 - mu) * (1.0 + mu))
    sin_s = safe_sqrt((1.0 - ms) * (1.0 + ms))
    sx = jnp.clip(safe_divide(nu - mu * ms, sin_v), -sin_s, sin_s)
    sy = safe_sqrt(sin_s * sin_s - sx * sx)
    view = jnp.stack(jnp.broadcast_arrays(sin_v, jnp.zeros_like(mu), mu), axis=-1)
    sun = jnp.stack(jnp.broadcast_arrays(sx, sy, ms * jnp.ones_like(sx)), axis=-1)
    return view, sun


def table_coordinates(atmosphere, shape, altitude_m, mu, mu_s, nu, sun_axis: str = "uniform"):
    """Inverse of the coordinate map: fractional node indices of points ``[...]``.

    Returns the four coordinates (altitude row, column within the half, sun column, nu column),
    each in ``[0, n - 1]`` of its axis, and the offset of the half (0 toward the ground, ``n_mu / 2``
    toward the sky) ``[...]``.
    """
    n_h, n_mu, n_mus, n_nu = shape
    half = n_mu // 2
    top = atmosphere.top_altitude_m
    mu_h = horizon_mu(atmosphere, altitude_m)
    ground = mu < mu_h
    below = jnp.clip((mu_h - _HORIZON_GAP - mu) / (mu_h - _HORIZON_GAP + 1.0), 0.0, 1.0)
    above = jnp.clip((mu - mu_h - _HORIZON_GAP) / (1.0 - mu_h - _HORIZON_GAP), 0.0, 1.0)
    u_mu = jnp.where(ground, 1.0 - safe_sqrt(below), safe_sqrt(above))
    coords = (
        safe_sqrt(jnp.clip(altitude_m / top, 0.0, 1.0)) * (n_h - 1),
        jnp.clip(u_mu, 0.0, 1.0) * (half - 1),
        sun_coordinate(atmosphere, mu_s, n_mus, sun_axis),
        jnp.clip((nu + 1.0) * 0.5, 0.0, 1.0) * (n_nu - 1),
    )
    return coords, jnp.where(ground, 0, half)


def lookup_direction_table(table: DirectionTable, atmosphere, altitude_m, mu, mu_s, nu):
    """Lookup of a direction table ``table [n_h, n_mu, n_mus, n_nu, *C]`` at altitude ``h`` [m],
    direction zenith cosine ``mu``, sun zenith cosine ``mu_s`` and direction-sun cosine ``nu`` (all
    ``[...]``) -> ``[..., *C]``: quadrilinear on the uniform sun axis; on the horizon rows linear
    across the other three axes and, between the two sun rows of each of their corners, the
    monotone cubic of the logarithm (:func:`hermite_log_rows`), less the floor. Never interpolates
    across the horizon."""
    values = table.stored
    n_h, n_mu, n_mus, n_nu = values.shape[:4]
    coords, offset = table_coordinates(atmosphere, values.shape[:4], altitude_m, mu, mu_s, nu, table.sun_axis)
    sizes = [n_h, n_mu // 2, n_mus, n_nu]
    index, frac = [], []
    for c, n in zip(coords, sizes):
        i0 = jnp.clip(jnp.floor(c).astype(jnp.int32), 0, n - 2)
        index.append(i0)
        frac.append(c - i0)
    extra = (None,) * (values.ndim - 4)
    total = 0.0
    if table.sun_axis == "uniform":
        for corner in range(16):
            bits = [(corner >> k) & 1 for k in range(4)]
            weight = 1.0
            for b, f in zip(bits, frac):
                weight = weight * (f if b else 1.0 - f)
            value = values[index[0] + bits[0], offset + index[1] + bits[1], index[2] + bits[2], index[3] + bits[3]]
            total = total + weight[(...,) + extra] * value
        return total
    f_sun = frac[2][(...,) + extra]
    for corner in range(8):
        bits = [(corner >> k) & 1 for k in range(3)]
        weight = 1.0
        for b, f in zip(bits, (frac[0], frac[1], frac[3])):
            weight = weight * (f if b else 1.0 - f)
        i_h, i_mu, i_nu = index[0] + bits[0], offset + index[1] + bits[1], index[3] + bits[2]
        low, high = values[i_h, i_mu, index[2], i_nu], values[i_h, i_mu, index[2] + 1, i_nu]
        d_low, d_high = table.slope[i_h, i_mu, index[2], i_nu], table.slope[i_h, i_mu, index[2] + 1, i_nu]
        total = total + weight[(...,) + extra] * hermite_log_rows(low, high, d_low, d_high, f_sun)
    return jnp.maximum(total - table.floor, 0.0)


def lookup_sun_table(table: DirectionTable, atmosphere, mu_s):
    """Interpolation of a table over the sun axis alone, ``table [n_mus, L]``, at sun zenith cosines
    ``[...]`` -> ``[..., L]`` (held at the ends): linear on the uniform axis, the monotone cubic in
    log on the horizon rows."""
    values = table.stored
    n = values.shape[0]
    c = sun_coordinate(atmosphere, mu_s, n, table.sun_axis)
    if table.sun_axis != "uniform":
        return log_rows_at(values, table.floor, table.slope, c)
    i0 = jnp.clip(jnp.floor(c).astype(jnp.int32), 0, n - 2)
    f = (c - i0)[..., None]
    return values[i0] * (1.0 - f) + values[i0 + 1] * f
