"""Many skies at once: batches over sun directions (and, optionally, over atmospheres).

The batch is split evenly over the devices (``jax.shard_map`` over a one-axis mesh of
``jax.devices()``), and on each device processed ``batch_size`` skies at a time
(``jax.lax.map`` with ``batch_size``: a vmap over each chunk, a loop over chunks), so memory stays
bounded whatever the count. With one shared atmosphere the transmittance table is computed once
and reused for every sky.

Several hosts: call ``jax.distributed.initialize(...)`` in every process first; ``jax.devices()``
then lists every host's devices, the mesh spans them all and each process passes the same full
list of sun directions. (Tested here on one host with several simulated CPU devices only.)
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from ._atmosphere import Atmosphere, canonical_atmosphere, checked
from ._checks import checked_altitude, checked_suns, flag_twilight
from ._config import SkyConfig
from ._image import SkyImage, check_image_size, image_radiance, projection_directions
from ._sky import (SkyMap, check_solar_irradiance, check_types, counted, map_directions, sky_tables_pure, tables_radiance,
                   to_units, view_shell_bound)
from ._xla import jit


def stack_atmospheres(atmospheres) -> Atmosphere:
    """Stack atmospheres of equal wavelength count (and phase function) along a leading axis."""
    atmospheres = list(atmospheres)
    if not atmospheres:
        raise ValueError("atmospheres must hold at least one Atmosphere")
    names = {a.mie_phase_function for a in atmospheres}
    if len(names) != 1:
        raise ValueError(f"stacked atmospheres must share mie_phase_function, got {sorted(names)}")
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *atmospheres)


def _is_stacked(atmosphere: Atmosphere) -> bool:
    return atmosphere.wavelengths_nm.ndim == 2


def _prepare(atmosphere, sun_directions, altitude_m, config, units):
    check_types(atmosphere, config, units)
    check_solar_irradiance(atmosphere, units)
    atmosphere = canonical_atmosphere(atmosphere)
    dtype = atmosphere.bottom_radius_m.dtype
    suns = checked_suns(sun_directions, dtype)
    flag_twilight(config.scattering, suns)
    if _is_stacked(atmosphere) and atmosphere.wavelengths_nm.shape[0] != suns.shape[0]:
        raise ValueError(
            f"a stacked atmosphere must have one entry per sun direction: {atmosphere.wavelengths_nm.shape[0]} "
            f"atmospheres for {suns.shape[0]} sun directions"
        )
    return atmosphere, suns, checked_altitude(altitude_m, dtype)


def _pad(tree, total):
    """Pad every leaf's leading axis to ``total`` by repeating its last entry (valid values)."""

    def pad(x):
        missing = total - x.shape[0]
        if missing == 0:
            return x
        return jnp.concatenate([x, jnp.repeat(x[-1:], missing, axis=0)], axis=0)

    return jax.tree_util.tree_map(pad, tree)


# Compiled batch programs by (body, config, chunk, devices), each with its counted body.
_PROGRAMS: dict = {}


def batch_trace_count() -> int:
    """How many times the batch programs built so far were traced (``eqx.debug.get_num_traces``
    of their bodies): a new batch of the same configuration and size must not add to it."""
    return sum(eqx.debug.get_num_traces(counted_run) for _, counted_run in _PROGRAMS.values())


def _batched_program(per_sky, config: SkyConfig, batch_size: int, devices: tuple):
    key = (per_sky, config, batch_size, devices)
    if key not in _PROGRAMS:
        if len(_PROGRAMS) >= 64:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
        _PROGRAMS[key] = _build_program(*key)
    return _PROGRAMS[key][0]


def _build_program(per_sky, config: SkyConfig, batch_size: int, devices: tuple):
    """A jitted, sharded, chunked program: ``(shared, per_sky_inputs) -> stacked outputs``.

    ``shared = (altitude, atmosphere or None)``; with a shared atmosphere its checks and its
    transmittance table are computed once, inside the program, before the batch is split.
    """
    mesh = Mesh(np.array(devices), ("sky",))

    def shard(shared, inputs):
        return jax.lax.map(lambda x: per_sky(shared, x), inputs, batch_size=batch_size)

    program = jax.shard_map(shard, mesh=mesh, in_specs=(PartitionSpec(), PartitionSpec("sky")),
                            out_specs=PartitionSpec("sky"), check_vma=False)

    def run(shared, inputs):
        altitude, atmosphere = shared
        if atmosphere is None:
            return program((altitude, None), inputs)
        atmosphere = checked(atmosphere)
        return program((altitude, sky_tables_pure(atmosphere, config)), inputs)

    counted_run = counted(run)
    return jit(counted_run), counted_run


def _run(per_sky, config, shared, inputs, count, batch_size, devices):
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    devices = tuple(jax.devices() if devices is None else devices)
    per_device = math.ceil(count / len(devices))
    inputs = _pad(inputs, per_device * len(devices))
    run = _batched_program(per_sky, config, min(batch_size, per_device), devices)
    out = run(shared, inputs)
    return jax.tree_util.tree_map(lambda x: x[:count], out)


# Per-sky bodies. Module-level functions (not closures), so that the compiled program is cached.


def _map_body(config, units, descending_shells):
    key = (config, units, descending_shells)
    if key not in _MAP_BODIES:
        _MAP_BODIES[key] = _make_map_body(*key)
    return _MAP_BODIES[key]


def _make_map_body(config, units, descending_shells):
    def body(shared, inputs):
        altitude, shared_tables = shared
        sun, stacked_atmosphere = inputs
        tables = shared_tables if stacked_atmosphere is None else sky_tables_pure(checked(stacked_atmosphere), config)
        views = map_directions(config, tables.atmosphere.bottom_radius_m.dtype)[2]
        return to_units(tables_radiance(tables, sun, views, altitude, descending_shells), tables.atmosphere, units)

    return body


_MAP_BODIES: dict = {}
_IMAGE_BODIES: dict = {}


def _shared_and_inputs(atmosphere, suns, altitude):
    if _is_stacked(atmosphere):
        return (altitude, None), (suns, atmosphere)
    return (altitude, atmosphere), (suns, None)


def sky_map_batch(
    atmosphere: Atmosphere,
    sun_directions,
    config: SkyConfig = SkyConfig(),
    *,
    altitude_m=10.0,
    units: str = "relative",
    batch_size: int = 8,
    devices=None,
) -> SkyMap:
    """Sky maps for many sun directions ``[B, 3]``: a :class:`SkyMap` with radiance ``[B, H, W, L]``.

    Args:
        atmosphere: one atmosphere for every sky, or ``B`` stacked with :func:`stack_atmospheres`.
        sun_directions: ENU unit vectors toward the sun ``[B, 3]``.
        config, altitude_m, units: as in :func:`skyjax.sky_map`.
        batch_size: skies computed together on a device (memory grows with it).
        devices: devices to shard the batch over (default: all of ``jax.devices()``).

    Equal, to float rounding, to a Python loop of :func:`skyjax.sky_map`.
    """
    atmosphere, suns, altitude = _prepare(atmosphere, sun_directions, altitude_m, config, units)
    shared, inputs = _shared_and_inputs(atmosphere, suns, altitude)
    body = _map_body(config, units, view_shell_bound(atmosphere, altitude, config))
    radiance = _run(body, config, shared, inputs, suns.shape[0], batch_size, devices)
    elevation, azimuth, _ = map_directions(config, suns.dtype)
    wavelengths = atmosphere.wavelengths_nm
    return SkyMap(radiance=radiance, elevation=elevation, azimuth=azimuth, wavelengths_nm=wavelengths,
                  sun_direction=suns, units=units)


def _image_body(config, units, projection, width, height, method, sun_disk, descending_shells):
    key = (config, units, projection, width, height, method, sun_disk, descending_shells)
    if key not in _IMAGE_BODIES:
        _IMAGE_BODIES[key] = _make_image_body(*key)
    return _IMAGE_BODIES[key]


def _make_image_body(config, units, projection, width, height, method, sun_disk, descending_shells):
    def body(shared, inputs):
        altitude, shared_tables = shared
        sun, stacked_atmosphere = inputs
        tables = shared_tables if stacked_atmosphere is None else sky_tables_pure(checked(stacked_atmosphere), config)
        dirs, mask = projection_directions(projection, width, height)
        return image_radiance(tables, sun, altitude, dirs, mask, method=method, sun_disk=sun_disk,
                              limb_darkening=False, pixel_rad=np.pi / height, units=units,
                              descending_shells=descending_shells)

    return body


def render_batch(
    atmosphere: Atmosphere,
    sun_directions,
    config: SkyConfig = SkyConfig(),
    *,
    projection: str = "equirectangular",
    width: int = 512,
    height: int = 256,
    altitude_m=10.0,
    method: str = "map",
    sun_disk: bool = False,
    units: str = "relative",
    batch_size: int = 4,
    devices=None,
) -> SkyImage:
    """Images for many sun directions ``[B, 3]``: a :class:`SkyImage` with radiance ``[B, rows, cols, L]``.

    Same projections and methods as :func:`skyjax.render_image`; ``method="map"`` (the default
    here) interpolates each sky's map, ``"pixel"`` traces every pixel.
    """
    check_image_size(projection, width, height)
    if method not in ("pixel", "map"):
        raise ValueError(f"method must be 'pixel' or 'map', got {method!r}")
    atmosphere, suns, altitude = _prepare(atmosphere, sun_directions, altitude_m, config, units)
    shared, inputs = _shared_and_inputs(atmosphere, suns, altitude)
    body = _image_body(config, units, projection, int(width), int(height), method, bool(sun_disk),
                       view_shell_bound(atmosphere, altitude, config))
    radiance = _run(body, config, shared, inputs, suns.shape[0], batch_size, devices)
    dirs, mask = projection_directions(projection, width, height)
    return SkyImage(radiance=radiance, directions=dirs, mask=mask, wavelengths_nm=atmosphere.wavelengths_nm, units=units)
