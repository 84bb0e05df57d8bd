"""The public sky computations: the sky map over elevation x azimuth, and radiance per direction.

Every entry point does the same three things and nothing else: check its arguments
(:mod:`skyjax._checks`), build the tables of its configuration (:func:`sky_tables_pure`: the
transmittance table and the scattering method's own), and gather along the view rays
(:mod:`skyjax._gather`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import Atmosphere, canonical_atmosphere, checked
from ._checks import checked_altitude, checked_sun, checked_views, flag_twilight, is_concrete
from ._config import SkyConfig
from ._gather import ScatteringMaps, diffuse_grid_light, direct_sun_transmittance, gather, radiance_for_views
from ._rays import descending_shell_bound
from ._geometry import direction, map_azimuths, map_elevations
from ._transmittance import transmittance_table
from ._xla import filter_jit

# The wavelengths of the ASTM G-173 solar table behind Atmosphere.earth's solar irradiance [nm].
SOLAR_TABLE_RANGE_NM = (360.0, 830.0)

UNITS = ("relative", "absolute")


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


def check_solar_irradiance(atmosphere, units):
    """Refuse ``units="absolute"`` where the atmosphere has no solar irradiance: outside the solar
    table's 360-830 nm, ``Atmosphere.earth`` (``solar_irradiance_for``) puts a placeholder of
    1 W m^-2 nm^-1, which would scale the radiance silently wrong."""
    if units != "absolute" or not is_concrete(atmosphere.wavelengths_nm, atmosphere.solar_irradiance):
        return
    wl = np.asarray(atmosphere.wavelengths_nm, dtype=float)
    irradiance = np.broadcast_to(np.asarray(atmosphere.solar_irradiance, dtype=float), wl.shape)
    outside = (wl < SOLAR_TABLE_RANGE_NM[0]) | (wl > SOLAR_TABLE_RANGE_NM[1])
    if np.any(outside & (irradiance == 1.0)):
        raise ValueError(f"units='absolute' needs the solar irradiance at {sorted(set(wl[outside].tolist()))} nm, outside "
                         f"the solar table's {SOLAR_TABLE_RANGE_NM[0]:g}-{SOLAR_TABLE_RANGE_NM[1]:g} nm: give "
                         "Atmosphere(..., solar_irradiance=[W m^-2 nm^-1]) or use units='relative'")


def check_inputs(atmosphere, sun_direction, altitude_m, config, units, sky=True):
    """The checked arguments every entry point takes: (atmosphere, sun [3], altitude []); for a
    ``sky``, a known sun deeper in twilight than ``config``'s method is validated for is flagged
    (:func:`skyjax._checks.flag_twilight`)."""
    check_types(atmosphere, config, units)
    check_solar_irradiance(atmosphere, units)
    atmosphere = checked(canonical_atmosphere(atmosphere))
    dtype = atmosphere.bottom_radius_m.dtype
    sun = checked_sun(sun_direction, dtype)
    if sky:
        flag_twilight(config.scattering, sun)
    return atmosphere, sun, checked_altitude(altitude_m, dtype)


class SkyTables(eqx.Module):
    """The tables of one atmosphere and configuration, computed once for many suns and views.

    Every table is over altitude and sun zenith angle (and, for the exact orders, view zenith and
    sun-view angles), never over one sun direction or viewer: :func:`sky_tables` builds them once
    and :func:`radiance_from_tables` / :func:`sky_map_from_tables` then cost only the view rays
    (for five exact orders the tables are 3.3 s of a 4.7 s call;
    ``experiments/results/bench_orders.json``). Differentiable like every other result (a pytree
    of arrays).

    Fields:
        atmosphere: the (checked) atmosphere the tables were computed for.
        transmittance: the transmittance table.
        method: the scattering method's tables (``config.scattering.tables``), or None.
        config: the configuration (static).
    """

    atmosphere: Atmosphere
    transmittance: object
    method: object
    config: SkyConfig = eqx.field(static=True)


def sky_tables_pure(atmosphere, config: SkyConfig) -> SkyTables:
    """The tables ``config`` needs (pure): the transmittance table of its species, then the
    scattering method's own."""
    table = transmittance_table(atmosphere, config.transmittance_shape, config.transmittance_steps, config.species)
    return SkyTables(atmosphere=atmosphere, transmittance=table, method=config.scattering.tables(atmosphere, table, config),
                     config=config)


def to_units(radiance, atmosphere, units):
    return radiance * atmosphere.solar_irradiance if units == "absolute" else radiance


def tables_radiance(tables: SkyTables, sun, views, altitude, descending_shells: int | None = None, grid_light=None):
    """Relative radiance ``[..., L]`` for view directions ``[..., 3]`` from tables (pure);
    ``descending_shells`` (static) from :func:`view_shell_bound`; ``grid_light`` from
    :func:`tables_grid_light` (or None: computed here when the method has a view grid)."""
    return radiance_for_views(tables.atmosphere, tables.transmittance, tables.method, sun, views, altitude, tables.config,
                              descending_shells, grid_light)


def tables_grid_light(tables: SkyTables, sun, altitude, descending_shells: int | None = None):
    """The diffuse light on the method's view grid (``skyjax._gather.diffuse_grid_light``) for
    calls of :func:`tables_radiance` that share one sun and viewer, or None when the method has
    no view grid (``descending_shells``: as :func:`tables_radiance`'s)."""
    if tables.config.scattering.view_grid is None or jnp.ndim(altitude) != 0:
        return None
    return diffuse_grid_light(tables.atmosphere, tables.transmittance, tables.method, sun, altitude, tables.config,
                              descending_shells)


def view_shell_bound(atmosphere, altitude, config: SkyConfig) -> int | None:
    """The static bound on the shells a concrete viewer's rays cross on their way down
    (:func:`skyjax._rays.descending_shell_bound`): about half the samples for a viewer near the
    ground, the same radiance. Called by each entry point before its compiled program."""
    return descending_shell_bound(atmosphere, altitude, config.shells)


def counted(fn):
    """``fn`` with its traces counted (``eqx.debug.get_num_traces``): the body of a jitted entry
    point, so that tests can prove that new parameter values do not compile again."""
    return eqx.debug.assert_max_traces(fn, max_traces=None)


def map_directions(config: SkyConfig, dtype):
    """The sky map's grids (elevation ``[H]``, azimuth ``[W]``) and view directions ``[H, W, 3]``."""
    elevation = jnp.asarray(map_elevations(config.map_shape[0], config.elevation_range_deg, config.elevation_spacing),
                            dtype=dtype)
    azimuth = jnp.asarray(map_azimuths(config.map_shape[1]), dtype=dtype)
    return elevation, azimuth, direction(azimuth[None, :], elevation[:, None])


@counted
def sky_map_body(atmosphere, sun, altitude, config, units, descending_shells=None):
    elevation, azimuth, views = map_directions(config, atmosphere.bottom_radius_m.dtype)
    tables = sky_tables_pure(atmosphere, config)
    return SkyMap(radiance=to_units(tables_radiance(tables, sun, views, altitude, descending_shells), atmosphere, units),
                  elevation=elevation, azimuth=azimuth, wavelengths_nm=atmosphere.wavelengths_nm, sun_direction=sun,
                  units=units)


def sky_map(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0, units="relative") -> SkyMap:
    """The seed's sky map: diffuse radiance over the elevation x azimuth grid of ``config``.

    Args:
        atmosphere: the physical parameters.
        sun_direction: ENU unit vector toward the sun ``[3]`` (:func:`skyjax.sun_direction`).
        config: resolutions and method (static: a new config compiles anew); the default,
            ``SkyConfig()``, computes every order by discrete ordinates (``DiscreteOrdinates()``).
        altitude_m: viewer altitude above the ground [m], any value >= 0 (space included).
        units: ``"relative"`` (1/sr per unit solar irradiance) or ``"absolute"``
            (W m^-2 sr^-1 nm^-1, with ``atmosphere.solar_irradiance``).

    Returns:
        a :class:`SkyMap`; ``radiance`` has shape ``[H, W, L]``.
    """
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    return _sky_map(atmosphere, sun, altitude, config, units, view_shell_bound(atmosphere, altitude, config))


# View counts are padded to few sizes before the compiled program (radiance, skyjax.fit): the
# next power of two, at least VIEW_PAD_MIN, up to VIEW_PAD, then the next multiple of VIEW_PAD.
VIEW_PAD = 512
VIEW_PAD_MIN = 16


def padded_view_count(count: int) -> int:
    """Views after padding (:data:`VIEW_PAD`): a new number of views seldom compiles a new
    program, and a few views are not traced as ``VIEW_PAD`` rays (at most twice as many rays
    below ``VIEW_PAD``, at most ``VIEW_PAD - 1`` more above)."""
    if count <= VIEW_PAD:
        return max(VIEW_PAD_MIN, 1 << max(count - 1, 0).bit_length())
    return -(-count // VIEW_PAD) * VIEW_PAD


@counted
def radiance_body(atmosphere, sun, views, altitude, config, units, descending_shells=None):
    return to_units(tables_radiance(sky_tables_pure(atmosphere, config), sun, views, altitude, descending_shells),
                    atmosphere, units)


def radiance(atmosphere: Atmosphere, sun_direction, view_directions, config: SkyConfig = SkyConfig(), *, altitude_m=10.0,
             units="relative"):
    """Diffuse sky radiance ``[..., L]`` for any array of ENU view directions ``[..., 3]``
    (normalised here).

    Computed ray by ray (no interpolation from a map), in chunks of ``config.ray_batch_size`` rays.
    Same units and arguments as :func:`sky_map`. The views are flattened and padded with copies
    of the last (:func:`padded_view_count`), so that a new number of views seldom compiles anew.
    """
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, units)
    views = checked_views(view_directions, sun.dtype)
    shape = views.shape[:-1]
    flat = views.reshape(-1, 3)
    count = flat.shape[0]
    padded = padded_view_count(count)
    if padded > count:
        flat = jnp.concatenate([flat, jnp.broadcast_to(flat[-1:], (padded - count, 3))])
    out = _radiance(atmosphere, sun, flat, altitude, config, units, view_shell_bound(atmosphere, altitude, config))
    return out[:count].reshape(shape + out.shape[-1:])


@filter_jit
def _maps(atmosphere, sun, views, altitude, config):
    tables = sky_tables_pure(atmosphere, config)
    return gather(atmosphere, tables.transmittance, tables.method, sun, views, altitude, config)


def scattering_maps(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0,
                    view_directions=None) -> ScatteringMaps:
    """Every intermediate map (density, illumination, phase, attenuation, scattering) on the map
    grid of ``config`` or for unit ``view_directions [..., 3]``; see :class:`ScatteringMaps`."""
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, "relative")
    if view_directions is None:
        view_directions = map_directions(config, sun.dtype)[2]
    return _maps(atmosphere, sun, checked_views(view_directions, sun.dtype), altitude, config)


@filter_jit
def _sun_transmittance(atmosphere, sun, altitude, config):
    return direct_sun_transmittance(atmosphere, sun, altitude, config)


def sun_transmittance(atmosphere: Atmosphere, sun_direction, config: SkyConfig = SkyConfig(), *, altitude_m=10.0):
    """Transmittance of the direct solar beam to the viewer ``[L]`` [-], times the visible
    fraction of the sun's disk above the horizon (the direct beam, kept apart from the sky)."""
    atmosphere, sun, altitude = check_inputs(atmosphere, sun_direction, altitude_m, config, "relative", sky=False)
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


@counted
def sky_tables_body(atmosphere, config):
    return sky_tables_pure(atmosphere, config)


def sky_tables(atmosphere: Atmosphere, config: SkyConfig = SkyConfig()) -> SkyTables:
    """Every table ``config`` needs for ``atmosphere`` (see :class:`SkyTables`)."""
    check_types(atmosphere, config, "relative")
    return _sky_tables(checked(canonical_atmosphere(atmosphere)), config)


@counted
def radiance_from_tables_body(tables, sun, views, altitude, units, descending_shells=None):
    return to_units(tables_radiance(tables, sun, views, altitude, descending_shells), tables.atmosphere, units)


def _check_tables(tables, sun_direction, altitude_m, units):
    if not isinstance(tables, SkyTables):
        raise TypeError(f"tables must be a skyjax.SkyTables (from skyjax.sky_tables), got {type(tables).__name__}")
    if units not in UNITS:
        raise ValueError(f"units must be one of {UNITS}, got {units!r}")
    dtype = tables.atmosphere.bottom_radius_m.dtype
    sun = checked_sun(sun_direction, dtype)
    flag_twilight(tables.config.scattering, sun)
    return sun, checked_altitude(altitude_m, dtype)


def radiance_from_tables(tables: SkyTables, sun_direction, view_directions, *, altitude_m=10.0, units="relative"):
    """:func:`radiance` from tables built once by :func:`sky_tables`: the same result (to float
    rounding) for any sun direction, views and viewer altitude, without recomputing the tables."""
    sun, altitude = _check_tables(tables, sun_direction, altitude_m, units)
    views = checked_views(view_directions, sun.dtype)
    return _radiance_from_tables(tables, sun, views, altitude, units,
                                 view_shell_bound(tables.atmosphere, altitude, tables.config))


def sky_map_from_tables(tables: SkyTables, sun_direction, *, altitude_m=10.0, units="relative") -> SkyMap:
    """:func:`sky_map` from tables built once by :func:`sky_tables`."""
    sun, altitude = _check_tables(tables, sun_direction, altitude_m, units)
    elevation, azimuth, views = map_directions(tables.config, sun.dtype)
    radiance = _radiance_from_tables(tables, sun, views, altitude, units,
                                     view_shell_bound(tables.atmosphere, altitude, tables.config))
    return SkyMap(radiance=radiance, elevation=elevation, azimuth=azimuth, wavelengths_nm=tables.atmosphere.wavelengths_nm,
                  sun_direction=sun, units=units)


_sky_map = filter_jit(sky_map_body)
_radiance = filter_jit(radiance_body)
_sky_tables = filter_jit(sky_tables_body)
_radiance_from_tables = filter_jit(radiance_from_tables_body)
