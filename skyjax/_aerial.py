"""Aerial perspective: transmittance and in-scattered light between the camera and scene points.

A scene point at distance ``d`` along a view ray is seen through the air in front of it: its
radiance ``L_0`` arrives as

    L = T(d) L_0 + S(d),   T(d) = exp(-tau(0, d)),
    S(d) = integral_0^d sum_s beta_s rho_s(t) [P_s(nu) T_sun(t) V(t) + psi(t)] T(t) dt,

with the same quantities as the sky (:mod:`skyjax._gather`): ``T_sun V`` the sunlight reaching
``t`` (transmittance table, planet's shadow), ``T(t)`` the transmittance back to the camera,
``P_s`` the phase functions, and ``psi`` the isotropic multiple-scattering radiance (only with
``IsotropicMultiple()``). ``S(d)`` is the sky's single (plus isotropic
multiple) scattering truncated at ``d``; at the end of the ray it is the sky radiance of
:func:`skyjax.radiance` without the ground's reflection (the scene supplies its own surface).

Quadrature: the sample points are the ray's shell crossings (:func:`~skyjax._rays.segment_samples`)
before ``d`` plus ``samples + 1`` points spread uniformly over ``[entry, d]``; the segments are
integrated with the sky's log-linear rule. At ``d`` beyond the end of the ray, the samples are
a superset of the sky's, so the limit is the sky radiance to within the sky's quadrature error;
a short path near the ground, which crosses no shell, is resolved by the uniform samples.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import Atmosphere
from ._checks import check_integer, checked_distances, checked_views
from ._config import SkyConfig
from ._methods import IsotropicMultiple
from ._gather import single_scattering_segments
from ._integrator import integrate_samples, sun_zenith_cosines
from ._rays import segment_samples
from ._sky import check_inputs, sky_tables_pure, to_units
from ._xla import filter_jit

# The default configuration of the aerial perspective: the most complete method it computes (the
# isotropic multiple scattering on top of the exact single scattering). SkyConfig()'s own method,
# DiscreteOrdinates, has no source along a path that ends at a scene point, and single scattering
# alone leaves the haze 20-45 % too dark where multiple scattering matters.
AERIAL_CONFIG = SkyConfig(scattering=IsotropicMultiple())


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


def aerial_perspective_pure(atmosphere, tables, sun, views, distances, altitude, config: SkyConfig, samples: int):
    """Transmittance and relative in-scattered radiance ``[..., L]`` for rays ``views [..., 3]``
    ending at ``distances [...]`` (pure; tables given; see :func:`aerial_perspective`)."""
    mu = views[..., 2]
    nu = jnp.clip(jnp.sum(views * sun, axis=-1), -1.0, 1.0)
    h0 = jnp.broadcast_to(altitude, mu.shape)
    samples = segment_samples(atmosphere, h0, mu, distances, config.shells, samples)
    mu_s = sun_zenith_cosines(atmosphere, samples, h0, jnp.broadcast_to(sun[2], mu.shape), nu)
    rays = integrate_samples(atmosphere, tables.transmittance, samples, mu_s, config.species, config.has("shadow"))
    _, scattering = single_scattering_segments(atmosphere, rays, nu, config.scatterers)
    higher = config.scattering.aerial_segments(atmosphere, tables.method, rays, config)
    if higher is not None:
        scattering = scattering + higher
    return jnp.exp(-rays.tau_view[..., -1, :]), jnp.sum(scattering, axis=-2)


@filter_jit
def _aerial_perspective(atmosphere, sun, views, distances, altitude, config, units, samples):
    tables = sky_tables_pure(atmosphere, config)
    views = views / jnp.linalg.norm(views, axis=-1, keepdims=True)

    def one(args):
        view, distance = args
        return aerial_perspective_pure(atmosphere, tables, sun, view, distance, altitude, config, samples)

    batch = config.ray_batch_size
    if batch is None or views.shape[0] <= batch:
        transmittance, inscattered = jax.vmap(one)((views, distances))
    else:
        transmittance, inscattered = jax.lax.map(one, (views, distances), batch_size=batch)
    return transmittance, to_units(inscattered, atmosphere, units)


def _check_rays(config, view_directions, distances_m, dtype, samples):
    if not config.has("aerial_perspective"):
        raise ValueError("config.effects lacks 'aerial_perspective'; add it to compute the aerial perspective")
    refusal = config.scattering.supports_aerial_perspective()
    if refusal is not None:
        raise NotImplementedError(refusal)
    check_integer("samples", samples, 1)
    views = checked_views(view_directions, dtype)
    distances = checked_distances(distances_m, dtype)
    try:
        shape = jnp.broadcast_shapes(views.shape[:-1], distances.shape)
    except ValueError:
        raise ValueError(
            f"distances_m {distances.shape} must broadcast against view_directions {views.shape[:-1]}"
        ) from None
    return jnp.broadcast_to(views, shape + (3,)), jnp.broadcast_to(distances, shape)


def aerial_perspective(
    atmosphere: Atmosphere,
    sun_direction,
    view_directions,
    distances_m,
    config: SkyConfig = AERIAL_CONFIG,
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
        config: resolutions and method (static); default ``SkyConfig(scattering=IsotropicMultiple())``,
            the exact single scattering plus the isotropic multiple-scattering source.
            ``SingleScattering()`` leaves the latter out; ``ExactOrders`` and ``DiscreteOrdinates``
            (``SkyConfig()``'s method) are refused.
        altitude_m: camera altitude [m], >= 0.
        units: ``"relative"`` or ``"absolute"`` (the in-scattered radiance; as :func:`skyjax.radiance`).
        samples: uniform quadrature segments over ``[0, d]`` added to the shell crossings (static).

    Returns:
        an :class:`AerialPerspective` with ``transmittance`` and ``inscattered`` ``[..., L]``.
    """
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, units)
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
    config: SkyConfig = AERIAL_CONFIG,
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
    (plus isotropic multiple) scattering. See :func:`aerial_perspective` (and its default ``config``).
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
