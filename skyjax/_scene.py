"""Scenes, and the effects they call for.

A :class:`Scene` says what is looked at (sun elevations, viewer altitude, aerosol amounts,
wavelengths, kind of output); :func:`choose_config` keeps every effect of ``SkyConfig.effects``
the scene needs and drops those whose estimated contribution is below a relative tolerance, so
the compiled program computes only what matters. :func:`explain_choice` gives each decision with
its estimate. The estimates are simple bounds, each stated with its physics below; the scene's
aerosol and ozone are in the units of :meth:`skyjax.Atmosphere.earth` (aerosol density multiplier
of its default aerosol, ozone column in Dobson units).

Rules (``tol`` the relative tolerance, ``e_min`` the lowest sun elevation):

- ``rayleigh``: always kept (air is the sky).
- ``mie``: kept unless ``d_max b_M < tol``, with ``b_M = max_lambda [tau_M P_M(0) / (tau_R P_R(0))
  + tau_M (m_sun + 1)]``: the aerosol's single scattering relative to the molecules' at the worst
  (forward) angle in the optically thin limit (vertical optical depths ``tau``: aerosol
  ``4.44e-6 /m x 1200 m`` per unit density, Rayleigh ``beta_R 8000 m``; Henyey-Greenstein g = 0.8
  peaks ~30 times Rayleigh's phase), plus the aerosol's extinction of the sun's and the view's
  paths. In practice any aerosol above ~1e-3 of Earth's keeps Mie; none drops it.
- ``ozone``: kept unless the column is 0 or ``tau_O3(lambda) (m_sun(e_min) + 1) < tol`` at every
  wavelength, ``tau_O3 = sigma(lambda) column`` (Chappuis band cross sections) and ``m_sun`` the
  air mass of a spherical shell at 25 km (the ozone peak); the "+1" is the view path, which crosses
  the layer at most once for the light scattered above it (light scattered below the layer meets
  ozone only on the sun's path). Kept whenever the sun can be below the horizon (twilight, where
  ozone sets the zenith's colour).
- ``shadow``: dropped when the sun is above the horizon of every point the view rays and tables
  reach: a ray from a viewer at radius ``r`` reaches points up to a central angle
  ``acos(R / r) + acos(R / r_top)`` away (7.9 degrees from the ground on Earth), where the sun is
  that much lower; with the sun's radius (0.27 deg) and a 0.5 degree margin,
  ``e_min > acos(R / r) + acos(R / r_top) + 0.77 deg`` gives a visible fraction of exactly 1 at
  every sample of single scattering. The multiple-scattering tables reach further, yet measured
  (isotropic table, 16 sun nodes) the shadow changes the sky by < 1e-6 relative with the sun at
  10 degrees and 4e-3 at 2 degrees (docs/effects.md).
- ``multiple`` (and its orders): each order adds about ``r`` times the previous one,
  ``r = 1 - exp(-4 tau_s(lambda_min)) + 1.5 a_max`` (``tau_s`` the vertical scattering optical
  depth with the largest aerosol, ``a_max`` the largest ground albedo). The factors 4 and 1.5 are
  calibrated to bound the fraction of multiple scattering measured with the isotropic treatment
  (``1 - single / total``, 440-800 nm, albedo 0 and 0.3, sun 10-45 degrees: e.g. at most 0.10 at
  800 nm over a black ground, where ``tau_s = 0.029`` gives r = 0.11); with the sun below
  10 degrees (where single scattering is extinguished and multiple scattering dominates) multiple
  scattering is always kept. The orders beyond ``n`` then contribute about ``r^n`` of the total:
  exact orders ``N`` become the smallest ``n <= N`` with ``r^n < tol`` (``n = 1``: single
  scattering), and the isotropic treatment is dropped when ``r < tol``. The viewer's altitude does
  not enter (conservative from above, where less air scatters).
- ``ground``: kept while some multiple-scattering treatment is and the largest albedo is > 0 (the
  ground only reflects into the sky through orders >= 2; single scattering has a black ground).
- ``sun_disk``, ``limb_darkening``: kept for images and aerial perspective with the sun in view;
  dropped otherwise (irradiance takes the direct beam from :func:`skyjax.sun_transmittance`).
- ``aerial_perspective``: kept only for ``output="aerial_perspective"``; the method is then one
  :func:`skyjax.aerial_perspective` computes: a base method it refuses (``DiscreteOrdinates``, the
  default's, or ``ExactOrders``) becomes ``IsotropicMultiple()`` while multiple scattering is kept.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._atmosphere import RGB_WAVELENGTHS_NM
from ._config import EFFECTS, SkyConfig
from ._methods import IsotropicMultiple
from ._ozone import DOBSON_UNIT_PER_M2, OZONE_CROSS_SECTION_RANGE_NM, STANDARD_OZONE_COLUMN_DU, ozone_cross_section

OUTPUTS = ("sky_image", "irradiance", "aerial_perspective")

# Earth's defaults (Atmosphere.earth): planet and top radii [m], vertical optical depths.
_BOTTOM_RADIUS_M = 6_360_000.0
_TOP_RADIUS_M = 6_420_000.0
_RAYLEIGH_K = 1.24062e-6  # beta_R = K / lambda_um^4 [1/m]
_RAYLEIGH_SCALE_HEIGHT_M = 8_000.0
_AEROSOL_TAU = 4.44e-6 * 1_200.0  # vertical aerosol extinction optical depth at unit density [-]
_AEROSOL_SSA = 0.9
_AEROSOL_SCALE_HEIGHT_M = 1_200.0  # the air mass of a shell at this height bounds the aerosol path
_MIE_G = 0.8
_OZONE_PEAK_M = 25_000.0
_SUN_RADIUS_DEG = math.degrees(0.004675)
_SHADOW_MARGIN_DEG = 0.5
_MULTIPLE_TAU_FACTOR = 4.0  # calibrated: see the module docstring
_MULTIPLE_ALBEDO_FACTOR = 1.5
_MULTIPLE_LOW_SUN_DEG = 10.0


@dataclasses.dataclass(frozen=True)
class Scene:
    """What a sky computation is for.

    Attributes:
        sun_elevation_deg_range: lowest and highest sun elevation at the viewer [deg], in [-90, 90].
        viewer_altitude_m: viewer altitude above the ground [m], >= 0 (orbit included).
        aerosol_density_range: lowest and highest aerosol density, as multiples of
            :meth:`skyjax.Atmosphere.earth`'s default aerosol [-], >= 0.
        wavelengths_nm: the wavelengths computed [nm], > 0.
        output: ``"sky_image"``, ``"irradiance"`` or ``"aerial_perspective"``.
        sun_in_view: whether the sun's disk is in the image.
        ozone_column_du: largest ozone column [DU], >= 0 (Earth: about 300).
        ground_albedo_max: largest ground albedo [-], in [0, 1].
    """

    sun_elevation_deg_range: tuple[float, float] = (-10.0, 90.0)
    viewer_altitude_m: float = 10.0
    aerosol_density_range: tuple[float, float] = (0.0, 1.0)
    wavelengths_nm: tuple[float, ...] = RGB_WAVELENGTHS_NM
    output: str = "sky_image"
    sun_in_view: bool = True
    ozone_column_du: float = STANDARD_OZONE_COLUMN_DU
    ground_albedo_max: float = 0.3

    def __post_init__(self):
        def pair(name, low_bound, high_bound):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not all(np.isfinite(value)) or not (low_bound <= value[0] <= value[1] <= high_bound):
                raise ValueError(f"Scene.{name} must be (low, high) with {low_bound} <= low <= high <= {high_bound}, "
                                 f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)

        pair("sun_elevation_deg_range", -90.0, 90.0)
        pair("aerosol_density_range", 0.0, math.inf)
        wavelengths = tuple(float(v) for v in np.atleast_1d(self.wavelengths_nm))
        if not wavelengths or not all(np.isfinite(wavelengths)) or min(wavelengths) <= 0:
            raise ValueError(f"Scene.wavelengths_nm must be positive wavelengths [nm], got {self.wavelengths_nm!r}")
        object.__setattr__(self, "wavelengths_nm", wavelengths)
        if not np.isfinite(self.viewer_altitude_m) or self.viewer_altitude_m < 0:
            raise ValueError(f"Scene.viewer_altitude_m must be finite and >= 0 [m], got {self.viewer_altitude_m!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"Scene.output must be one of {OUTPUTS}, got {self.output!r}")
        if not isinstance(self.sun_in_view, bool):
            raise ValueError(f"Scene.sun_in_view must be True or False, got {self.sun_in_view!r}")
        if not np.isfinite(self.ozone_column_du) or self.ozone_column_du < 0:
            raise ValueError(f"Scene.ozone_column_du must be finite and >= 0 [DU], got {self.ozone_column_du!r}")
        if not (0.0 <= self.ground_albedo_max <= 1.0):
            raise ValueError(f"Scene.ground_albedo_max must be in [0, 1], got {self.ground_albedo_max!r}")


def rayleigh_optical_depth(wavelengths_nm) -> np.ndarray:
    """Vertical Rayleigh optical depth of Earth's default air ``[L]`` [-]."""
    wl = np.asarray(wavelengths_nm, dtype=float)
    return _RAYLEIGH_K / (wl / 1000.0) ** 4 * _RAYLEIGH_SCALE_HEIGHT_M


def shell_air_mass(elevation_deg, shell_altitude_m) -> float:
    """Path length through a thin shell at ``shell_altitude_m`` relative to the vertical one, for
    a ray leaving the ground at elevation ``e`` (>= 0): ``1 / sqrt(1 - (R cos e / (R + h))^2)``."""
    c = _BOTTOM_RADIUS_M * math.cos(math.radians(max(elevation_deg, 0.0))) / (_BOTTOM_RADIUS_M + shell_altitude_m)
    return 1.0 / math.sqrt(1.0 - c * c)


def shadow_free_elevation_deg(viewer_altitude_m) -> float:
    """Lowest sun elevation at the viewer [deg] above which every point of the atmosphere a view
    ray reaches sees the whole sun: ``acos(R / r) + acos(R / r_top)`` + sun radius + margin."""
    r = _BOTTOM_RADIUS_M + viewer_altitude_m
    reach = math.acos(_BOTTOM_RADIUS_M / r) + math.acos(_BOTTOM_RADIUS_M / _TOP_RADIUS_M)
    return math.degrees(reach) + _SUN_RADIUS_DEG + _SHADOW_MARGIN_DEG


def _henyey_greenstein_forward(g):
    return (1.0 - g * g) / (4.0 * math.pi * (1.0 - g) ** 3)


def aerosol_contribution(scene: Scene) -> float:
    """Estimated largest relative change of the sky from the scene's aerosol [-] (module docstring)."""
    tau_r = rayleigh_optical_depth(scene.wavelengths_nm)
    d = scene.aerosol_density_range[1]
    phase_ratio = _AEROSOL_SSA * _henyey_greenstein_forward(_MIE_G) / (2.0 * 3.0 / (16.0 * math.pi))
    m_sun = shell_air_mass(scene.sun_elevation_deg_range[0], _AEROSOL_SCALE_HEIGHT_M)
    return float(np.max(d * _AEROSOL_TAU * (phase_ratio / tau_r + m_sun + 1.0)))


def ozone_contribution(scene: Scene) -> float:
    """Estimated largest relative change of the sky from the scene's ozone [-] (inf: unknown or
    twilight, where it is kept)."""
    if scene.ozone_column_du == 0.0:
        return 0.0
    low, high = OZONE_CROSS_SECTION_RANGE_NM
    if scene.sun_elevation_deg_range[0] < 0.0 or min(scene.wavelengths_nm) < low or max(scene.wavelengths_nm) > high:
        return math.inf
    sigma = np.asarray(ozone_cross_section(np.asarray(scene.wavelengths_nm)))
    tau = sigma * scene.ozone_column_du * DOBSON_UNIT_PER_M2
    m_sun = shell_air_mass(scene.sun_elevation_deg_range[0], _OZONE_PEAK_M)
    return float(np.max(tau * (m_sun + 1.0)))


def order_ratio(scene: Scene) -> float:
    """Estimated ratio ``r`` of each scattering order to the previous one [-] (module docstring;
    inf with the sun below 10 degrees, where multiple scattering is always kept)."""
    if scene.sun_elevation_deg_range[0] < _MULTIPLE_LOW_SUN_DEG:
        return math.inf
    wl = min(scene.wavelengths_nm)
    tau_s = rayleigh_optical_depth(wl) + scene.aerosol_density_range[1] * _AEROSOL_TAU * _AEROSOL_SSA
    return float(1.0 - math.exp(-_MULTIPLE_TAU_FACTOR * tau_s) + _MULTIPLE_ALBEDO_FACTOR * scene.ground_albedo_max)


def explain_choice(scene: Scene, tolerance: float = 0.01, base: SkyConfig = SkyConfig()) -> dict:
    """Each effect of ``EFFECTS`` -> ``(kept, reason)`` for ``scene`` at relative ``tolerance``,
    plus ``"orders"`` -> the orders kept and ``"method"`` -> the scattering method chosen (see
    :func:`choose_config`)."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a skyjax.Scene, got {type(scene).__name__}")
    if not isinstance(base, SkyConfig):
        raise TypeError(f"base must be a skyjax.SkyConfig, got {type(base).__name__}")
    if not (isinstance(tolerance, (int, float)) and 0.0 < tolerance < 1.0):
        raise ValueError(f"tolerance must be a relative tolerance in (0, 1), got {tolerance!r}")
    out = {"rayleigh": (True, "air is the sky")}

    b = aerosol_contribution(scene)
    out["mie"] = (b >= tolerance, f"aerosol estimate {b:.3g} vs tolerance {tolerance}")
    b = ozone_contribution(scene)
    out["ozone"] = (b >= tolerance, "twilight or wavelengths outside the cross sections" if b == math.inf
                    else f"ozone estimate {b:.3g} vs tolerance {tolerance}")
    e_free = shadow_free_elevation_deg(scene.viewer_altitude_m)
    out["shadow"] = (scene.sun_elevation_deg_range[0] <= e_free,
                     f"lowest sun {scene.sun_elevation_deg_range[0]} deg vs shadow-free above {e_free:.2f} deg")

    r = order_ratio(scene)
    highest = base.scattering.highest_order
    if highest == 1:
        orders, why = 1, "single scattering in the base configuration"
    elif highest is not None:
        orders = highest
        while orders > 1 and r ** (orders - 1) < tolerance:
            orders -= 1
        why = f"order ratio estimate {r:.3g}: orders beyond {orders} add about {r ** orders:.3g}"
    else:
        orders = 1 if r < tolerance else 2
        why = f"order ratio estimate {r:.3g} vs tolerance {tolerance}"
    out["multiple"] = (orders >= 2, why)
    out["orders"] = orders
    out["ground"] = (orders >= 2 and scene.ground_albedo_max > 0.0,
                     f"albedo up to {scene.ground_albedo_max}, reflected into the sky only by orders >= 2")
    disk = scene.sun_in_view and scene.output != "irradiance"
    out["sun_disk"] = (disk, f"output {scene.output!r}, sun in view: {scene.sun_in_view}")
    out["limb_darkening"] = out["sun_disk"]
    out["aerial_perspective"] = (scene.output == "aerial_perspective", f"output {scene.output!r}")
    method = base.scattering.truncated(orders)
    if out["aerial_perspective"][0] and method.supports_aerial_perspective() is not None:
        method = IsotropicMultiple()
        out["multiple"] = (out["multiple"][0], f"{out['multiple'][1]}; IsotropicMultiple() in place of "
                           f"{type(base.scattering).__name__}, which aerial_perspective does not compute")
    out["method"] = method
    return out


def choose_config(scene: Scene, tolerance: float = 0.01, base: SkyConfig = SkyConfig()) -> SkyConfig:
    """``base`` with only the effects ``scene`` calls for at relative ``tolerance`` (module
    docstring; :func:`explain_choice` gives the reasons). Effects already off in ``base`` stay off;
    exact orders may be lowered, and a multiple-scattering treatment dropped. The default ``base``
    is ``SkyConfig()`` (discrete ordinates: every order), whose method stays while the scene needs
    multiple scattering."""
    choice = explain_choice(scene, tolerance, base)
    effects = frozenset(e for e in EFFECTS if choice[e][0] and e in base.effects)
    return base.replace(effects=effects, scattering=choice["method"])
