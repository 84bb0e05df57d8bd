"""Aerial perspective: transmittance and in-scattered light between the camera and scene points.

A scene point at distance ``d`` along a view ray is seen through the air in front of it: its
radiance ``L_0`` arrives as

    L = T(d) L_0 + S(d),   T(d) = exp(-tau(0, d)),
    S(d) = integral_0^d sum_s beta_s rho_s(t) [P_s(nu) T_sun(t) V(t) + psi(t)] T(t) dt,

with the same quantities as the sky (:mod:`skyjax._single`): ``T_sun V`` the sunlight reaching
``t`` (transmittance table, planet's shadow), ``T(t)`` the transmittance back to the camera,
``P_s`` the phase functions, and ``psi`` the isotropic multiple-scattering radiance (only when
``config.multiple_scattering == "isotropic"``). ``S(d)`` is the sky's single (plus isotropic
multiple) scattering truncated at ``d``; at the end of the ray it is the sky radiance of
:func:`skyjax.radiance` without the ground's reflection (the scene supplies its own surface).

Quadrature: the sample points are the ray's shell crossings (:func:`~skyjax._geometry.ray_samples`)
before ``d`` plus ``samples + 1`` points spread uniformly over ``[entry, d]``; the segments are
integrated with the sky's log-linear rule. At ``d`` beyond the end of the ray, the samples are
a superset of the sky's, so the limit is the sky radiance to within the sky's quadrature error;
a short path near the ground, which crosses no shell, is resolved by the uniform samples.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import Atmosphere, checked, extinction_per_species, scattering_per_species
from ._config import SkyConfig
from ._geometry import RaySamples, ray_samples
from ._phase import species_phases
from ._safe import loglinear_segment_integral, safe_sqrt
from ._single import illumination, view_ray_columns
from ._sky import _check_inputs, checked_view_directions, concrete, precompute_tables, to_units


class AerialPerspective(eqx.Module):
    """What the air between the camera and scene points does to their light.

    Fields:
        transmittance: ``T(d)`` ``[..., L]`` [-].
        inscattered: ``S(d)``, light scattered toward the camera in front of the scene point
            ``[..., L]``: relative (1/sr per unit solar irradiance) or W m^-2 sr^-1 nm^-1.
        units: ``"relative"`` or ``"absolute"`` (static).
    """

    transmittance: jax.Array
    inscattered: jax.Array
    units: str = eqx.field(static=True, default="relative")


def altitude_along_ray(atmosphere, viewer_altitude_m, mu, distance_m):
    """Altitude [m] at distance ``t`` along a ray of zenith cosine ``mu``, clipped to [0, top].

    ``r(t)^2 = r0^2 + t (2 r0 mu + t)``, so ``h(t) = h0 + t (2 r0 mu + t) / (r(t) + r0)`` (no
    difference of large radii). ``r(t) >= r0 sqrt(1 - mu^2) > 0`` keeps the square root regular.
    """
    r0 = atmosphere.bottom_radius_m + viewer_altitude_m
    rise = distance_m * (2.0 * r0 * mu + distance_m)
    r_t = safe_sqrt(r0 * r0 + rise)
    return jnp.clip(viewer_altitude_m + rise / (r_t + r0), 0.0, atmosphere.top_altitude_m)


def segment_samples(atmosphere, viewer_altitude_m, mu, distance_m, config: SkyConfig, samples: int) -> RaySamples:
    """Sample points of the rays ``[...]`` between the camera and distance ``distance_m [...]``.

    The shell crossings of :func:`~skyjax._geometry.ray_samples` that lie before the end point,
    merged with ``samples + 1`` uniformly spaced points from the ray's entry into the atmosphere
    to the end point (``distance_m`` clipped to the ray's entry and end). ``[..., 2 n + 5 + samples]``.
    """
    shells = ray_samples(atmosphere, viewer_altitude_m, mu, config)
    t_shell, h_shell = shells.distance_m, shells.altitude_m
    t_start, t_end = t_shell[..., :1], t_shell[..., -1:]
    t_stop = jnp.clip(distance_m[..., None], t_start, t_end)
    h_stop = altitude_along_ray(atmosphere, viewer_altitude_m[..., None], mu[..., None], t_stop)
    before = t_shell <= t_stop
    t_shell = jnp.where(before, t_shell, t_stop)
    h_shell = jnp.where(before, h_shell, h_stop)
    u = jnp.linspace(0.0, 1.0, samples + 1, dtype=t_shell.dtype)
    t_uniform = t_start + (t_stop - t_start) * u
    h_uniform = altitude_along_ray(atmosphere, viewer_altitude_m[..., None], mu[..., None], t_uniform)
    t = jnp.concatenate([t_shell, t_uniform], axis=-1)
    h = jnp.concatenate([h_shell, h_uniform], axis=-1)
    order = jnp.argsort(t, axis=-1)
    return RaySamples(
        distance_m=jnp.take_along_axis(t, order, axis=-1),
        altitude_m=jnp.take_along_axis(h, order, axis=-1),
        hits_ground=shells.hits_ground & (distance_m >= t_end[..., 0]),
    )


def aerial_perspective_pure(atmosphere, table, multiple, sun, views, distances, altitude, config: SkyConfig, samples: int):
    """Transmittance and relative in-scattered radiance ``[..., L]`` for rays ``views [..., 3]``
    ending at ``distances [...]`` (pure; tables given; see :func:`aerial_perspective`)."""
    R = atmosphere.bottom_radius_m
    mu = views[..., 2]
    nu = jnp.clip(jnp.sum(views * sun, axis=-1), -1.0, 1.0)
    h0 = jnp.broadcast_to(altitude, mu.shape)
    rays = segment_samples(atmosphere, h0, mu, distances, config, samples)
    t, h = rays.distance_m, rays.altitude_m

    log_rho, _, column = view_ray_columns(atmosphere, rays, config.species)
    tau_view = column @ extinction_per_species(atmosphere, config.species)  # [..., S, L]
    mu_s = jnp.clip(((R + h0[..., None]) * sun[2] + t * nu[..., None]) / (R + h), -1.0, 1.0)
    tau_sun, visible = illumination(atmosphere, table, h, mu_s, config.has("shadow"))

    dt = jnp.diff(t, axis=-1)[..., None, None]
    g_view = log_rho[..., None, :] - tau_view[..., :, None]  # [..., S, L, n]
    g_sun = g_view - tau_sun[..., :, None]
    mean_visible = 0.5 * (visible[..., :-1] + visible[..., 1:])[..., None, None]
    sun_segments = loglinear_segment_integral(g_sun[..., :-1, :, :], g_sun[..., 1:, :, :], dt) * mean_visible

    phases = species_phases(atmosphere, nu, config.scatterers)  # [..., n]
    beta = scattering_per_species(atmosphere, config.scatterers).T  # [L, n]
    inscattered = jnp.sum(sun_segments * (beta * phases[..., None, :])[..., None, :, :], axis=(-3, -1))
    if multiple is not None:
        from ._multiple import lookup_multiple_scattering

        view_segments = loglinear_segment_integral(g_view[..., :-1, :, :], g_view[..., 1:, :, :], dt)
        psi = lookup_multiple_scattering(multiple, atmosphere, h, mu_s)  # [..., S, L]
        mean_psi = 0.5 * (psi[..., :-1, :] + psi[..., 1:, :])
        inscattered = inscattered + jnp.sum(mean_psi * jnp.sum(view_segments * beta, axis=-1), axis=-2)
    return jnp.exp(-tau_view[..., -1, :]), inscattered


@eqx.filter_jit
def _aerial_perspective(atmosphere, sun, views, distances, altitude, config, units, samples):
    atmosphere = checked(atmosphere)
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    distances = eqx.error_if(distances, jnp.any((distances < 0) | jnp.isnan(distances)),
                             "distances_m must be >= 0 [m] (inf: to the end of the ray)")
    table, multiple = precompute_tables(atmosphere, config)
    views = views / jnp.linalg.norm(views, axis=-1, keepdims=True)

    def one(args):
        view, distance = args
        return aerial_perspective_pure(atmosphere, table, multiple, sun, view, distance, altitude, config, samples)

    batch = config.ray_batch_size
    if batch is None or views.shape[0] <= batch:
        transmittance, inscattered = jax.vmap(one)((views, distances))
    else:
        transmittance, inscattered = jax.lax.map(one, (views, distances), batch_size=batch)
    return transmittance, to_units(inscattered, atmosphere, units)


def _check_rays(config, view_directions, distances_m, dtype, samples):
    if not config.has("aerial_perspective"):
        raise ValueError("config.effects lacks 'aerial_perspective'; add it to compute the aerial perspective")
    if config.orders != 1:
        raise NotImplementedError(
            f"aerial_perspective computes single scattering (plus the isotropic multiple-scattering term); "
            f"config.orders must be 1, got {config.orders}"
        )
    if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    views = checked_view_directions(view_directions, dtype)
    distances = jnp.asarray(distances_m, dtype=dtype)
    try:
        shape = jnp.broadcast_shapes(views.shape[:-1], distances.shape)
    except ValueError:
        raise ValueError(
            f"distances_m {distances.shape} must broadcast against view_directions {views.shape[:-1]}"
        ) from None
    distances_value = concrete(distances_m)
    if distances_value is not None and np.any(np.isnan(distances_value) | (distances_value < 0)):
        raise ValueError("distances_m must be >= 0 [m] (inf: to the end of the ray), got negative or NaN values")
    return jnp.broadcast_to(views, shape + (3,)), jnp.broadcast_to(distances, shape)


def aerial_perspective(
    atmosphere: Atmosphere,
    sun_direction,
    view_directions,
    distances_m,
    config: SkyConfig = SkyConfig(),
    *,
    altitude_m=10.0,
    units="relative",
    samples: int = 32,
) -> AerialPerspective:
    """Transmittance and in-scattered radiance between the camera and scene points.

    Args:
        atmosphere: the physical parameters.
        sun_direction: ENU unit vector toward the sun ``[3]``.
        view_directions: ENU view directions ``[..., 3]`` (normalised here).
        distances_m: distance of each scene point along its view ray ``[...]`` [m], >= 0,
            broadcasting against ``view_directions[..., 0]``; distances beyond the end of the ray
            (the ground or the top of the atmosphere) stop there, so ``inf`` gives the whole ray.
            A renderer's z-depth is not this distance: divide it by the cosine of the angle
            between the ray and the optical axis.
        config: resolutions and method (static). ``multiple_scattering="isotropic"`` adds the
            isotropic multiple-scattering source; exact ``orders > 1`` are refused.
        altitude_m: camera altitude [m], >= 0.
        units: ``"relative"`` or ``"absolute"`` (the in-scattered radiance; as :func:`skyjax.radiance`).
        samples: uniform quadrature segments over ``[0, d]`` added to the shell crossings (static).

    Returns:
        an :class:`AerialPerspective` with ``transmittance`` and ``inscattered`` ``[..., L]``.
    """
    atmosphere, sun, altitude = _check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    views, distances = _check_rays(config, view_directions, distances_m, sun.dtype, samples)
    # Rays go in flat, so every batch of the same number of rays shares one compiled program.
    shape = distances.shape
    transmittance, inscattered = _aerial_perspective(
        atmosphere, sun, views.reshape(-1, 3), distances.reshape(-1), altitude, config, units, samples)
    n = atmosphere.num_wavelengths
    return AerialPerspective(transmittance=transmittance.reshape(*shape, n),
                             inscattered=inscattered.reshape(*shape, n), units=units)


def haze_image(
    image_radiance,
    depth_m,
    view_directions,
    atmosphere: Atmosphere,
    sun_direction,
    config: SkyConfig = SkyConfig(),
    *,
    altitude_m=10.0,
    units="relative",
    samples: int = 32,
):
    """A scene seen through the air: ``image_radiance * T(depth) + S(depth)`` ``[..., L]``.

    ``image_radiance [..., L]`` is the radiance leaving the scene toward the camera, in ``units``
    (relative: per unit extraterrestrial solar irradiance, e.g. ``albedo / pi * mu_s * T_sun`` for
    a sunlit Lambertian surface), at the wavelengths of ``atmosphere``; ``depth_m [...]`` the
    distance along each pixel's ray ``view_directions [..., 3]``. Sky pixels take ``inf`` and an
    image radiance of 0 (or the light from beyond the atmosphere): they then show the sky's single
    (plus isotropic multiple) scattering. See :func:`aerial_perspective`.
    """
    image = jnp.asarray(image_radiance, dtype=jnp.result_type(float))
    if image.ndim < 1 or image.shape[-1] != atmosphere.num_wavelengths:
        raise ValueError(
            f"image_radiance must have shape [..., {atmosphere.num_wavelengths}] (one value per wavelength), "
            f"got {image.shape}"
        )
    air = aerial_perspective(atmosphere, sun_direction, view_directions, depth_m, config,
                             altitude_m=altitude_m, units=units, samples=samples)
    if image.shape[:-1] != air.transmittance.shape[:-1]:
        raise ValueError(f"image_radiance {image.shape} must match the pixels of depth_m and view_directions "
                         f"{air.transmittance.shape[:-1]}")
    return image * air.transmittance + air.inscattered
