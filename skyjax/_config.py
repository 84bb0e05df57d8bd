"""Static configuration: everything that sets array shapes or the program's structure.

A :class:`SkyConfig` is frozen and hashable; it is a static argument of every jitted function,
so changing it recompiles (by design) while changing an :class:`~skyjax.Atmosphere` does not.
"""

from __future__ import annotations

import dataclasses

SHELL_PLACEMENTS = ("quadratic", "uniform", "exponential")
MULTIPLE_SCATTERING = ("none", "isotropic")
ELEVATION_SPACINGS = ("horizon", "uniform")
# The physical effects a configuration can compute (all on by default; see SkyConfig.effects).
EFFECTS = ("rayleigh", "mie", "ozone", "multiple", "ground", "shadow", "sun_disk", "limb_darkening",
           "aerial_perspective")
# Species of the extinction arrays and tables, and the effect that brings each one in.
_SPECIES_EFFECT = (("rayleigh", "rayleigh"), ("aerosol", "mie"), ("ozone", "ozone"))


# Named presets of SkyConfig.preset: field values (the rest default).
PRESETS = {
    "draft": dict(shell_count=10, shell_placement="uniform"),
    "fast": dict(shell_count=10, multiple_scattering="isotropic"),
    "high": dict(orders=5, n_omega=15, phase_normalization=True),
    "reference": dict(orders=6, n_omega=64, shell_count=100, transmittance_shape=(128, 256), transmittance_steps=128),
}


@dataclasses.dataclass(frozen=True)
class SkyConfig:
    """Resolution and method choices of a sky computation.

    Attributes:
        map_shape: (elevations, azimuths) of the sky map; the paper's is 32 x 60.
        elevation_range_deg: lowest and highest view elevation of the map [deg]; (0, 90) is the
            sky dome, (-90, 90) the whole sphere (views below the horizon end at the ground).
        elevation_spacing: ``"horizon"`` (elevation proportional to the square of the row
            coordinate on each side of the horizon, so rows crowd where the sky changes fastest)
            or ``"uniform"``.
        shell_count: number of sampling shells between the ground and the top (the paper: 40).
        shell_placement: ``"quadratic"`` (altitude proportional to the square of the shell index:
            dense low down, where the density and its curvature are), ``"uniform"`` or
            ``"exponential"`` (equal steps of Rayleigh density).
        transmittance_shape: (altitudes, zenith cosines) of the transmittance table.
        transmittance_steps: quadrature segments per ray when building the transmittance table.
        orders: scattering orders computed exactly (an order counts each scattering and each
            ground reflection): 1 (single scattering, black ground), 2 (the seed's second order:
            ``n_omega`` sampling directions over a single-scattering table) or any N > 2 (each
            order's table feeding the next, :mod:`skyjax._orders`); from 2 on, the ground is
            Lambertian with ``Atmosphere.ground_albedo``.
        n_omega: sampling directions of the second order.
        direction_set: ``"fibonacci"`` (``n_omega`` equal-weight directions of a Fibonacci lattice)
            or ``"gauss"`` (Gauss-Legendre in the zenith cosine times uniform azimuths, the nearest
            ``2 k^2`` to ``n_omega``).
        second_order_table_shape: (altitudes, zenith cosines (even: half hit the ground), sun
            zenith cosines, view-sun cosines) of the single-scattering table the second order reads,
            and of every order's tables when ``orders > 2``.
        second_order_shells: shells of the rays that fill those tables.
        phase_normalization: divide each scatterer's phase function over the ``n_omega``
            directions by its quadrature sum ``sum_j w_j P(omega_j . v)`` at every point, so that
            every gathered scattering conserves energy whatever ``n_omega``. Without it a few
            directions can catch the aerosol's forward peak (Henyey-Greenstein g = 0.8: up to 3
            times the true integral at 15 directions) and the exact orders gain energy order after
            order in aerosol-dominated skies (README, "Planning"); with it the phase's shape is still
            sampled by the ``n_omega`` directions.
        second_order_species: ``"rayleigh_mie"`` (both scatter at every event after the first)
            or ``"rayleigh"`` (only molecules, as in the paper's second order).
        second_order_ray_batch: view rays per chunk of second-order lookups (bounds memory).
        multiple_scattering: ``"none"`` (single scattering, black ground) or ``"isotropic"`` (all
            orders >= 2 from an isotropic multiple-scattering table summed as a geometric series,
            after Hillaire 2020, with a Lambertian ground of ``Atmosphere.ground_albedo``).
        multiple_scattering_shape: (altitudes, sun zenith cosines) of that table.
        multiple_scattering_directions: rays per table node.
        multiple_scattering_shells: shells of those rays.
        ray_batch_size: rays per chunk in :func:`skyjax.radiance`; bounds memory for large
            images (``None``: all rays at once).
        effects: the physical effects computed (a frozenset of names from ``EFFECTS``; default
            all). An effect left out is removed from the compiled program, not only zeroed:
            ``"rayleigh"`` / ``"mie"`` / ``"ozone"``: the species is absent from every column,
            extinction and scattering array and table (its species axis shrinks); at least one of
            ``"rayleigh"`` and ``"mie"`` is needed. ``"multiple"``: orders >= 2, treated as
            ``orders`` / ``multiple_scattering`` say; without it both must be single scattering
            (``orders=1``, ``multiple_scattering="none"``). ``"ground"``: the Lambertian ground's
            reflection (it only acts with orders >= 2 or the isotropic treatment); without it the
            ground is black and its irradiance tables are not built. ``"shadow"``: the visible
            fraction of the sun's disk above each point's horizon (the planet's shadow, twilight);
            without it every point sees the whole sun (valid only while the sun is well above every
            point's horizon, :func:`skyjax.choose_config`). ``"sun_disk"`` / ``"limb_darkening"``:
            :func:`skyjax.render_image` draws the disk (and darkens its limb) only when asked and
            when these are in. ``"aerial_perspective"``: :func:`skyjax.aerial_perspective` refuses
            a configuration without it.
    """

    map_shape: tuple[int, int] = (32, 60)
    elevation_range_deg: tuple[float, float] = (0.0, 90.0)
    elevation_spacing: str = "horizon"
    shell_count: int = 40
    shell_placement: str = "quadratic"
    transmittance_shape: tuple[int, int] = (64, 128)
    transmittance_steps: int = 32
    orders: int = 1
    n_omega: int = 15
    direction_set: str = "fibonacci"
    second_order_table_shape: tuple[int, int, int, int] = (16, 32, 16, 8)
    second_order_shells: int = 20
    second_order_species: str = "rayleigh_mie"
    phase_normalization: bool = False
    second_order_ray_batch: int = 16
    multiple_scattering: str = "none"
    multiple_scattering_shape: tuple[int, int] = (16, 16)
    multiple_scattering_directions: int = 32
    multiple_scattering_shells: int = 16
    ray_batch_size: int | None = 65536
    effects: frozenset = frozenset(EFFECTS)

    def __post_init__(self):
        def positive_int(name, value, minimum=1):
            if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
                raise ValueError(f"SkyConfig.{name} must be an integer >= {minimum}, got {value!r}")

        object.__setattr__(self, "map_shape", tuple(self.map_shape))
        object.__setattr__(self, "transmittance_shape", tuple(self.transmittance_shape))
        object.__setattr__(self, "elevation_range_deg", tuple(float(v) for v in self.elevation_range_deg))
        if len(self.map_shape) != 2:
            raise ValueError(f"SkyConfig.map_shape must be (elevations, azimuths), got {self.map_shape!r}")
        positive_int("map_shape[0] (elevations)", self.map_shape[0], 2)
        positive_int("map_shape[1] (azimuths)", self.map_shape[1], 1)
        low, high = self.elevation_range_deg
        if not (-90.0 <= low < high <= 90.0):
            raise ValueError(
                f"SkyConfig.elevation_range_deg must satisfy -90 <= low < high <= 90 [deg], got {self.elevation_range_deg}"
            )
        if self.elevation_spacing not in ELEVATION_SPACINGS:
            raise ValueError(f"SkyConfig.elevation_spacing must be one of {ELEVATION_SPACINGS}, got {self.elevation_spacing!r}")
        positive_int("shell_count", self.shell_count, 2)
        if self.shell_placement not in SHELL_PLACEMENTS:
            raise ValueError(f"SkyConfig.shell_placement must be one of {SHELL_PLACEMENTS}, got {self.shell_placement!r}")
        if len(self.transmittance_shape) != 2:
            raise ValueError(f"SkyConfig.transmittance_shape must be (altitudes, cosines), got {self.transmittance_shape!r}")
        positive_int("transmittance_shape[0]", self.transmittance_shape[0], 2)
        positive_int("transmittance_shape[1]", self.transmittance_shape[1], 2)
        positive_int("transmittance_steps", self.transmittance_steps, 1)
        positive_int("orders", self.orders, 1)
        positive_int("n_omega", self.n_omega, 1)
        if self.direction_set not in ("fibonacci", "gauss"):
            raise ValueError(f"SkyConfig.direction_set must be 'fibonacci' or 'gauss', got {self.direction_set!r}")
        object.__setattr__(self, "second_order_table_shape", tuple(self.second_order_table_shape))
        shape = self.second_order_table_shape
        if len(shape) != 4 or any(not isinstance(n, int) or n < 2 for n in shape) or shape[1] % 2 or shape[1] < 4:
            raise ValueError(f"SkyConfig.second_order_table_shape must be 4 integers >= 2 with an even second one >= 4, got {shape!r}")
        positive_int("second_order_shells", self.second_order_shells, 2)
        positive_int("second_order_ray_batch", self.second_order_ray_batch, 1)
        if not isinstance(self.phase_normalization, bool):
            raise ValueError(f"SkyConfig.phase_normalization must be True or False, got {self.phase_normalization!r}")
        if self.second_order_species not in ("rayleigh_mie", "rayleigh"):
            raise ValueError(f"SkyConfig.second_order_species must be 'rayleigh_mie' or 'rayleigh', got {self.second_order_species!r}")
        if self.multiple_scattering not in MULTIPLE_SCATTERING:
            raise ValueError(f"SkyConfig.multiple_scattering must be one of {MULTIPLE_SCATTERING}, got {self.multiple_scattering!r}")
        object.__setattr__(self, "multiple_scattering_shape", tuple(self.multiple_scattering_shape))
        if len(self.multiple_scattering_shape) != 2:
            raise ValueError(f"SkyConfig.multiple_scattering_shape must be (altitudes, cosines), got {self.multiple_scattering_shape!r}")
        positive_int("multiple_scattering_shape[0]", self.multiple_scattering_shape[0], 2)
        positive_int("multiple_scattering_shape[1]", self.multiple_scattering_shape[1], 2)
        positive_int("multiple_scattering_directions", self.multiple_scattering_directions, 2)
        positive_int("multiple_scattering_shells", self.multiple_scattering_shells, 2)
        if self.orders >= 2 and self.multiple_scattering != "none":
            raise ValueError("SkyConfig: orders >= 2 computes those orders exactly; combine them with multiple_scattering='none'")
        if self.ray_batch_size is not None:
            positive_int("ray_batch_size", self.ray_batch_size, 1)
        self._check_effects()

    def _check_effects(self):
        effects = self.effects
        if isinstance(effects, str) or not all(isinstance(e, str) for e in effects):
            raise ValueError(f"SkyConfig.effects must be a set of names from {EFFECTS}, got {effects!r}")
        effects = frozenset(effects)
        unknown = sorted(effects - set(EFFECTS))
        if unknown:
            raise ValueError(f"SkyConfig.effects has unknown names {unknown}; valid names are {EFFECTS}")
        if not effects & {"rayleigh", "mie"}:
            raise ValueError("SkyConfig.effects must contain 'rayleigh' or 'mie' (something has to scatter)")
        if "multiple" not in effects and (self.orders != 1 or self.multiple_scattering != "none"):
            raise ValueError(
                "SkyConfig.effects lacks 'multiple', so orders must be 1 and multiple_scattering 'none', "
                f"got orders={self.orders}, multiple_scattering={self.multiple_scattering!r}"
            )
        object.__setattr__(self, "effects", effects)

    def has(self, effect: str) -> bool:
        """Whether ``effect`` (a name of ``EFFECTS``) is computed."""
        if effect not in EFFECTS:
            raise ValueError(f"effect must be one of {EFFECTS}, got {effect!r}")
        return effect in self.effects

    @property
    def species(self) -> tuple[str, ...]:
        """Species of the column, extinction and table arrays, in order: a subset of
        ("rayleigh", "aerosol", "ozone") (static)."""
        return tuple(s for s, effect in _SPECIES_EFFECT if effect in self.effects)

    @property
    def scatterers(self) -> tuple[str, ...]:
        """The scattering species among :attr:`species` (ozone only absorbs)."""
        return tuple(s for s in self.species if s != "ozone")

    def without(self, *effects: str) -> "SkyConfig":
        """This configuration with ``effects`` removed (dropping "multiple" also sets single
        scattering)."""
        for e in effects:
            self.has(e)
        changes = dict(effects=self.effects - set(effects))
        if "multiple" in effects:
            changes.update(orders=1, multiple_scattering="none")
        return self.replace(**changes)

    @property
    def samples_per_ray(self) -> int:
        """Sample points per view ray: each shell on the way down and on the way up, plus ends."""
        return 2 * self.shell_count + 4

    def replace(self, **changes) -> "SkyConfig":
        return dataclasses.replace(self, **changes)

    @classmethod
    def preset(cls, name: str, **changes) -> "SkyConfig":
        """A named quality preset (:data:`PRESETS`), with any field changed by ``changes``.

        Each is a point of the measured accuracy-time front (``experiments/accuracy_vs_time.py``,
        errors against a float64 reference of all orders, median over the 16 x 32 sky map, for a
        clear noon / low sun (5°) / hazy sky; steady time of that map on a 2-core CPU, float32):

        - ``"draft"``: single scattering, 10 uniform shells: 6 ms; 26 / 22 / 29 % (all multiple
          scattering missing: a quick look only).
        - ``"fast"``: the isotropic multiple-scattering table, 10 shells: 60 ms; 0.8 / 3.4 / 4.7 %,
          CIELAB ΔE 0.3 / 0.9 / 1.4.
        - ``"high"``: five exact orders, 15 directions, normalized phase sums
          (``phase_normalization``): about 4 s; over the planner's grid of scenes
          (``skyjax.plan``, README "Planning"; worst wavelength 380-800 nm, viewer at 10 m or
          10 km) median errors at most
          1.7 % (clear day, sun >= 10°), 1.6 % (sun 0-10°), 2.7 % (aerosol up to 8x), 3.2 %
          (twilight), 95th percentiles 4.3 / 5.2 / 33 / 16 %. Without the normalization the same
          orders reach 95th percentiles of 280 % in aerosol-dominated skies (the energy gained at
          each gathered scattering compounds over the orders).
        - ``"reference"``: six exact orders, 64 directions, 100 shells, fine transmittance table
          (use it in float64): within 0.04 % (median) and 0.54 % (max) of DISORT, 0.3 % / 2.9 %
          of a spherical Monte Carlo (not timed: the slowest).
        """
        if name not in PRESETS:
            raise ValueError(f"SkyConfig.preset name must be one of {tuple(PRESETS)}, got {name!r}")
        return cls(**{**PRESETS[name], **changes})

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["effects"] = sorted(self.effects, key=EFFECTS.index)
        return out
