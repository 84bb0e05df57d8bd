"""Solar limb darkening: the sun's disk is brighter at its centre than at its edge.

The specific intensity of the solar disk at a point where the line of sight meets the solar
surface at ``mu = cos(theta)`` (1 at the centre, 0 at the limb) is, relative to the centre,

    I(mu) / I(1) = sum_{k=0}^{5} A_k(lambda) mu^k

with the continuum coefficients of Neckel & Labs 1994 (Solar Physics 153, 91-114;
``data/neckel_labs_1994_limb_darkening.csv``, 303-1099 nm), interpolated linearly in wavelength.
On a disk of small angular radius ``a`` a direction at angle ``theta'`` from its centre sees
``mu = sqrt(1 - r^2)``, ``r = sin(theta' / 2) / sin(a / 2)``. The disk-averaged intensity is
``I(1) m`` with ``m = 2 integral_0^1 I(mu) mu dmu = 2 sum_k A_k / (k + 2)``, so a disk carrying the
irradiance ``E`` has the radiance ``E / (pi a^2) I(mu) / (I(1) m)`` (about 1.25 times the uniform
disk's at the centre at 550 nm, 0.33 times at the limb).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._colour import _read_csv
from ._safe import safe_sqrt


@functools.lru_cache(maxsize=None)
def limb_darkening_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(wavelengths [nm] ``[K]``, coefficients ``A_0..A_5`` ``[K, 6]``, tabulated disk-averaged
    intensity ratios ``[K]``) of Neckel & Labs 1994."""
    table = _read_csv("neckel_labs_1994_limb_darkening.csv")
    return table[:, 0], table[:, 1:7], table[:, 7]


def limb_darkening_range_nm() -> tuple[float, float]:
    wl = limb_darkening_table()[0]
    return float(wl[0]), float(wl[-1])


def limb_darkening_coefficients(wavelengths_nm):
    """Coefficients ``A_k`` ``[L, 6]`` at wavelengths ``[L]`` [nm], normalised so ``I(1) = 1``.

    Refuses (ValueError) known wavelengths outside the table's 303.3-1099 nm.
    """
    low, high = limb_darkening_range_nm()
    if not isinstance(wavelengths_nm, jax.core.Tracer):
        value = np.asarray(wavelengths_nm, dtype=float)
        if not np.all(np.isfinite(value) & (value >= low) & (value <= high)):
            raise ValueError(f"wavelengths_nm must lie in [{low:g}, {high:g}] nm for the limb darkening, got {value}")
    table_wl, coefficients, _ = limb_darkening_table()
    wl = jnp.atleast_1d(jnp.asarray(wavelengths_nm, dtype=jnp.result_type(float)))
    columns = [jnp.interp(wl, jnp.asarray(table_wl, wl.dtype), jnp.asarray(coefficients[:, k], wl.dtype)) for k in range(6)]
    a = jnp.stack(columns, axis=-1)
    return a / jnp.sum(a, axis=-1, keepdims=True)


def limb_darkening(coefficients, mu):
    """``I(mu) / I(1)`` ``[..., L]`` for coefficients ``[L, 6]`` and cosines ``mu [...]`` in [0, 1]."""
    mu = jnp.asarray(mu)[..., None]
    value = coefficients[:, 5]
    for k in range(4, -1, -1):  # Horner: finite derivative at mu = 0, unlike mu ** k
        value = coefficients[:, k] + mu * value
    return value


def mean_intensity_ratio(coefficients):
    """Disk-averaged over central intensity ``2 sum_k A_k / (k + 2)`` ``[L]``."""
    return 2.0 * jnp.sum(coefficients / jnp.arange(2, 8, dtype=coefficients.dtype), axis=-1)


def limb_darkened_disk(coefficients, sun_direction, directions, angular_radius_rad):
    """Radiance of a limb-darkened disk per unit irradiance ``[..., L]`` [1/sr] (0 outside it).

    ``r^2 = |v - s|^2 / (4 sin^2(a / 2))`` from the chord between the unit vectors (no cancellation
    for small angles), ``mu = sqrt(1 - r^2)``; the disk integrates to 1 (``pi a^2`` for its solid
    angle, as the uniform disk of :func:`skyjax.sun_disk_radiance`).
    """
    a = angular_radius_rad
    chord = jnp.asarray(directions) - jnp.asarray(sun_direction)
    r2 = jnp.sum(chord * chord, axis=-1) / (4.0 * jnp.sin(0.5 * a) ** 2)
    inside = r2 <= 1.0
    mu = safe_sqrt(1.0 - jnp.where(inside, r2, 1.0))
    profile = limb_darkening(coefficients, mu) / mean_intensity_ratio(coefficients)
    return jnp.where(inside[..., None], profile / (jnp.pi * a * a), 0.0)
