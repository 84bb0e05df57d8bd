"""A cheaper treatment of all scattering orders >= 2: an isotropic multiple-scattering table.

After Hillaire 2020 ("A scalable and production ready sky and atmosphere rendering technique",
EGSR, doi:10.1111/cgf.14050). At a point ``x`` (altitude ``h``, sun zenith cosine ``mu_s``),
rays in ``N`` directions ``omega_j`` (a Fibonacci lattice on the sphere, equal weights) give

- the second-order light arriving at ``x``, assuming an isotropic phase function at the first
  scattering: ``L2(x) = mean_j [ integral sigma_s T_view T_sun V dt / (4 pi)
  + T_view(ground) (albedo / pi) E_sun(ground) ]``;
- the fraction of isotropic light at ``x`` that is scattered again before it leaves:
  ``f(x) = mean_j integral sigma_s T_view dt``;

and every order >= 2 is summed as a geometric series, ``psi(x) = L2(x) / (1 - f(x))``, the mean
radiance (1/sr per unit solar irradiance) arriving at ``x`` through multiple scattering. The
view-ray integral then adds the isotropic source ``sigma_s(x) psi(x)``, and a ground seen at the end
of a ray reflects ``(albedo / pi) (E_sun + pi psi)``.

It is exact for neither the angular shape of multiply scattered light nor its orders, but it costs
one small table over (altitude, sun zenith) and adds one lookup per sample point.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import scattering_per_species
from ._integrator import direct_ground_irradiance, ground_reflection, trace_rays
from ._quadrature import fibonacci_directions
from ._rays import Shells
from ._safe import safe_sqrt
from ._sun_rows import log_rows, sun_row_coordinate, sun_row_elevations
from ._transmittance import TransmittanceTable


class MultipleScatteringTable(eqx.Module):
    """``log_psi [n_h, n_sun, L]``: the log of the mean multiply scattered radiance psi [1/sr]
    plus ``floor`` (:func:`skyjax._sun_rows.log_rows`) over altitude ``h = top x^2`` (``x``
    uniform in [0, 1]) and the sun rows of :mod:`skyjax._sun_rows` (crowded toward the horizon and below it, where
    psi falls exponentially as the sun sinks; interpolated in log across them)."""

    log_psi: jax.Array
    floor: jax.Array


def isotropic_multiple_scattering_table(atmosphere, table: TransmittanceTable, shape: tuple[int, int], directions: int,
                                         shells: Shells, species, ground: bool, shadow: bool) -> MultipleScatteringTable:
    """Precompute :class:`MultipleScatteringTable` on ``shape`` (altitudes, sun zenith cosines),
    with ``directions`` rays per node through ``shells``, for the static ``species`` (its
    scatterers scatter), a Lambertian ground when ``ground`` and the planet's shadow when
    ``shadow``."""
    n_h, n_mus = shape
    dtype = atmosphere.bottom_radius_m.dtype
    x = jnp.linspace(0.0, 1.0, n_h, dtype=dtype)
    altitude = atmosphere.top_altitude_m * x * x
    elevation = sun_row_elevations(atmosphere, n_mus)  # from the atmosphere's geometry: differentiated
    sun = jnp.stack([jnp.cos(elevation), jnp.zeros_like(elevation), jnp.sin(elevation)], axis=-1)
    views = jnp.asarray(fibonacci_directions(directions), dtype=dtype)
    scatterers = tuple(s for s in species if s != "ozone")

    def per_altitude(h):
        rays = trace_rays(atmosphere, table, sun[:, None, :], views[None, :, :], h, shells, species, shadow)  # [n_mus, N]
        beta = scattering_per_species(atmosphere, scatterers).T  # [L, n]
        inscattered = jnp.sum(rays.sun_segments * beta, axis=(-3, -1)) / (4.0 * jnp.pi)  # [n_mus, N, L]
        if ground:
            inscattered = inscattered + ground_reflection(rays, direct_ground_irradiance(rays), atmosphere.ground_albedo)
        transfer = jnp.sum(rays.view_segments * beta, axis=(-3, -1))
        second = jnp.mean(inscattered, axis=-2)  # [n_mus, L]
        fraction = jnp.mean(transfer, axis=-2)
        return second / jnp.maximum(1.0 - fraction, 1e-6)

    # Checkpointed: a linearised or differentiated table keeps each altitude's inputs and
    # recomputes its rays, instead of holding every altitude's rays at once.
    psi = jax.lax.map(jax.checkpoint(per_altitude), altitude)
    log_psi, floor = log_rows(psi)
    return MultipleScatteringTable(log_psi=log_psi, floor=floor)


def lookup_multiple_scattering(ms: MultipleScatteringTable, atmosphere, altitude_m, mu_s):
    """``psi`` ``[..., L]`` at altitudes [m] and sun zenith cosines ``[...]``: bilinear in the log
    of the table (a product of powers of the four nodes), less the floor."""
    n_h, n_sun = ms.log_psi.shape[:2]
    x = safe_sqrt(jnp.clip(altitude_m / atmosphere.top_altitude_m, 0.0, 1.0))
    u = jnp.clip(x * (n_h - 1), 0.0, n_h - 1)
    v = sun_row_coordinate(atmosphere, mu_s, n_sun)
    i0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, n_h - 2)
    j0 = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, n_sun - 2)
    fu = (u - i0)[..., None]
    fv = (v - j0)[..., None]
    p = ms.log_psi
    log_psi = ((1 - fu) * ((1 - fv) * p[i0, j0] + fv * p[i0, j0 + 1])
               + fu * ((1 - fv) * p[i0 + 1, j0] + fv * p[i0 + 1, j0 + 1]))
    return jnp.maximum(jnp.exp(log_psi) - ms.floor, 0.0)
