"""skyjax: physically based clear skies in JAX, differentiable end to end.

Rayleigh and aerosol (Mie) scattering in a spherical exponential atmosphere, computed with
sampling shells and tabulated maps (Sato-style shell accumulation) as jit-compiled pure
functions. The scattering method is an object in the configuration:
``SkyConfig(scattering=SingleScattering() | IsotropicMultiple() | ExactOrders(orders=N))``.

Modules, from the bottom up (each imports only modules below it):
``_safe``, ``_checks`` (validation rules), ``_phase``, ``_colour``, ``_ozone``, ``_limb``,
``_solar``, ``_quadrature`` (direction sets) -> ``_atmosphere`` (parameters, density profiles),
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

from importlib.metadata import PackageNotFoundError, version

from ._aerial import (
    AerialPerspective as AerialPerspective,
    aerial_perspective as aerial_perspective,
    haze_image as haze_image,
)
from ._atmosphere import Atmosphere as Atmosphere
from ._batch import (
    render_batch as render_batch,
    sky_map_batch as sky_map_batch,
    stack_atmospheres as stack_atmospheres,
)
from ._camera import PinholeCamera as PinholeCamera
from ._colour import (
    linear_srgb_from_spectrum as linear_srgb_from_spectrum,
    linear_srgb_from_xyz as linear_srgb_from_xyz,
    luminance as luminance,
    solar_irradiance as solar_irradiance,
    spectrum_to_linear_srgb_matrix as spectrum_to_linear_srgb_matrix,
    spectrum_to_xyz_matrix as spectrum_to_xyz_matrix,
    xyz_from_spectrum as xyz_from_spectrum,
)
from ._config import EFFECTS as EFFECTS, PRESETS as PRESETS, SkyConfig as SkyConfig
from ._fit import (
    FIT_PARAMETERS as FIT_PARAMETERS,
    FitError as FitError,
    FitResult as FitResult,
    FitWarning as FitWarning,
    camera_directions as camera_directions,
    fit as fit,
)
from ._geometry import (
    azimuth_elevation as azimuth_elevation,
    direction as direction,
    sun_direction as sun_direction,
)
from ._methods import (
    ExactOrders as ExactOrders,
    IsotropicMultiple as IsotropicMultiple,
    ScatteringMethod as ScatteringMethod,
    SingleScattering as SingleScattering,
)
from ._ozone import (
    DOBSON_UNIT_PER_M2 as DOBSON_UNIT_PER_M2,
    STANDARD_OZONE_COLUMN_DU as STANDARD_OZONE_COLUMN_DU,
    ozone_column_du as ozone_column_du,
    ozone_cross_section as ozone_cross_section,
    with_ozone_column as with_ozone_column,
)
from ._phase import (
    cornette_shanks_phase as cornette_shanks_phase,
    henyey_greenstein_phase as henyey_greenstein_phase,
    rayleigh_phase as rayleigh_phase,
)
from ._plan import (
    Option as Option,
    Plan as Plan,
    candidate_config as candidate_config,
    describe_plan as describe_plan,
    plan as plan,
    planner_candidates as planner_candidates,
    predicted_error as predicted_error,
    predicted_time as predicted_time,
)
from ._scene import Scene as Scene, choose_config as choose_config, explain_choice as explain_choice
from ._gather import ScatteringMaps as ScatteringMaps
from ._solar import solar_position as solar_position
from ._sky import (
    SkyMap as SkyMap,
    SkyTables as SkyTables,
    radiance as radiance,
    radiance_from_tables as radiance_from_tables,
    sample_sky_map as sample_sky_map,
    scattering_maps as scattering_maps,
    sky_map as sky_map,
    sky_map_from_tables as sky_map_from_tables,
    sky_tables as sky_tables,
    sun_transmittance as sun_transmittance,
)
from ._image import (
    SkyImage as SkyImage,
    equirectangular_directions as equirectangular_directions,
    fisheye_directions as fisheye_directions,
    render_image as render_image,
    sun_disk_radiance as sun_disk_radiance,
)
from ._io import (
    preview_from_spectrum as preview_from_spectrum,
    read_exr as read_exr,
    read_png as read_png,
    tonemap as tonemap,
    write_exr as write_exr,
    write_png as write_png,
)
from ._transmittance import TransmittanceTable as TransmittanceTable, transmittance_table as transmittance_table

try:
    __version__ = version("skyjax")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
