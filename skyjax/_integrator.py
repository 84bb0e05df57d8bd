"""The ray integrator: sunlit segment integrals along rays, used by every table and view ray.

For a ray with sample points ``P_i`` (:mod:`skyjax._rays`), the light a scatterer ``s`` sends
toward the ray's start from the segment between ``P_i`` and ``P_{i+1}`` is, per unit solar
irradiance and before its phase function and coefficient,

    integral rho_s(t) T_sun(t) V(t) T_view(t) dt,

with ``rho_s`` the relative density, ``T_sun`` and ``V`` the sunlight reaching ``t``
(transmittance to the sun from the transmittance table, times the visible fraction of the sun's
disk: 0 in the planet's shadow), ``T_view`` the transmittance back to the start. Between
consecutive samples the integrand is a product of exponentials, ``exp(g_s)`` with
``g_s = log rho_s - tau_sun - tau_view`` known in closed form at each sample, and each segment is
integrated with ``log f`` linear in ``t`` (:func:`~skyjax._safe.loglinear_segment_integral`):
exact for an exponential integrand, second order otherwise, never overflowing. The same with
``T_sun V`` left out gives the segments of any other source (the higher orders).

The single-scattering table, the source and radiance tables of every order, the isotropic
multiple-scattering table, the view rays of every product and the aerial perspective all
integrate here: :func:`trace_rays` (shell crossings from a start point) or :func:`integrate_samples`
(any sample points), then :func:`direct_ground_irradiance`, :func:`source_segments` and
:func:`ground_reflection` for the quantities their ends need. The single-scattering table's
nodes take :func:`node_single_scattering`, the same integrals with the suns as the arrays' last
axis.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import extinction_per_species
from ._rays import RaySamples, Shells, ray_samples, sun_visible_fraction, view_ray_columns
from ._safe import loglinear_segment_integral
from ._transmittance import TransmittanceTable, lookup_column_to_top_rows, sun_illumination


class RayIntegrals(eqx.Module):
    """What every scattering order needs along a batch of rays ``[...]`` (``S`` samples).

    Fields (``n`` scatterers, ``species`` of the computation): ``samples``; ``log_rho [..., S, n]``
    and ``density [..., S, species]``; ``column_view [..., S, species]`` (column of each species
    from the ray's start [m]) and ``tau_view [..., S, L]`` (optical depth from the start);
    ``mu_s [..., S]`` (the sun's zenith cosine at each sample); ``column_sun [..., S, species]``
    (column of each species to the top toward the sun [m]), ``tau_sun [..., S, L]`` and
    ``visible [..., S]`` (illumination); ``sun_segments [..., S-1, L, n]``: per scatterer,
    ``integral rho T_sun V T_view dt`` over each segment [m]; ``view_segments [..., S-1, L, n]``:
    per scatterer, ``integral rho T_view dt`` [m].
    """

    samples: RaySamples
    log_rho: jax.Array
    density: jax.Array
    column_view: jax.Array
    tau_view: jax.Array
    mu_s: jax.Array
    column_sun: jax.Array
    tau_sun: jax.Array
    visible: jax.Array
    sun_segments: jax.Array
    view_segments: jax.Array


def integrate_samples(atmosphere, table: TransmittanceTable, samples: RaySamples, mu_s, species, shadow: bool) -> RayIntegrals:
    """Densities, attenuation, illumination and segment integrals along rays of given sample
    points ``samples [..., S]``, with the sun's zenith cosine ``mu_s [..., S]`` at each sample,
    for the static ``species`` (``shadow``: the planet's shadow, see :func:`trace_rays`).

    ``samples`` may have a smaller batch than ``mu_s`` that broadcasts against it (one ray seen
    under several suns, as a table's nodes are): what depends on the ray alone (densities,
    columns, attenuation from the start, ``view_segments``) is then computed once per ray, and
    every field of the result is broadcast to ``mu_s``'s batch."""
    log_rho, density, column_view = view_ray_columns(atmosphere, samples, species)
    dt = jnp.diff(samples.distance_m, axis=-1)[..., None, None]  # [..., S-1, 1, 1]
    tau_view = column_view @ extinction_per_species(atmosphere, species)  # [..., S, L]
    # [..., S, species], [..., S, L], [..., S]
    column_sun, tau_sun, visible = sun_illumination(atmosphere, table, samples.altitude_m, mu_s, shadow)

    # Log-linear segments of exp(g_s), g_s = log rho_s - tau_sun - tau_view (and without tau_sun).
    g_view = log_rho[..., None, :] - tau_view[..., :, None]  # [..., S, L, n]
    g_sun = g_view - tau_sun[..., :, None]
    mean_visible = 0.5 * (visible[..., :-1] + visible[..., 1:])[..., None, None]
    sun_segments = loglinear_segment_integral(g_sun[..., :-1, :, :], g_sun[..., 1:, :, :], dt) * mean_visible
    view_segments = loglinear_segment_integral(g_view[..., :-1, :, :], g_view[..., 1:, :, :], dt)
    batch = mu_s.shape[:-1]

    def full(x, trailing):  # a field of the rays alone, broadcast to every sun of the batch
        return jnp.broadcast_to(x, batch + x.shape[x.ndim - trailing:])

    samples = RaySamples(distance_m=full(samples.distance_m, 1), altitude_m=full(samples.altitude_m, 1),
                         hits_ground=full(samples.hits_ground, 0))
    return RayIntegrals(samples=samples, log_rho=full(log_rho, 2), density=full(density, 2),
                        column_view=full(column_view, 2), tau_view=full(tau_view, 2), mu_s=mu_s, column_sun=column_sun,
                        tau_sun=tau_sun, visible=visible, sun_segments=sun_segments,
                        view_segments=full(view_segments, 3))


def sun_zenith_cosines(atmosphere, samples: RaySamples, start_altitude_m, mu_s0, nu):
    """The sun's zenith cosine at each sample ``[..., S]`` of rays that start at altitude
    ``start_altitude_m [...]`` where the sun's zenith cosine is ``mu_s0 [...]``, with ``nu [...]``
    the cosine between ray and sun: ``mu_s = (r0 mu_s0 + t nu) / r``."""
    R = atmosphere.bottom_radius_m
    r0 = R + start_altitude_m[..., None]
    return jnp.clip((r0 * mu_s0[..., None] + samples.distance_m * nu[..., None]) / (R + samples.altitude_m), -1.0, 1.0)


def trace_rays(atmosphere, table: TransmittanceTable, sun_direction, view_directions, start_altitude_m, shells: Shells,
               species, shadow: bool, descending_shells: int | None = None) -> RayIntegrals:
    """Sample points (the crossings of ``shells``), densities, attenuation, illumination and
    segment integrals of rays ``view_directions [..., 3]``.

    ``sun_direction`` and ``start_altitude_m`` broadcast against the ray batch ``[...]`` (one sun
    and start for all rays, or one per ray). A ray seen under several suns (``view_directions``
    and ``start_altitude_m`` broadcasting against a larger ``sun_direction``, as the table nodes
    are: one ray per altitude and zenith cosine, for every sun) has its samples and columns
    computed once (:func:`integrate_samples`). ``species`` (static): the species of the
    computation; ``shadow`` (static): the visible fraction of the sun's disk above each point's
    horizon (False: every point sees the whole sun). ``descending_shells`` (static): see
    :func:`~skyjax._rays.ray_samples`.
    """
    sun = jnp.asarray(sun_direction)
    # The rays' own batch (directions and starts) and the whole batch (with the suns): each
    # ray's samples and columns are computed once, however many suns it is seen under.
    rays_batch = jnp.broadcast_shapes(view_directions.shape[:-1], jnp.shape(start_altitude_m))
    batch = jnp.broadcast_shapes(rays_batch, sun.shape[:-1])
    view_directions = jnp.broadcast_to(view_directions, rays_batch + (3,))
    mu = view_directions[..., 2]
    nu = jnp.clip(jnp.sum(view_directions * sun, axis=-1), -1.0, 1.0)
    mu_s0 = jnp.broadcast_to(sun[..., 2], batch)
    altitude = jnp.broadcast_to(jnp.asarray(start_altitude_m, dtype=mu.dtype), rays_batch)
    samples = ray_samples(atmosphere, altitude, mu, shells, descending_shells)
    mu_s = sun_zenith_cosines(atmosphere, samples, altitude, mu_s0, jnp.broadcast_to(nu, batch))
    return integrate_samples(atmosphere, table, samples, mu_s, species, shadow)


def node_single_scattering(atmosphere, table: TransmittanceTable, altitude_m, mu, mu_s0, nu, shells: Shells, species,
                           shadow: bool, ground_albedo=None):
    """The single scattering of rays from one altitude ``altitude_m`` with zenith cosines ``mu
    [R]``, each seen under the suns of zenith cosines ``mu_s0 [R, M]`` at the start and cosines
    ``nu [R, M]`` to the ray (a direction table's nodes: R zenith cosines, M suns): per
    scatterer, ``integral rho T_sun V T_view dt`` along the whole ray, ``[L, n, R, M]`` [m], and
    with ``ground_albedo`` also the direct sun reflected by a Lambertian ground at the end of the
    rays that hit it (:func:`ground_reflection` of :func:`direct_ground_irradiance`), ``[L, R,
    M]``; else None.

    The values of :func:`trace_rays`' ``sun_segments`` summed along each ray (the same formulas),
    with the arrays laid out ``[L, n, samples, R, M]``: XLA's CPU loops vectorise along the last
    axis, and here it runs over the M suns (128 for the seed's table) where :func:`trace_rays`'
    layout has the 3 wavelengths x 2 scatterers (the seed's table 2 times faster forward, measured in
    docs/speed.md). What depends on the ray alone (samples, densities, columns, the
    attenuation from the start) is computed once per ray."""
    ext = extinction_per_species(atmosphere, species)  # [species, L]
    altitude = jnp.broadcast_to(jnp.asarray(altitude_m, dtype=mu.dtype), mu.shape)
    samples = ray_samples(atmosphere, altitude, mu, shells)  # [R, S]
    log_rho, _, column_view = view_ray_columns(atmosphere, samples, species)  # [R, S, n], [R, S, species]
    tau_view = column_view @ ext  # [R, S, L]
    distance = samples.distance_m.T[:, :, None]  # [S, R, 1]
    sample_altitude = samples.altitude_m.T[:, :, None]
    # The sun's zenith cosine at each sample, as sun_zenith_cosines: (r0 mu_s0 + t nu) / r.
    r0 = atmosphere.bottom_radius_m + altitude[None, :, None]
    mu_s = jnp.clip((r0 * mu_s0[None] + distance * nu[None]) / (atmosphere.bottom_radius_m + sample_altitude), -1.0, 1.0)
    column_sun = lookup_column_to_top_rows(table, atmosphere, samples.altitude_m.T, mu_s)  # [species, S, R, M]
    tau_sun = jnp.einsum("cL,csrm->Lsrm", ext, column_sun)  # [L, S, R, M]
    visible = sun_visible_fraction(atmosphere, sample_altitude, mu_s) if shadow else jnp.ones_like(mu_s)  # [S, R, M]
    g_view = jnp.transpose(log_rho, (2, 1, 0))[None] - jnp.transpose(tau_view, (2, 1, 0))[:, None]  # [L, n, S, R]
    g_sun = g_view[..., None] - tau_sun[:, None]  # [L, n, S, R, M]
    dt = jnp.diff(distance, axis=0)  # [S-1, R, 1]
    mean_visible = 0.5 * (visible[:-1] + visible[1:])
    scattered = jnp.sum(loglinear_segment_integral(g_sun[:, :, :-1], g_sun[:, :, 1:], dt) * mean_visible, axis=2)
    if ground_albedo is None:
        return scattered, None
    hits = samples.hits_ground[:, None]  # [R, 1]
    direct = jnp.where(hits, jnp.exp(-tau_sun[:, -1]) * visible[-1] * jnp.maximum(mu_s[-1], 0.0), 0.0)  # [L, R, M]
    albedo = jnp.broadcast_to(ground_albedo, tau_view.shape[-1:])[:, None, None]  # one or one per wavelength
    reflected = albedo / jnp.pi * direct * jnp.exp(-tau_view[:, -1, :]).T[:, :, None]
    return scattered, jnp.where(hits, reflected, 0.0)


def direct_ground_irradiance(rays: RayIntegrals):
    """Direct-sun irradiance on the ground at each ray's last sample ``[..., L]`` (per unit solar
    irradiance; 0 for rays that do not end at the ground)."""
    last = jnp.exp(-rays.tau_sun[..., -1, :]) * rays.visible[..., -1:] * jnp.maximum(rays.mu_s[..., -1:], 0.0)
    return jnp.where(rays.samples.hits_ground[..., None], last, 0.0)


def ground_reflection(rays: RayIntegrals, irradiance, ground_albedo):
    """``T (albedo / pi) E`` ``[..., L]``: a Lambertian ground at the end of the rays that hit it,
    lit by the irradiance ``irradiance [..., L]`` there, seen through the ray's transmittance."""
    reflected = ground_albedo / jnp.pi * irradiance * jnp.exp(-rays.tau_view[..., -1, :])
    return jnp.where(rays.samples.hits_ground[..., None], reflected, 0.0)


def source_segments(rays: RayIntegrals, q, beta):
    """``sum_s beta_s integral rho_s T_view q_s dt`` over each segment ``[..., S-1, L]`` from a
    source at the samples ``q [..., S, L, n]`` (mean of each segment's ends times its closed-form
    column) and the scattering coefficients ``beta [L, n]``."""
    mean_q = 0.5 * (q[..., :-1, :, :] + q[..., 1:, :, :])
    return jnp.sum(rays.view_segments * beta * mean_q, axis=-1)
