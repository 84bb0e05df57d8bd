"""The seed method's second order: n_omega sampling directions at every sample point.

At a sample point ``P`` of a view ray, the second-order light scattered toward the viewer per
unit length is ``sum_s beta_s rho_s(P) q_s(P)`` with

    q_s(P) = sum_j w_j P_s(omega_j . v) I_1(P, omega_j),

over ``n_omega`` sampling directions ``omega_j`` (weights ``w_j``, summing to 4 pi), ``v`` the view
direction and ``I_1(P, omega)`` the single-scattered radiance reaching ``P`` from ``omega``. ``I_1``
is precomputed as a table over the spherically symmetric variables (altitude, zenith cosine of
``omega``, sun zenith cosine, cosine between ``omega`` and the sun), per species and without its
phase function (which is applied at the lookup, so the aerosol's forward peak is exact):
``I_1 = P_R(nu) S_R + P_M(nu) S_M``.

Table layout: altitude ``h = top x^2``; zenith cosine split at the horizon of each altitude into
rays that hit the ground (first half) and rays that do not (second half), each half uniform in
``mu`` and never interpolated across; sun zenith cosine uniform in [-0.3, 1] (the sun further
below the horizon lights nothing); ``nu`` uniform in [-1, 1].
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import scattering_per_species
from ._config import SkyConfig
from ._multiple import fibonacci_directions
from ._phase import mie_phase, rayleigh_phase
from ._safe import safe_divide, safe_sqrt
from ._single import trace_rays
from ._transmittance import TransmittanceTable

MU_S_MIN = -0.3
_HORIZON_GAP = 1e-5  # nodes on either side of the horizon, just off the grazing ray


class SingleScatteringTable(eqx.Module):
    """Phase-less single scattering ``[species=2, n_h, n_mu, n_mu_s, n_nu, L]`` [1/m x m = -]."""

    phaseless: jax.Array


def _horizon_mu(atmosphere, altitude_m):
    R = atmosphere.bottom_radius_m
    return -safe_sqrt(altitude_m * (2.0 * R + altitude_m)) / (R + altitude_m)


def _mu_from_index(atmosphere, altitude_m, u, half):
    """Zenith cosine of table column fraction ``u`` in [0, 1] of the ground (0) or sky (1) half."""
    mu_h = _horizon_mu(atmosphere, altitude_m)
    ground = -1.0 + (mu_h - _HORIZON_GAP + 1.0) * u
    sky = mu_h + _HORIZON_GAP + (1.0 - mu_h - _HORIZON_GAP) * u
    return jnp.where(half == 0, ground, sky)


def single_scattering_table(atmosphere, table: TransmittanceTable, config: SkyConfig) -> SingleScatteringTable:
    """Precompute :class:`SingleScatteringTable` on ``config.second_order_table_shape``."""
    n_h, n_mu, n_mus, n_nu = config.second_order_table_shape
    half = n_mu // 2
    dtype = atmosphere.bottom_radius_m.dtype
    x = jnp.linspace(0.0, 1.0, n_h, dtype=dtype)
    altitude = atmosphere.top_altitude_m * x * x
    u = jnp.linspace(0.0, 1.0, half, dtype=dtype)
    halves = jnp.concatenate([jnp.zeros(half, jnp.int32), jnp.ones(half, jnp.int32)])
    us = jnp.concatenate([u, u])
    mu_s = jnp.linspace(MU_S_MIN, 1.0, n_mus, dtype=dtype)
    nu = jnp.linspace(-1.0, 1.0, n_nu, dtype=dtype)
    ray_config = config.replace(shell_count=config.second_order_shells)
    beta = scattering_per_species(atmosphere).T  # [L, 2]

    def per_altitude(h):
        mu = _mu_from_index(atmosphere, h, us, halves)[:, None, None]  # [n_mu, 1, 1]
        sin_v = safe_sqrt((1.0 - mu) * (1.0 + mu))
        ms = mu_s[None, :, None]
        sin_s = safe_sqrt((1.0 - ms) * (1.0 + ms))
        sx = jnp.clip(safe_divide(nu[None, None, :] - mu * ms, sin_v), -sin_s, sin_s)
        sy = safe_sqrt(sin_s * sin_s - sx * sx)
        view = jnp.stack(jnp.broadcast_arrays(sin_v, jnp.zeros_like(mu), mu), axis=-1)
        sun = jnp.stack(jnp.broadcast_arrays(sx, sy, ms * jnp.ones_like(sx)), axis=-1)
        view = jnp.broadcast_to(view, sun.shape)
        rays = trace_rays(atmosphere, table, sun, view, h, ray_config)  # [n_mu, n_mus, n_nu]
        return jnp.moveaxis(jnp.sum(rays.sun_segments, axis=-3) * beta, -1, 0)  # [2, n_mu, n_mus, n_nu, L]

    return SingleScatteringTable(phaseless=jnp.moveaxis(jax.lax.map(per_altitude, altitude), 0, 1))


def lookup_single_scattering(sst: SingleScatteringTable, atmosphere, altitude_m, mu, mu_s, nu):
    """Single-scattered radiance ``[..., L]`` arriving at altitude ``h`` from a direction of zenith
    cosine ``mu`` (sun zenith cosine ``mu_s``, cosine ``nu`` to the sun), phase applied."""
    _, n_h, n_mu, n_mus, n_nu, _ = sst.phaseless.shape
    half = n_mu // 2
    top = atmosphere.top_altitude_m
    mu_h = _horizon_mu(atmosphere, altitude_m)
    ground = mu < mu_h
    u_mu = jnp.where(ground, (mu + 1.0) / (mu_h - _HORIZON_GAP + 1.0),
                     (mu - mu_h - _HORIZON_GAP) / (1.0 - mu_h - _HORIZON_GAP))
    coords = [
        safe_sqrt(jnp.clip(altitude_m / top, 0.0, 1.0)) * (n_h - 1),
        jnp.clip(u_mu, 0.0, 1.0) * (half - 1),
        jnp.clip((mu_s - MU_S_MIN) / (1.0 - MU_S_MIN), 0.0, 1.0) * (n_mus - 1),
        jnp.clip((nu + 1.0) * 0.5, 0.0, 1.0) * (n_nu - 1),
    ]
    sizes = [n_h, half, n_mus, n_nu]
    index, frac = [], []
    for c, n in zip(coords, sizes):
        i0 = jnp.clip(jnp.floor(c).astype(jnp.int32), 0, n - 2)
        index.append(i0)
        frac.append(c - i0)
    offset = jnp.where(ground, 0, half)
    table = jnp.moveaxis(sst.phaseless, 0, -1)  # [n_h, n_mu, n_mus, n_nu, L, 2]
    total = 0.0
    for corner in range(16):
        bits = [(corner >> k) & 1 for k in range(4)]
        weight = 1.0
        for b, f in zip(bits, frac):
            weight = weight * (f if b else 1.0 - f)
        value = table[index[0] + bits[0], offset + index[1] + bits[1], index[2] + bits[2], index[3] + bits[3]]
        total = total + weight[..., None, None] * value
    phases = jnp.stack([rayleigh_phase(nu), mie_phase(atmosphere.mie_phase_function, nu, atmosphere.mie_g)], axis=-1)
    return jnp.sum(total * phases[..., None, :], axis=-1)


def gauss_product_directions(count: int):
    """A product rule on the sphere: Gauss-Legendre nodes in the polar cosine times ``2 k``
    equally spaced azimuths, ``k = max(1, round(sqrt(count / 2)))`` (``2 k^2`` directions, exact for
    polynomials of degree ``2 k - 1`` in the cosine and trigonometric ones of order ``< 2 k`` in
    the azimuth). Returns directions ``[2 k^2, 3]`` and weights summing to 4 pi."""
    k = max(1, int(round(np.sqrt(count / 2.0))))
    mu, w_mu = np.polynomial.legendre.leggauss(k)
    phi = (np.arange(2 * k) + 0.5) * np.pi / k
    mu_g, phi_g = np.meshgrid(mu, phi, indexing="ij")
    rho = np.sqrt(1.0 - mu_g**2)
    dirs = np.stack([rho * np.cos(phi_g), rho * np.sin(phi_g), mu_g], axis=-1).reshape(-1, 3)
    weights = (w_mu[:, None] * np.full(2 * k, np.pi / k)[None, :]).reshape(-1)
    return dirs, weights


def sampling_directions(config: SkyConfig):
    """The sampling directions ``[n, 3]`` and weights ``[n]`` summing to 4 pi:
    ``config.direction_set`` ``"fibonacci"`` (``n_omega`` equal-weight directions, laid in the
    local frame: z up, x toward the sun's azimuth) or ``"gauss"`` (:func:`gauss_product_directions`,
    laid with its pole on the view direction)."""
    n = config.n_omega
    if config.direction_set == "gauss":
        return gauss_product_directions(n)
    return fibonacci_directions(n), np.full(n, 4.0 * np.pi / n)


def second_order_source(sst: SingleScatteringTable, atmosphere, altitude_m, mu_v, mu_s, nu, config: SkyConfig):
    """``q_s`` ``[..., L, 2]`` at sample points: altitude, view zenith cosine at the point ``mu_v``,
    sun zenith cosine ``mu_s`` and view-sun cosine ``nu`` (all ``[...]``)."""
    dirs, weights = sampling_directions(config)
    dtype = mu_v.dtype
    dirs = jnp.asarray(dirs, dtype)
    weights = jnp.asarray(weights, dtype)
    # Local frame at the point: the sun in the x-z plane, the view direction from mu_v and nu.
    sin_s = safe_sqrt((1.0 - mu_s) * (1.0 + mu_s))
    vx = jnp.clip(safe_divide(nu - mu_v * mu_s, sin_s), -1.0, 1.0)
    vy = safe_sqrt(1.0 - mu_v * mu_v - vx * vx)
    if config.direction_set == "gauss":
        # The product rule is laid in a frame whose pole is the view direction, so its Gauss nodes
        # in the polar cosine integrate the phase function's forward peak (a function of that
        # cosine alone). Orthonormal frame of Duff et al. 2017 (|sign + z| >= 1: no singularity).
        sign = jnp.where(mu_v >= 0, 1.0, -1.0)
        a = -1.0 / (sign + mu_v)
        b = vx * vy * a
        e1 = jnp.stack([1.0 + sign * vx * vx * a, sign * b, -sign * vx], axis=-1)
        e2 = jnp.stack([b, sign + vy * vy * a, -vy], axis=-1)
        v = jnp.stack([vx, vy, mu_v], axis=-1)
        omega = dirs[:, 0, None] * e1[..., None, :] + dirs[:, 1, None] * e2[..., None, :] + dirs[:, 2, None] * v[..., None, :]
        mu_j = omega[..., 2]
        nu_j = omega[..., 0] * sin_s[..., None] + omega[..., 2] * mu_s[..., None]
        cos_out = jnp.broadcast_to(dirs[:, 2], nu_j.shape)
    else:
        mu_j = jnp.broadcast_to(dirs[:, 2], mu_v.shape + (dirs.shape[0],))
        nu_j = dirs[:, 0] * sin_s[..., None] + dirs[:, 2] * mu_s[..., None]  # omega_j . sun   [..., n]
        cos_out = dirs[:, 0] * vx[..., None] + dirs[:, 1] * vy[..., None] + dirs[:, 2] * mu_v[..., None]
    incoming = lookup_single_scattering(
        sst, atmosphere, altitude_m[..., None], mu_j, mu_s[..., None], jnp.clip(nu_j, -1.0, 1.0)
    )  # [..., n, L]
    phases = jnp.stack([rayleigh_phase(cos_out), mie_phase(atmosphere.mie_phase_function, cos_out, atmosphere.mie_g)], axis=-1)
    if config.second_order_species == "rayleigh":
        phases = phases * jnp.asarray([1.0, 0.0], dtype)
    return jnp.einsum("...nl,...ns,n->...ls", incoming, phases, weights)
