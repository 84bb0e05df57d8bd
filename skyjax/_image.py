"""Cameras (projections) and sky images.

- Equirectangular panorama ``[height, width]``: column ``j`` at azimuth ``360 (j + 0.5) / width``
  degrees (0 = north, clockwise), row ``i`` at elevation ``90 - 180 (i + 0.5) / height`` degrees.
- Fisheye, equidistant all-sky ``[size, size]``: the zenith at the centre, the radius proportional
  to the zenith angle, the horizon on the inscribed circle; north up and east to the left (the sky
  seen from below). Pixels outside the circle are masked.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import Atmosphere
from ._config import SkyConfig
from ._gather import direct_sun_transmittance
from ._geometry import direction
from ._limb import limb_darkened_disk, limb_darkening_coefficients
from ._sky import (
    SkyMap,
    SkyTables,
    check_inputs,
    map_directions,
    sample_sky_map,
    sky_tables_pure,
    sun_transmittance,
    tables_radiance,
    to_units,
    view_shell_bound,
)
from ._xla import filter_jit

PROJECTIONS = ("equirectangular", "fisheye")


class SkyImage(eqx.Module):
    """A rendered sky image.

    Fields:
        radiance: spectral radiance ``[rows, cols, L]`` (0 where ``mask`` is False).
        directions: ENU view direction of each pixel ``[rows, cols, 3]``.
        mask: pixels that see the sky ``[rows, cols]``.
        wavelengths_nm: ``[L]``.
        units: ``"relative"`` or ``"absolute"`` (static).
    """

    radiance: jax.Array
    directions: jax.Array
    mask: jax.Array
    wavelengths_nm: jax.Array
    units: str = eqx.field(static=True, default="relative")


def equirectangular_directions(width: int, height: int):
    """View directions ``[height, width, 3]`` and mask (all True) of an equirectangular panorama."""
    azimuth = 2.0 * np.pi * (np.arange(width) + 0.5) / width
    elevation = np.pi / 2 - np.pi * (np.arange(height) + 0.5) / height
    dirs = direction(azimuth[None, :], elevation[:, None])
    return jnp.asarray(dirs.astype(jnp.result_type(float))), jnp.asarray(np.ones((height, width), dtype=bool))


def fisheye_directions(size: int):
    """View directions ``[size, size, 3]`` and mask of an equidistant all-sky fisheye image."""
    coord = (np.arange(size) + 0.5) / size * 2.0 - 1.0  # -1 .. 1 across the image
    x = coord[None, :]  # right
    y = -coord[:, None]  # up
    radius = np.hypot(x, y)
    zenith = radius * (np.pi / 2)
    # North up, east to the left: azimuth measured clockwise from north as seen from below.
    azimuth = np.mod(np.arctan2(-x, y), 2.0 * np.pi)
    dirs = direction(jnp.asarray(azimuth), jnp.asarray(np.pi / 2 - np.minimum(zenith, np.pi / 2)))
    return dirs.astype(jnp.result_type(float)), jnp.asarray(radius <= 1.0)


def check_image_size(projection: str, width, height):
    """Refuse an unknown projection and image sizes that are not integers >= 1, by name."""
    if projection not in PROJECTIONS:
        raise ValueError(f"projection must be one of {PROJECTIONS}, got {projection!r}")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 [pixels], got {value!r}")


def projection_directions(projection: str, width: int, height: int):
    """Directions and mask for ``projection`` (fisheye images are ``height x height``)."""
    if projection == "equirectangular":
        return equirectangular_directions(width, height)
    if projection == "fisheye":
        return fisheye_directions(height)
    raise ValueError(f"projection must be one of {PROJECTIONS}, got {projection!r}")


def sun_disk_radiance(atmosphere: Atmosphere, sun_direction, directions, config: SkyConfig, *, altitude_m=10.0,
                      min_angular_radius_rad=0.0, limb_darkening=False):
    """Radiance of the sun's disk ``[..., L]`` (relative units: 1/sr per unit irradiance).

    A uniform disk of angular radius ``a`` carrying the transmitted beam, ``T / (pi a^2)``, on the
    directions within ``a`` of the sun; 0 elsewhere. ``min_angular_radius_rad`` widens a disk that
    is smaller than an image's pixels to that radius, keeping its irradiance (the radiance falls
    as ``(a / a_min)^2``), so the sun never falls between pixel centres. ``limb_darkening=True``
    shapes the disk with the Neckel & Labs 1994 limb darkening (:mod:`skyjax._limb`; wavelengths
    303-1099 nm) at the same irradiance.
    """
    transmitted = sun_transmittance(atmosphere, sun_direction, config, altitude_m=altitude_m)
    return sun_disk_radiance_with_transmittance(atmosphere, sun_direction, directions, transmitted, min_angular_radius_rad,
                                                limb_darkening)


def sun_disk_radiance_with_transmittance(atmosphere, sun_direction, directions, transmitted, min_angular_radius_rad=0.0,
                                         limb_darkening=False):
    """:func:`sun_disk_radiance` for a known direct-beam transmittance ``[L]`` (pure)."""
    a = jnp.maximum(atmosphere.sun_angular_radius_rad, min_angular_radius_rad)
    if limb_darkening:
        coefficients = limb_darkening_coefficients(atmosphere.wavelengths_nm).astype(transmitted.dtype)
        disk = limb_darkened_disk(coefficients, jnp.asarray(sun_direction, dtype=transmitted.dtype),
                                  jnp.asarray(directions, dtype=transmitted.dtype), a)
        return transmitted * disk
    cos_angle = jnp.asarray(directions, dtype=transmitted.dtype) @ jnp.asarray(sun_direction, dtype=transmitted.dtype)
    inside = cos_angle >= jnp.cos(a)
    return jnp.where(inside[..., None], transmitted / (jnp.pi * a * a), 0.0)


def render_image(
    atmosphere: Atmosphere,
    sun_direction,
    config: SkyConfig = SkyConfig(),
    *,
    projection: str = "equirectangular",
    width: int = 512,
    height: int = 256,
    altitude_m=10.0,
    method: str = "pixel",
    sun_disk: bool = False,
    units: str = "relative",
    camera=None,
    limb_darkening: bool = False,
) -> SkyImage:
    """Render a sky image.

    ``method="pixel"`` computes every pixel's ray (exact); ``"map"`` interpolates the sky map of
    ``config`` (fast; its elevation range should cover the image's). ``sun_disk`` adds the direct
    beam as a uniform disk (``limb_darkening=True``: a limb-darkened one of the same irradiance),
    when ``config.effects`` has ``"sun_disk"`` (and ``"limb_darkening"``): a configuration that
    leaves them out (:func:`skyjax.choose_config` for a scene without the sun in view) skips them.
    A :class:`~skyjax.PinholeCamera` as ``camera`` replaces the projection (and its width and height).
    """
    if method not in ("pixel", "map"):
        raise ValueError(f"method must be 'pixel' or 'map', got {method!r}")
    if camera is None:
        check_image_size(projection, width, height)
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    if camera is not None:
        dirs, mask = camera.directions()
        pixel_rad = 2.0 * float(np.tan(np.deg2rad(camera.fov_deg) / 2.0)) / camera.width
    else:
        dirs, mask = projection_directions(projection, width, height)
        pixel_rad = np.pi / height  # angular size of a pixel in both projections
    rad = _render_image(atmosphere, sun, altitude, jnp.asarray(dirs, sun.dtype), jnp.asarray(mask), config, method,
                        bool(sun_disk), bool(limb_darkening), float(pixel_rad), units,
                        view_shell_bound(atmosphere, altitude, config))
    return SkyImage(radiance=rad, directions=dirs, mask=mask, wavelengths_nm=atmosphere.wavelengths_nm, units=units)


@filter_jit
def _render_image(atmosphere, sun, altitude, dirs, mask, config, method, sun_disk, limb_darkening, pixel_rad, units,
                  descending_shells):
    return image_radiance(sky_tables_pure(atmosphere, config), sun, altitude, dirs, mask, method=method, sun_disk=sun_disk,
                          limb_darkening=limb_darkening, pixel_rad=pixel_rad, units=units,
                          descending_shells=descending_shells)


def image_radiance(tables: SkyTables, sun, altitude, dirs, mask, *, method, sun_disk, limb_darkening, pixel_rad, units,
                   descending_shells=None):
    """An image's radiance ``[rows, cols, L]`` from a configuration's tables (pure; the body of
    :func:`render_image` and of each sky of :func:`skyjax.render_batch`).

    ``method="pixel"`` traces every direction of ``dirs``, ``"map"`` interpolates the sky map of
    the tables' configuration; the sun's disk (when ``sun_disk`` and ``config`` has the effect) is at least
    ``0.75 pixel_rad`` in radius; 0 outside ``mask``. ``descending_shells``: see
    :func:`skyjax._sky.view_shell_bound`.
    """
    atmosphere, config = tables.atmosphere, tables.config
    dtype = atmosphere.bottom_radius_m.dtype
    dirs = dirs.astype(dtype)
    if method == "pixel":
        rad = tables_radiance(tables, sun, dirs, altitude, descending_shells)
    else:
        elevation, azimuth, views = map_directions(config, dtype)
        sky = SkyMap(radiance=tables_radiance(tables, sun, views, altitude, descending_shells),
                     elevation=elevation, azimuth=azimuth, wavelengths_nm=atmosphere.wavelengths_nm, sun_direction=sun)
        rad = sample_sky_map(sky, dirs)
    if sun_disk and config.has("sun_disk"):
        transmitted = direct_sun_transmittance(atmosphere, sun, altitude, config)
        rad = rad + sun_disk_radiance_with_transmittance(atmosphere, sun, dirs, transmitted, 0.75 * pixel_rad,
                                                         limb_darkening=limb_darkening and config.has("limb_darkening"))
    return jnp.where(mask[..., None], to_units(rad, atmosphere, units), 0.0)
