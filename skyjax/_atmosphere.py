"""The atmosphere: every physical parameter of the sky, as differentiable arrays.

A spherical planet of radius ``bottom_radius_m`` with an atmosphere up to ``top_radius_m``
(nothing above it). Three species:

- air molecules, Rayleigh scattering ``beta_R(lambda) * rayleigh_density * exp(-h / H_R)``;
- aerosols, Mie scattering and extinction
  ``beta_M(lambda) * aerosol_density * exp(-h / H_M)`` (extinction >= scattering; the difference is
  aerosol absorption);
- ozone, absorption only, ``ozone_absorption(lambda) * max(0, 1 - |h - c| / w)`` (a tent profile of
  centre ``c`` and half-width ``w``).

Units: metres, 1/m, nm, radians (module docstring of :mod:`skyjax`).
"""

from __future__ import annotations


import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import Rule, enforce, is_concrete
from ._colour import solar_irradiance
from ._ozone import with_ozone_column
from ._phase import MIE_PHASE_FUNCTIONS

# Rayleigh scattering of dry air at sea level, beta_R = K / lambda_um^4 [1/m]; K reproduces the
# widely used (5.802, 13.558, 33.1) e-6 /m at (680, 550, 440) nm (Bruneton 2017).
_RAYLEIGH_K = 1.24062e-6
# Aerosol (Bruneton 2017 defaults): extinction 4.44e-6 /m at sea level, single-scattering albedo 0.9.
_MIE_EXTINCTION = 4.44e-6
_MIE_SINGLE_SCATTERING_ALBEDO = 0.9
RGB_WAVELENGTHS_NM = (680.0, 550.0, 440.0)


def _float_array(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


class Atmosphere(eqx.Module):
    """Physical parameters of a clear sky (an equinox Module: a pytree of arrays).

    Every array field is a dynamic leaf: changing a value neither recompiles a jitted render nor
    loses its gradient. Per-wavelength fields have shape ``[L]`` (scalars broadcast), the others
    are scalars. ``mie_phase_function`` is static (changing it recompiles).

    Fields:
        wavelengths_nm: wavelength samples ``[L]`` [nm].
        bottom_radius_m: planet (ground) radius [m].
        top_radius_m: radius of the top of the atmosphere [m]; nothing scatters above it.
        rayleigh_scattering: sea-level Rayleigh scattering coefficient ``[L]`` [1/m].
        rayleigh_scale_height_m: Rayleigh scale height [m].
        rayleigh_density: multiplier of the air density [-] (1 = the coefficients above).
        mie_scattering: sea-level aerosol scattering coefficient ``[L]`` [1/m].
        mie_extinction: sea-level aerosol extinction coefficient ``[L]`` [1/m], >= scattering.
        mie_scale_height_m: aerosol scale height [m].
        aerosol_density: multiplier of the aerosol density [-] (1 = the coefficients above).
        mie_g: asymmetry of the aerosol phase function, in (-1, 1) [-].
        ozone_absorption: ozone absorption coefficient at the profile's peak ``[L]`` [1/m].
        ozone_center_m: altitude of the ozone peak [m].
        ozone_half_width_m: half-width of the ozone tent profile [m].
        ground_albedo: Lambertian ground albedo ``[L]`` in [0, 1] [-].
        solar_irradiance: extraterrestrial solar spectral irradiance ``[L]`` [W m^-2 nm^-1], used
            for absolute units and colour.
        sun_angular_radius_rad: angular radius of the sun's disk [rad].
        mie_phase_function: ``"henyey_greenstein"`` or ``"cornette_shanks"`` (static).
    """

    wavelengths_nm: jax.Array
    bottom_radius_m: jax.Array
    top_radius_m: jax.Array
    rayleigh_scattering: jax.Array
    rayleigh_scale_height_m: jax.Array
    rayleigh_density: jax.Array
    mie_scattering: jax.Array
    mie_extinction: jax.Array
    mie_scale_height_m: jax.Array
    aerosol_density: jax.Array
    mie_g: jax.Array
    ozone_absorption: jax.Array
    ozone_center_m: jax.Array
    ozone_half_width_m: jax.Array
    ground_albedo: jax.Array
    solar_irradiance: jax.Array
    sun_angular_radius_rad: jax.Array
    mie_phase_function: str = eqx.field(static=True)

    def __init__(
        self,
        *,
        wavelengths_nm,
        rayleigh_scattering,
        mie_scattering,
        mie_extinction,
        bottom_radius_m=6_360_000.0,
        top_radius_m=6_420_000.0,
        rayleigh_scale_height_m=8_000.0,
        rayleigh_density=1.0,
        mie_scale_height_m=1_200.0,
        aerosol_density=1.0,
        mie_g=0.8,
        ozone_absorption=0.0,
        ozone_center_m=25_000.0,
        ozone_half_width_m=15_000.0,
        ground_albedo=0.1,
        solar_irradiance=None,
        sun_angular_radius_rad=0.004675,
        mie_phase_function: str = "henyey_greenstein",
    ):
        self.wavelengths_nm = _float_array(wavelengths_nm)
        if self.wavelengths_nm.ndim != 1 or self.wavelengths_nm.shape[0] == 0:
            raise ValueError(
                f"wavelengths_nm must be a non-empty 1-D array, got shape {self.wavelengths_nm.shape}"
            )
        n = self.wavelengths_nm.shape[0]

        def spectral(name, value):
            value = _float_array(value)
            if value.ndim > 1 or (value.ndim == 1 and value.shape[0] not in (1, n)):
                raise ValueError(
                    f"{name} must be a scalar or have one value per wavelength ({n}), got shape {value.shape}"
                )
            return jnp.broadcast_to(value, (n,))

        def scalar(name, value):
            value = _float_array(value)
            if value.ndim != 0:
                raise ValueError(f"{name} must be a scalar, got shape {value.shape}")
            return value

        self.bottom_radius_m = scalar("bottom_radius_m", bottom_radius_m)
        self.top_radius_m = scalar("top_radius_m", top_radius_m)
        self.rayleigh_scattering = spectral("rayleigh_scattering", rayleigh_scattering)
        self.rayleigh_scale_height_m = scalar("rayleigh_scale_height_m", rayleigh_scale_height_m)
        self.rayleigh_density = scalar("rayleigh_density", rayleigh_density)
        self.mie_scattering = spectral("mie_scattering", mie_scattering)
        self.mie_extinction = spectral("mie_extinction", mie_extinction)
        self.mie_scale_height_m = scalar("mie_scale_height_m", mie_scale_height_m)
        self.aerosol_density = scalar("aerosol_density", aerosol_density)
        self.mie_g = scalar("mie_g", mie_g)
        self.ozone_absorption = spectral("ozone_absorption", ozone_absorption)
        self.ozone_center_m = scalar("ozone_center_m", ozone_center_m)
        self.ozone_half_width_m = scalar("ozone_half_width_m", ozone_half_width_m)
        self.ground_albedo = spectral("ground_albedo", ground_albedo)
        if solar_irradiance is None:
            if not is_concrete(wavelengths_nm):
                raise ValueError("solar_irradiance must be given when wavelengths_nm is traced")
            solar_irradiance = solar_irradiance_for(np.asarray(wavelengths_nm))
        self.solar_irradiance = spectral("solar_irradiance", solar_irradiance)
        self.sun_angular_radius_rad = scalar("sun_angular_radius_rad", sun_angular_radius_rad)
        if mie_phase_function not in MIE_PHASE_FUNCTIONS:
            raise ValueError(
                f"mie_phase_function must be one of {MIE_PHASE_FUNCTIONS}, got {mie_phase_function!r}"
            )
        self.mie_phase_function = mie_phase_function
        self._check_values()

    def _check_values(self):
        """Refuse physically invalid values (only where the values are known, outside jit)."""
        if is_concrete(self):
            enforce(ATMOSPHERE_RULES, self)

    @property
    def num_wavelengths(self) -> int:
        return self.wavelengths_nm.shape[0]

    @property
    def top_altitude_m(self):
        """Thickness of the atmosphere [m]."""
        return self.top_radius_m - self.bottom_radius_m

    @classmethod
    def earth(
        cls,
        wavelengths_nm=RGB_WAVELENGTHS_NM,
        *,
        aerosol_density=1.0,
        angstrom_exponent=0.0,
        ozone_du=0.0,
        **overrides,
    ) -> "Atmosphere":
        """Earth's clear sky at any wavelengths [nm] (DESIGN defaults, after Bruneton 2017).

        Rayleigh ``1.24062e-6 / lambda_um^4`` /m at sea level (5.802, 13.558, 33.1 e-6 /m at 680,
        550, 440 nm), scale height 8 km; aerosol extinction ``4.44e-6 (lambda / 550 nm)^-alpha``
        /m with single-scattering albedo 0.9, scale height 1.2 km, Henyey-Greenstein g = 0.8;
        ground albedo 0.1; planet 6360 km, top 6420 km. ``overrides`` sets any field.

        Ozone: ``ozone_du`` Dobson units in the tent profile between 10 and 40 km (peak at 25 km),
        with the 233 K cross section (:mod:`skyjax._ozone`; wavelengths 360-840 nm). The default
        is 0 (no ozone), so that the default sky stays the one validated against DISORT and Monte
        Carlo, and any wavelength works; Earth's real column is about 300 DU
        (``skyjax.STANDARD_OZONE_COLUMN_DU``), which matters near and after sunset (ozone keeps
        the twilight zenith blue) and barely in daylight (a few per cent in the orange).
        """
        wl = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
        rayleigh = _RAYLEIGH_K / (wl / 1000.0) ** 4
        extinction = _MIE_EXTINCTION * (wl / 550.0) ** (-float(angstrom_exponent))
        params = dict(
            wavelengths_nm=wl,
            rayleigh_scattering=rayleigh,
            mie_scattering=_MIE_SINGLE_SCATTERING_ALBEDO * extinction,
            mie_extinction=extinction,
            aerosol_density=aerosol_density,
        )
        params.update(overrides)
        atmosphere = cls(**params)
        if is_concrete(ozone_du) and np.ndim(ozone_du) == 0 and float(ozone_du) == 0.0:
            return atmosphere
        if "ozone_absorption" in overrides:
            raise ValueError("give either ozone_du [DU] or ozone_absorption [1/m], not both")
        return with_ozone_column(atmosphere, ozone_du)

    @classmethod
    def hazy(cls, wavelengths_nm=RGB_WAVELENGTHS_NM, **overrides) -> "Atmosphere":
        """A hazy Earth sky: 8 times the default aerosol, a deeper (2 km) aerosol layer, g = 0.75."""
        params = dict(aerosol_density=8.0, mie_scale_height_m=2_000.0, mie_g=0.75)
        params.update(overrides)
        return cls.earth(wavelengths_nm, **params)

    def to_dict(self) -> dict:
        """The parameters as plain Python numbers and lists (for file headers and manifests)."""
        out = {}
        for name in ARRAY_FIELDS:
            value = np.asarray(getattr(self, name))
            out[name] = value.tolist() if value.ndim else float(value)
        out["mie_phase_function"] = self.mie_phase_function
        return out

    @classmethod
    def from_dict(cls, params: dict) -> "Atmosphere":
        """Inverse of :meth:`to_dict`."""
        return cls(**params)


ARRAY_FIELDS = (
    "wavelengths_nm", "bottom_radius_m", "top_radius_m", "rayleigh_scattering",
    "rayleigh_scale_height_m", "rayleigh_density", "mie_scattering", "mie_extinction",
    "mie_scale_height_m", "aerosol_density", "mie_g", "ozone_absorption", "ozone_center_m",
    "ozone_half_width_m", "ground_albedo", "solar_irradiance", "sun_angular_radius_rad",
)


def solar_irradiance_for(wavelengths_nm) -> np.ndarray:
    """ASTM G-173 solar irradiance at the wavelengths, or 1 W m^-2 nm^-1 outside 360-830 nm."""
    wl = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
    if np.all((wl >= 360.0) & (wl <= 830.0)):
        return solar_irradiance(wl)
    return np.ones_like(wl)



def _positive(v):
    return jnp.isfinite(v) & (v > 0)


def _non_negative(v):
    return jnp.isfinite(v) & (v >= 0)


# Every value rule of an Atmosphere, once: applied at construction (values known) and by
# checked() on the values a jitted computation receives.
ATMOSPHERE_RULES = (
    Rule("wavelengths_nm", lambda a: _positive(a.wavelengths_nm), "positive [nm]"),
    Rule("bottom_radius_m", lambda a: _positive(a.bottom_radius_m), "positive [m]"),
    Rule("top_radius_m", lambda a: jnp.isfinite(a.top_radius_m) & (a.top_radius_m > a.bottom_radius_m),
         "finite and greater than bottom_radius_m [m]"),
    *(Rule(name, lambda a, name=name: _non_negative(getattr(a, name)), f"finite and >= 0{unit}")
      for name, unit in (("rayleigh_scattering", " [1/m]"), ("mie_scattering", " [1/m]"), ("ozone_absorption", " [1/m]"),
                         ("rayleigh_density", ""), ("aerosol_density", ""), ("solar_irradiance", " [W m^-2 nm^-1]"))),
    Rule("mie_extinction", lambda a: jnp.isfinite(a.mie_extinction) & (a.mie_extinction >= a.mie_scattering * (1 - 1e-6)),
         "finite and >= mie_scattering [1/m]"),
    *(Rule(name, lambda a, name=name: _positive(getattr(a, name)), "positive [m]")
      for name in ("rayleigh_scale_height_m", "mie_scale_height_m", "ozone_half_width_m")),
    Rule("ozone_center_m", lambda a: jnp.isfinite(a.ozone_center_m), "finite [m]"),
    Rule("mie_g", lambda a: (a.mie_g > -1) & (a.mie_g < 1), "in the open interval (-1, 1)"),
    Rule("ground_albedo", lambda a: (a.ground_albedo >= 0) & (a.ground_albedo <= 1), "in [0, 1]"),
    Rule("sun_angular_radius_rad", lambda a: (a.sun_angular_radius_rad > 0) & (a.sun_angular_radius_rad < 0.5),
         "in (0, 0.5) [rad]"),
)


def checked(atmosphere: Atmosphere) -> Atmosphere:
    """The atmosphere after :data:`ATMOSPHERE_RULES`: a ``ValueError`` when its values are known,
    runtime checks (``eqx.error_if``) when they are traced (values swapped in with
    ``eqx.tree_at`` bypass the constructor, and a fit may step out of range).
    Set ``EQX_ON_ERROR=nan`` to get NaNs instead of an error.
    """
    return enforce(ATMOSPHERE_RULES, atmosphere)


def canonical_atmosphere(atmosphere: Atmosphere) -> Atmosphere:
    """The atmosphere with every leaf a strongly typed array of the floating dtype.

    A leaf replaced by ``jnp.asarray(2.0)`` is weakly typed; without this a jitted function would
    compile again for it.
    """
    dtype = jnp.result_type(float)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), atmosphere)

# ---------------------------------------------------------------------------------------------
# Density profiles and extinction, shared by every table and map.


def exponential_log_density(altitude_m, scale_height_m):
    """``log rho = -h / H`` for an exponential profile (used by the log-linear quadrature)."""
    return -altitude_m / scale_height_m


def ozone_density(atmosphere: Atmosphere, altitude_m):
    """Relative ozone density ``max(0, 1 - |h - c| / w)`` [-] (1 at the peak)."""
    distance = jnp.abs(altitude_m - atmosphere.ozone_center_m)
    return jnp.maximum(0.0, 1.0 - distance / atmosphere.ozone_half_width_m)


SPECIES = ("rayleigh", "aerosol", "ozone")
SCATTERERS = ("rayleigh", "aerosol")


def extinction_per_species(atmosphere: Atmosphere, species=SPECIES):
    """Extinction coefficients at unit relative density, ``[len(species), L]`` [1/m], for the
    static ``species`` (a subset of ("rayleigh", "aerosol", "ozone"), in that order; by default
    all three; ``SkyConfig.species`` leaves out the effects a configuration drops).

    Tables store the column density of each species (the integral of its relative density along a
    path, in metres); the optical depth is ``column @ extinction_per_species`` [-].
    """
    rows = {
        "rayleigh": lambda: atmosphere.rayleigh_scattering * atmosphere.rayleigh_density,
        "aerosol": lambda: atmosphere.mie_extinction * atmosphere.aerosol_density,
        "ozone": lambda: atmosphere.ozone_absorption,
    }
    return jnp.stack([rows[s]() for s in species])


def scattering_per_species(atmosphere: Atmosphere, species=SPECIES):
    """Scattering coefficients at unit relative density, ``[n, L]`` [1/m], of the scatterers
    among ``species`` (Rayleigh, aerosol; ozone does not scatter)."""
    rows = {
        "rayleigh": lambda: atmosphere.rayleigh_scattering * atmosphere.rayleigh_density,
        "aerosol": lambda: atmosphere.mie_scattering * atmosphere.aerosol_density,
    }
    return jnp.stack([rows[s]() for s in species if s in rows])


def scale_heights(atmosphere: Atmosphere, species=SPECIES):
    """Scale heights ``[n]`` [m] of the exponential species (the scatterers) among ``species``."""
    heights = {"rayleigh": atmosphere.rayleigh_scale_height_m, "aerosol": atmosphere.mie_scale_height_m}
    return jnp.stack([heights[s] for s in species if s in heights])
