"""Directions, the map grid, sampling shells and the sample points of view rays.

Frame at the viewer: ENU (x east, y north, z up). Elevation from the horizon, azimuth clockwise
from north: ``direction(az, el) = (sin az cos el, cos az cos el, sin el)``.

A view ray from a viewer at radius ``r0`` (altitude ``h0``) in a direction of zenith cosine ``mu``
is parametrised by its distance ``t``; its radius is ``r(t) = sqrt(r0^2 + 2 r0 mu t + t^2)``. For
``mu < 0`` the radius falls to ``r_min = r0 sqrt(1 - mu^2)`` at ``t* = -r0 mu`` and rises again;
for ``mu >= 0`` it only rises. The ray crosses the shell of radius ``r`` where
``t = -r0 mu -+ sqrt(D)``, ``D = r^2 - r_min^2 = (r - r0)(r + r0) + (r0 mu)^2``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._config import SkyConfig
from ._safe import safe_divide, safe_sqrt


def direction(azimuth, elevation):
    """Unit ENU vector ``[..., 3]`` from azimuth (clockwise from north) and elevation [rad]."""
    azimuth, elevation = jnp.broadcast_arrays(azimuth, elevation)
    cos_el = jnp.cos(elevation)
    return jnp.stack([jnp.sin(azimuth) * cos_el, jnp.cos(azimuth) * cos_el, jnp.sin(elevation)], axis=-1)


def azimuth_elevation(directions):
    """(azimuth in [0, 2 pi), elevation in [-pi/2, pi/2]) [rad] of unit ENU vectors ``[..., 3]``."""
    x, y, z = directions[..., 0], directions[..., 1], directions[..., 2]
    horizontal = jnp.hypot(x, y)
    azimuth = jnp.mod(jnp.arctan2(x, y), 2.0 * jnp.pi)
    return azimuth, jnp.arctan2(z, horizontal)


def sun_direction(azimuth_deg=180.0, elevation_deg=30.0):
    """Unit ENU vector ``[3]`` toward the sun from its azimuth and elevation [deg]."""
    az = jnp.deg2rad(jnp.asarray(azimuth_deg, dtype=jnp.result_type(float)))
    el = jnp.deg2rad(jnp.asarray(elevation_deg, dtype=jnp.result_type(float)))
    return direction(az, el)


def map_elevations(config: SkyConfig) -> np.ndarray:
    """View elevations of the map rows ``[H]`` [rad], ascending, both range ends included.

    With ``"horizon"`` spacing the elevation on each side of the horizon is proportional to the
    square of a uniform coordinate (the sky-view mapping of Hillaire 2020), so rows crowd at 0.
    """
    n = config.map_shape[0]
    low, high = np.deg2rad(config.elevation_range_deg)
    if config.elevation_spacing == "uniform":
        return np.linspace(low, high, n)
    # u = sign(el) sqrt(|el| / (pi/2)) is uniform between the ends.
    def to_u(el):
        return np.sign(el) * np.sqrt(abs(el) / (np.pi / 2))
    u = np.linspace(to_u(low), to_u(high), n)
    return np.sign(u) * u * u * (np.pi / 2)


def map_azimuths(config: SkyConfig) -> np.ndarray:
    """View azimuths of the map columns ``[W]`` [rad]: ``2 pi j / W`` (periodic, 0 = north)."""
    n = config.map_shape[1]
    return 2.0 * np.pi * np.arange(n) / n


def shell_altitudes(atmosphere, config: SkyConfig):
    """Altitudes of the sampling shells ``[n]`` [m], ascending from the ground (0) to the top."""
    top = atmosphere.top_altitude_m
    x = jnp.linspace(0.0, 1.0, config.shell_count, dtype=top.dtype)
    if config.shell_placement == "uniform":
        return top * x
    if config.shell_placement == "quadratic":
        return top * x * x
    # "exponential": equal steps of exp(-h / H_R) between the ground and the top.
    scale = atmosphere.rayleigh_scale_height_m
    fraction = -jnp.expm1(-top / scale)
    return -scale * jnp.log1p(-x * fraction)


class RaySamples(eqx.Module):
    """Sample points of view rays: where each ray crosses each shell, in ray order.

    Slot layout (``S = 2 n + 4`` slots per ray): the descending part of the ray (the start, every
    shell on the way down, the lowest point or the ground) then the ascending part (its start,
    every shell on the way up, the top). Slots a ray does not reach are collapsed onto their
    neighbours, so consecutive slots always bound a segment of the ray (of length 0 for an unused
    slot): the quadrature is a sum over consecutive pairs, with no data-dependent shapes.

    Fields (``[...]`` is the shape of the ray batch):
        distance_m: distance from the viewer ``[..., S]`` [m], non-decreasing along the slots.
        altitude_m: altitude of each sample ``[..., S]`` [m], in [0, top].
        hits_ground: whether the ray ends at the ground ``[...]``.
    """

    distance_m: jax.Array
    altitude_m: jax.Array
    hits_ground: jax.Array


def ray_samples(atmosphere, viewer_altitude_m, mu, config: SkyConfig) -> RaySamples:
    """Sample points of rays of zenith cosines ``mu [...]`` from a viewer at ``viewer_altitude_m``
    (a scalar, or one altitude per ray broadcasting against ``mu``).

    Ray topology (does the ray hit the ground, does it reach the atmosphere) is decided here once.
    All differences of radii are formed from altitudes, so nothing cancels in float32.
    """
    R = atmosphere.bottom_radius_m
    top = atmosphere.top_altitude_m
    h0 = jnp.broadcast_to(jnp.asarray(viewer_altitude_m, dtype=jnp.result_type(mu)), jnp.shape(mu))[..., None]
    r0 = R + h0
    shells = shell_altitudes(atmosphere, config)
    mu = jnp.clip(mu, -1.0, 1.0)[..., None]  # [..., 1] against the slots

    # Lowest altitude of the whole line, h_min = r0 sqrt(1 - mu^2) - R, without cancellation.
    h_min = h0 - r0 * mu * mu / (1.0 + safe_sqrt((1.0 - mu) * (1.0 + mu)))
    going_down = mu < 0
    hits_ground = going_down & (h_min < 0)
    inside = h0 <= top
    reaches = inside | (going_down & (h_min < top))

    r0_mu = r0 * mu

    def discriminant(h):  # D = r^2 - r_min^2, from altitudes
        return (h - h0) * (2.0 * R + h + h0) + r0_mu * r0_mu

    def t_descending(h):  # t = -r0 mu - sqrt(D), written as (r0^2 - r^2) / (-r0 mu + sqrt(D))
        return safe_divide((h0 - h) * (2.0 * R + h + h0), -r0_mu + safe_sqrt(discriminant(h)))

    def t_ascending(h):  # t = -r0 mu + sqrt(D); the conjugate form where mu >= 0
        root = safe_sqrt(discriminant(h))
        up = safe_divide((h - h0) * (2.0 * R + h + h0), r0_mu + root)
        return jnp.where(going_down, -r0_mu + root, up)

    # Descending part: from min(h0, top) down to max(h_min, 0).
    a_start = jnp.minimum(h0, top) * jnp.ones_like(mu)
    a_end = jnp.clip(h_min, 0.0, a_start)
    shells_down = shells[::-1]
    h_a = jnp.concatenate([a_start, jnp.clip(shells_down, a_end, a_start), a_end], axis=-1)
    t_a = t_descending(h_a)

    # Ascending part: from h0 (looking up) or the lowest point (looking down, missing the ground).
    b_start = jnp.where(going_down, jnp.clip(h_min, 0.0, top), jnp.minimum(h0, top))
    h_b = jnp.concatenate([b_start, jnp.clip(shells, b_start, top), top * jnp.ones_like(mu)], axis=-1)
    t_b = t_ascending(h_b)

    use_a = going_down & reaches
    use_b = reaches & ~hits_ground & (inside | going_down)
    zero = jnp.zeros_like(t_a)
    t_a = jnp.where(use_a, t_a, jnp.where(use_b, t_b[..., :1], zero))
    h_a = jnp.where(use_a, h_a, jnp.where(use_b, h_b[..., :1], h_a))
    t_b = jnp.where(use_b, t_b, t_a[..., -1:])
    h_b = jnp.where(use_b, h_b, h_a[..., -1:])
    # The two parts meet at the lowest point, computed by two formulas that may differ by an ulp:
    # a running maximum keeps the distances non-decreasing, so no segment has negative length.
    distance = jax.lax.cummax(jnp.concatenate([t_a, t_b], axis=-1), axis=distance_axis(t_a))
    return RaySamples(
        distance_m=distance,
        altitude_m=jnp.concatenate([h_a, h_b], axis=-1),
        hits_ground=hits_ground[..., 0],
    )


def distance_axis(x):
    return x.ndim - 1


def distance_to_top(atmosphere, altitude_m, mu):
    """Distance [m] along a ray of zenith cosine ``mu`` from altitude ``altitude_m`` to the top.

    ``d = -r mu + sqrt((top - r)(top + r) + (r mu)^2)``, in the conjugate form for ``mu > 0``.
    Defined for points inside the atmosphere; ignores the ground.
    """
    R = atmosphere.bottom_radius_m
    top = atmosphere.top_altitude_m
    r = R + altitude_m
    r_mu = r * mu
    discriminant = (top - altitude_m) * (2.0 * R + top + altitude_m) + r_mu * r_mu
    root = safe_sqrt(discriminant)
    up = safe_divide((top - altitude_m) * (2.0 * R + top + altitude_m), r_mu + root)
    return jnp.where(mu > 0, up, root - r_mu)
