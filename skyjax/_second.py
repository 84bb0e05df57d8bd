"""The seed method's second order: n_omega sampling directions at every sample point.

At a sample point ``P`` of a view ray, the second-order light scattered toward the viewer per
unit length is ``sum_s beta_s rho_s(P) q_s(P)`` with

    q_s(P) = sum_j w_j P_s(omega_j . v) I_1(P, omega_j),

over ``n_omega`` sampling directions ``omega_j`` (weights ``w_j``, summing to 4 pi), ``v`` the view
direction and ``I_1(P, omega)`` the single-scattered radiance reaching ``P`` from ``omega``. ``I_1``
is precomputed as a table over the spherically symmetric variables (altitude, zenith cosine of
``omega``, sun zenith cosine, cosine between ``omega`` and the sun), per species and without its
phase function (which is applied at the lookup, so the aerosol's forward peak is exact), plus the
direct sun reflected by a Lambertian ground: ``I_1 = P_R(nu) S_R + P_M(nu) S_M + S_ground``.
Along a view ray the Fibonacci set is turned from one sample point to the next
(:func:`rotated_fibonacci_directions`), so its quadrature error averages out along the ray.

Table layout: altitude ``h = top x^2``; zenith cosine split at the horizon of each altitude into
rays that hit the ground (first half) and rays that do not (second half), each half quadratic in
its coordinate with nodes crowding toward the horizon (where the radiance changes fastest:
``mu - mu_horizon`` proportional to ``u^2``), never interpolated across; sun zenith cosine
uniform in [-0.3, 1] (the sun further below the horizon lights nothing); ``nu`` uniform in [-1, 1].
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import scattering_per_species
from ._config import SkyConfig
from ._multiple import fibonacci_directions
from ._phase import species_phases
from ._safe import safe_divide, safe_sqrt
from ._single import ground_irradiance, trace_rays
from ._transmittance import TransmittanceTable

MU_S_MIN = -0.3
_HORIZON_GAP = 1e-5  # nodes on either side of the horizon, just off the grazing ray


class SingleScatteringTable(eqx.Module):
    """Phase-less order-1 light ``[n_h, n_mu, n_mus, n_nu, L, C]`` [1/sr x sr = -]: single
    scattering by each of the static ``scatterers`` (Rayleigh, aerosol; by default both) without
    its phase function, then, when ``ground`` (static) is True, the direct sun reflected by a
    Lambertian ground (``albedo / pi E_sun T``, isotropic: its "phase" is 1)."""

    phaseless: jax.Array
    scatterers: tuple = eqx.field(static=True, default=("rayleigh", "aerosol"))
    ground: bool = eqx.field(static=True, default=True)


def _horizon_mu(atmosphere, altitude_m):
    R = atmosphere.bottom_radius_m
    return -safe_sqrt(altitude_m * (2.0 * R + altitude_m)) / (R + altitude_m)


def _mu_from_index(atmosphere, altitude_m, u, half):
    """Zenith cosine of table column fraction ``u`` in [0, 1] of the ground (0) or sky (1) half."""
    mu_h = _horizon_mu(atmosphere, altitude_m)
    ground = mu_h - _HORIZON_GAP - (mu_h - _HORIZON_GAP + 1.0) * (1.0 - u) ** 2
    sky = mu_h + _HORIZON_GAP + (1.0 - mu_h - _HORIZON_GAP) * u**2
    return jnp.where(half == 0, ground, sky)


def table_altitudes(atmosphere, n_h):
    """Altitudes of a direction table's rows, ``h = top x^2`` with ``x`` uniform in [0, 1] [m]."""
    x = jnp.linspace(0.0, 1.0, n_h, dtype=atmosphere.bottom_radius_m.dtype)
    return atmosphere.top_altitude_m * x * x


def node_directions(atmosphere, altitude_m, shape):
    """View and sun unit vectors ``[n_mu, n_mus, n_nu, 3]`` of the table nodes at one altitude.

    The view lies in the x-z plane; where a grid ``nu`` is out of reach of its ``(mu, mu_s)``
    (``|nu - mu mu_s| > sin sin``) the sun is put at the nearest reachable azimuth.
    """
    _, n_mu, n_mus, n_nu = shape
    half = n_mu // 2
    dtype = atmosphere.bottom_radius_m.dtype
    u = jnp.linspace(0.0, 1.0, half, dtype=dtype)
    halves = jnp.concatenate([jnp.zeros(half, jnp.int32), jnp.ones(half, jnp.int32)])
    mu = _mu_from_index(atmosphere, altitude_m, jnp.concatenate([u, u]), halves)[:, None, None]  # [n_mu, 1, 1]
    ms = jnp.linspace(MU_S_MIN, 1.0, n_mus, dtype=dtype)[None, :, None]
    nu = jnp.linspace(-1.0, 1.0, n_nu, dtype=dtype)[None, None, :]
    sin_v = safe_sqrt((1.0 - mu) * (1.0 + mu))
    sin_s = safe_sqrt((1.0 - ms) * (1.0 + ms))
    sx = jnp.clip(safe_divide(nu - mu * ms, sin_v), -sin_s, sin_s)
    sy = safe_sqrt(sin_s * sin_s - sx * sx)
    view = jnp.stack(jnp.broadcast_arrays(sin_v, jnp.zeros_like(mu), mu), axis=-1)
    sun = jnp.stack(jnp.broadcast_arrays(sx, sy, ms * jnp.ones_like(sx)), axis=-1)
    return jnp.broadcast_to(view, sun.shape), sun


def single_scattering_table(atmosphere, table: TransmittanceTable, config: SkyConfig) -> SingleScatteringTable:
    """Precompute :class:`SingleScatteringTable` on ``config.second_order_table_shape``."""
    shape = config.second_order_table_shape
    ray_config = config.replace(shell_count=config.second_order_shells)
    beta = scattering_per_species(atmosphere, config.scatterers).T  # [L, n]
    ground = config.has("ground")

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape)
        rays = trace_rays(atmosphere, table, sun, view, h, ray_config)  # [n_mu, n_mus, n_nu]
        scattered = jnp.sum(rays.sun_segments, axis=-3) * beta  # [n_mu, n_mus, n_nu, L, n]
        if not ground:
            return scattered
        reflected = atmosphere.ground_albedo / jnp.pi * ground_irradiance(rays) * jnp.exp(-rays.tau_view[..., -1, :])
        return jnp.concatenate([scattered, reflected[..., None]], axis=-1)

    return SingleScatteringTable(phaseless=jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0])),
                                 scatterers=config.scatterers, ground=ground)


def lookup_direction_table(values, atmosphere, altitude_m, mu, mu_s, nu):
    """Quadrilinear lookup of a direction table ``values [n_h, n_mu, n_mus, n_nu, *C]`` at altitude
    ``h`` [m], direction zenith cosine ``mu``, sun zenith cosine ``mu_s`` and direction-sun cosine
    ``nu`` (all ``[...]``) -> ``[..., *C]``. Never interpolates across the horizon."""
    n_h, n_mu, n_mus, n_nu = values.shape[:4]
    half = n_mu // 2
    top = atmosphere.top_altitude_m
    mu_h = _horizon_mu(atmosphere, altitude_m)
    ground = mu < mu_h
    below = jnp.clip((mu_h - _HORIZON_GAP - mu) / (mu_h - _HORIZON_GAP + 1.0), 0.0, 1.0)
    above = jnp.clip((mu - mu_h - _HORIZON_GAP) / (1.0 - mu_h - _HORIZON_GAP), 0.0, 1.0)
    u_mu = jnp.where(ground, 1.0 - safe_sqrt(below), safe_sqrt(above))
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
    extra = (None,) * (values.ndim - 4)
    total = 0.0
    for corner in range(16):
        bits = [(corner >> k) & 1 for k in range(4)]
        weight = 1.0
        for b, f in zip(bits, frac):
            weight = weight * (f if b else 1.0 - f)
        value = values[index[0] + bits[0], offset + index[1] + bits[1], index[2] + bits[2], index[3] + bits[3]]
        total = total + weight[(...,) + extra] * value
    return total


def lookup_single_scattering(sst: SingleScatteringTable, atmosphere, altitude_m, mu, mu_s, nu):
    """Order-1 radiance ``[..., L]`` arriving at altitude ``h`` from a direction of zenith cosine
    ``mu`` (sun zenith cosine ``mu_s``, cosine ``nu`` to the sun), phase functions applied."""
    total = lookup_direction_table(sst.phaseless, atmosphere, altitude_m, mu, mu_s, nu)  # [..., L, C]
    phases = species_phases(atmosphere, nu, sst.scatterers)
    if sst.ground:
        phases = jnp.concatenate([phases, jnp.ones_like(nu)[..., None]], axis=-1)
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


def second_order_source(sst: SingleScatteringTable, atmosphere, altitude_m, mu_v, mu_s, nu, config: SkyConfig,
                        per_sample=False):
    """``q_s`` ``[..., L, n]`` (the scatterers of ``config``) at sample points: altitude, view zenith cosine at the point ``mu_v``,
    sun zenith cosine ``mu_s`` and view-sun cosine ``nu`` (all ``[...]``)."""

    def incoming(h, mu, mu_s_, nu_):
        return lookup_single_scattering(sst, atmosphere, h, mu, mu_s_, nu_)

    return scattering_source(incoming, atmosphere, altitude_m, mu_v, mu_s, nu, config, per_sample)


def rotated_fibonacci_directions(count: int, copies: int) -> np.ndarray:
    """``copies`` Fibonacci lattices of ``count`` directions ``[copies, count, 3]``, copy ``k``
    shifted in the zenith cosine by a fraction ``frac(k / golden ratio)`` of its spacing and turned
    about the vertical by ``2 pi frac(k / plastic number)`` (a low-discrepancy sequence of
    rotations): neighbouring sample points of a ray then sample the sphere differently, so the
    quadrature error of a peaked phase function averages out along the ray instead of repeating."""
    k = np.arange(copies)[:, None]
    shift = np.mod(0.5 + k * 0.6180339887498949, 1.0)
    turn = 2.0 * np.pi * np.mod(k * 0.7548776662466927, 1.0)
    i = np.arange(count)[None, :]
    z = 1.0 - 2.0 * (i + shift) / count
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i + turn
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def scattering_source(incoming, atmosphere, altitude_m, mu_v, mu_s, nu, config: SkyConfig, per_sample=False):
    """``q_s = sum_j w_j P_s(omega_j . v) I(omega_j)`` ``[..., L, n]`` (the scatterers of ``config``)
    over the sampling directions,
    with ``incoming(h, mu, mu_s, nu) -> [..., n, L]`` the radiance arriving from each direction.
    ``per_sample``: the points' last axis runs along a ray, and the Fibonacci set is rotated from
    one point to the next (:func:`rotated_fibonacci_directions`)."""
    dirs, weights = sampling_directions(config)
    if per_sample and config.direction_set == "fibonacci":
        dirs = rotated_fibonacci_directions(config.n_omega, mu_v.shape[-1])
    dtype = mu_v.dtype
    dirs = jnp.asarray(dirs, dtype)
    weights = jnp.asarray(weights, dtype)
    # Local frame at the point: the sun in the x-z plane, the view direction from mu_v and nu.
    # vx is clipped to the view's horizontal extent, so that (vx, vy, mu_v) stays a unit vector
    # when rounding puts nu out of reach of mu_v and mu_s (a sun near the zenith: sin_s -> 0).
    sin_s = safe_sqrt((1.0 - mu_s) * (1.0 + mu_s))
    sin_v = safe_sqrt((1.0 - mu_v) * (1.0 + mu_v))
    vx = jnp.clip(safe_divide(nu - mu_v * mu_s, sin_s), -sin_v, sin_v)
    vy = safe_sqrt(sin_v * sin_v - vx * vx)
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
        dx, dy, dz = dirs[..., 0], dirs[..., 1], dirs[..., 2]  # [n] or [S, n]
        mu_j = jnp.broadcast_to(dz, mu_v.shape + (dz.shape[-1],))
        nu_j = dx * sin_s[..., None] + dz * mu_s[..., None]  # omega_j . sun   [..., n]
        cos_out = dx * vx[..., None] + dy * vy[..., None] + dz * mu_v[..., None]
    arriving = incoming(altitude_m[..., None], mu_j, mu_s[..., None], jnp.clip(nu_j, -1.0, 1.0))  # [..., n, L]
    phases = species_phases(atmosphere, jnp.clip(cos_out, -1.0, 1.0), config.scatterers)
    if config.second_order_species == "rayleigh":
        phases = phases * jnp.asarray([1.0 if s == "rayleigh" else 0.0 for s in config.scatterers], dtype)
    if config.phase_normalization:
        # The discrete phase integral of each scatterer at each point (> 0, or 0 for a species
        # masked above, which stays 0).
        norm = jnp.einsum("...ns,n->...s", phases, weights)
        phases = phases / jnp.where(norm > 0.0, norm, 1.0)[..., None, :]
    return jnp.einsum("...nl,...ns,n->...ls", arriving, phases, weights)
