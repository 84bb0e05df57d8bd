"""Test helpers: view directions from angles, finite differences."""

import jax.numpy as jnp
import numpy as np

import skyjax


def views_from_zenith_azimuth(view_zenith_deg, azimuth_deg):
    """ENU unit vectors ``[..., 3]`` from view zenith and azimuth angles [deg] (broadcast)."""
    zen, az = np.broadcast_arrays(np.deg2rad(view_zenith_deg), np.deg2rad(azimuth_deg))
    return skyjax.direction(jnp.asarray(az), jnp.asarray(np.pi / 2 - zen))


def central_difference(f, x, step):
    """``(f(x + step) - f(x - step)) / (2 step)`` for a scalar parameter."""
    return (f(x + step) - f(x - step)) / (2.0 * step)
