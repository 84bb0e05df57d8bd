"""Scattering methods: how a sky computation treats the orders beyond the first.

A method is a static, hashable value passed in the configuration
(``SkyConfig(scattering=skyjax.ExactOrders(orders=5))``), in the manner of optimistix's solvers:
it owns its fields, builds its own tables and supplies, at every sample point of a view ray, the
light it adds to the exact single scattering. The view-ray gathering (:mod:`skyjax._gather`)
calls the same three methods of every method and never asks which one it has:

- ``tables(atmosphere, transmittance, config)``: the method's tables (a pytree, or None);
- ``view_segments(atmosphere, tables, rays, views, sun, altitude, config)``: the light of orders
  >= 2 scattered toward the viewer by each segment of the view rays ``[..., S-1, L]`` (or None);
- ``ground_radiance(atmosphere, tables, rays, config)``: the light reflected toward the viewer by
  a Lambertian ground where a ray ends there ``[..., L]`` (or None: a black ground).

Methods:

- :class:`SingleScattering`: order 1 only, over a black ground (the seed's first order).
- :class:`IsotropicMultiple`: all orders >= 2 from an isotropic multiple-scattering table
  summed as a geometric series (after Hillaire 2020; :mod:`skyjax._isotropic`).
- :class:`DiscreteOrdinates`: every order from a discrete-ordinate solution of the diffuse field
  (plane-parallel per sun elevation, lit through the spherical atmosphere, delta-M scaled;
  :mod:`skyjax._ordinates`), integrated along the spherical view rays.
- :class:`ExactOrders`: orders 2..N exactly, each order's table feeding the next
  (:mod:`skyjax._order_tables`); ``ExactOrders(orders=2)`` is the seed paper's second order
  through ``n_omega`` sampling directions.
"""

from __future__ import annotations

import abc
import dataclasses

import jax
import jax.numpy as jnp

from ._atmosphere import scattering_per_species
from ._checks import check_integer
from ._direction_table import SUN_AXES, lookup_direction_table, lookup_sun_table
from ._inscatter import inscattering_source
from ._integrator import direct_ground_irradiance, ground_reflection, source_segments
from ._isotropic import isotropic_multiple_scattering_table, lookup_multiple_scattering
from ._order_tables import TAIL_MIN_ORDERS, TAILS, lookup_single_scattering, order_tables
from ._ordinates import diffuse_source, lookup_ground_irradiance, ordinate_tables, peak_scattered_segments, scaled_view_segments
from ._quadrature import DIRECTION_SETS
from ._rays import Shells, ray_zenith_cosines


def _positive_int(owner: str, name: str, value, minimum: int = 1):
    check_integer(f"{owner}.{name}", value, minimum)


def _int_tuple(owner: str, name: str, value, length: int, minimum: int, meaning: str) -> tuple:
    value = tuple(value) if isinstance(value, (tuple, list)) else value
    if not isinstance(value, tuple) or len(value) != length:
        raise ValueError(f"{owner}.{name} must be {length} integers ({meaning}), got {value!r}")
    for n in value:
        _positive_int(owner, name, n, minimum)
    return value


class ScatteringMethod(abc.ABC):
    """The interface every scattering method implements (see the module docstring)."""

    #: whether the method computes orders >= 2 (needs the ``"multiple"`` effect)
    multiple: bool = True
    #: (rows per side of the horizon, relative azimuths) of a grid on which the view rays' diffuse
    #: light is computed and interpolated (skyjax._gather.diffuse_on_grid), or None: every ray
    view_grid = None
    #: whether the single scattering's geometry and the ground are taken from that grid too
    single_on_grid = False

    @abc.abstractmethod
    def tables(self, atmosphere, transmittance, config):
        """The method's tables for ``atmosphere`` (a pytree of arrays, or None)."""

    @abc.abstractmethod
    def view_segments(self, atmosphere, tables, rays, views, sun, altitude, config):
        """Light of orders >= 2 scattered toward the viewer by each segment ``[..., S-1, L]``."""

    @abc.abstractmethod
    def ground_radiance(self, atmosphere, tables, rays, config):
        """Radiance reflected by the ground at the end of the rays that hit it ``[..., L]``."""

    #: the highest scattering order computed, or None for all of them (a series summed to infinity)
    highest_order: int | None = None

    def truncated(self, orders: int) -> "ScatteringMethod":
        """The method computing at most ``orders`` orders (``SingleScattering()`` for 1)."""
        return self if orders >= 2 else SingleScattering()

    def view_ray_batch(self, requested: int | None, count: int) -> int | None:
        """View rays computed at once, from the configuration's ``requested`` chunk size."""
        return requested

    def single_segments(self, tables, rays):
        """Light the method adds to each segment's single scattering, per scatterer as the rays'
        ``sun_segments`` ``[..., S-1, L, n]`` [m] (times coefficient and phase), or None."""
        return None

    def aerial_segments(self, atmosphere, tables, rays, config):
        """The method's light scattered toward the camera by each segment of a path ending at a
        scene point ``[..., S-1, L]`` (for :func:`skyjax.aerial_perspective`), or None."""
        return None

    def supports_aerial_perspective(self) -> str | None:
        """None if :func:`skyjax.aerial_perspective` can use this method, else the reason why not."""
        return None

    def twilight_note(self) -> str | None:
        """What is known of the method's sky with the sun below -3 degrees, the deepest twilight
        an independent reference covers (``skyjax.AccuracyWarning`` flags such suns with it), or
        None where the method has no limit there."""
        return "no reference covers a deeper twilight" if self.multiple else None

    def to_dict(self) -> dict:
        """The method's name and fields as plain Python values (file headers, JSON)."""
        return {"method": type(self).__name__, **{f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}}


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def view_sample_geometry(atmosphere, rays, views, sun, altitude):
    """At every sample of view rays ``[..., S]`` from a viewer at ``altitude``: the altitude, the
    view's local zenith cosine and the view-sun cosine (the same all along a straight ray)."""
    R = atmosphere.bottom_radius_m
    batch = rays.samples.distance_m.shape[:-1]
    views = jnp.broadcast_to(views, batch + (3,))
    nu = jnp.broadcast_to(jnp.clip(jnp.sum(views * jnp.asarray(sun), axis=-1), -1.0, 1.0)[..., None], rays.mu_s.shape)
    h = rays.samples.altitude_m
    r0 = R + jnp.broadcast_to(jnp.asarray(altitude, dtype=h.dtype), batch)[..., None]
    return h, ray_zenith_cosines(rays.samples, views[..., 2], r0, R), nu


@dataclasses.dataclass(frozen=True)
class SingleScattering(ScatteringMethod):
    """Order 1 only, exact, over a black ground: fast, and 20-45 % too dark where multiply
    scattered light matters (docs/accuracy.md)."""

    multiple = False
    highest_order = 1

    def tables(self, atmosphere, transmittance, config):
        return None

    def view_segments(self, atmosphere, tables, rays, views, sun, altitude, config):
        return None

    def ground_radiance(self, atmosphere, tables, rays, config):
        return None


@dataclasses.dataclass(frozen=True)
class IsotropicMultiple(ScatteringMethod):
    """All orders >= 2 from an isotropic multiple-scattering table (after Hillaire 2020), with a
    Lambertian ground of ``Atmosphere.ground_albedo``.

    Fields:
        table_shape: (altitudes, sun rows) of the table; the sun rows are those of
            :mod:`skyjax._sun_rows` (crowded toward the horizon and below it), across which the
            table is interpolated in log.
        directions: rays per table node (a Fibonacci set).
        shells: sampling shells of those rays.
    """

    table_shape: tuple[int, int] = (16, 16)
    directions: int = 32
    shells: int = 16

    def __post_init__(self):
        object.__setattr__(self, "table_shape", _int_tuple("IsotropicMultiple", "table_shape", self.table_shape, 2, 2,
                                                           "altitudes, sun zenith cosines"))
        _positive_int("IsotropicMultiple", "directions", self.directions, 2)
        _positive_int("IsotropicMultiple", "shells", self.shells, 2)

    def tables(self, atmosphere, transmittance, config):
        shells = Shells(self.shells, config.shell_placement)
        return isotropic_multiple_scattering_table(atmosphere, transmittance, self.table_shape, self.directions, shells,
                                                   config.species, config.has("ground"), config.has("shadow"))

    def view_segments(self, atmosphere, tables, rays, views, sun, altitude, config):
        return self.aerial_segments(atmosphere, tables, rays, config)

    def aerial_segments(self, atmosphere, tables, rays, config):
        # The isotropic source sigma_s psi, psi the mean of each segment's ends.
        psi = lookup_multiple_scattering(tables, atmosphere, rays.samples.altitude_m, rays.mu_s)  # [..., S, L]
        mean_psi = 0.5 * (psi[..., :-1, :] + psi[..., 1:, :])
        beta = scattering_per_species(atmosphere, config.scatterers).T
        return mean_psi * jnp.sum(rays.view_segments * beta, axis=-1)

    def ground_radiance(self, atmosphere, tables, rays, config):
        # A Lambertian ground seen at the end of the ray: (albedo / pi) (E_sun + E_sky), with the
        # isotropic multiple-scattering radiance psi giving E_sky = pi psi at the ground.
        psi = lookup_multiple_scattering(tables, atmosphere, rays.samples.altitude_m[..., -1], rays.mu_s[..., -1])
        return ground_reflection(rays, direct_ground_irradiance(rays) + jnp.pi * psi, atmosphere.ground_albedo)


SECOND_ORDER_SPECIES = ("rayleigh_mie", "rayleigh")


@dataclasses.dataclass(frozen=True)
class ExactOrders(ScatteringMethod):
    """Scattering orders 2..``orders`` computed exactly, each order's tables feeding the next,
    with a Lambertian ground of ``Atmosphere.ground_albedo`` (an order counts each scattering and
    each ground reflection). ``ExactOrders(orders=2, n_omega=15)`` is the seed paper's second
    order.

    Fields:
        orders: the highest order (>= 2).
        n_omega: sampling directions of every gathered scattering.
        direction_set: ``"fibonacci"`` (``n_omega`` equal-weight directions of a Fibonacci lattice,
            turned from sample to sample along a view ray) or ``"gauss"`` (Gauss-Legendre in the
            polar cosine about the view direction times uniform azimuths, the nearest ``2 k^2`` to
            ``n_omega``).
        table_shape: (altitudes, zenith cosines (even: half toward the ground), sun zenith
            cosines, view-sun cosines) of every order's direction tables
            (:mod:`skyjax._direction_table`).
        shells: sampling shells of the rays that fill those tables.
        species: ``"rayleigh_mie"`` (both scatter at every event after the first) or
            ``"rayleigh"`` (only molecules, as in the paper's second order).
        phase_normalization: divide each scatterer's phase function over the ``n_omega``
            directions by its quadrature sum at every point, so that every gathered scattering
            conserves energy whatever ``n_omega``. Without it a few directions can catch the
            aerosol's forward peak (Henyey-Greenstein g = 0.8: up to 3 times the true integral at
            15 directions) and the orders gain energy order after order in aerosol-dominated skies
            (docs/planning.md); with it the phase's shape is still sampled by the directions.
        ray_batch: view rays per chunk of the second order's lookups (bounds memory).
        sun_axis: the tables' sun axis: ``"uniform"`` (sun zenith cosines uniform in [-0.3, 1],
            interpolated linearly: the seed's) or ``"horizon"`` (the sun rows of
            :mod:`skyjax._sun_rows`, from 2 degrees below the depression at which the top of the
            atmosphere enters the planet's shadow, -9.9 deg for the Earth, to the zenith, crowded
            toward the horizon and below it, interpolated in log with a monotone cubic). In
            twilight the light at a point falls about tenfold between two uniform rows, and with
            them the multiply scattered light comes out 1.4-1.6 times the spherical Monte Carlo's
            at sun -3 deg; with the horizon rows 0.90-1.04 (docs/accuracy.md), for 3 % more time.
        tail: ``"none"`` (orders after the ``orders``-th left out) or ``"geometric"`` (added as a
            geometric series whose ratio is that of the last two orders at each table node, the
            acceleration of successive-orders codes; needs ``orders >= 4``). Six orders over a
            Lambertian ground of albedo 0.3 leave 2.4 % of a Rayleigh sky at 380 nm out; with the
            tail 0.22 %, ten orders without it 0.38 % (``experiments/reference_orders.py``). From four
            orders on the ratio has settled; three orders with the tail overshoot (a white ground:
            +48 % against -3 % without).
    """

    orders: int = 2
    n_omega: int = 15
    direction_set: str = "fibonacci"
    table_shape: tuple[int, int, int, int] = (16, 32, 16, 8)
    shells: int = 20
    species: str = "rayleigh_mie"
    phase_normalization: bool = False
    ray_batch: int = 16
    sun_axis: str = "uniform"
    tail: str = "none"

    def __post_init__(self):
        _positive_int("ExactOrders", "orders", self.orders, 2)
        _positive_int("ExactOrders", "n_omega", self.n_omega, 1)
        if self.direction_set not in DIRECTION_SETS:
            raise ValueError(f"ExactOrders.direction_set must be one of {DIRECTION_SETS}, got {self.direction_set!r}")
        shape = _int_tuple("ExactOrders", "table_shape", self.table_shape, 4, 2,
                           "altitudes, zenith cosines, sun zenith cosines, view-sun cosines")
        if shape[1] % 2 or shape[1] < 4:
            raise ValueError(f"ExactOrders.table_shape[1] (zenith cosines) must be even and >= 4, got {shape!r}")
        object.__setattr__(self, "table_shape", shape)
        if self.sun_axis not in SUN_AXES:
            raise ValueError(f"ExactOrders.sun_axis must be one of {SUN_AXES}, got {self.sun_axis!r}")
        _positive_int("ExactOrders", "shells", self.shells, 2)
        if self.species not in SECOND_ORDER_SPECIES:
            raise ValueError(f"ExactOrders.species must be one of {SECOND_ORDER_SPECIES}, got {self.species!r}")
        if not isinstance(self.phase_normalization, bool):
            raise ValueError(f"ExactOrders.phase_normalization must be True or False, got {self.phase_normalization!r}")
        _positive_int("ExactOrders", "ray_batch", self.ray_batch, 1)
        if self.tail not in TAILS:
            raise ValueError(f"ExactOrders.tail must be one of {TAILS}, got {self.tail!r}")
        if self.tail != "none" and self.orders < TAIL_MIN_ORDERS:
            raise ValueError(f"ExactOrders.tail={self.tail!r} needs orders >= {TAIL_MIN_ORDERS} (the ratio of "
                             f"orders 3 and 2 is not yet the series' own), got orders={self.orders}")

    @property
    def highest_order(self) -> int:
        return self.orders

    def truncated(self, orders):
        if orders < 2:
            return SingleScattering()
        if orders >= self.orders:
            return self
        # At most `orders` orders: none of the tail's extrapolated ones.
        return dataclasses.replace(self, orders=orders, tail="none")

    @property
    def rule(self) -> dict:
        """The direction sum of every gathered scattering (keywords of
        :func:`~skyjax._inscatter.inscattering_source`)."""
        return dict(n_omega=self.n_omega, direction_set=self.direction_set, molecules_only=self.species == "rayleigh",
                    phase_normalization=self.phase_normalization)

    def tables(self, atmosphere, transmittance, config):
        return order_tables(atmosphere, transmittance, orders=self.orders, shape=self.table_shape,
                            shells=Shells(self.shells, config.shell_placement), species=config.species,
                            ground=config.has("ground"), shadow=config.has("shadow"), rule=self.rule,
                            sun_axis=self.sun_axis, tail=self.tail)

    def view_ray_batch(self, requested, count):
        # Each ray of the second order holds [samples, n_omega, 16 corners] lookups: fewer at once.
        return min(requested or count, 256)

    def view_segments(self, atmosphere, tables, rays, views, sun, altitude, config):
        """Orders 2..N scattered toward the viewer by each segment ``[..., S-1, L]``: order 2
        through the ``n_omega`` directions at every sample over the single-scattering table,
        orders 3..N from one lookup of their summed source table."""
        h, mu_v, nu = view_sample_geometry(atmosphere, rays, views, sun, altitude)
        batch = rays.samples.distance_m.shape[:-1]

        def from_single(h_, mu, mu_s, nu_):
            return lookup_single_scattering(tables.single, atmosphere, h_, mu, mu_s, nu_)

        # The Fibonacci set turns from slot to slot: rays without their leading descending slots
        # (a low viewer, skyjax._rays.ray_samples) start at this slot of the full layout.
        offset = config.shells.samples_per_ray - rays.samples.distance_m.shape[-1]

        def second_order(args):
            return inscattering_source(from_single, atmosphere, *args, scatterers=config.scatterers, per_sample=True,
                                       slot_offset=offset, **self.rule)

        # The lookups are large ([rays, samples, directions, 16 corners]): do them in chunks of rays.
        flat = [x.reshape(-1, x.shape[-1]) for x in (h, mu_v, rays.mu_s, nu)]
        q = jax.lax.map(second_order, tuple(flat), batch_size=min(self.ray_batch, flat[0].shape[0]))
        q = q.reshape(batch + q.shape[1:])  # [..., S, L, n]
        if tables.source is not None:
            q = q + lookup_direction_table(tables.source, atmosphere, h, mu_v, rays.mu_s, nu)
        beta = scattering_per_species(atmosphere, config.scatterers).T
        return source_segments(rays, q, beta)

    def ground_radiance(self, atmosphere, tables, rays, config):
        # The direct sun and orders 1..N-1 of the skylight, reflected once more.
        irradiance = direct_ground_irradiance(rays) + lookup_sun_table(tables.ground, atmosphere, rays.mu_s[..., -1])
        return ground_reflection(rays, irradiance, atmosphere.ground_albedo)

    def supports_aerial_perspective(self):
        return (f"aerial_perspective computes single scattering (plus the isotropic multiple-scattering term); "
                f"ExactOrders(orders={self.orders}) is refused: use SingleScattering() or IsotropicMultiple()")

    def twilight_note(self):
        # experiments/results/fast_twilight.json, against_exact_orders.
        return ("the orders follow the light spherically, but no reference covers a deeper twilight: the 'high' "
                "preset is within 1.6-4.5 % in the median of 6 exact orders with 64 directions at -5 and -6 deg, 7-17 % at "
                "-8 deg; where the sun at a point is below the tables' lowest row (-9.9 deg for the Earth with "
                "sun_axis='horizon', -17.5 deg with the uniform axis) they hold that row, too bright")


@dataclasses.dataclass(frozen=True)
class DiscreteOrdinates(ScatteringMethod):
    """Every order of scattering from a discrete-ordinate solution of the diffuse light field, with
    a Lambertian ground of ``Atmosphere.ground_albedo`` (:mod:`skyjax._ordinates`).

    For each of ``sun_rows`` sun elevations the plane-parallel transfer equation of a column of
    ``layers`` layers is solved exactly (all orders at once, every Fourier mode) with ``streams``
    discrete ordinates, the sun reaching each level through the spherical atmosphere and the
    planet's shadow; the aerosol's forward peak is delta-M scaled. The view rays integrate that
    field's source in their own spherical geometry, where the sun's local elevation changes along
    the ray; the single scattering stays exact.

    Fields:
        streams: discrete ordinates (even, >= 2; double-Gauss, half up and half down); DISORT's
            ``NSTR``.
        layers: layers of the column, at equal steps of molecular optical depth.
        sun_rows: sun elevations of the table, from 2 degrees below the one at which the top of the
            atmosphere enters the planet's shadow (-9.9 for the Earth) to 90, denser toward the
            horizon and below it (the share ``twilight_share`` of them drawn toward civil twilight).
        modes: azimuthal Fourier modes kept (None: all ``streams`` of them).
        delta_m: delta-M scaling of each scatterer's forward peak (Wiscombe 1977).
        view_grid: (elevations on each side of the horizon, relative azimuths in [0, 180] deg) of
            the rays on which the diffuse light toward the viewer is computed and interpolated
            (``skyjax._gather.diffuse_on_grid``; the single scattering and the ground stay exact
            per view), or None: along every view ray. The grid costs ``2 x rows x azimuths`` rays
            whatever the views: for fewer views than that (a scanner's directions), None is
            cheaper and exact (``skyjax.fit`` makes that choice itself).
        single_on_grid: take the single scattering's geometry (per scatterer, without its phase
            function) and the ground's reflection from the view grid too, the phase functions
            exact per view: no ray is traced per view (3x faster on 7371 views; for images and
            dense maps). Against the exact per-view single scattering (Earth, ground albedo 0.3):
            above the horizon from 10 m within 0.05 %; from 1 km p95 0.2 %, max 1 % (twilight
            3.5 %); from 10 km in twilight p95 3 %, max 30 %; from 100 km p95 1.4 %, max 6 %; just below
            the horizon of a 10 m viewer (0.01-0.5 deg, where the rays to the ground shorten from
            57 km to 1 km) up to 15 %. Off by default.
        ray_batch: rays (view rays, or the view grid's) whose diffuse light is looked up at once
            (a ``lax.map`` over chunks this size). 16 keeps each chunk's rows of the field's
            moments in cache, the fastest forward pass; reverse-mode gradients are faster in few
            large chunks: the ``fast`` preset's gradient is 4.2 times its forward pass with
            ``ray_batch=512`` (its 416 grid rays at once) against 5.6 in chunks of 16, its forward
            pass 0.010 against 0.011 s (docs/speed.md).
        twilight_share: the share of the sun rows drawn toward civil twilight (a normal
            distribution of the sun's elevation about 3 degrees below the horizon, 5 degrees wide;
            :func:`skyjax._sun_rows.sun_row_elevations`), in [0, 1). The light at a point falls
            tenfold every few degrees there: with 32 rows and no share, the twilight sky (sun at
            -3 deg) was 6.0 % off at its p95 against a spherical Monte Carlo; with 0.45, 4.7 %
            (docs/accuracy.md). 0 for the quadratic map alone.
        sun_interpolation: how the field is interpolated across the sun rows: ``"linear"`` (its
            logarithm's magnitude and its shape, between two rows) or ``"cubic"`` (Catmull-Rom over
            four rows, 8 row reads per point instead of 4). Cubic takes 16 streams' max error
            against DISORT from 0.13 to 0.056 % (docs/accuracy.md).
    """

    streams: int = 10
    layers: int = 32
    sun_rows: int = 32
    modes: int | None = None
    delta_m: bool = True
    view_grid: tuple[int, int] | None = (32, 25)
    single_on_grid: bool = False
    ray_batch: int = 16
    twilight_share: float = 0.45
    sun_interpolation: str = "linear"

    def __post_init__(self):
        _positive_int("DiscreteOrdinates", "streams", self.streams, 2)
        if self.streams % 2:
            raise ValueError(f"DiscreteOrdinates.streams must be even (half up, half down), got {self.streams!r}")
        _positive_int("DiscreteOrdinates", "layers", self.layers, 1)
        _positive_int("DiscreteOrdinates", "sun_rows", self.sun_rows, 2)
        if self.modes is not None:
            _positive_int("DiscreteOrdinates", "modes", self.modes, 1)
        if not isinstance(self.delta_m, bool):
            raise ValueError(f"DiscreteOrdinates.delta_m must be True or False, got {self.delta_m!r}")
        if not isinstance(self.single_on_grid, bool):
            raise ValueError(f"DiscreteOrdinates.single_on_grid must be True or False, got {self.single_on_grid!r}")
        if self.single_on_grid and self.view_grid is None:
            raise ValueError("DiscreteOrdinates.single_on_grid needs a view_grid")
        _positive_int("DiscreteOrdinates", "ray_batch", self.ray_batch, 1)
        share = self.twilight_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 <= share < 1.0:
            raise ValueError(f"DiscreteOrdinates.twilight_share must be a number in [0, 1), got {share!r}")
        object.__setattr__(self, "twilight_share", float(share))
        if self.sun_interpolation not in ("linear", "cubic"):
            raise ValueError(f"DiscreteOrdinates.sun_interpolation must be 'linear' or 'cubic', got {self.sun_interpolation!r}")
        if self.view_grid is not None:
            object.__setattr__(self, "view_grid", _int_tuple("DiscreteOrdinates", "view_grid", self.view_grid, 2, 2,
                                                             "elevations per side of the horizon, relative azimuths"))

    @property
    def kept_modes(self) -> int:
        return self.streams if self.modes is None else min(self.modes, self.streams)

    def _sizes(self):
        return dict(streams=self.streams, layers=self.layers, modes=self.kept_modes)

    def view_ray_batch(self, requested, count):
        return min(requested or count, self.ray_batch)

    def tables(self, atmosphere, transmittance, config):
        return ordinate_tables(atmosphere, transmittance, sun_rows=self.sun_rows, twilight_share=self.twilight_share,
                               sun_interpolation=self.sun_interpolation, delta_m=self.delta_m, species=config.species,
                               scatterers=config.scatterers, ground=config.has("ground"), shadow=config.has("shadow"),
                               **self._sizes())

    def view_segments(self, atmosphere, tables, rays, views, sun, altitude, config):
        h, mu_v, nu = view_sample_geometry(atmosphere, rays, views, sun, altitude)
        source = diffuse_source(tables, atmosphere, h, mu_v, rays.mu_s, nu, **self._sizes())  # [..., S, L, n]
        segments = scaled_view_segments(rays, tables.optics)  # [..., S-1, L, n]
        mean = 0.5 * (source[..., :-1, :, :] + source[..., 1:, :, :])
        return jnp.sum(segments * tables.optics.scattering.T * mean, axis=-1)

    def single_segments(self, tables, rays):
        # The forward peak's light (Nakajima and Tanaka 1988's TMS correction, as DISORT's): the
        # light delta-M counts as unscattered lights the single scattering too.
        return peak_scattered_segments(rays, tables.optics) if self.delta_m else None

    def ground_radiance(self, atmosphere, tables, rays, config):
        return ground_reflection(rays, lookup_ground_irradiance(tables, atmosphere, rays.mu_s[..., -1]), atmosphere.ground_albedo)

    def supports_aerial_perspective(self):
        return ("aerial_perspective computes single scattering (plus the isotropic multiple-scattering term); "
                "DiscreteOrdinates is refused: use SingleScattering() or IsotropicMultiple()")

    def twilight_note(self):
        # experiments/results/fast_twilight.json, against_exact_orders (Atmosphere.earth).
        return ("its diffuse field is plane-parallel at each point, lit by the sun there, and misses the light "
                "scattered from distant sunlit air as the sun sinks: against exact orders SkyConfig() is 5-12 % too dark "
                "in the median at -5 deg, 14-40 % at -6 deg, and nearly black from -8 deg; ExactOrders (the 'high' or "
                "'reference' preset) follows that light")
