"""The tables of scattering orders 2..N, each order's table feeding the next, with a Lambertian
ground.

An order counts every scattering event and every ground reflection (as the Monte Carlo reference
does). Write ``I_k(x, omega)`` for the order-``k`` radiance arriving at a point ``x`` from the
direction ``omega`` (the radiance seen looking along ``omega``), per unit solar irradiance, and
``E_k`` for the irradiance it gives a horizontal ground (``E_0`` is the direct sun). Then

    q_k,s(x, v) = sum_j w_j P_s(omega_j . v) I_{k-1}(x, omega_j)          (the seed's n_omega sum)
    I_k(x, v)   = integral T(x, x + t v) sum_s beta_s rho_s q_k,s(x + t v, v) dt
                  + T(x, ground) (albedo / pi) E_{k-1}(ground)             (if the ray hits it)
    E_k(mu_s)   = integral over the upper hemisphere of I_k(ground, omega) cos(zenith) d omega

``I_1`` is the phase-less single-scattering table (:class:`SingleScatteringTable`: single
scattering by each scatterer without its phase function, which is applied at the lookup so that
the aerosol's forward peak is exact, plus the direct sun reflected by the ground). Every ``q_k``
and ``I_k`` is a direction table (:mod:`skyjax._direction_table`); ``E_k`` a table over the sun
zenith cosine at the ground; all of them over the same sun axis (``sun_axis``, one of
:data:`~skyjax._direction_table.SUN_AXES`), each kept as a
:class:`~skyjax._direction_table.DirectionTable` where it is looked up. Orders 3 to N are a
``lax.scan`` over one order's step, so compile time does not grow with N. This is the scheme of Bruneton and Neyret 2008 ("Precomputed
atmospheric scattering", EGSR), with the seed's direction sum (:mod:`skyjax._inscatter`) for the
gathering step.

``rule`` below is the keyword arguments of :func:`~skyjax._inscatter.inscattering_source` that
set the direction sum (``n_omega``, ``direction_set``, ``molecules_only``, ``phase_normalization``).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._atmosphere import scattering_per_species
from ._direction_table import (
    DirectionTable,
    direction_table,
    lookup_direction_table,
    lookup_sun_table,
    node_directions,
    table_altitudes,
    table_sun_cosines,
)
from ._inscatter import inscattering_source
from ._integrator import ground_reflection, node_single_scattering, source_segments, trace_rays
from ._phase import species_phases
from ._quadrature import cosine_hemisphere_rule
from ._rays import Shells, ray_zenith_cosines
from ._safe import safe_sqrt
from ._transmittance import TransmittanceTable


TAILS = ("none", "geometric")
# The largest ratio of consecutive orders the geometric tail extrapolates with (a tail of at most
# 9 times the last order): beyond it the series converges too slowly for its last two terms to
# tell its sum (a white ground without absorption, ratio -> 1).
GEOMETRIC_TAIL_MAX_RATIO = 0.9
# The fewest orders the tail extrapolates from: the ratio of orders 3 and 2 is not yet the
# series' own (order 2 still carries the single scattering's angular shape): over a white ground
# the flux escaping the top comes out 48 % above the incident with three orders and the tail,
# 0.14 % above with four (tests/test_orders.py).
TAIL_MIN_ORDERS = 4


class SingleScatteringTable(eqx.Module):
    """Phase-less order-1 light ``[n_h, n_mu, n_mus, n_nu, L, C]`` [1/sr x sr = -] (a
    :class:`~skyjax._direction_table.DirectionTable`): single scattering by each of the static
    ``scatterers`` (Rayleigh, aerosol; by default both) without its phase function, then, when
    ``ground`` (static) is True, the direct sun reflected by a Lambertian ground
    (``albedo / pi E_sun T``, isotropic: its "phase" is 1)."""

    phaseless: DirectionTable
    scatterers: tuple = eqx.field(static=True, default=("rayleigh", "aerosol"))
    ground: bool = eqx.field(static=True, default=True)


class OrderTables(eqx.Module):
    """What view rays need for orders 2..N.

    Fields:
        single: order-1 light (:class:`SingleScatteringTable`), read by the second order's
            ``n_omega`` directions.
        source: ``sum_{k=3}^{N} q_k`` ``[n_h, n_mu, n_mus, n_nu, L, n]`` [1/sr], per scatterer
            with its phase toward the direction applied (None when N = 2).
        ground: ``E_1 + ... + E_{N-1}`` ``[n_mus, L]``: diffuse irradiance of the ground per unit
            solar irradiance, over the sun axis of the tables (None for a black ground, which
            needs no irradiance tables).

    Each is a :class:`~skyjax._direction_table.DirectionTable` over the same sun axis.
    """

    single: SingleScatteringTable
    source: DirectionTable | None
    ground: DirectionTable | None


def single_scattering_table(atmosphere, table: TransmittanceTable, shape, shells: Shells, species, ground: bool,
                            shadow: bool, sun_axis: str = "uniform") -> SingleScatteringTable:
    """Precompute :class:`SingleScatteringTable` on the direction-table ``shape`` and ``sun_axis``,
    each node's ray through ``shells``."""
    scatterers = tuple(s for s in species if s != "ozone")
    beta = scattering_per_species(atmosphere, scatterers).T  # [L, n]

    _, n_mu, n_mus, n_nu = shape

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape, sun_axis)  # [n_mu, 1, 1, 3], [n_mu, n_mus, n_nu, 3]
        nu = jnp.clip(jnp.sum(view * sun, axis=-1), -1.0, 1.0).reshape(n_mu, n_mus * n_nu)
        scattered, reflected = node_single_scattering(atmosphere, table, h, view[:, 0, 0, 2], sun[..., 2].reshape(n_mu, -1), nu,
                                                      shells, species, shadow, atmosphere.ground_albedo if ground else None)
        parts = [scattered * beta[:, :, None, None]]  # [L, n, n_mu, M]
        if ground:
            parts.append(reflected[:, None])
        values = jnp.concatenate(parts, axis=1)  # [L, C, n_mu, M]
        return jnp.transpose(values, (2, 3, 0, 1)).reshape(n_mu, n_mus, n_nu, *values.shape[:2])

    phaseless = jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0]))
    return SingleScatteringTable(phaseless=direction_table(phaseless, sun_axis), scatterers=scatterers, ground=ground)


def lookup_single_scattering(sst: SingleScatteringTable, atmosphere, altitude_m, mu, mu_s, nu):
    """Order-1 radiance ``[..., L]`` arriving at altitude ``h`` from a direction of zenith cosine
    ``mu`` (sun zenith cosine ``mu_s``, cosine ``nu`` to the sun), phase functions applied."""
    total = lookup_direction_table(sst.phaseless, atmosphere, altitude_m, mu, mu_s, nu)  # [..., L, C]
    phases = species_phases(atmosphere, nu, sst.scatterers)
    if sst.ground:
        phases = jnp.concatenate([phases, jnp.ones_like(nu)[..., None]], axis=-1)
    return jnp.sum(total * phases[..., None, :], axis=-1)


def ground_irradiance_table(incoming, atmosphere, n_mus, sun_axis: str = "uniform"):
    """``E(mu_s)`` ``[n_mus, L]``: the irradiance of a horizontal ground from the radiance
    ``incoming(h, mu, mu_s, nu) -> [..., L]``, over the sun zenith cosines of ``sun_axis``."""
    dtype = atmosphere.bottom_radius_m.dtype
    dirs, weights = (jnp.asarray(a, dtype) for a in cosine_hemisphere_rule())
    mu_s = table_sun_cosines(atmosphere, n_mus, sun_axis)[:, None]
    sin_s = safe_sqrt((1.0 - mu_s) * (1.0 + mu_s))
    nu = jnp.clip(dirs[:, 2] * mu_s + dirs[:, 0] * sin_s, -1.0, 1.0)  # [n_mus, n]
    shape = nu.shape
    radiance = incoming(jnp.zeros(shape, dtype), jnp.broadcast_to(dirs[:, 2], shape), jnp.broadcast_to(mu_s, shape), nu)
    return jnp.einsum("mnl,n->ml", radiance, weights)


def source_table(incoming, atmosphere, shape, scatterers, rule: dict, sun_axis: str = "uniform"):
    """``q_k`` ``[n_h, n_mu, n_mus, n_nu, L, n]`` on the table nodes from the radiance arriving
    there, ``incoming(h, mu, mu_s, nu) -> [..., L]`` (the seed's ``n_omega`` sum)."""

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape, sun_axis)
        nu = jnp.clip(jnp.sum(view * sun, axis=-1), -1.0, 1.0)
        h_nodes = jnp.broadcast_to(h, nu.shape)
        mu = jnp.broadcast_to(view[..., 2], nu.shape)
        return inscattering_source(incoming, atmosphere, h_nodes, mu, sun[..., 2], nu, scatterers=scatterers, **rule)

    return jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0]))


def radiance_table(source: DirectionTable, ground: DirectionTable | None, atmosphere, table: TransmittanceTable, shape,
                   shells: Shells, species, shadow: bool):
    """``I_k`` ``[n_h, n_mu, n_mus, n_nu, L]`` on the table nodes (of ``source``'s sun axis):
    ``source = q_k`` integrated along each node's ray, plus the ground's reflection of
    ``ground = E_{k-1}`` ``[n_mus, L]`` (None: a black ground)."""
    scatterers = tuple(s for s in species if s != "ozone")
    beta = scattering_per_species(atmosphere, scatterers).T  # [L, n]
    R = atmosphere.bottom_radius_m

    def per_altitude(h):
        view, sun = node_directions(atmosphere, h, shape, source.sun_axis)
        rays = trace_rays(atmosphere, table, sun, view, h, shells, species, shadow)  # [n_mu, n_mus, n_nu]
        q = lookup_direction_table(source, atmosphere, rays.samples.altitude_m,
                                   ray_zenith_cosines(rays.samples, view[..., 2], R + h, R), rays.mu_s,
                                   jnp.broadcast_to(jnp.sum(view * sun, axis=-1)[..., None], rays.mu_s.shape))
        along = jnp.sum(source_segments(rays, q, beta), axis=-2)
        if ground is None:
            return along
        irradiance = lookup_sun_table(ground, atmosphere, rays.mu_s[..., -1])
        return along + ground_reflection(rays, irradiance, atmosphere.ground_albedo)

    return jax.lax.map(per_altitude, table_altitudes(atmosphere, shape[0]))


def geometric_tail(last, before, max_ratio=GEOMETRIC_TAIL_MAX_RATIO):
    """The orders after the last one computed, summed as a geometric series: ``last r / (1 - r)``
    with ``r = last / before`` the ratio of the last two orders at each node, clipped to
    ``[0, max_ratio]`` (0 where ``before`` is not positive). Value and derivative finite everywhere:
    the ratio's division never sees a zero (the double where of :mod:`skyjax._safe`)."""
    positive = before > 0
    ratio = jnp.where(positive, last / jnp.where(positive, before, 1.0), 0.0)
    ratio = jnp.clip(ratio, 0.0, max_ratio)
    return last * ratio / (1.0 - ratio)


def order_tables(atmosphere, table: TransmittanceTable, *, orders: int, shape, shells: Shells, species, ground: bool,
                 shadow: bool, rule: dict, sun_axis: str = "uniform", tail: str = "none") -> OrderTables:
    """Precompute :class:`OrderTables` for ``orders >= 2`` on the direction-table ``shape`` and
    ``sun_axis``, the table rays through ``shells``, the direction sum set by ``rule``; ``tail``
    (one of :data:`TAILS`): ``"geometric"`` adds the orders after the ``orders``-th as a geometric
    series of the ratio of the last two at each table node (:func:`geometric_tail`), ``"none"``
    leaves them out."""
    n_mus = shape[2]
    scatterers = tuple(s for s in species if s != "ozone")
    single = single_scattering_table(atmosphere, table, shape, shells, species, ground, shadow, sun_axis)

    def from_single(h, mu, mu_s, nu):
        return lookup_single_scattering(single, atmosphere, h, mu, mu_s, nu)

    def irradiance(incoming):
        # A black ground reflects nothing: no irradiance tables at all.
        return ground_irradiance_table(incoming, atmosphere, n_mus, sun_axis) if ground else None

    def stored(values, sun_dim=2):
        return None if values is None else direction_table(values, sun_axis, sun_dim)

    e1 = irradiance(from_single)
    if orders == 2:
        return OrderTables(single=single, source=None, ground=stored(e1, 0))

    def table_lookup(values: DirectionTable):
        return lambda h, mu, mu_s, nu: lookup_direction_table(values, atmosphere, h, mu, mu_s, nu)

    def add(a, b):
        return None if a is None else a + b

    def next_order(i_prev, e_prev):
        q = source_table(table_lookup(i_prev), atmosphere, shape, scatterers, rule, sun_axis)
        i_next = stored(radiance_table(stored(q), stored(e_prev, 0), atmosphere, table, shape, shells, species, shadow))
        return q, i_next, irradiance(table_lookup(i_next))

    # Order 2's table (feeds order 3), then orders 3..N-1 as a scan, then q_N. The sums are of the
    # tables' values; each table is kept in its sun axis' form (direction_table) where it is looked up.
    q2 = source_table(from_single, atmosphere, shape, scatterers, rule, sun_axis)
    i_prev = stored(radiance_table(stored(q2), stored(e1, 0), atmosphere, table, shape, shells, species, shadow))
    e_prev = irradiance(table_lookup(i_prev))

    def step(carry, _):
        i_prev, e_prev, q_sum, e_sum, _, _ = carry  # the last two: the orders before, for the tail
        q, i_next, e_next = next_order(i_prev, e_prev)
        return (i_next, e_next, q_sum + q, add(e_sum, e_next), q, e_prev), None

    # The carry also keeps the last order's source table and the irradiance before the last, for
    # the geometric tail (q_{N-1} and E_{N-2} when the scan ends).
    q_sum = jnp.zeros(q2.shape, q2.dtype)
    carry = (i_prev, e_prev, q_sum, add(e1, e_prev), q2, e1)
    (i_prev, e_prev, q_sum, e_sum, q_before, e_before), _ = jax.lax.scan(step, carry, None, length=orders - 3)
    q_last = source_table(table_lookup(i_prev), atmosphere, shape, scatterers, rule, sun_axis)
    q_sum = q_sum + q_last
    if tail == "geometric":
        q_sum = q_sum + geometric_tail(q_last, q_before)
        if e_sum is not None:
            e_sum = e_sum + geometric_tail(e_prev, e_before)
    return OrderTables(single=single, source=stored(q_sum), ground=stored(e_sum, 0))
