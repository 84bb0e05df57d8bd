"""The transmittance table: column densities from any point to the top of the atmosphere.

For a point at altitude ``h`` and a direction of zenith cosine ``mu`` that does not hit the
ground, the table stores the column density of each species along the ray to the top,
``N_s(h, mu) = integral_0^d rho_s(h(t)) dt`` [m]. The optical depth at any wavelength is then
``tau = sum_s N_s k_s(lambda)`` (:func:`~skyjax._atmosphere.extinction_per_species`), so the
table depends on the profiles (scale heights, radii) but not on the coefficients: changing the
aerosol density or a scattering coefficient needs no new table.

Parametrisation (Bruneton 2017, "Precomputed atmospheric scattering: a new implementation"):
with ``H = sqrt(top^2 - R^2)`` and ``rho = sqrt(r^2 - R^2)``, ``x_r = rho / H`` and
``x_mu = (d - d_min) / (d_max - d_min)`` with ``d_min = top - r``, ``d_max = rho + H``; both are in
[0, 1] and spread the table's resolution where transmittance varies fastest (near the horizon).
:func:`uv_from_altitude_mu` is the coordinate map, :func:`altitude_mu_from_uv` its inverse.

The table holds ``log(N_s + eps_s)`` rather than ``N_s``: columns of exponential profiles vary
exponentially with altitude, so their logarithm interpolates linearly with far smaller error
(``eps_s`` = 1e-6 of a scale height keeps the logarithm finite where ``N_s = 0``, at the top; it
changes optical depths by less than 1e-6 of a vertical column).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import SPECIES, extinction_per_species, scale_heights
from ._rays import column_to_top, distance_to_top, sun_visible_fraction
from ._safe import safe_divide, safe_sqrt


class TransmittanceTable(eqx.Module):
    """Logarithms of the column densities to the top, ``log(N + eps)`` ``[species, n_r, n_mu]``
    (N and eps in m), and ``eps [species]`` [m]; ``species`` (static) names them: by default
    ("rayleigh", "aerosol", "ozone"), fewer when a configuration drops an effect."""

    log_column: jax.Array
    epsilon_m: jax.Array
    species: tuple = eqx.field(static=True, default=SPECIES)


def _horizon_radius(atmosphere):
    R = atmosphere.bottom_radius_m
    top = atmosphere.top_altitude_m
    return safe_sqrt(top * (2.0 * R + top))  # H = sqrt(top_r^2 - R^2)


def uv_from_altitude_mu(atmosphere, altitude_m, mu):
    """Table coordinates (x_r, x_mu) in [0, 1] of a point and direction (clamped to the table)."""
    R = atmosphere.bottom_radius_m
    H = _horizon_radius(atmosphere)
    h = jnp.clip(altitude_m, 0.0, atmosphere.top_altitude_m)
    rho = safe_sqrt(h * (2.0 * R + h))
    d = distance_to_top(atmosphere, h, mu)
    d_min = atmosphere.top_altitude_m - h
    d_max = rho + H
    x_mu = safe_divide(d - d_min, d_max - d_min)
    return rho / H, jnp.clip(x_mu, 0.0, 1.0)


def altitude_mu_from_uv(atmosphere, x_r, x_mu):
    """Inverse of :func:`uv_from_altitude_mu`: (altitude [m], mu) of table coordinates."""
    R = atmosphere.bottom_radius_m
    H = _horizon_radius(atmosphere)
    rho = H * x_r
    r = jnp.sqrt(rho * rho + R * R)
    altitude = jnp.minimum(rho * rho / (r + R), atmosphere.top_altitude_m)  # r - R without cancellation
    d_min = atmosphere.top_altitude_m - altitude
    d_max = rho + H
    d = d_min + x_mu * (d_max - d_min)
    # mu = (H^2 - rho^2 - d^2) / (2 r d), with H^2 - rho^2 = top_r^2 - r^2 = d_min (d_min + 2 r) so that
    # the ray straight up (d = d_min) gets mu = 1 exactly, even at the top where d_min -> 0.
    mu = safe_divide(d_min * (d_min + 2.0 * r) - d * d, 2.0 * r * d)
    mu = jnp.where(d > 0, mu, 1.0)
    return altitude, jnp.clip(mu, -1.0, 1.0)


def transmittance_table(atmosphere, shape: tuple[int, int] = (64, 128), steps: int = 32,
                        species: tuple[str, ...] = SPECIES) -> TransmittanceTable:
    """Precompute the column-density table on the (x_r, x_mu) grid of ``shape`` (altitudes, zenith
    cosines), each node's column by :func:`~skyjax._rays.column_to_top` with ``steps`` segments,
    for the static ``species``."""
    n_r, n_mu = shape
    dtype = atmosphere.bottom_radius_m.dtype
    x_r = jnp.linspace(0.0, 1.0, n_r, dtype=dtype)
    x_mu = jnp.linspace(0.0, 1.0, n_mu, dtype=dtype)
    altitude, mu = altitude_mu_from_uv(atmosphere, x_r[:, None], x_mu[None, :])
    column = column_to_top(atmosphere, altitude, mu, steps, species)
    epsilon = _column_epsilon(atmosphere, species)
    return TransmittanceTable(log_column=jnp.moveaxis(jnp.log(column + epsilon), -1, 0), epsilon_m=epsilon,
                              species=species)


def _column_epsilon(atmosphere, species=SPECIES):
    scales = [scale_heights(atmosphere, species)]
    if "ozone" in species:
        scales.append(atmosphere.ozone_half_width_m[None])
    return 1e-6 * jnp.concatenate(scales)


def _table_cell(table: TransmittanceTable, atmosphere, altitude_m, mu):
    """The table cell of points ``[...]``: its lower corner's indices (altitude row, x_mu column)
    and the fractions ``fu``, ``fv`` past it."""
    x_r, x_mu = uv_from_altitude_mu(atmosphere, altitude_m, mu)
    n_r, n_mu = table.log_column.shape[1:]
    u = jnp.clip(x_r * (n_r - 1), 0.0, n_r - 1)
    v = jnp.clip(x_mu * (n_mu - 1), 0.0, n_mu - 1)
    i0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, n_r - 2)
    j0 = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, n_mu - 2)
    return i0, j0, u - i0, v - j0


def lookup_column_to_top(table: TransmittanceTable, atmosphere, altitude_m, mu):
    """Column densities ``[..., species]`` [m] to the top, bilinearly interpolated from the table.

    Directions below the horizon get the horizon's value (callers multiply by the visible fraction
    of the sun, which is 0 there).
    """
    i0, j0, fu, fv = _table_cell(table, atmosphere, altitude_m, mu)
    fu, fv = fu[..., None], fv[..., None]
    # Interpolate log N along altitude (exponential there) and N itself along x_mu (about
    # linear in the distance to the top there).
    table_last = jnp.moveaxis(table.log_column, 0, -1)  # [n_r, n_mu, species]

    def along_r(j):
        return jnp.exp((1.0 - fu) * table_last[i0, j] + fu * table_last[i0 + 1, j])

    column = (1.0 - fv) * along_r(j0) + fv * along_r(j0 + 1)
    return jnp.maximum(column - table.epsilon_m, 0.0)


def lookup_column_to_top_rows(table: TransmittanceTable, atmosphere, altitude_m, mu):
    """:func:`lookup_column_to_top` for ``M`` directions at each of a batch of points: altitudes
    ``altitude_m [...]``, zenith cosines ``mu [..., M]`` -> columns ``[species, ..., M]`` [m].

    The same interpolation, in an order that shares what depends on the altitude alone: each
    point's two table rows are interpolated in ``log N`` across altitude once, for every column of
    the table (``exp`` at ``n_mu`` columns of a point instead of at four corners of each of its
    ``M`` directions), then each direction reads its two columns (the seed's single-scattering
    table: 128 suns at each sample of a node's ray). The species lead, the directions come last:
    XLA's CPU loops vectorise along the last axis. (XLA fuses the rows' ``exp`` into the gathers
    that read them: 5 % faster than four corners per direction in the same layout, docs/speed.md.)"""
    i0, j0, fu, fv = _table_cell(table, atmosphere, altitude_m[..., None], mu)
    row = i0[..., 0]  # i0 and fu are [..., 1]: the point's altitude row and the fraction past it
    species = table.log_column.shape[0]
    # [species, ..., n_mu]: log N interpolated across altitude at every column of the point's rows
    rows = jnp.exp((1.0 - fu) * table.log_column[:, row] + fu * table.log_column[:, row + 1])

    def at(j):
        return jnp.take_along_axis(rows, jnp.broadcast_to(j, (species,) + j.shape), axis=-1)

    column = (1.0 - fv) * at(j0) + fv * at(j0 + 1)
    return jnp.maximum(column - table.epsilon_m.reshape((species,) + (1,) * (column.ndim - 1)), 0.0)


def sun_illumination(atmosphere, table: TransmittanceTable, altitude_m, mu_s, shadow: bool = True):
    """The sun seen from points of altitude ``h`` and sun zenith cosine ``mu_s``: column densities to
    the top ``[..., species]`` [m] (for the table's species), optical depth to the sun ``[..., L]``
    [-] and visible fraction of the sun's disk ``[...]`` [-] (``shadow=False``: 1 everywhere, the
    planet casting no shadow)."""
    column = lookup_column_to_top(table, atmosphere, altitude_m, mu_s)
    tau_sun = column @ extinction_per_species(atmosphere, table.species)
    visible = sun_visible_fraction(atmosphere, altitude_m, mu_s) if shadow else jnp.ones_like(mu_s)
    return column, tau_sun, visible
