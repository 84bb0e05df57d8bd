"""skyjax: physically based clear skies in JAX, differentiable end to end.

Rayleigh and aerosol (Mie) scattering in a spherical exponential atmosphere, computed with
sampling shells and tabulated maps (Sato-style shell accumulation) as jit-compiled pure
functions. The scattering method is an object in the configuration:
``SkyConfig(scattering=SingleScattering() | IsotropicMultiple() | ExactOrders(orders=N))``.

Modules, from the bottom up (each imports only modules below it):
``_safe``, ``_checks`` (validation rules), ``_phase``, ``_colour``, ``_ozone``, ``_limb``,
``_solar``, ``_rayleigh`` (air after Bodhaine et al. 1999), ``_quadrature`` (direction sets) ->
``_atmosphere`` (parameters, density profiles),
``_geometry`` (directions, map grid) -> ``_rays`` (shells, sample points, columns) ->
``_transmittance`` (table) -> ``_integrator`` (sunlit segment integrals) -> ``_direction_table``,
``_inscatter`` (the n_omega sum) -> ``_isotropic``, ``_order_tables`` (tables) -> ``_methods``
-> ``_gather`` (shell accumulation), ``_config`` -> ``_sky`` (entry points) -> ``_image``,
``_aerial`` -> ``_batch``, ``_fit``, ``_scene`` -> ``_plan`` -> ``_camera``, ``_io``, ``_cli``.

Conventions: lengths in metres, coefficients in 1/m, wavelengths in nm, angles in radians
(degrees only in helpers named ``*_deg`` and at the command line). Frame at the viewer: ENU
(x east, y north, z up); azimuth clockwise from north. Radiance is diffuse (the direct solar beam
is kept apart) and, by default, relative: 1/sr per unit extraterrestrial solar irradiance.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

# The public names and the module that defines each. They are imported on first use (PEP 562), so
# that `import skyjax` and the command line's `--help` start without loading JAX.
_PUBLIC = {
    "enable_compilation_cache": "_cache",
    "compiler_options": "_xla",
    "aerial_perspective": "_aerial",
    "AerialPerspective": "_aerial",
    "haze_image": "_aerial",
    "Atmosphere": "_atmosphere",
    "AccuracyWarning": "_checks",
    "twilight_flag": "_checks",
    "VALIDATED_SUN_ELEVATION_DEG": "_checks",
    "aerosol_angstrom_exponent": "_atmosphere",
    "aerosol_optical_depth": "_atmosphere",
    "aerosol_optical_depth_at": "_atmosphere",
    "aerosol_single_scattering_albedo": "_atmosphere",
    "vertical_optical_depth": "_atmosphere",
    "with_aerosol": "_atmosphere",
    "render_batch": "_batch",
    "sky_map_batch": "_batch",
    "stack_atmospheres": "_batch",
    "PinholeCamera": "_camera",
    "linear_srgb_from_spectrum": "_colour",
    "linear_srgb_from_xyz": "_colour",
    "luminance": "_colour",
    "solar_irradiance": "_colour",
    "spectrum_to_linear_srgb_matrix": "_colour",
    "spectrum_to_xyz_matrix": "_colour",
    "xyz_from_spectrum": "_colour",
    "EFFECTS": "_config",
    "PRESETS": "_config",
    "SkyConfig": "_config",
    "camera_directions": "_fit",
    "fit": "_fit",
    "FIT_PARAMETERS": "_fit",
    "FitError": "_fit",
    "FitResult": "_fit",
    "FitWarning": "_fit",
    "ScatteringMaps": "_gather",
    "azimuth_elevation": "_geometry",
    "direction": "_geometry",
    "sun_direction": "_geometry",
    "equirectangular_directions": "_image",
    "fisheye_directions": "_image",
    "render_image": "_image",
    "SkyImage": "_image",
    "sun_disk_radiance": "_image",
    "EMISSIVE_UNITS": "_io",
    "preview_from_spectrum": "_io",
    "read_exr": "_io",
    "read_png": "_io",
    "tonemap": "_io",
    "write_exr": "_io",
    "write_png": "_io",
    "ExactOrders": "_methods",
    "DiscreteOrdinates": "_methods",
    "IsotropicMultiple": "_methods",
    "ScatteringMethod": "_methods",
    "SingleScattering": "_methods",
    "DOBSON_UNIT_PER_M2": "_ozone",
    "ozone_column_du": "_ozone",
    "ozone_cross_section": "_ozone",
    "STANDARD_OZONE_COLUMN_DU": "_ozone",
    "with_ozone_column": "_ozone",
    "cornette_shanks_phase": "_phase",
    "henyey_greenstein_phase": "_phase",
    "rayleigh_phase": "_phase",
    "two_term_henyey_greenstein_phase": "_phase",
    "depolarization_ratio": "_rayleigh",
    "king_factor": "_rayleigh",
    "rayleigh_cross_section": "_rayleigh",
    "rayleigh_optical_depth": "_rayleigh",
    "candidate_config": "_plan",
    "describe_plan": "_plan",
    "Option": "_plan",
    "Plan": "_plan",
    "plan": "_plan",
    "planner_candidates": "_plan",
    "predicted_error": "_plan",
    "predicted_time": "_plan",
    "choose_config": "_scene",
    "explain_choice": "_scene",
    "Scene": "_scene",
    "radiance": "_sky",
    "radiance_from_tables": "_sky",
    "sample_sky_map": "_sky",
    "scattering_maps": "_sky",
    "sky_map": "_sky",
    "sky_map_from_tables": "_sky",
    "sky_tables": "_sky",
    "SkyMap": "_sky",
    "SkyTables": "_sky",
    "sun_transmittance": "_sky",
    "earth_sun_distance_au": "_solar",
    "earth_sun_distance_factor": "_solar",
    "solar_position": "_solar",
    "transmittance_table": "_transmittance",
    "TransmittanceTable": "_transmittance",
}
__all__ = sorted(_PUBLIC)



def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'skyjax' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"skyjax.{module}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))


if TYPE_CHECKING:  # what static tools see: the eager imports
    from ._cache import enable_compilation_cache as enable_compilation_cache
    from ._xla import compiler_options as compiler_options
    from ._aerial import (
        aerial_perspective as aerial_perspective,
        AerialPerspective as AerialPerspective,
        haze_image as haze_image,
    )
    from ._atmosphere import (
        aerosol_angstrom_exponent as aerosol_angstrom_exponent,
        aerosol_optical_depth as aerosol_optical_depth,
        aerosol_optical_depth_at as aerosol_optical_depth_at,
        aerosol_single_scattering_albedo as aerosol_single_scattering_albedo,
        Atmosphere as Atmosphere,
        vertical_optical_depth as vertical_optical_depth,
        with_aerosol as with_aerosol,
    )
    from ._batch import (
        render_batch as render_batch,
        sky_map_batch as sky_map_batch,
        stack_atmospheres as stack_atmospheres,
    )
    from ._checks import (
        AccuracyWarning as AccuracyWarning,
        twilight_flag as twilight_flag,
        VALIDATED_SUN_ELEVATION_DEG as VALIDATED_SUN_ELEVATION_DEG,
    )
    from ._camera import (
        PinholeCamera as PinholeCamera,
    )
    from ._colour import (
        linear_srgb_from_spectrum as linear_srgb_from_spectrum,
        linear_srgb_from_xyz as linear_srgb_from_xyz,
        luminance as luminance,
        solar_irradiance as solar_irradiance,
        spectrum_to_linear_srgb_matrix as spectrum_to_linear_srgb_matrix,
        spectrum_to_xyz_matrix as spectrum_to_xyz_matrix,
        xyz_from_spectrum as xyz_from_spectrum,
    )
    from ._config import (
        EFFECTS as EFFECTS,
        PRESETS as PRESETS,
        SkyConfig as SkyConfig,
    )
    from ._fit import (
        camera_directions as camera_directions,
        fit as fit,
        FIT_PARAMETERS as FIT_PARAMETERS,
        FitError as FitError,
        FitResult as FitResult,
        FitWarning as FitWarning,
    )
    from ._gather import (
        ScatteringMaps as ScatteringMaps,
    )
    from ._geometry import (
        azimuth_elevation as azimuth_elevation,
        direction as direction,
        sun_direction as sun_direction,
    )
    from ._image import (
        equirectangular_directions as equirectangular_directions,
        fisheye_directions as fisheye_directions,
        render_image as render_image,
        SkyImage as SkyImage,
        sun_disk_radiance as sun_disk_radiance,
    )
    from ._io import (
        EMISSIVE_UNITS as EMISSIVE_UNITS,
        preview_from_spectrum as preview_from_spectrum,
        read_exr as read_exr,
        read_png as read_png,
        tonemap as tonemap,
        write_exr as write_exr,
        write_png as write_png,
    )
    from ._methods import (
        ExactOrders as ExactOrders,
        DiscreteOrdinates as DiscreteOrdinates,
        IsotropicMultiple as IsotropicMultiple,
        ScatteringMethod as ScatteringMethod,
        SingleScattering as SingleScattering,
    )
    from ._ozone import (
        DOBSON_UNIT_PER_M2 as DOBSON_UNIT_PER_M2,
        ozone_column_du as ozone_column_du,
        ozone_cross_section as ozone_cross_section,
        STANDARD_OZONE_COLUMN_DU as STANDARD_OZONE_COLUMN_DU,
        with_ozone_column as with_ozone_column,
    )
    from ._phase import (
        cornette_shanks_phase as cornette_shanks_phase,
        henyey_greenstein_phase as henyey_greenstein_phase,
        rayleigh_phase as rayleigh_phase,
        two_term_henyey_greenstein_phase as two_term_henyey_greenstein_phase,
    )
    from ._rayleigh import (
        depolarization_ratio as depolarization_ratio,
        king_factor as king_factor,
        rayleigh_cross_section as rayleigh_cross_section,
        rayleigh_optical_depth as rayleigh_optical_depth,
    )
    from ._plan import (
        candidate_config as candidate_config,
        describe_plan as describe_plan,
        Option as Option,
        Plan as Plan,
        plan as plan,
        planner_candidates as planner_candidates,
        predicted_error as predicted_error,
        predicted_time as predicted_time,
    )
    from ._scene import (
        choose_config as choose_config,
        explain_choice as explain_choice,
        Scene as Scene,
    )
    from ._sky import (
        radiance as radiance,
        radiance_from_tables as radiance_from_tables,
        sample_sky_map as sample_sky_map,
        scattering_maps as scattering_maps,
        sky_map as sky_map,
        sky_map_from_tables as sky_map_from_tables,
        sky_tables as sky_tables,
        SkyMap as SkyMap,
        SkyTables as SkyTables,
        sun_transmittance as sun_transmittance,
    )
    from ._solar import (
        earth_sun_distance_au as earth_sun_distance_au,
        earth_sun_distance_factor as earth_sun_distance_factor,
        solar_position as solar_position,
    )
    from ._transmittance import (
        transmittance_table as transmittance_table,
        TransmittanceTable as TransmittanceTable,
    )

try:
    __version__ = version("skyjax")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
