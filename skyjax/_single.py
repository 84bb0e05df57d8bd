"""Single scattering as the seed's tabulated maps, and their shell accumulation.

For a view ray with sample points ``P_i`` (where it crosses the shells, :class:`RaySamples`), the
single-scattered radiance per unit solar irradiance [1/sr] is

    L = sum_s P_s(nu) beta_s integral rho_s(t) T_sun(t) V(t) T_view(t) dt,

with ``s`` in {Rayleigh, aerosol}, ``nu`` the cosine between view and sun (the phase maps),
``rho_s`` the density map, ``T_sun`` and ``V`` the illumination map (transmittance to the sun from
the table, times the visible fraction of the sun's disk: 0 in the planet's shadow), ``T_view``
the attenuation map (transmittance back to the viewer).

Quadrature: between consecutive sample points the integrand is a product of exponentials,
``rho_s T_sun T_view = exp(g_s)`` with ``g_s = -h / H_s - tau_sun - tau_view``, known in closed form
at each point. Each segment is integrated with ``log f`` linear in ``t``
(:func:`~skyjax._safe.loglinear_segment_integral`): exact for an exponential integrand, second
order otherwise, never overflowing. The segment integrals are the scattering maps; summing them
over the samples is the shell accumulation.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import (
    exponential_log_density,
    extinction_per_species,
    ozone_density,
    scale_heights,
    scattering_per_species,
)
from ._config import SkyConfig
from ._geometry import RaySamples, ray_samples
from ._phase import mie_phase, rayleigh_phase
from ._safe import disk_fraction_above, loglinear_segment_integral, safe_sqrt
from ._transmittance import TransmittanceTable, lookup_column_to_top


class ScatteringMaps(eqx.Module):
    """Every map of the single-scattering computation for a batch of view rays ``[...]``.

    Fields (``S`` samples per ray, ``L`` wavelengths):
        samples: the sample points (:class:`RaySamples`), ``[..., S]``.
        density: relative densities ``[..., S, 3]`` (Rayleigh, aerosol, ozone) [-].
        illumination: sunlight reaching each sample, ``T_sun * V``, ``[..., S, L]`` [-].
        rayleigh_phase, mie_phase: phase maps ``[...]`` [1/sr].
        attenuation: transmittance from each sample back to the viewer ``[..., S, L]`` [-].
        scattering: radiance scattered toward the viewer by each segment (sample ``i`` to
            ``i + 1``; the last slot is 0), Rayleigh and aerosol summed, ``[..., S, L]`` [1/sr].
        radiance: the shell accumulation, ``scattering.sum(axis=-2)``, ``[..., L]`` [1/sr].
    """

    samples: RaySamples
    density: jax.Array
    illumination: jax.Array
    rayleigh_phase: jax.Array
    mie_phase: jax.Array
    attenuation: jax.Array
    scattering: jax.Array
    radiance: jax.Array


def view_ray_columns(atmosphere, samples: RaySamples):
    """Density map and column densities from the viewer to each sample, segment by segment.

    Returns ``log_rho [..., S, 2]`` (Rayleigh, aerosol), ``density [..., S, 3]`` (with ozone) and
    the cumulative column ``[..., S, 3]`` [m] (0 at the first sample).
    """
    h = samples.altitude_m
    heights = scale_heights(atmosphere)
    log_rho = jnp.stack([exponential_log_density(h, heights[0]), exponential_log_density(h, heights[1])], axis=-1)
    rho_ozone = ozone_density(atmosphere, h)
    density = jnp.concatenate([jnp.exp(log_rho), rho_ozone[..., None]], axis=-1)
    dt = jnp.diff(samples.distance_m, axis=-1)[..., None]
    segment_column = jnp.concatenate(
        [
            loglinear_segment_integral(log_rho[..., :-1, :], log_rho[..., 1:, :], dt),
            0.5 * (rho_ozone[..., :-1, None] + rho_ozone[..., 1:, None]) * dt,
        ],
        axis=-1,
    )
    # Running sum along the ray (a log-depth scan: faster than cumsum on CPU).
    running = jax.lax.associative_scan(jnp.add, segment_column, axis=segment_column.ndim - 2)
    column = jnp.concatenate([jnp.zeros_like(segment_column[..., :1, :]), running], axis=-2)
    return log_rho, density, column


def sun_visible_fraction(atmosphere, altitude_m, mu_s):
    """Fraction of the sun's disk above the geometric horizon of a point ``[...]`` [-].

    The sun's centre is at angle ``e`` above the horizon with
    ``sin e = (mu_s R + sqrt(1 - mu_s^2) rho) / r`` (``rho = sqrt(r^2 - R^2)``); the visible fraction
    of a disk of angular radius ``a`` is that of a circle cut at height ``sin(e) / a``.
    """
    R = atmosphere.bottom_radius_m
    r = R + altitude_m
    rho = safe_sqrt(altitude_m * (2.0 * R + altitude_m))
    sin_e = (mu_s * R + safe_sqrt((1.0 - mu_s) * (1.0 + mu_s)) * rho) / r
    return disk_fraction_above(sin_e / atmosphere.sun_angular_radius_rad)


def illumination(atmosphere, table: TransmittanceTable, altitude_m, mu_s):
    """Optical depth to the sun ``[..., L]`` [-] and visible fraction of the sun ``[...]`` [-]."""
    column = lookup_column_to_top(table, atmosphere, altitude_m, mu_s)
    tau_sun = column @ extinction_per_species(atmosphere)
    return tau_sun, sun_visible_fraction(atmosphere, altitude_m, mu_s)


def single_scattering_maps(
    atmosphere,
    table: TransmittanceTable,
    sun_direction,
    view_directions,
    viewer_altitude_m,
    config: SkyConfig,
) -> ScatteringMaps:
    """All single-scattering maps for view directions ``[..., 3]`` (ENU unit vectors)."""
    R = atmosphere.bottom_radius_m
    mu = view_directions[..., 2]
    nu = jnp.clip(view_directions @ sun_direction, -1.0, 1.0)
    mu_s0 = sun_direction[2]
    samples = ray_samples(atmosphere, viewer_altitude_m, mu, config)
    t, h = samples.distance_m, samples.altitude_m

    log_rho, density, column_view = view_ray_columns(atmosphere, samples)
    dt = jnp.diff(t, axis=-1)[..., None]  # [..., S-1, 1]
    tau_view = column_view @ extinction_per_species(atmosphere)  # [..., S, L]

    # Illumination map: the sun's zenith cosine at each sample, mu_s = (r0 mu_s0 + t nu) / r.
    r0 = R + viewer_altitude_m
    mu_s = jnp.clip((r0 * mu_s0 + t * nu[..., None]) / (R + h), -1.0, 1.0)
    tau_sun, visible = illumination(atmosphere, table, h, mu_s)

    # Scattering maps: log-linear segments of exp(g_s), g_s = log rho_s - tau_sun - tau_view.
    g = log_rho[..., None, :] - (tau_sun + tau_view)[..., :, None]  # [..., S, L, 2]
    mean_visible = 0.5 * (visible[..., :-1] + visible[..., 1:])[..., None, None]
    segment = loglinear_segment_integral(g[..., :-1, :, :], g[..., 1:, :, :], dt[..., None]) * mean_visible
    phases = jnp.stack([rayleigh_phase(nu), mie_phase(atmosphere.mie_phase_function, nu, atmosphere.mie_g)], axis=-1)
    weights = scattering_per_species(atmosphere).T * phases[..., None, :]  # [..., L, 2]
    scattering = jnp.sum(segment * weights[..., None, :, :], axis=-1)  # [..., S-1, L]
    scattering = jnp.concatenate([scattering, jnp.zeros_like(scattering[..., :1, :])], axis=-2)

    return ScatteringMaps(
        samples=samples,
        density=density,
        illumination=jnp.exp(-tau_sun) * visible[..., None],
        rayleigh_phase=phases[..., 0],
        mie_phase=phases[..., 1],
        attenuation=jnp.exp(-tau_view),
        scattering=scattering,
        radiance=jnp.sum(scattering, axis=-2),
    )
