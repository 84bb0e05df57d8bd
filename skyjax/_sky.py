"""The public sky computations: the sky map over elevation x azimuth, and radiance per direction."""

from __future__ import annotations

import collections

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import Atmosphere, checked, extinction_per_species
from ._config import SkyConfig
from ._geometry import direction, map_azimuths, map_elevations, ray_samples
from ._single import ScatteringMaps, single_scattering_maps, sun_visible_fraction, view_ray_columns
from ._transmittance import transmittance_table

UNITS = ("relative", "absolute")

# Number of times each jitted entry point has been traced (a Python side effect that runs only
# while tracing): tests use it to prove that new parameter values do not recompile.
TRACE_COUNTS: collections.Counter = collections.Counter()


class SkyMap(eqx.Module):
    """Diffuse sky radiance on the map grid.

    Fields:
        radiance: ``[H, W, L]``, rows of ascending elevation, columns of azimuth; in 1/sr per unit
            extraterrestrial solar irradiance (``units="relative"``) or W m^-2 sr^-1 nm^-1.
        elevation: row elevations ``[H]`` [rad].
        azimuth: column azimuths ``[W]`` [rad] (clockwise from north; periodic).
        wavelengths_nm: ``[L]`` [nm].
        sun_direction: ENU unit vector toward the sun ``[3]``.
        units: ``"relative"`` or ``"absolute"`` (static).
    """

    radiance: jax.Array
    elevation: jax.Array
    azimuth: jax.Array
    wavelengths_nm: jax.Array
    sun_direction: jax.Array
    units: str = eqx.field(static=True, default="relative")


def check_types(atmosphere, config, units):
    """Refuse arguments of the wrong kind, naming them."""
    if not isinstance(atmosphere, Atmosphere):
        raise TypeError(f"atmosphere must be a skyjax.Atmosphere, got {type(atmosphere).__name__}")
    if not isinstance(config, SkyConfig):
        raise TypeError(f"config must be a skyjax.SkyConfig, got {type(config).__name__}")
    if units not in UNITS:
        raise ValueError(f"units must be one of {UNITS}, got {units!r}")


def _check_inputs(atmosphere, sun_direction, altitude_m, config, units):
    check_types(atmosphere, config, units)
    dtype = atmosphere.bottom_radius_m.dtype
    sun = jnp.asarray(sun_direction, dtype=dtype)
    atmosphere = canonical_atmosphere(atmosphere)
    if sun.shape != (3,):
        raise ValueError(f"sun_direction must be an ENU vector of shape (3,), got shape {sun.shape}")
    altitude = jnp.asarray(altitude_m, dtype=dtype)
    if altitude.shape != ():
        raise ValueError(f"altitude_m must be a scalar [m], got shape {altitude.shape}")
    altitude_value = concrete(altitude_m)
    if altitude_value is not None and (not np.isfinite(altitude_value) or altitude_value < 0):
        raise ValueError(f"altitude_m must be finite and >= 0 (above the ground) [m], got {float(altitude_value)}")
    sun_value = concrete(sun_direction)
    if sun_value is not None:
        norm = float(np.linalg.norm(sun_value))
        if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
            raise ValueError(f"sun_direction must be a unit vector, got norm {norm}")
    return atmosphere, sun, altitude


def concrete(x):
    """``x`` as a numpy array when its value is known (not traced), else None."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def canonical_atmosphere(atmosphere: Atmosphere) -> Atmosphere:
    """The atmosphere with every leaf a strongly typed array of the floating dtype.

    A leaf replaced by ``jnp.asarray(2.0)`` is weakly typed; without this a jitted function would
    compile again for it.
    """
    dtype = jnp.result_type(float)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), atmosphere)


def precompute_tables(atmosphere, config: SkyConfig):
    """The tables a configuration needs: the transmittance table, and the isotropic
    multiple-scattering table (``config.multiple_scattering == "isotropic"``) or the tables of
    orders 2..N (``config.orders >= 2``), else None."""
    table = transmittance_table(atmosphere, config)
    if config.multiple_scattering == "isotropic":
        from ._multiple import isotropic_multiple_scattering_table

        return table, isotropic_multiple_scattering_table(atmosphere, table, config)
    if config.orders >= 2:
        from ._orders import order_tables

        return table, order_tables(atmosphere, table, config)
    return table, None


def to_units(radiance, atmosphere, units):
    return radiance * atmosphere.solar_irradiance if units == "absolute" else radiance


@eqx.filter_jit
def _sky_map(atmosphere, sun, altitude, config, units):
    TRACE_COUNTS["sky_map"] += 1
    atmosphere = checked(atmosphere)
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    elevation, azimuth, views = map_directions(config, atmosphere.bottom_radius_m.dtype)
    table, multiple = precompute_tables(atmosphere, config)
    radiance = radiance_for_views(atmosphere, table, sun, views, altitude, config, multiple)  # chunked
    return SkyMap(
        radiance=to_units(radiance, atmosphere, units),
        elevation=elevation,
        azimuth=azimuth,
        wavelengths_nm=atmosphere.wavelengths_nm,
        sun_direction=sun,
        units=units,
    )


def sky_map(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0, units="relative") -> SkyMap:
    """The seed's sky map: diffuse radiance over the elevation x azimuth grid of ``config``.

    Args:
        atmosphere: the physical parameters.
        sun_direction: ENU unit vector toward the sun ``[3]`` (:func:`skyjax.sun_direction`).
        config: resolutions and method (static: a new config compiles anew).
        altitude_m: viewer altitude above the ground [m], any value >= 0 (space included).
        units: ``"relative"`` (1/sr per unit solar irradiance) or ``"absolute"``
            (W m^-2 sr^-1 nm^-1, with ``atmosphere.solar_irradiance``).

    Returns:
        a :class:`SkyMap`; ``radiance`` has shape ``[H, W, L]``.
    """
    atmosphere, sun, altitude = _check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    return _sky_map(atmosphere, sun, altitude, config, units)


def radiance_for_views(atmosphere, table, sun, views, altitude, config, multiple=None):
    """Relative radiance ``[..., L]`` for view directions ``[..., 3]`` with a given table, in chunks
    of ``config.ray_batch_size`` rays (pure; used by the single and the batched entry points)."""
    shape = views.shape[:-1]
    flat = views.reshape(-1, 3)
    flat = flat / jnp.linalg.norm(flat, axis=-1, keepdims=True)

    def one(view):
        return single_scattering_maps(atmosphere, table, sun, view, altitude, config, multiple).radiance

    batch = config.ray_batch_size
    if config.orders >= 2:
        # Each ray of the second order holds [samples, n_omega, 16 corners] lookups: fewer at once.
        batch = min(batch or flat.shape[0], 256)
    if batch is None or flat.shape[0] <= batch:
        out = jax.vmap(one)(flat)
    else:
        out = jax.lax.map(one, flat, batch_size=batch)
    return out.reshape(*shape, -1)


def map_directions(config: SkyConfig, dtype):
    """The sky map's grids (elevation ``[H]``, azimuth ``[W]``) and view directions ``[H, W, 3]``."""
    elevation = jnp.asarray(map_elevations(config), dtype=dtype)
    azimuth = jnp.asarray(map_azimuths(config), dtype=dtype)
    return elevation, azimuth, direction(azimuth[None, :], elevation[:, None])


@eqx.filter_jit
def _radiance(atmosphere, sun, views, altitude, config, units):
    TRACE_COUNTS["radiance"] += 1
    atmosphere = checked(atmosphere)
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    table, multiple = precompute_tables(atmosphere, config)
    return to_units(radiance_for_views(atmosphere, table, sun, views, altitude, config, multiple), atmosphere, units)


def radiance(atmosphere: Atmosphere, sun_direction, view_directions, config: SkyConfig = SkyConfig(), *, altitude_m=10.0, units="relative"):
    """Diffuse sky radiance ``[..., L]`` for any array of ENU unit view directions ``[..., 3]``.

    Computed ray by ray (no interpolation from a map), in chunks of ``config.ray_batch_size`` rays.
    Same units and arguments as :func:`sky_map`.
    """
    atmosphere, sun, altitude = _check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    views = checked_view_directions(view_directions, sun.dtype)
    return _radiance(atmosphere, sun, views, altitude, config, units)


def checked_view_directions(view_directions, dtype):
    """``view_directions`` as an array ``[..., 3]`` of ``dtype``; refuses other shapes and, when
    the values are known (not traced), zero or non-finite vectors."""
    views = jnp.asarray(view_directions, dtype=dtype)
    if views.ndim < 1 or views.shape[-1] != 3:
        raise ValueError(f"view_directions must have shape [..., 3], got {views.shape}")
    views_value = concrete(view_directions)
    if views_value is not None and views_value.size:
        norms = np.linalg.norm(views_value, axis=-1)
        if not np.all(np.isfinite(norms)) or np.any(norms < 1e-6):
            raise ValueError("view_directions must be finite, non-zero vectors")
    return views


@eqx.filter_jit
def _maps(atmosphere, sun, views, altitude, config):
    atmosphere = checked(atmosphere)
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    table, multiple = precompute_tables(atmosphere, config)
    return single_scattering_maps(atmosphere, table, sun, views, altitude, config, multiple)


def scattering_maps(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0, view_directions=None) -> ScatteringMaps:
    """Every intermediate map (density, illumination, phase, attenuation, scattering) on the map
    grid of ``config`` or for ``view_directions [..., 3]``; see :class:`ScatteringMaps`."""
    atmosphere, sun, altitude = _check_inputs(atmosphere, sun_direction, altitude_m, config, "relative")
    if view_directions is None:
        view_directions = map_directions(config, sun.dtype)[2]
    return _maps(atmosphere, sun, jnp.asarray(view_directions, dtype=sun.dtype), altitude, config)


@eqx.filter_jit
def _sun_transmittance(atmosphere, sun, altitude, config):
    atmosphere = checked(atmosphere)
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    return sun_transmittance_pure(atmosphere, sun, altitude, config)


def sun_transmittance_pure(atmosphere, sun, altitude, config):
    """Direct-beam transmittance ``[L]`` (pure; see :func:`sun_transmittance`)."""
    samples = ray_samples(atmosphere, altitude, sun[2], config)
    _, _, column = view_ray_columns(atmosphere, samples, config.species)
    tau = column[..., -1, :] @ extinction_per_species(atmosphere, config.species)
    if not config.has("shadow"):
        return jnp.where(samples.hits_ground, 0.0, jnp.exp(-tau))
    visible = sun_visible_fraction(atmosphere, jnp.minimum(altitude, atmosphere.top_altitude_m), sun[2])
    return jnp.where(samples.hits_ground, 0.0, jnp.exp(-tau) * visible)


def sun_transmittance(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0):
    """Transmittance of the direct solar beam to the viewer ``[L]`` [-], times the visible
    fraction of the sun's disk above the horizon (the direct beam, kept apart from the sky)."""
    atmosphere, sun, altitude = _check_inputs(atmosphere, sun_direction, altitude_m, config, "relative")
    return _sun_transmittance(atmosphere, sun, altitude, config)


def sample_sky_map(sky: SkyMap, view_directions):
    """Bilinear interpolation of a :class:`SkyMap` at view directions ``[..., 3]`` -> ``[..., L]``.

    Elevations outside the map's range take the nearest row; azimuth wraps around.
    """
    views = jnp.asarray(view_directions, dtype=sky.radiance.dtype)
    x, y, z = views[..., 0], views[..., 1], views[..., 2]
    elevation = jnp.arctan2(z, jnp.hypot(x, y))
    azimuth = jnp.mod(jnp.arctan2(x, y), 2.0 * jnp.pi)
    n_el, n_az = sky.radiance.shape[:2]
    row = jnp.interp(elevation, sky.elevation, jnp.arange(n_el, dtype=views.dtype))
    col = azimuth / (2.0 * jnp.pi) * n_az
    r0 = jnp.clip(jnp.floor(row).astype(jnp.int32), 0, n_el - 2)
    fr = (row - r0)[..., None]
    c0 = jnp.floor(col).astype(jnp.int32)
    fc = (col - c0)[..., None]
    c0 = jnp.mod(c0, n_az)
    c1 = jnp.mod(c0 + 1, n_az)
    rad = sky.radiance
    top = rad[r0 + 1, c0] * (1 - fc) + rad[r0 + 1, c1] * fc
    bottom = rad[r0, c0] * (1 - fc) + rad[r0, c1] * fc
    return bottom * (1 - fr) + top * fr


class SkyTables(eqx.Module):
    """The tables of one atmosphere and configuration, computed once for many suns and views.

    Every table is over altitude and sun zenith angle (and, for the exact orders, view zenith and
    sun-view angles), never over one sun direction or viewer: :func:`sky_tables` builds them once
    and :func:`radiance_from_tables` / :func:`sky_map_from_tables` then cost only the view rays
    (for five exact orders the tables are 3.3 s of a 4.7 s call; README, "Scattering orders").
    Differentiable like every other result (a pytree of arrays).

    Fields:
        atmosphere: the (checked) atmosphere the tables were computed for.
        transmittance: the transmittance table.
        multiple: the isotropic multiple-scattering table, the exact orders' tables, or None.
        config: the configuration (static).
    """

    atmosphere: Atmosphere
    transmittance: object
    multiple: object
    config: SkyConfig = eqx.field(static=True)


@eqx.filter_jit
def _sky_tables(atmosphere, config):
    TRACE_COUNTS["sky_tables"] += 1
    atmosphere = checked(atmosphere)
    table, multiple = precompute_tables(atmosphere, config)
    return SkyTables(atmosphere=atmosphere, transmittance=table, multiple=multiple, config=config)


def sky_tables(atmosphere: Atmosphere, config: SkyConfig = SkyConfig()) -> SkyTables:
    """Every table ``config`` needs for ``atmosphere`` (see :class:`SkyTables`)."""
    check_types(atmosphere, config, "relative")
    return _sky_tables(canonical_atmosphere(atmosphere), config)


@eqx.filter_jit
def _radiance_from_tables(tables, sun, views, altitude, units):
    TRACE_COUNTS["radiance_from_tables"] += 1
    altitude = eqx.error_if(altitude, (altitude < 0) | jnp.isnan(altitude), "altitude_m must be >= 0 [m]")
    a = tables.atmosphere
    return to_units(radiance_for_views(a, tables.transmittance, sun, views, altitude, tables.config, tables.multiple), a, units)


def _check_tables(tables, sun_direction, altitude_m, units):
    if not isinstance(tables, SkyTables):
        raise TypeError(f"tables must be a skyjax.SkyTables (from skyjax.sky_tables), got {type(tables).__name__}")
    return _check_inputs(tables.atmosphere, sun_direction, altitude_m, tables.config, units)[1:]


def radiance_from_tables(tables: SkyTables, sun_direction, view_directions, *, altitude_m=10.0, units="relative"):
    """:func:`radiance` from tables built once by :func:`sky_tables`: the same result (to float
    rounding) for any sun direction, views and viewer altitude, without recomputing the tables."""
    sun, altitude = _check_tables(tables, sun_direction, altitude_m, units)
    views = checked_view_directions(view_directions, sun.dtype)
    return _radiance_from_tables(tables, sun, views, altitude, units)


def sky_map_from_tables(tables: SkyTables, sun_direction, *, altitude_m=10.0, units="relative") -> SkyMap:
    """:func:`sky_map` from tables built once by :func:`sky_tables`."""
    sun, altitude = _check_tables(tables, sun_direction, altitude_m, units)
    elevation, azimuth, views = map_directions(tables.config, sun.dtype)
    radiance = _radiance_from_tables(tables, sun, views, altitude, units)
    return SkyMap(radiance=radiance, elevation=elevation, azimuth=azimuth, wavelengths_nm=tables.atmosphere.wavelengths_nm,
                  sun_direction=sun, units=units)
