"""Test helpers: view directions from angles, finite differences, the optically thin limit."""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import skyjax

from conftest import alien_atmosphere


EPS_RAD = 1e-4
# Views on and next to the horizon, the zenith and the nadir, and off-axis (hard cases).
HARD_VIEWS = skyjax.direction(
    jnp.array([0.0, 90.0, 180.0, 0.0, 90.0, 180.0, 45.0, 45.0]) * np.pi / 180,
    jnp.array([0.0, EPS_RAD, -EPS_RAD, np.pi / 2, -np.pi / 2, 0.0, 0.3, -0.3]),
)


def finite_nonnegative(x):
    """Whether every value of ``x`` is finite and >= 0."""
    x = np.asarray(x)
    return bool(np.all(np.isfinite(x)) and np.all(x >= 0))


def views_from_zenith_azimuth(view_zenith_deg, azimuth_deg):
    """ENU unit vectors ``[..., 3]`` from view zenith and azimuth angles [deg] (broadcast)."""
    zen, az = np.broadcast_arrays(np.deg2rad(view_zenith_deg), np.deg2rad(azimuth_deg))
    return skyjax.direction(jnp.asarray(az), jnp.asarray(np.pi / 2 - zen))


def central_difference(f, x, step):
    """``(f(x + step) - f(x - step)) / (2 step)`` for a scalar parameter."""
    return (f(x + step) - f(x - step)) / (2.0 * step)


def thin_limit_growth(config, lower_config, scale=1e-3):
    """How the orders ``config`` adds to ``lower_config`` grow with the scattering coefficients.

    In an optically thin atmosphere (the black-ground alien atmosphere of ``conftest`` with its
    air and aerosol densities set to ``scale``; tau ~ 1e-3 at 1e-3) order k is proportional to the
    k-th power of the coefficients, so doubling them multiplies the excess
    ``L(config) - L(lower_config)`` by 2^k, to O(tau). Returns that ratio ``[views, L]`` for
    three views (zenith, 50 and 80 deg from it) and the sun at 40 deg elevation.
    """
    views = views_from_zenith_azimuth(np.array([0.0, 50.0, 80.0]), np.array([0.0, 90.0, 180.0]))
    sun = skyjax.sun_direction(30.0, 40.0)

    def excess(density):
        base = alien_atmosphere(ground_albedo=0.0)
        atm = eqx.tree_at(lambda a: (a.rayleigh_density, a.aerosol_density), base, (jnp.asarray(density), jnp.asarray(density)))
        return np.asarray(skyjax.radiance(atm, sun, views, config)) - np.asarray(skyjax.radiance(atm, sun, views, lower_config))

    return excess(2.0 * scale) / excess(scale)


def with_method(config, **changes):
    """``config`` with fields of its scattering method changed (``orders=1``: single scattering)."""
    if changes.get("orders") == 1:
        return config.replace(scattering=skyjax.SingleScattering())
    return config.replace(scattering=dataclasses.replace(config.scattering, **changes))
