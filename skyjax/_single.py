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
    SPECIES,
    exponential_log_density,
    extinction_per_species,
    ozone_density,
    scale_heights,
    scattering_per_species,
)
from ._config import SkyConfig
from ._geometry import RaySamples, ray_samples
from ._phase import species_phases
from ._safe import disk_fraction_above, loglinear_segment_integral, safe_sqrt
from ._transmittance import TransmittanceTable, lookup_column_to_top


class ScatteringMaps(eqx.Module):
    """Every map of the single-scattering computation for a batch of view rays ``[...]``.

    Fields (``S`` samples per ray, ``L`` wavelengths):
        samples: the sample points (:class:`RaySamples`), ``[..., S]``.
        density: relative densities ``[..., S, species]`` [-] of ``config.species`` (by default
            Rayleigh, aerosol, ozone).
        illumination: sunlight reaching each sample, ``T_sun * V``, ``[..., S, L]`` [-].
        rayleigh_phase, mie_phase: phase maps ``[...]`` [1/sr] (0 where the configuration
            leaves the species out).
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


def view_ray_columns(atmosphere, samples: RaySamples, species=SPECIES):
    """Density map and column densities from the viewer to each sample, segment by segment.

    Returns ``log_rho [..., S, n]`` (the scatterers among the static ``species``: Rayleigh,
    aerosol), ``density [..., S, len(species)]`` (with ozone when it is in) and the cumulative
    column ``[..., S, len(species)]`` [m] (0 at the first sample).
    """
    h = samples.altitude_m
    heights = scale_heights(atmosphere, species)
    log_rho = jnp.stack([exponential_log_density(h, heights[k]) for k in range(heights.shape[0])], axis=-1)
    dt = jnp.diff(samples.distance_m, axis=-1)[..., None]
    density = [jnp.exp(log_rho)]
    segment_column = [loglinear_segment_integral(log_rho[..., :-1, :], log_rho[..., 1:, :], dt)]
    if "ozone" in species:
        rho_ozone = ozone_density(atmosphere, h)
        density.append(rho_ozone[..., None])
        segment_column.append(0.5 * (rho_ozone[..., :-1, None] + rho_ozone[..., 1:, None]) * dt)
    density = jnp.concatenate(density, axis=-1)
    segment_column = jnp.concatenate(segment_column, axis=-1)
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


def illumination(atmosphere, table: TransmittanceTable, altitude_m, mu_s, shadow: bool = True):
    """Optical depth to the sun ``[..., L]`` [-] and visible fraction of the sun ``[...]`` [-]
    (for the table's species; ``shadow=False``: 1 everywhere, the planet casting no shadow)."""
    column = lookup_column_to_top(table, atmosphere, altitude_m, mu_s)
    tau_sun = column @ extinction_per_species(atmosphere, table.species)
    if not shadow:
        return tau_sun, jnp.ones_like(mu_s)
    return tau_sun, sun_visible_fraction(atmosphere, altitude_m, mu_s)


class RayIntegrals(eqx.Module):
    """What every scattering order needs along a batch of view rays ``[...]`` (``S`` samples).

    Fields (``n`` scatterers, ``species`` of the configuration): ``samples``; ``log_rho [..., S, n]``
    and ``density [..., S, species]``; ``tau_view [..., S, L]``
    (optical depth from the viewer); ``mu_s [..., S]`` (the sun's zenith cosine at each sample);
    ``tau_sun [..., S, L]`` and ``visible [..., S]`` (illumination); ``sun_segments
    [..., S-1, L, n]``: per scatterer, ``integral rho T_sun V T_view dt`` over each segment [m];
    ``view_segments [..., S-1, L, n]``: per scatterer, ``integral rho T_view dt`` [m].
    """

    samples: RaySamples
    log_rho: jax.Array
    density: jax.Array
    tau_view: jax.Array
    mu_s: jax.Array
    tau_sun: jax.Array
    visible: jax.Array
    sun_segments: jax.Array
    view_segments: jax.Array


def trace_rays(atmosphere, table: TransmittanceTable, sun_direction, view_directions, viewer_altitude_m, config: SkyConfig) -> RayIntegrals:
    """Sample points, densities, attenuation, illumination and segment integrals of view rays.

    ``view_directions [..., 3]``; ``sun_direction`` and ``viewer_altitude_m`` broadcast against the
    ray batch ``[...]`` (one sun and viewer for all rays, or one per ray).
    """
    R = atmosphere.bottom_radius_m
    sun = jnp.asarray(sun_direction)
    batch = jnp.broadcast_shapes(view_directions.shape[:-1], sun.shape[:-1], jnp.shape(viewer_altitude_m))
    view_directions = jnp.broadcast_to(view_directions, batch + (3,))
    mu = view_directions[..., 2]
    nu = jnp.clip(jnp.sum(view_directions * sun, axis=-1), -1.0, 1.0)
    mu_s0 = jnp.broadcast_to(sun[..., 2], mu.shape)[..., None]
    altitude = jnp.broadcast_to(jnp.asarray(viewer_altitude_m, dtype=mu.dtype), mu.shape)
    samples = ray_samples(atmosphere, altitude, mu, config)
    t, h = samples.distance_m, samples.altitude_m

    log_rho, density, column_view = view_ray_columns(atmosphere, samples, config.species)
    dt = jnp.diff(t, axis=-1)[..., None, None]  # [..., S-1, 1, 1]
    tau_view = column_view @ extinction_per_species(atmosphere, config.species)  # [..., S, L]

    # Illumination map: the sun's zenith cosine at each sample, mu_s = (r0 mu_s0 + t nu) / r.
    r0 = R + altitude[..., None]
    mu_s = jnp.clip((r0 * mu_s0 + t * nu[..., None]) / (R + h), -1.0, 1.0)
    tau_sun, visible = illumination(atmosphere, table, h, mu_s, config.has("shadow"))

    # Log-linear segments of exp(g_s), g_s = log rho_s - tau_sun - tau_view (and without tau_sun).
    g_view = log_rho[..., None, :] - tau_view[..., :, None]  # [..., S, L, n]
    g_sun = g_view - tau_sun[..., :, None]
    mean_visible = 0.5 * (visible[..., :-1] + visible[..., 1:])[..., None, None]
    sun_segments = loglinear_segment_integral(g_sun[..., :-1, :, :], g_sun[..., 1:, :, :], dt) * mean_visible
    view_segments = loglinear_segment_integral(g_view[..., :-1, :, :], g_view[..., 1:, :, :], dt)
    return RayIntegrals(samples=samples, log_rho=log_rho, density=density, tau_view=tau_view, mu_s=mu_s,
                        tau_sun=tau_sun, visible=visible, sun_segments=sun_segments, view_segments=view_segments)


def ground_irradiance(rays: RayIntegrals):
    """Direct-sun irradiance on the ground at each ray's last sample ``[..., L]`` (per unit solar
    irradiance; 0 for rays that do not end at the ground)."""
    last = jnp.exp(-rays.tau_sun[..., -1, :]) * rays.visible[..., -1:] * jnp.maximum(rays.mu_s[..., -1:], 0.0)
    return jnp.where(rays.samples.hits_ground[..., None], last, 0.0)


def single_scattering_maps(
    atmosphere,
    table: TransmittanceTable,
    sun_direction,
    view_directions,
    viewer_altitude_m,
    config: SkyConfig,
    higher_orders=None,
) -> ScatteringMaps:
    """All scattering maps for view directions ``[..., 3]`` (ENU unit vectors).

    ``higher_orders``: None (single scattering, black ground); a
    :class:`~skyjax._multiple.MultipleScatteringTable` (the scattering maps also hold the isotropic
    multiple-scattering source of every segment, and a Lambertian ground reflects direct sun and
    multiply scattered skylight at the end of the rays that hit it); or
    :class:`~skyjax._orders.OrderTables` (the maps also hold orders 2..N, and the ground reflects
    the direct sun and orders 1..N-1 of the skylight).
    """
    from ._multiple import MultipleScatteringTable

    multiple = higher_orders if isinstance(higher_orders, MultipleScatteringTable) else None
    orders = None if multiple is not None else higher_orders
    rays = trace_rays(atmosphere, table, sun_direction, view_directions, viewer_altitude_m, config)
    nu = jnp.clip(jnp.sum(view_directions * jnp.asarray(sun_direction), axis=-1), -1.0, 1.0)
    phases = species_phases(atmosphere, nu, config.scatterers)  # [..., n]
    beta = scattering_per_species(atmosphere, config.scatterers).T  # [L, n]
    weights = beta * phases[..., None, :]  # [..., L, n]
    scattering = jnp.sum(rays.sun_segments * weights[..., None, :, :], axis=-1)  # [..., S-1, L]
    if multiple is not None:
        from ._multiple import lookup_multiple_scattering

        psi = lookup_multiple_scattering(multiple, atmosphere, rays.samples.altitude_m, rays.mu_s)  # [..., S, L]
        mean_psi = 0.5 * (psi[..., :-1, :] + psi[..., 1:, :])
        scattering = scattering + mean_psi * jnp.sum(rays.view_segments * beta, axis=-1)
    if orders is not None:
        scattering = scattering + _higher_order_segments(atmosphere, orders, rays, view_directions, sun_direction,
                                                         viewer_altitude_m, config)
    scattering = jnp.concatenate([scattering, jnp.zeros_like(scattering[..., :1, :])], axis=-2)
    radiance = jnp.sum(scattering, axis=-2)
    if multiple is not None:
        # A Lambertian ground seen at the end of the ray: (albedo / pi) (E_sun + E_sky), with the
        # isotropic multiple-scattering radiance psi giving E_sky = pi psi at the ground.
        if config.has("ground"):
            ground = ground_irradiance(rays) / jnp.pi + jnp.where(rays.samples.hits_ground[..., None], psi[..., -1, :], 0.0)
            radiance = radiance + atmosphere.ground_albedo * ground * jnp.exp(-rays.tau_view[..., -1, :])
    if orders is not None and config.has("ground"):
        from ._orders import ground_reflection

        direct = atmosphere.ground_albedo / jnp.pi * ground_irradiance(rays) * jnp.exp(-rays.tau_view[..., -1, :])
        radiance = radiance + direct + ground_reflection(rays, orders.ground, atmosphere)

    return ScatteringMaps(
        samples=rays.samples,
        density=rays.density,
        illumination=jnp.exp(-rays.tau_sun) * rays.visible[..., None],
        rayleigh_phase=_phase_map(phases, config.scatterers, "rayleigh"),
        mie_phase=_phase_map(phases, config.scatterers, "aerosol"),
        attenuation=jnp.exp(-rays.tau_view),
        scattering=scattering,
        radiance=radiance,
    )


def _higher_order_segments(atmosphere, orders, rays: RayIntegrals, view_directions, sun_direction, viewer_altitude_m, config):
    """Radiance of orders 2..N scattered toward the viewer by each segment ``[..., S-1, L]``:
    order 2 through the seed's ``n_omega`` directions at every sample, orders 3..N from one lookup
    of their summed source table (:class:`~skyjax._orders.OrderTables`)."""
    from ._orders import ray_zenith_cosines
    from ._second import lookup_direction_table, second_order_source

    R = atmosphere.bottom_radius_m
    sun = jnp.asarray(sun_direction)
    batch = rays.samples.distance_m.shape[:-1]
    views = jnp.broadcast_to(view_directions, batch + (3,))
    nu = jnp.broadcast_to(jnp.clip(jnp.sum(views * sun, axis=-1), -1.0, 1.0)[..., None], rays.mu_s.shape)
    h = rays.samples.altitude_m
    r0 = R + jnp.broadcast_to(jnp.asarray(viewer_altitude_m, dtype=h.dtype), batch)[..., None]
    mu_v = ray_zenith_cosines(rays, views[..., 2], r0, R)  # view zenith cosine at each sample

    # The lookups are large ([rays, samples, directions, 16 corners]): do them in chunks of rays.
    flat = [x.reshape(-1, x.shape[-1]) for x in (h, mu_v, rays.mu_s, nu)]
    chunk = min(config.second_order_ray_batch, flat[0].shape[0])
    q = jax.lax.map(lambda a: second_order_source(orders.single, atmosphere, *a, config, per_sample=True), tuple(flat),
                    batch_size=chunk)
    q = q.reshape(batch + q.shape[1:])  # [..., S, L, n]
    if orders.source is not None:
        q = q + lookup_direction_table(orders.source, atmosphere, h, mu_v, rays.mu_s, nu)
    mean_q = 0.5 * (q[..., :-1, :, :] + q[..., 1:, :, :])
    beta = scattering_per_species(atmosphere, config.scatterers).T
    return jnp.sum(rays.view_segments * beta * mean_q, axis=-1)


def _phase_map(phases, scatterers, name):
    """The phase map of scatterer ``name`` from ``phases [..., n]``, or 0 where it is left out."""
    if name in scatterers:
        return phases[..., scatterers.index(name)]
    return jnp.zeros(phases.shape[:-1], phases.dtype)
