"""Any number of scattering orders, each order's table feeding the next, with a Lambertian ground.

An order counts every scattering event and every ground reflection (as the Monte Carlo reference
does). Write ``I_k(x, omega)`` for the order-``k`` radiance arriving at a point ``x`` from the
direction ``omega`` (the radiance seen looking along ``omega``), per unit solar irradiance, and
``E_k`` for the irradiance it gives a horizontal ground (``E_0`` is the direct sun). Then

    q_k,s(x, v) = sum_j w_j P_s(omega_j . v) I_{k-1}(x, omega_j)          (the seed's n_omega sum)
    I_k(x, v)   = integral T(x, x + t v) sum_s beta_s rho_s q_k,s(x + t v, v) dt
                  + T(x, ground) (albedo / pi) E_{k-1}(ground)             (if the ray hits it)
    E_k(mu_s)   = integral over the upper hemisphere of I_k(ground, omega) cos(zenith) d omega

``I_1`` is the phase-less single-scattering table of :mod:`skyjax._second` (plus the direct sun
reflected by the ground). Every ``q_k`` and ``I_k`` is a table over the spherically symmetric
variables (altitude, direction zenith cosine split at the horizon, sun zenith cosine, direction-sun
cosine) of ``config.second_order_table_shape``; ``E_k`` a table over the sun zenith cosine at the
ground. Orders 3 to N are a ``lax.scan`` over one order's step, so compile time does not grow with N.

A view ray then gathers: order 1 exactly (the phase maps); order 2 by the seed's ``n_omega``
directions at each of its sample points over ``I_1`` (exact view direction and phase); orders 3..N
from one lookup per sample of ``sum_{k>=3} q_k``; and, where it ends at the ground,
``(albedo / pi) (E_0 + ... + E_{N-1}) T``. This is the scheme of Bruneton and Neyret 2008
("Precomputed atmospheric scattering", EGSR), with the seed's direction sum for the gathering step.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import scattering_per_species
from ._config import SkyConfig
from ._second import (
    MU_S_MIN,
    SingleScatteringTable,
    lookup_direction_table,
    lookup_single_scattering,
    node_directions,
    scattering_source,
    single_scattering_table,
    table_altitudes,
)
from ._safe import safe_sqrt
from ._single import trace_rays
from ._transmittance import TransmittanceTable

# Quadrature of the ground irradiance: Gauss-Legendre in the zenith cosine x uniform azimuths.
_IRRADIANCE_MU, _IRRADIANCE_AZIMUTHS = 12, 24


class OrderTables(eqx.Module):
    """What view rays need for orders 2..N.

    Fields:
        single: order-1 light (:class:`~skyjax._second.SingleScatteringTable`), read by the second
            order's ``n_omega`` directions.
        source: ``sum_{k=3}^{N} q_k`` ``[n_h, n_mu, n_mus, n_nu, L, n]`` [1/sr], per scatterer
            with its phase toward the direction applied (None when N = 2).
        ground: ``E_1 + ... + E_{N-1}`` ``[n_mus, L]``: diffuse irradiance of the ground per unit
            solar irradiance, over the sun zenith cosines of the tables (None without the
            ``"ground"`` effect: a black ground needs no irradiance tables).
    """

    single: SingleScatteringTable
    source: jax.Array | None
    ground: jax.Array


def lookup_ground_irradiance(ground, mu_s):
    """Linear interpolation of ``ground [n_mus, L]`` at sun zenith cosines ``[...]`` -> ``[..., L]``
    (held at the first node below ``MU_S_MIN``)."""
    n = ground.shape[0]
    c = jnp.clip((mu_s - MU_S_MIN) / (1.0 - MU_S_MIN), 0.0, 1.0) * (n - 1)
    i0 = jnp.clip(jnp.floor(c).astype(jnp.int32), 0, n - 2)
    f = (c - i0)[..., None]
    return ground[i0] * (1.0 - f) + ground[i0 + 1] * f


def _irradiance_directions():
    """Directions of the upper hemisphere ``[n, 3]`` (sun azimuth 0) and weights ``mu dOmega``."""
    x, w = np.polynomial.legendre.leggauss(_IRRADIANCE_MU)
    mu, w_mu = 0.5 * (x + 1.0), 0.5 * w
    phi = (np.arange(_IRRADIANCE_AZIMUTHS) + 0.5) * 2.0 * np.pi / _IRRADIANCE_AZIMUTHS
    m, p = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1.0 - m * m)
    dirs = np.stack([s * np.cos(p), s * np.sin(p), m], axis=-1).reshape(-1, 3)
    weights = (w_mu[:, None] * m * (2.0 * np.pi / _IRRADIANCE_AZIMUTHS)).reshape(-1)
    return dirs, weights


def ground_irradiance_table(incoming, atmosphere, n_mus):
    """``E(mu_s)`` ``[n_mus, L]``: the irradiance of a horizontal ground from the radiance
    ``incoming(h, mu, mu_s, nu) -> [..., L]``, over the tables' sun zenith cosines."""
    dtype = atmosphere.bottom_radius_m.dtype
    dirs, weights = (jnp.asarray(a, dtype) for a in _irradiance_directions())
    mu_s = jnp.linspace(MU_S_MIN, 1.0, n_mus, dtype=dtype)[:, None]
    sin_s = safe_sqrt((1.0 - mu_s) * (1.0 + mu_s))
    nu = jnp.clip(dirs[:, 2] * mu_s + dirs[:, 0] * sin_s, -1.0, 1.0)  # [n_mus, n]
    shape = nu.shape
    radiance = incoming(jnp.zeros(shape, dtype), jnp.broadcast_to(dirs[:, 2], shape), jnp.broadcast_to(mu_s, shape), nu)
    return jnp.einsum("mnl,n->ml", radiance, weights)


def source_table(incoming, atmosphere, config: SkyConfig):
    """``q_k`` ``[n_h, n_mu, n_mus, n_nu, L, 2]`` on the table nodes from the radiance arriving
    there, ``incoming(h, mu, mu_s, nu) -> [..., L]`` (the seed's ``n_omega`` sum)."""
    shape = config.second_order_table_shape

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape)
        nu = jnp.clip(jnp.sum(view * sun, axis=-1), -1.0, 1.0)
        h_nodes = jnp.broadcast_to(h, nu.shape)
        return scattering_source(incoming, atmosphere, h_nodes, view[..., 2], sun[..., 2], nu, config)

    return jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0]))


def radiance_table(source, ground, atmosphere, table: TransmittanceTable, config: SkyConfig):
    """``I_k`` ``[n_h, n_mu, n_mus, n_nu, L]`` on the table nodes: ``source = q_k`` integrated along
    each node's ray, plus the ground's reflection of ``ground = E_{k-1}`` ``[n_mus, L]`` (None: a
    black ground)."""
    shape = config.second_order_table_shape
    ray_config = config.replace(shell_count=config.second_order_shells)
    beta = scattering_per_species(atmosphere, config.scatterers).T  # [L, n]
    R = atmosphere.bottom_radius_m

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape)
        rays = trace_rays(atmosphere, table, sun, view, h, ray_config)  # [n_mu, n_mus, n_nu]
        q = lookup_direction_table(source, atmosphere, rays.samples.altitude_m,
                                   ray_zenith_cosines(rays, view[..., 2], R + h, R), rays.mu_s,
                                   jnp.broadcast_to(jnp.sum(view * sun, axis=-1)[..., None], rays.mu_s.shape))
        along = segments_of_source(rays, q, beta)
        if ground is None:
            return along
        return along + ground_reflection(rays, ground, atmosphere)

    return jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0]))


def ray_zenith_cosines(rays, mu0, r0, bottom_radius_m):
    """Zenith cosine of a ray's direction at each of its samples ``[..., S]``,
    ``(r0 mu0 + t) / r`` (``mu0 [...]`` at the start, at radius ``r0``)."""
    t, h = rays.samples.distance_m, rays.samples.altitude_m
    return jnp.clip((r0 * mu0[..., None] + t) / (bottom_radius_m + h), -1.0, 1.0)


def segments_of_source(rays, q, beta):
    """``sum_s beta_s integral rho_s T_view q_s dt`` over a ray ``[..., L]`` from the source at its
    samples ``q [..., S, L, 2]`` (mean of each segment's ends times its closed-form column)."""
    mean_q = 0.5 * (q[..., :-1, :, :] + q[..., 1:, :, :])
    return jnp.sum(rays.view_segments * beta * mean_q, axis=(-3, -1))


def ground_reflection(rays, ground, atmosphere):
    """``T (albedo / pi) E(mu_s at the ground)`` ``[..., L]`` for rays that end at the ground."""
    e = lookup_ground_irradiance(ground, rays.mu_s[..., -1])
    reflected = atmosphere.ground_albedo / jnp.pi * e * jnp.exp(-rays.tau_view[..., -1, :])
    return jnp.where(rays.samples.hits_ground[..., None], reflected, 0.0)


def order_tables(atmosphere, table: TransmittanceTable, config: SkyConfig) -> OrderTables:
    """Precompute :class:`OrderTables` for ``config.orders >= 2``."""
    n_mus = config.second_order_table_shape[2]
    single = single_scattering_table(atmosphere, table, config)

    def from_single(h, mu, mu_s, nu):
        return lookup_single_scattering(single, atmosphere, h, mu, mu_s, nu)

    ground = config.has("ground")

    def irradiance(incoming):
        # A black ground (no "ground" effect) reflects nothing: no irradiance tables at all.
        return ground_irradiance_table(incoming, atmosphere, n_mus) if ground else None

    e1 = irradiance(from_single)
    if config.orders == 2:
        return OrderTables(single=single, source=None, ground=e1)

    def table_lookup(values):
        return lambda h, mu, mu_s, nu: lookup_direction_table(values, atmosphere, h, mu, mu_s, nu)

    def add(a, b):
        return None if a is None else a + b

    # Order 2's table (feeds order 3), then orders 3..N-1 as a scan, then q_N.
    q2 = source_table(from_single, atmosphere, config)
    i_prev = radiance_table(q2, e1, atmosphere, table, config)
    e_prev = irradiance(table_lookup(i_prev))

    def step(carry, _):
        i_prev, e_prev, q_sum, e_sum = carry
        q = source_table(table_lookup(i_prev), atmosphere, config)
        i_next = radiance_table(q, e_prev, atmosphere, table, config)
        e_next = irradiance(table_lookup(i_next))
        return (i_next, e_next, q_sum + q, add(e_sum, e_next)), None

    q_sum = jnp.zeros(q2.shape, q2.dtype)
    (i_prev, e_prev, q_sum, e_sum), _ = jax.lax.scan(step, (i_prev, e_prev, q_sum, add(e1, e_prev)), None,
                                                     length=config.orders - 3)
    q_sum = q_sum + source_table(table_lookup(i_prev), atmosphere, config)
    return OrderTables(single=single, source=q_sum, ground=e_sum)
