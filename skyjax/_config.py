"""Static configuration: everything that sets array shapes or the program's structure.

A :class:`SkyConfig` is frozen and hashable; it is a static argument of every jitted function,
so changing it recompiles (by design) while changing an :class:`~skyjax.Atmosphere` does not.
The scattering method is an object in it (:mod:`skyjax._methods`):
``SkyConfig(scattering=skyjax.ExactOrders(orders=5))``; ``SkyConfig()`` alone is the accurate
method, :class:`~skyjax.DiscreteOrdinates` (every order, Lambertian ground).
"""

from __future__ import annotations

import dataclasses
import warnings

from ._checks import check_integer
from ._methods import DiscreteOrdinates, ExactOrders, IsotropicMultiple, ScatteringMethod, SingleScattering
from ._rays import SHELL_PLACEMENTS, Shells

ELEVATION_SPACINGS = ("horizon", "uniform")
# The physical effects a configuration can compute (all on by default; see SkyConfig.effects).
EFFECTS = ("rayleigh", "mie", "ozone", "multiple", "ground", "shadow", "sun_disk", "limb_darkening",
           "aerial_perspective")
# Species of the extinction arrays and tables, and the effect that brings each one in.
_SPECIES_EFFECT = (("rayleigh", "rayleigh"), ("aerosol", "mie"), ("ozone", "ozone"))
METHODS = {cls.__name__: cls for cls in (SingleScattering, IsotropicMultiple, ExactOrders, DiscreteOrdinates)}

# Named presets of SkyConfig.preset: field values (the rest default; SkyConfig.preset's docstring
# has what each was measured to reach).
PRESETS = {
    "default": dict(),
    "fast": dict(scattering=DiscreteOrdinates(streams=10, layers=16, sun_rows=24, modes=3, view_grid=(16, 13),
                                              single_on_grid=True, ray_batch=512),
                 shell_count=20, transmittance_shape=(32, 64)),
    "single": dict(scattering=SingleScattering()),
    "seed": dict(scattering=ExactOrders(orders=2, n_omega=15), shell_count=40),
    "draft": dict(scattering=SingleScattering(), shell_count=10, shell_placement="uniform"),
    "high": dict(scattering=ExactOrders(orders=5, n_omega=15, phase_normalization=True, sun_axis="horizon")),
    "reference": dict(scattering=ExactOrders(orders=6, n_omega=64, sun_axis="horizon"), shell_count=100,
                      transmittance_shape=(128, 256),
                      transmittance_steps=128),
}

# The fields SkyConfig had before the method objects, and where each one went (new_field, method);
# also the flat names of method fields added since (second_order_sun_axis), so that the flat
# layout (the planner's candidates, experiments/planner_model.py) can name them.
_LEGACY_FIELDS = {
    "orders": ("orders", ExactOrders),
    "n_omega": ("n_omega", ExactOrders),
    "direction_set": ("direction_set", ExactOrders),
    "second_order_table_shape": ("table_shape", ExactOrders),
    "second_order_shells": ("shells", ExactOrders),
    "second_order_species": ("species", ExactOrders),
    "phase_normalization": ("phase_normalization", ExactOrders),
    "second_order_ray_batch": ("ray_batch", ExactOrders),
    "second_order_sun_axis": ("sun_axis", ExactOrders),
    "multiple_scattering": (None, IsotropicMultiple),
    "multiple_scattering_shape": ("table_shape", IsotropicMultiple),
    "multiple_scattering_directions": ("directions", IsotropicMultiple),
    "multiple_scattering_shells": ("shells", IsotropicMultiple),
}


def method_from_legacy_fields(fields: dict) -> ScatteringMethod:
    """The method object that the former ``SkyConfig`` fields ``fields`` (``orders``,
    ``n_omega``, ``multiple_scattering``, ...) described, for configurations written before the
    method objects (files, the planner's model, user code)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    orders = fields.get("orders", 1)
    isotropic = fields.get("multiple_scattering", "none")
    if isotropic not in ("none", "isotropic"):
        raise ValueError(f"multiple_scattering must be 'none' or 'isotropic', got {isotropic!r}")
    if orders != 1 and isotropic != "none":
        raise ValueError("SkyConfig: orders >= 2 computes those orders exactly; combine them with multiple_scattering='none'")
    if isotropic == "isotropic":
        cls = IsotropicMultiple
    elif orders == 1:
        cls = SingleScattering
    else:
        cls = ExactOrders
    changes = {}
    defaults = {"orders": 1, "multiple_scattering": "none"}
    for name, value in fields.items():
        new_name, owner = _LEGACY_FIELDS[name]
        if owner is cls and new_name is not None:
            changes[new_name] = value
        elif new_name is not None and owner is not cls:
            default = getattr(owner(), new_name) if name not in defaults else defaults[name]
            if value != default:
                raise ValueError(f"SkyConfig: {name}={value!r} belongs to {owner.__name__}, but the configuration "
                                 f"describes {cls.__name__}")
    return cls(**changes)


def _legacy_spelling(fields: dict) -> str:
    method = method_from_legacy_fields(fields)
    args = ", ".join(f"{f.name}={getattr(method, f.name)!r}" for f in dataclasses.fields(method)
                     if getattr(method, f.name) != getattr(type(method)(), f.name))
    return f"SkyConfig(scattering=skyjax.{type(method).__name__}({args}))"


def _default_method(effects) -> ScatteringMethod:
    """The method of a configuration that names none: the accurate one, or single scattering when
    ``effects`` leaves out ``"multiple"`` (the only method it allows)."""
    try:
        multiple = isinstance(effects, str) or "multiple" in set(effects)
    except TypeError:  # not a set of names: SkyConfig._check_effects says so
        multiple = True
    return DiscreteOrdinates() if multiple else SingleScattering()


def _positive_int(name, value, minimum=1):
    check_integer(f"SkyConfig.{name}", value, minimum)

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
        shell_count: number of sampling shells between the ground and the top of the view rays
            (the paper: 40).
        shell_placement: ``"quadratic"`` (altitude proportional to the square of the shell index:
            dense low down, where the density and its curvature are), ``"uniform"`` or
            ``"exponential"`` (equal steps of Rayleigh density); also the placement of the
            method's table rays.
        transmittance_shape: (altitudes, zenith cosines) of the transmittance table.
        transmittance_steps: quadrature segments per ray when building the transmittance table.
        scattering: the scattering method (:mod:`skyjax._methods`): :class:`~skyjax.DiscreteOrdinates`
            (default: every order at once by discrete ordinates, with the ground's reflection;
            within 0.1 % (median) of DISORT and 0.3-0.4 % of a spherical Monte Carlo),
            :class:`~skyjax.SingleScattering` (order 1, black ground: 20-45 % too dark where
            multiple scattering matters), :class:`~skyjax.IsotropicMultiple` (all orders >= 2
            from an isotropic table, after Hillaire 2020) or :class:`~skyjax.ExactOrders` (orders
            2..N exactly; ``orders=2`` is the seed paper's second order); each owns its fields.
            Left out (None) with ``"multiple"`` absent from ``effects``, it is
            ``SingleScattering()`` (the only method such a configuration allows).
        ray_batch_size: view rays per chunk in :func:`skyjax.radiance`; bounds memory for large
            images (``None``: all rays at once).
        effects: the physical effects computed (a frozenset of names from ``EFFECTS``; default
            all). An effect left out is removed from the compiled program, not only zeroed:
            ``"rayleigh"`` / ``"mie"`` / ``"ozone"``: the species is absent from every column,
            extinction and scattering array and table (its species axis shrinks); at least one of
            ``"rayleigh"`` and ``"mie"`` is needed. ``"multiple"``: orders >= 2, treated as
            ``scattering`` says; without it the method must be ``SingleScattering()``.
            ``"ground"``: the Lambertian ground's reflection (it only acts with a multiple-
            scattering method); without it the ground is black and its irradiance tables are not
            built. ``"shadow"``: the visible fraction of the sun's disk above each point's horizon
            (the planet's shadow, twilight); without it every point sees the whole sun (valid only
            while the sun is well above every point's horizon, :func:`skyjax.choose_config`).
            ``"sun_disk"`` / ``"limb_darkening"``: :func:`skyjax.render_image` draws the disk (and
            darkens its limb) only when asked and when these are in. ``"aerial_perspective"``:
            :func:`skyjax.aerial_perspective` refuses a configuration without it.

    The fields of earlier versions (``orders``, ``n_omega``, ``multiple_scattering``, ...) are
    accepted with a warning that names the new spelling, and read from files by :meth:`from_dict`
    (which reads a dictionary without a method as single scattering, the default of the versions
    that wrote one).
    """

    map_shape: tuple[int, int] = (32, 60)
    elevation_range_deg: tuple[float, float] = (0.0, 90.0)
    elevation_spacing: str = "horizon"
    shell_count: int = 40
    shell_placement: str = "quadratic"
    transmittance_shape: tuple[int, int] = (64, 128)
    transmittance_steps: int = 32
    scattering: ScatteringMethod = DiscreteOrdinates()
    ray_batch_size: int | None = 65536
    effects: frozenset = frozenset(EFFECTS)

    def __init__(self, map_shape=(32, 60), elevation_range_deg=(0.0, 90.0), elevation_spacing="horizon", shell_count=40,
                 shell_placement="quadratic", transmittance_shape=(64, 128), transmittance_steps=32,
                 scattering=None, ray_batch_size=65536, effects=frozenset(EFFECTS), **legacy):
        unknown = sorted(set(legacy) - set(_LEGACY_FIELDS))
        if unknown:
            raise TypeError(f"SkyConfig got unknown fields {unknown}")
        if legacy:
            if scattering is not None:
                raise ValueError(f"SkyConfig: give the method as scattering=..., not also {sorted(legacy)}")
            scattering = method_from_legacy_fields(legacy)
            warnings.warn(f"SkyConfig({', '.join(f'{k}=...' for k in legacy)}) is spelled "
                          f"{_legacy_spelling(legacy)} now", FutureWarning, stacklevel=2)
        values = dict(map_shape=map_shape, elevation_range_deg=elevation_range_deg, elevation_spacing=elevation_spacing,
                      shell_count=shell_count, shell_placement=shell_placement, transmittance_shape=transmittance_shape,
                      transmittance_steps=transmittance_steps,
                      scattering=_default_method(effects) if scattering is None else scattering,
                      ray_batch_size=ray_batch_size, effects=effects)
        for name, value in values.items():
            object.__setattr__(self, name, value)
        self._check()

    def _check(self):
        object.__setattr__(self, "map_shape", tuple(self.map_shape))
        object.__setattr__(self, "transmittance_shape", tuple(self.transmittance_shape))
        object.__setattr__(self, "elevation_range_deg", tuple(float(v) for v in self.elevation_range_deg))
        if len(self.map_shape) != 2:
            raise ValueError(f"SkyConfig.map_shape must be (elevations, azimuths), got {self.map_shape!r}")
        _positive_int("map_shape[0] (elevations)", self.map_shape[0], 2)
        _positive_int("map_shape[1] (azimuths)", self.map_shape[1], 1)
        low, high = self.elevation_range_deg
        if not (-90.0 <= low < high <= 90.0):
            raise ValueError(
                f"SkyConfig.elevation_range_deg must satisfy -90 <= low < high <= 90 [deg], got {self.elevation_range_deg}"
            )
        if self.elevation_spacing not in ELEVATION_SPACINGS:
            raise ValueError(f"SkyConfig.elevation_spacing must be one of {ELEVATION_SPACINGS}, got {self.elevation_spacing!r}")
        _positive_int("shell_count", self.shell_count, 2)
        if self.shell_placement not in SHELL_PLACEMENTS:
            raise ValueError(f"SkyConfig.shell_placement must be one of {SHELL_PLACEMENTS}, got {self.shell_placement!r}")
        if len(self.transmittance_shape) != 2:
            raise ValueError(f"SkyConfig.transmittance_shape must be (altitudes, cosines), got {self.transmittance_shape!r}")
        _positive_int("transmittance_shape[0]", self.transmittance_shape[0], 2)
        _positive_int("transmittance_shape[1]", self.transmittance_shape[1], 2)
        _positive_int("transmittance_steps", self.transmittance_steps, 1)
        if not isinstance(self.scattering, ScatteringMethod):
            raise TypeError(f"SkyConfig.scattering must be a scattering method ({', '.join(METHODS)}), "
                            f"got {type(self.scattering).__name__}")
        if self.ray_batch_size is not None:
            _positive_int("ray_batch_size", self.ray_batch_size, 1)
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
        if "multiple" not in effects and self.scattering.multiple:
            raise ValueError(f"SkyConfig.effects lacks 'multiple', so the scattering method must be SingleScattering(), "
                             f"got {self.scattering!r}")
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

    @property
    def shells(self) -> Shells:
        """The sampling shells of the view rays."""
        return Shells(self.shell_count, self.shell_placement)

    @property
    def samples_per_ray(self) -> int:
        """Sample points per view ray: each shell on the way down and on the way up, plus ends."""
        return self.shells.samples_per_ray

    def without(self, *effects: str) -> "SkyConfig":
        """This configuration with ``effects`` removed (dropping "multiple" also sets single
        scattering)."""
        for e in effects:
            self.has(e)
        changes = dict(effects=self.effects - set(effects))
        if "multiple" in effects:
            changes.update(scattering=SingleScattering())
        return self.replace(**changes)

    def spelling(self) -> str:
        """The Python expression that builds this configuration, naming only the fields that
        differ from the defaults (what ``skyjax plan`` prints)."""
        default = SkyConfig()
        parts = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value == getattr(default, f.name):
                continue
            if f.name == "scattering":
                parts.append(f"scattering=skyjax.{value!r}")
            elif f.name == "effects":
                parts.append(f"effects=frozenset({sorted(value, key=EFFECTS.index)!r})")
            else:
                parts.append(f"{f.name}={value!r}")
        return f"skyjax.SkyConfig({', '.join(parts)})"

    def replace(self, **changes) -> "SkyConfig":
        """This configuration with fields changed."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def preset(cls, name: str, **changes) -> "SkyConfig":
        """A named quality preset (:data:`PRESETS`), with any field changed by ``changes``.

        Measured two ways. (a) ``experiments/bench_vs_disort.py`` (results in
        ``experiments/results/bench_vs_disort.json``, docs/speed.md): relative error against the
        96-stream DISORT on six plane-parallel skies (median / p95 / max) and against a spherical
        Monte Carlo (sun at 10°, views from 1° elevation up, black ground / albedo 0.3: median /
        p95), and the steady time of one of those skies (7371 views, 3 wavelengths, float32)
        beside DISORT-8's in the same run on a shared 2-core CPU. (b)
        ``experiments/accuracy_vs_time.py`` (``experiments/results/accuracy_vs_time.json``,
        docs/accuracy.md): median error against a float64 reference of all orders over the
        16 x 32 sky map for a clear noon / low sun (5°) / hazy sky, and the steady time of that map.

        - ``"default"``: ``SkyConfig()``, ``DiscreteOrdinates()`` (10 streams, 32 layers, 32 sun
          rows with a twilight share of 0.45, 40 shells): (a) DISORT 0.063 / 0.54 / 0.77 %, Monte
          Carlo (views from 1° up) 0.51 / 1.06 % and 0.65 / 1.19 % (at the horizon itself median
          1.5 %, max 2.4 %); in twilight (sun -3°, ``tests/data/ordinates_reference.npz``) median
          0.46 / 0.42 %, p95 4.7 / 3.6 %; 6.1-6.8 times DISORT-8's time (0.09-0.22 s per sky), 4-36 s
          to compile (quiet to loaded machine).
        - ``"fast"``: ``DiscreteOrdinates(streams=10, layers=16, sun_rows=24, modes=3,
          view_grid=(16, 13), single_on_grid=True, ray_batch=512)`` (the default twilight share),
          20 shells, a 32 x 64 transmittance table (the grid's 416 rays in one chunk):
          (a) DISORT 0.13 / 0.58 / 0.91 % (DISORT-8 itself: 0.32 / 1.1 / 1.5 %), Monte Carlo
          0.35 / 0.89 % and 0.73 / 1.26 % (at the horizon itself median 2.4 / 2.5 %, max 3.2 %);
          in twilight (sun -3°) median 0.83 / 0.81 %, p95 3.8 / 3.6 % (max 14 / 13 %); 0.53 / 0.54
          times DISORT-8's time (min / median, ``bench_vs_disort.py``; 0.54 / 0.55 in an earlier
          run; 0.94 / 0.93 in the candidates' run, in chunks of 16 grid rays), 3-5 s to compile. No ray is traced per view:
          the single scattering's geometry comes from the view grid (the exact single scattering
          of the 7371 rays alone takes 0.7-1.2 times DISORT-8's time). The 20 shells set the
          twilight median (10 shells: 6 %), the sun rows' twilight share and 16 layers its p95 (12
          layers 7 %, 32 layers 5.9 %; docs/accuracy.md has the candidates and what limits the
          claim: one twilight reference, at 3° below the horizon). More shells lower the twilight
          median (32: 0.54 %) but under a traced Atmosphere (a fit, a gradient) the grid's one
          chunk slows 2-3 fold above 20. Deeper twilight is not vouched for: against
          ``SkyConfig()`` on ``Atmosphere.earth()`` (with its ozone; 400 views from 1° up, 680 /
          550 / 440 nm) the median difference is 0.3 / 3.8 / 0.3 % at sun -3° (550 nm: the
          ozone's Chappuis band, which 16 layers resolve coarsely) and 2.7 / 13 / 11 % at -5°
          (p95 13 / 44 / 39 %; with 24 layers 1.6 / 2.0 / 0.8 %). Neither is vouched for below -3°:
          against exact orders both discrete-ordinate presets fall off there (``"default"`` 5-12 %
          too dark in the median at -5°, 14-40 % at -6°, nearly black from -8°), and such suns are
          flagged (``skyjax.AccuracyWarning``); ``"high"`` follows the light of deep twilight. The
          former ``fast`` (12 layers, 16 rows without the share, 10 shells) took
          0.5-0.6 times DISORT-8's time at 0.21 / 0.65 / 1.3 %, 6 % off in twilight (against
          ``SkyConfig()`` with ozone: 9 / 47 % at 550 nm, sun -3 / -5°).
        - ``"single"``: ``SingleScattering()`` (``SkyConfig()``'s method in earlier versions):
          order 1 over a black ground, 40 shells: (b) 5.5-9.5 ms (7.7 ms in the latest run);
          29 / 21 / 36 % too dark; (a) at 10 shells, DISORT 15 / 35 / 40 %, Monte Carlo 19 / 41 % and 26 / 49 %.
        - ``"seed"``: the seed paper's method, ``ExactOrders(orders=2, n_omega=15)`` (orders 1 and 2,
          Rayleigh and Mie in both), 40 shells, its 32 x 60 map: (b) 0.11 s (for the 16 x 32 map
          of (b); 0.24-0.37 s before the single-scattering table's node layout); 6.1 / 4.9 / 11 %
          (orders >= 3 missing); the paper's whole workload (its 32 x 60 map), 95-96 ms steady as
          ``skyjax.sky_map`` is called with a known atmosphere, the first call 2.5 s, and 124-133
          ms jitted with the Atmosphere traced (sun 10° / 60°,
          ``experiments/results/bench_orders.json``; 0.36-0.67 s before the node layout).
        - ``"draft"``: single scattering, 10 uniform shells: (b) 2.9-4.4 ms (3.2 ms in the latest
          run); 26 / 22 / 29 % (all multiple
          scattering missing: a quick look only).
        - ``"high"``: ``ExactOrders(orders=5, n_omega=15, phase_normalization=True,
          sun_axis="horizon")``: 4.5 s (32 x 60 map, ``resolution_study.json``); against the
          spherical Monte Carlo (views from 1° up, black ground / albedo 0.3) median 0.43 / 0.54 %,
          95th percentile 1.3 / 1.7 % (sun 10°), 0.53 / 0.73 % and 4.9 / 3.9 % (sun -3°, Rayleigh;
          ``experiments/results/reference_orders.json``). Without the normalization the same
          orders reach 95th percentiles of 280 % in aerosol-dominated skies (the energy gained at
          each gathered scattering compounds over the orders).
        - ``"reference"``: ``ExactOrders(orders=6, n_omega=64)``, 100 shells, fine transmittance
          table (use it in float64): within 0.04 % (median) and 0.54 % (max) of DISORT over a black
          ground, 0.3 % / 2.9 % of a spherical Monte Carlo
          (``experiments/results/validate_disort.json``). Over a ground of albedo 0.3 at 380 nm six
          orders are 2.4 % too dark against DISORT-32; ``.replace`` its method with
          ``tail="geometric"`` for 0.2 % (``experiments/results/reference_orders.json``).

        The isotropic table of the former ``"fast"`` is
        ``SkyConfig(scattering=IsotropicMultiple(), shell_count=10)``: (a) DISORT 1.6 / 3.7 / 4.3 %,
        Monte Carlo 2.9 / 5.5 % and 5.4 / 13 %, 7-13 times DISORT-8's time; (b) 23 ms (32 ms in the run before);
        0.8 / 3.5 / 4.7 %.
        """
        if name not in PRESETS:
            raise ValueError(f"SkyConfig.preset name must be one of {tuple(PRESETS)}, got {name!r}")
        return cls(**{**PRESETS[name], **changes})

    def to_dict(self) -> dict:
        """The configuration as plain Python values (file headers, JSON); :meth:`from_dict` reads it."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
        out["scattering"] = self.scattering.to_dict()
        out["effects"] = sorted(self.effects, key=EFFECTS.index)
        return out

    @classmethod
    def from_dict(cls, fields: dict) -> "SkyConfig":
        """Inverse of :meth:`to_dict`; also reads the dictionaries of earlier versions (with
        ``orders``, ``multiple_scattering``, ... in place of ``scattering``). A dictionary with
        neither ``scattering`` nor those fields was written when the default method was single
        scattering (``to_dict`` always writes the method), and reads as ``SingleScattering()``, not
        as today's default."""
        fields = {k: tuple(v) if isinstance(v, list) and k != "effects" else v for k, v in fields.items()}
        legacy = {k: fields.pop(k) for k in list(fields) if k in _LEGACY_FIELDS}
        if "scattering" not in fields and not legacy:
            fields["scattering"] = SingleScattering()
        if "effects" in fields:
            fields["effects"] = frozenset(fields["effects"])
        scattering = fields.pop("scattering", None)
        if isinstance(scattering, dict):
            scattering = dict(scattering)
            name = scattering.pop("method", None)
            if name not in METHODS:
                raise ValueError(f"scattering.method must be one of {tuple(METHODS)}, got {name!r}")
            scattering = METHODS[name](**{k: tuple(v) if isinstance(v, list) else v for k, v in scattering.items()})
        if legacy:
            if scattering is not None:
                raise ValueError(f"SkyConfig.from_dict: give 'scattering' or the fields {sorted(legacy)}, not both")
            scattering = method_from_legacy_fields(legacy)
        return cls(scattering=scattering, **fields)
