"""Fitting atmospheric parameters to measured sky radiance (least squares with optimistix).

The problem. Measured values ``d[i, c]`` (sample or pixel ``i`` seen along view direction ``v_i``,
channel ``c``) are compared with the model ``k_c m_c(v_i; p)``: the diffuse sky radiance of the
atmosphere with parameters ``p``, in ``units``, projected onto the channels by a matrix ``M [L, C]``
(``m = radiance @ M``; the identity when the channels are the wavelengths), times an exposure
``k_c``. The fit minimises ``1/2 sum_i,c w_ic rho(r_ic)^2`` over ``p`` with

- ``residual="linear"``: ``r = (k m - d) / s_c``, ``s_c`` the RMS of the valid data of channel
  ``c`` (so ``r`` is a relative error and every channel counts alike);
- ``residual="log"``: ``r = log(k m) - log(d)`` (relative errors at every brightness; the model is
  floored at ``1e-6`` of the channel's mean datum so the logarithm and its derivative stay finite);
- ``huber_delta``: ``rho(r) = sign(r) sqrt(2 h(r))`` with the Huber function ``h`` (``r^2 / 2``
  inside ``|r| <= delta``, ``delta |r| - delta^2 / 2`` outside): outliers count linearly, not
  quadratically. Without it ``rho(r) = r``.

Exposure. ``exposure="none"`` takes the model as it is (calibrated data, ``units="absolute"``);
``"common"`` one unknown scale for all channels; ``"per_channel"`` one per channel (exposure times
white balance). Unknown scales are eliminated in closed form (variable projection, Golub and
Pereyra 1973): for given ``p`` the optimal ``k`` of the L2 problem (``k_c = sum w m d / sum w m^2``
for linear residuals, ``log k_c = mean_w(log d - log m)`` for log residuals), differentiated
through. With ``fit_exposure=True`` the scales are instead explicit parameters ``log k``. With a
Huber loss the closed form is that of the plain L2 problem (an approximation).

Coordinates. The solver moves dimensionless coordinates ``x`` of order one, all 0 at the start:
``p = p0 exp(x)`` for positive parameters (densities, scale heights, ``aod_550``),
``g = tanh(atanh(g0) + x/2)`` (a logit of ``(g + 1) / 2``) for the asymmetries ``mie_g``, ``mie_g2``,
``a = sigmoid(logit(a0) + x)`` for the ground albedo (one wavelength-independent value), the
single-scattering albedo and the lobe weight, ``x`` itself for the Angstrom exponent and (in
degrees) the sun angles. ``aod_550``, ``angstrom_exponent`` and ``single_scattering_albedo`` set
the aerosol through :func:`skyjax.with_aerosol` after the other fields (so the optical depth is
held while ``mie_scale_height_m`` changes the layer's shape).

Uncertainty. At the optimum, with the Jacobian ``J`` of all residuals with respect to all fitted
coordinates (the exposure's ``log k`` included, eliminated or not: at the optimum both give the
same covariance of ``p``), ``cov_x = s^2 (J^T J)^-1`` with ``s^2 = sum r^2 / (n - P)``, then
``cov_p = D cov_x D`` with ``D = dp/dx`` (the chain rule). Correlations above 0.95 in magnitude
are reported as degenerate pairs, and their members as not determined alone; the condition number
is that of ``J^T J`` scaled to a unit diagonal. The aerosol optical depth at every model wavelength
is reported with its 1-sigma, ``g cov_x g^T`` with ``g`` its gradient in ``x``: from the ground only
the aerosol column is determined (density and scale height correlate at -0.99 or closer), and the column's
uncertainty stays finite and small where the two parameters' are not.

Determined or not. A solver that stops at a minimum does not mean the data fix every parameter:
along a flat direction of the cost it stops anywhere. ``FitResult.undetermined`` names each
parameter the data do not determine, with the reason: its covariance is infinite (``J^T J``
singular), its 1-sigma uncertainty in the solver's coordinates exceeds 1 (log and logit
coordinates: not known to within a factor e; sun angles: 10 degrees), or a positive parameter
moved more than a factor 1000 from its start (a run along a flat valley, e.g. an aerosol scale
height of thousands of kilometres). Such values are not results; the table says so.

Compilation. The whole solve (the residual, the optimistix loop and the final Jacobian) is one
``eqx.filter_jit`` function of the data arrays. The sky appears in it once: each step computes the
model with its Jacobian in forward mode (``P`` tangents), and the solver's linearisation is the
product with that Jacobian (``_linearised_model``), so neither the solver's repeated applications
of it nor the final Jacobian pass through the sky again (a Kider scan's first call 49 -> 22 s, XLA
compilation 29 -> 10 s, the same fitted values to 4 digits). New data, start values or masks of
the same padded size reuse the compiled program (the valid samples are packed and padded as
:func:`skyjax.radiance` pads its views, ``skyjax._sky.padded_view_count``: to the next power of
two, at least 16, up to 512, then to a multiple of 512; every padded sample costs a traced ray,
so a scanner's 80 directions are not traced as 512). A new configuration, parameter list, loss,
solver or ``max_steps`` compiles anew.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._atmosphere import (
    Atmosphere,
    aerosol_angstrom_exponent,
    aerosol_optical_depth,
    aerosol_optical_depth_at,
    aerosol_single_scattering_albedo,
    canonical_atmosphere,
    with_aerosol,
)
from ._camera import PinholeCamera
from ._checks import checked_altitude, checked_sun, flag_twilight
from ._config import SkyConfig
from ._geometry import direction
from ._image import projection_directions
from ._safe import safe_divide
from ._sky import (SkyMap, check_solar_irradiance, check_types, counted, map_directions, padded_view_count, sample_sky_map,
                   sky_tables_pure, tables_grid_light, tables_radiance, to_units, view_shell_bound)
from ._xla import filter_jit

# Fields that move the sampling shells (skyjax._rays.shell_altitudes): fitting one keeps every
# ray's descending slots.
_SHELL_FIELDS = ("top_radius_m", "bottom_radius_m", "rayleigh_scale_height_m")

# Atmosphere fields that can be fitted, with their coordinate map.
_POSITIVE = ("aerosol_density", "mie_scale_height_m", "rayleigh_scale_height_m", "rayleigh_density", "aod_550")
_ASYMMETRIES = ("mie_g", "mie_g2")  # in (-1, 1)
_FRACTIONS = ("ground_albedo", "single_scattering_albedo", "mie_lobe_weight")  # in (0, 1)
# The aerosol in instrument terms (skyjax.with_aerosol): set together after the fields.
_AEROSOL_TERMS = ("aod_550", "angstrom_exponent", "single_scattering_albedo")
_ATMOSPHERE_PARAMETERS = (_POSITIVE + _ASYMMETRIES + ("mie_lobe_weight", "ground_albedo", "angstrom_exponent",
                                                      "single_scattering_albedo"))
_SUN_PARAMETERS = ("sun_azimuth_offset_deg", "sun_elevation_deg")
FIT_PARAMETERS = _ATMOSPHERE_PARAMETERS + _SUN_PARAMETERS
UNITS_OF = {
    "aerosol_density": "-", "mie_scale_height_m": "m", "rayleigh_scale_height_m": "m", "rayleigh_density": "-",
    "mie_g": "-", "ground_albedo": "-", "sun_azimuth_offset_deg": "deg", "sun_elevation_deg": "deg",
    "aod_550": "-", "angstrom_exponent": "-", "single_scattering_albedo": "-", "mie_g2": "-", "mie_lobe_weight": "-",
}
EXPOSURES = ("none", "common", "per_channel")
RESIDUALS = ("linear", "log")
SOLVERS = ("levenberg_marquardt", "gauss_newton", "dogleg")
CORRELATION_LIMIT = 0.95
# A parameter is reported as undetermined by the data (FitResult.undetermined) when its 1-sigma
# uncertainty in the solver's coordinates exceeds these (module docstring, "Determined or not").
UNDETERMINED_SIGMA = 1.0  # log or logit coordinates: not known to within a factor e
UNDETERMINED_SIGMA_DEG = 10.0  # sun angles [deg]
RUNAWAY_LOG_FACTOR = math.log(1000.0)  # a positive parameter that moved a factor 1000 from its start


def _model_config(config: SkyConfig, samples: int, model: str) -> SkyConfig:
    """The configuration of a fit's model. A method's view grid (``2 x rows x azimuths`` rays whose
    diffuse light is interpolated to every view) pays for itself only over more views than its
    rays: a model of as many views or fewer (the padded samples of ``"rays"``, the sky map's cells
    of ``"map"``) traces each view's own ray, which is exact (a scanner's 80 directions: 128 rays
    instead of 1600; the steady fit of a Kider scan 14 -> 2 s, the fitted values the same to 3
    digits)."""
    method = config.scattering
    if method.view_grid is None:
        return config
    views = samples if model == "rays" else config.map_shape[0] * config.map_shape[1]
    rows, azimuths = method.view_grid
    if views > 2 * rows * azimuths:
        return config
    return config.replace(scattering=dataclasses.replace(method, view_grid=None, single_on_grid=False))


class FitError(RuntimeError):
    """A fit that failed (raised with ``on_failure="raise"``)."""


class FitWarning(RuntimeWarning):
    """A fit that did not converge or is poorly determined (``on_failure="warn"``)."""


# ---------------------------------------------------------------------------------------------
# Coordinate maps: physical value from the solver's coordinate x (0 at the start) and dp/dx.


def _logit(a):
    return math.log(a / (1.0 - a))


def _physical(name, x, start):
    """Physical value of parameter ``name`` at coordinate ``x`` (``start`` the value at ``x = 0``)."""
    if name in _POSITIVE:
        return start * jnp.exp(x)
    if name in _ASYMMETRIES:
        return jnp.tanh(jnp.arctanh(start) + 0.5 * x)
    if name in _FRACTIONS:
        return jax.nn.sigmoid(_logit_jnp(start) + x)
    return start + x  # the sun angles, in degrees; the Angstrom exponent


def _logit_jnp(a):
    return jnp.log(a) - jnp.log1p(-a)


def _derivative(name, value):
    """``dp/dx`` at the physical value ``value`` (the chain rule of the covariance)."""
    if name in _POSITIVE:
        return value
    if name in _ASYMMETRIES:
        return 0.5 * (1.0 - value * value)
    if name in _FRACTIONS:
        return value * (1.0 - value)
    return 1.0


def _check_start(name, value):
    """Start values must lie inside the domain of the coordinate map (else the map is singular)."""
    if not math.isfinite(value):
        raise ValueError(f"start value of {name} must be finite, got {value}")
    if name in _POSITIVE and value <= 0:
        raise ValueError(f"start value of {name} must be > 0 to fit it in log space, got {value}")
    if name in _ASYMMETRIES and not -0.999 < value < 0.999:
        raise ValueError(f"start value of {name} must be in (-0.999, 0.999), got {value}")
    if name in _FRACTIONS and not 1e-4 <= value <= 1 - 1e-4:
        raise ValueError(f"start value of {name} must be in [1e-4, 1 - 1e-4], got {value}")


# ---------------------------------------------------------------------------------------------
# The jitted problem.


class FitData(eqx.Module):
    """Every array of a fit (dynamic: new values reuse the compiled solve)."""

    atmosphere: Atmosphere
    starts: jax.Array  # [P] physical start values (albedo: the grey start value)
    sun_azimuth_rad: jax.Array
    sun_elevation_rad: jax.Array
    altitude_m: jax.Array
    views: jax.Array  # [N, 3]
    measured: jax.Array  # [N, C] (1 where invalid)
    weights: jax.Array  # [N, C] 1 valid, 0 invalid
    channel_matrix: jax.Array  # [L, C]
    channel_scale: jax.Array  # [C] RMS of the valid data (linear residuals)
    log_floor: jax.Array  # [C] floor of the model in data units (log residuals)
    log_exposure_start: jax.Array  # [E] explicit exposures: log k at x = 0


class FitSetup(eqx.Module):
    """Everything static about a fit: changing any of it compiles anew."""

    names: tuple = eqx.field(static=True)
    config: SkyConfig = eqx.field(static=True)
    units: str = eqx.field(static=True)
    exposure: str = eqx.field(static=True)
    fit_exposure: bool = eqx.field(static=True)
    residual: str = eqx.field(static=True)
    huber_delta: float | None = eqx.field(static=True)
    model: str = eqx.field(static=True, default="rays")
    # The shells the view rays cross on their way down (skyjax._sky.view_shell_bound) from the
    # start atmosphere and the data's altitude, where no fitted value moves the shells: about half
    # the samples of a ray for a viewer near the ground, the same radiance.
    descending_shells: int | None = eqx.field(static=True, default=None)


def _atmosphere_and_sun(setup: FitSetup, data: FitData, x):
    """The atmosphere and sun direction at coordinates ``x [P]``."""
    atmosphere = data.atmosphere
    azimuth, elevation = data.sun_azimuth_rad, data.sun_elevation_rad
    aerosol = {}
    for i, name in enumerate(setup.names):
        value = _physical(name, x[i], data.starts[i])
        if name in _AEROSOL_TERMS:
            aerosol[name] = value
        elif name == "ground_albedo":
            atmosphere = eqx.tree_at(lambda a: a.ground_albedo, atmosphere, jnp.broadcast_to(value, atmosphere.ground_albedo.shape))
        elif name == "sun_azimuth_offset_deg":
            azimuth = azimuth + jnp.deg2rad(value)
        elif name == "sun_elevation_deg":
            elevation = jnp.deg2rad(value)
        else:
            atmosphere = eqx.tree_at(lambda a, n=name: getattr(a, n), atmosphere, value)
    if aerosol:  # after the scale height: the optical depth is held while the layer's shape changes
        atmosphere = with_aerosol(atmosphere, **aerosol)
    return atmosphere, direction(azimuth, elevation)


def _model(setup: FitSetup, data: FitData, x):
    """Model values ``[N, C]`` in data channels, before the exposure."""
    # No runtime value checks (checked()): the coordinate maps keep every fitted value in its
    # domain, and the fixed ones were checked when the Atmosphere was built.
    atmosphere, sun = _atmosphere_and_sun(setup, data, x)
    tables = sky_tables_pure(atmosphere, setup.config)
    if setup.model == "map":
        # The sky map of config (map_shape over elevation_range_deg), interpolated at the samples.
        elevation, azimuth, map_views = map_directions(setup.config, data.views.dtype)
        sky = SkyMap(radiance=tables_radiance(tables, sun, map_views, data.altitude_m, setup.descending_shells),
                     elevation=elevation, azimuth=azimuth, wavelengths_nm=atmosphere.wavelengths_nm, sun_direction=sun)
        rad = sample_sky_map(sky, data.views)
    else:
        rad = _chunked_radiance(tables, sun, data.views, data.altitude_m, setup.config.ray_batch_size, setup.descending_shells)
    return to_units(rad, atmosphere, setup.units) @ data.channel_matrix


def _model_and_jacobian(setup: FitSetup, data: FitData, x):
    """The model ``[N, C]`` and its Jacobian ``[N, C, P]`` in ``x``, by forward mode: one pass
    through the sky with ``P`` tangents."""
    jacobian, model = jax.jacfwd(lambda xx: (lambda m: (m, m))(_model(setup, data, xx)), has_aux=True)(x)
    return model, jacobian


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _linearised_model(setup: FitSetup, data: FitData, x):
    """``_model_and_jacobian`` whose derivative in ``x`` is the product with that Jacobian.

    The solver linearises the residuals at each step and applies the linearisation several times
    (materialising it for the QR solve of the damped step, and again inside the step): through
    ``_model`` each application is another pass through the sky, and each place is another copy of
    the sky's program for XLA to compile. Here the sky is differentiated once, where the value is
    computed, and every application is a small matrix product. The Jacobian output is returned
    as a constant (its own derivative is taken as zero, as under ``stop_gradient``): the solver
    needs first derivatives only and reads the Jacobian as auxiliary output. A derivative with
    respect to the data (not one the fit takes) goes through the sky itself.
    """
    return _model_and_jacobian(setup, data, x)


def _is_zero(tangent) -> bool:
    return isinstance(tangent, jax.custom_derivatives.SymbolicZero)


@functools.partial(_linearised_model.defjvp, symbolic_zeros=True)
def _linearised_model_jvp(setup, primals, tangents):
    data, x = primals
    data_dot, x_dot = tangents
    model, jacobian = _linearised_model(setup, data, x)
    if _is_zero(x_dot):
        model_dot = jnp.zeros_like(model)
    else:
        model_dot = jacobian @ x_dot
    if not all(_is_zero(t) for t in jax.tree_util.tree_leaves(data_dot, is_leaf=_is_zero)):
        data_dot = jax.tree_util.tree_map(lambda t, p: jnp.zeros_like(p) if _is_zero(t) else t, data_dot, data,
                                          is_leaf=_is_zero)
        _, data_part = jax.jvp(lambda d: _model(setup, d, x), (data,), (data_dot,))
        model_dot = model_dot + data_part
    return (model, jacobian), (model_dot, jnp.zeros_like(jacobian))


def _chunked_radiance(tables, sun, views, altitude, chunk, descending_shells=None):
    """``tables_radiance`` of views ``[N, 3]`` in chunks of ``chunk`` rays (``lax.map``): the fit
    differentiates in forward mode, whose tangents go through the same chunks, so its memory grows
    with the chunk, not with the pixels. (The last chunk is padded with copies of the last view
    and cut off.)"""
    n = views.shape[0]
    if chunk is None or n <= chunk:
        return tables_radiance(tables, sun, views, altitude, descending_shells)
    count = -(-n // chunk)
    padded = jnp.concatenate([views, jnp.broadcast_to(views[-1:], (count * chunk - n, 3))], axis=0)
    light = tables_grid_light(tables, sun, altitude, descending_shells)  # a method's view grid: once, not per chunk
    out = jax.lax.map(lambda v: tables_radiance(tables, sun, v, altitude, descending_shells, grid_light=light),
                      padded.reshape(count, chunk, 3))
    return out.reshape(count * chunk, -1)[:n]


def _safe_log(x, floor):
    """``log(max(x, floor))`` whose derivative is 0 (not infinite) where ``x <= floor``."""
    above = x > floor
    return jnp.log(jnp.where(above, x, floor))


def _optimal_log_exposure(setup: FitSetup, data: FitData, model):
    """Closed-form ``log k`` ``[C]`` (or ``[1]``) of the L2 problem for a given model (differentiable)."""
    w = data.weights
    axis = 0 if setup.exposure == "per_channel" else None
    if setup.residual == "log":
        tiny = jnp.asarray(1e-30, model.dtype)
        gap = jnp.log(data.measured) - _safe_log(model, tiny)
        log_k = safe_divide(jnp.sum(w * gap, axis=axis), jnp.sum(w, axis=axis))
    else:
        inv_s2 = 1.0 / data.channel_scale**2
        num = jnp.sum(w * model * data.measured * inv_s2, axis=axis)
        den = jnp.sum(w * model * model * inv_s2, axis=axis)
        # A model that is zero on every valid sample leaves k undetermined: take k = 1.
        k = jnp.where(den > 0, safe_divide(num, den), 1.0)
        log_k = _safe_log(k, jnp.asarray(1e-30, model.dtype))
    return jnp.atleast_1d(log_k)


def _residuals(setup: FitSetup, data: FitData, model, log_k):
    """Weighted residuals ``[N * C]`` of the model times ``exp(log_k)``."""
    predicted = model * jnp.exp(log_k) if log_k.shape[0] else model  # log_k [C], [1] or [0] (no exposure)
    if setup.residual == "log":
        r = _safe_log(predicted, data.log_floor) - jnp.log(data.measured)
    else:
        r = (predicted - data.measured) / data.channel_scale
    if setup.huber_delta is not None:
        delta = setup.huber_delta
        outside = jnp.abs(r) > delta
        # sqrt(2 delta |r| - delta^2) >= delta > 0 outside: a finite derivative; the inside value
        # (|r| <= delta) never reaches the square root.
        r_out = jnp.where(outside, r, delta)
        robust = jnp.sign(r_out) * jnp.sqrt(2.0 * delta * jnp.abs(r_out) - delta * delta)
        r = jnp.where(outside, robust, r)
    return (data.weights * r).reshape(-1)


def _split(setup: FitSetup, z):
    p = len(setup.names)
    return z[:p], z[p:]


def _log_exposure(setup: FitSetup, data: FitData, model, log_k_shift):
    """The exposure's ``log k`` for a model: none, explicit (its start plus the solver's shift) or
    eliminated in closed form."""
    if setup.exposure == "none":
        return jnp.zeros((0,), model.dtype)
    if setup.fit_exposure:
        return data.log_exposure_start + log_k_shift
    return _optimal_log_exposure(setup, data, model)


@counted
def residual_function(z, args):
    """The solver's residual function of coordinates ``z`` (physical ones, then explicit log k).

    Returns the residuals ``[N * C]`` and, as auxiliary output, the exposure's ``log k`` with the
    model ``[N, C]`` and its Jacobian ``[N, C, P]`` in the physical coordinates.
    """
    setup, data = args
    x, log_k_shift = _split(setup, z)
    model, jacobian = _linearised_model(setup, data, x)
    log_k = _log_exposure(setup, data, model, log_k_shift)
    aux = (jax.lax.stop_gradient(log_k), jax.lax.stop_gradient(model), jax.lax.stop_gradient(jacobian))
    return _residuals(setup, data, model, log_k), aux


def _full_jacobian(setup: FitSetup, data: FitData, x, log_k, model, jacobian):
    """Residuals ``[N * C]`` and their Jacobian in every coordinate with the exposure explicit
    (``[x, log k]``, for the covariance at the optimum), from the model and its Jacobian in ``x``
    at ``x``: the residuals of the model's linearisation there, whose first derivatives are the
    model's own (no further pass through the sky)."""

    def residuals(z_full):
        xx, lk = _split(setup, z_full)
        return _residuals(setup, data, model + jnp.tensordot(jacobian, xx - x, axes=1), lk)

    z_full = jnp.concatenate([x, log_k])
    return residuals(z_full), jax.jacfwd(residuals)(z_full)


def _progress(**kwargs):
    """Per-step progress of the solver (``verbose=True``): step, accepted steps and loss."""
    step = kwargs.get("num_steps", (None, 0))[1]
    loss = kwargs.get("loss_this_step", (None, 0.0))[1]
    best = kwargs.get("loss_last_accepted_step", (None, 0.0))[1]
    jax.debug.print("skyjax fit: step {} loss {} (last accepted {})", step, loss, best)


@counted
def solve_body(setup: FitSetup, data: FitData, solver, max_steps: int):
    """The whole fit in one compiled program: solve, then residuals, model and Jacobian at the end."""
    p = len(setup.names)
    dtype = data.views.dtype
    x0 = jnp.zeros((p,), dtype)
    n_exposure_explicit = data.log_exposure_start.shape[0] if setup.fit_exposure else 0
    z0 = jnp.zeros((p + n_exposure_explicit,), dtype)
    if setup.fit_exposure:
        # Start the explicit exposures at their closed-form optimum for the start parameters.
        data = eqx.tree_at(lambda d: d.log_exposure_start, data,
                           _optimal_log_exposure(setup, data, _model(setup, data, x0)))
    sol = optx.least_squares(residual_function, solver, z0, args=(setup, data), has_aux=True, max_steps=max_steps,
                             throw=False)
    x, log_k_shift = _split(setup, sol.value)
    if isinstance(solver, optx.AbstractGaussNewton):
        # The Gauss-Newton family's state holds the auxiliary output at its accepted point, which
        # is sol.value (sol.aux is that of the point accepted before it): the model and its
        # Jacobian there, without a further pass through the sky.
        log_k, model, jacobian = sol.state.aux
    else:
        model, jacobian = _model_and_jacobian(setup, data, x)
        log_k = _log_exposure(setup, data, model, log_k_shift)
    residuals, full_jacobian = _full_jacobian(setup, data, x, log_k, model, jacobian)
    return x, log_k, sol.result, sol.stats["num_steps"], residuals, model, full_jacobian


_solve = filter_jit(solve_body)


# ---------------------------------------------------------------------------------------------
# The result.


@dataclasses.dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit` (host values: numpy arrays and Python numbers).

    Attributes:
        names: fitted quantities, in the order of the covariance: the requested parameters, then
            the exposures (``exposure`` or ``exposure[c]``), eliminated or fitted.
        values: fitted value of each name, in physical units (``UNITS_OF``; exposures in data
            units per model unit).
        start: start value of each name.
        uncertainty: 1-sigma uncertainty of each name (physical units; ``inf`` when undetermined).
        covariance: ``[K, K]`` covariance in physical units; ``correlation`` the same normalised.
        degenerate_pairs: ``(name_a, name_b, correlation)`` with ``|correlation| > 0.95``.
        condition_number: of ``J^T J`` scaled to a unit diagonal (``inf`` when singular).
        converged: the solver succeeded and every output is finite (the parameters may still be
            undetermined: see ``undetermined``).
        result: the optimistix result (``optimistix.RESULTS``); ``message`` says it in words.
        num_steps: solver steps taken.
        cost: ``1/2 sum r^2`` at the end; ``rms``: ``sqrt(mean r^2)`` over the valid samples.
        num_samples: valid (sample, channel) values fitted.
        atmosphere: the fitted :class:`~skyjax.Atmosphere`; ``sun_direction`` the fitted sun ``[3]``.
        model: fitted model times exposure ``[..., C]`` (data shape; 0 where invalid).
        residuals: ``r`` per value ``[..., C]`` (0 where invalid); ``mask`` the valid values.
        exposure: scale per channel ``[C]`` (ones when ``exposure="none"``).
        wall_time_s: time of the call (compilation included on a first call).
        undetermined: each parameter the data do not determine -> the reason (module docstring);
            empty when every fitted value is determined.
        aod: vertical aerosol optical depth of the fitted atmosphere at each model wavelength,
            keyed by the wavelength in nm as a string (``"440"``); ``aod_uncertainty`` its 1-sigma
            (0 when no fitted parameter moves it). The column is what sky radiance determines:
            it stays determined when its split into ``aerosol_density`` and
            ``mie_scale_height_m`` is not.
    """

    names: tuple
    values: dict
    start: dict
    uncertainty: dict
    covariance: np.ndarray
    correlation: np.ndarray
    degenerate_pairs: list
    condition_number: float
    converged: bool
    result: object
    message: str
    num_steps: int
    cost: float
    rms: float
    num_samples: int
    atmosphere: Atmosphere
    sun_direction: np.ndarray
    model: np.ndarray
    residuals: np.ndarray
    mask: np.ndarray
    exposure: np.ndarray
    wall_time_s: float
    undetermined: dict = dataclasses.field(default_factory=dict)
    aod: dict = dataclasses.field(default_factory=dict)
    aod_uncertainty: dict = dataclasses.field(default_factory=dict)

    @property
    def determined(self) -> bool:
        """Converged, and the data determine every fitted parameter."""
        return self.converged and not self.undetermined

    def table(self) -> str:
        """The results as a text table (value, 1-sigma, start, unit), then the diagnostics."""
        lines = [f"{'parameter':<26} {'value':>13} {'1-sigma':>11} {'start':>13}  unit"]
        for name in self.names:
            unit = UNITS_OF.get(name, "-")
            flag = "  (not determined alone)" if name in self.undetermined else ""
            lines.append(f"{name:<26} {self.values[name]:>13.6g} {self.uncertainty[name]:>11.3g} "
                         f"{self.start[name]:>13.6g}  {unit}{flag}")
        for key, value in self.aod.items():
            lines.append(f"{'aerosol optical depth ' + key + ' nm':<26} {value:>13.6g} {self.aod_uncertainty[key]:>11.3g} "
                         f"{'':>13}  -")
        status = "converged" if self.converged else "NOT CONVERGED"
        if self.converged and self.undetermined:
            status = "UNDETERMINED (the solver stopped, but the data do not fix every parameter)"
        lines.append(f"{status} in {self.num_steps} steps ({self.message or 'successful'}); "
                     f"rms residual {self.rms:.4g} over {self.num_samples} values; "
                     f"condition number {self.condition_number:.3g}; {self.wall_time_s:.2f} s")
        for a, b, c in self.degenerate_pairs:
            column = {a, b} <= {"aerosol_density", "mie_scale_height_m", "aod_550"}
            lines.append(f"degenerate: {a} and {b} are correlated ({c:+.4f}): the data fix a combination of them"
                         + (" (the aerosol optical depth above)" if column else "")
                         + ", not each; their values are not determined")
        for name, reason in self.undetermined.items():
            lines.append(f"undetermined: {name}: {reason}")
        return "\n".join(lines)

    def __str__(self):
        return self.table()

    def to_dict(self) -> dict:
        """JSON-serialisable summary (no per-sample arrays)."""
        def number(v):
            v = float(v)
            return v if math.isfinite(v) else str(v)

        return {
            "names": list(self.names),
            "values": {k: number(v) for k, v in self.values.items()},
            "start": {k: number(v) for k, v in self.start.items()},
            "uncertainty": {k: number(v) for k, v in self.uncertainty.items()},
            "units": {k: UNITS_OF.get(k, "-") for k in self.names},
            "correlation": [[number(v) for v in row] for row in self.correlation],
            "degenerate_pairs": [[a, b, float(c)] for a, b, c in self.degenerate_pairs],
            "condition_number": number(self.condition_number),
            "converged": self.converged,
            "undetermined": dict(self.undetermined),
            "message": self.message,
            "num_steps": self.num_steps,
            "cost": number(self.cost),
            "rms": number(self.rms),
            "num_samples": self.num_samples,
            "sun_direction": [float(v) for v in self.sun_direction],
            "exposure": [float(v) for v in self.exposure],
            "wall_time_s": self.wall_time_s,
            "aod": {k: number(v) for k, v in self.aod.items()},
            "aod_uncertainty": {k: number(v) for k, v in self.aod_uncertainty.items()},
        }


# ---------------------------------------------------------------------------------------------
# The public function.


def camera_directions(camera, rows: int, cols: int):
    """View directions ``[rows, cols, 3]`` and mask ``[rows, cols]`` of an image's camera.

    ``camera``: ``"equirectangular"`` (any ``rows x cols``), ``"fisheye"`` (square images) or a
    :class:`~skyjax.PinholeCamera` of the image's size.
    """
    if isinstance(camera, PinholeCamera):
        if (camera.height, camera.width) != (rows, cols):
            raise ValueError(f"camera is {camera.height} x {camera.width} pixels but the image is {rows} x {cols}")
        dirs, mask = camera.directions()
    elif camera == "fisheye":
        if rows != cols:
            raise ValueError(f"a fisheye image must be square, got {rows} x {cols}")
        dirs, mask = projection_directions("fisheye", cols, rows)
    elif camera == "equirectangular":
        dirs, mask = projection_directions("equirectangular", cols, rows)
    else:
        raise ValueError(f"camera must be 'equirectangular', 'fisheye' or a skyjax.PinholeCamera, got {camera!r}")
    return np.asarray(dirs), np.asarray(mask)


def _make_solver(solver, rtol, atol, verbose):
    if isinstance(solver, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        return solver
    kwargs = dict(rtol=rtol, atol=atol, verbose=_progress if verbose else False)
    if solver == "levenberg_marquardt":
        return optx.LevenbergMarquardt(**kwargs)
    if solver == "gauss_newton":
        return optx.GaussNewton(**kwargs)
    if solver == "dogleg":
        return optx.Dogleg(**kwargs)
    raise ValueError(f"solver must be one of {SOLVERS} or an optimistix least-squares solver, got {solver!r}")


def _check_names(parameters):
    if isinstance(parameters, str):
        parameters = tuple(p.strip() for p in parameters.split(",") if p.strip())
    names = tuple(parameters)
    unknown = [n for n in names if n not in FIT_PARAMETERS]
    if unknown:
        raise ValueError(f"unknown fit parameter(s) {unknown}; valid parameters are {list(FIT_PARAMETERS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"fit parameters must be distinct, got {list(names)}")
    return names


def fit(
    atmosphere: Atmosphere,
    sun_direction,
    view_directions,
    measured,
    config: SkyConfig = SkyConfig(),
    *,
    parameters=("aerosol_density",),
    mask=None,
    altitude_m=10.0,
    units: str = "relative",
    channel_matrix=None,
    exposure: str = "per_channel",
    fit_exposure: bool = False,
    residual: str = "linear",
    huber_delta: float | None = None,
    solver="levenberg_marquardt",
    rtol: float = 1e-4,
    atol: float = 1e-4,
    max_steps: int = 64,
    on_failure: str = "warn",
    verbose: bool = False,
    model: str = "rays",
) -> FitResult:
    """Fit atmospheric parameters (and the sun's direction) to measured sky radiance.

    Least squares (module docstring) with optimistix, Levenberg-Marquardt by default.

    Args:
        atmosphere: the start values of the fitted parameters and the fixed values of the others.
        sun_direction: ENU unit vector toward the sun ``[3]`` (:func:`skyjax.sun_direction`); the
            start of ``sun_elevation_deg`` and the azimuth that ``sun_azimuth_offset_deg`` shifts.
        view_directions: ENU unit vectors ``[..., 3]`` of the samples, or the camera of an image
            (``"equirectangular"``, ``"fisheye"`` or a :class:`~skyjax.PinholeCamera`, see
            :func:`camera_directions`), then ``measured`` is the image ``[rows, cols, C]``.
        measured: the data ``[..., C]`` (any linear unit when an exposure is fitted).
        config: the sky's resolution and method (static). The default, ``SkyConfig()``, is the
            accurate method (``DiscreteOrdinates()``, every order): a model without multiple
            scattering is 20-45 % too dark and biases what is fitted (the aerosol above all).
            ``SkyConfig(scattering=skyjax.IsotropicMultiple())`` compiles in a fraction of the
            time and needs less memory, a few per cent less accurate (``skyjax fit`` uses it, with 24
            shells, for images of many pixels); docs/fitting.md has the times of both. A method's
            view grid is used only where the model's views (the samples, or the cells of the map
            model's sky map) outnumber its rays; with fewer, each view's own ray is traced (exact
            and cheaper).
        parameters: names from ``FIT_PARAMETERS`` (a tuple or a comma-separated string):
            ``aerosol_density``, ``mie_scale_height_m``, ``rayleigh_scale_height_m``,
            ``rayleigh_density``, ``mie_g``, ``ground_albedo`` (one grey value; needs multiple
            scattering), ``sun_azimuth_offset_deg``, ``sun_elevation_deg``; the aerosol in
            instrument terms (:func:`skyjax.with_aerosol`; instead of ``aerosol_density``):
            ``aod_550`` (vertical optical depth at 550 nm), ``angstrom_exponent``,
            ``single_scattering_albedo`` (one grey value); the two-term Henyey-Greenstein
            phase function's ``mie_g2`` and ``mie_lobe_weight``. ``aod_550`` with
            ``mie_scale_height_m`` fits the column and the layer's shape apart.
        mask: valid samples ``[...]`` or values ``[..., C]`` (True = fitted); None = all. Every
            valid value must be finite (and positive for ``residual="log"``).
        altitude_m: viewer altitude [m].
        units: ``"relative"`` or ``"absolute"`` model radiance (W m^-2 sr^-1 nm^-1).
        channel_matrix: ``[L, C]`` from model wavelengths to data channels (e.g. a camera's
            spectral responses, or CIE XYZ -> linear sRGB); None: the channels are the wavelengths.
        exposure: ``"none"``, ``"common"`` or ``"per_channel"`` unknown scale (module docstring).
        fit_exposure: fit the scales as explicit parameters instead of eliminating them.
        residual: ``"linear"`` or ``"log"``; ``huber_delta``: robust loss threshold (in units of
            ``r``), None for plain least squares.
        solver: ``"levenberg_marquardt"``, ``"gauss_newton"``, ``"dogleg"`` or an optimistix
            least-squares solver; ``rtol`` / ``atol`` its tolerances on the coordinates ``x`` (of
            order one: 1e-4 is a relative change of 1e-4 in a parameter, far below any
            uncertainty a sky determines) and on the cost. Tighter tolerances meet float32's
            rounding of the cost and only add steps.
        max_steps: most solver steps.
        on_failure: ``"warn"`` (a :class:`FitWarning`) or ``"raise"`` (a :class:`FitError`) when
            the fit does not converge.
        verbose: print the solver's loss at every step.
        model: ``"rays"`` (every sample's radiance traced along its own ray) or ``"map"`` (the sky
            map of ``config`` — ``map_shape`` over ``elevation_range_deg`` — interpolated at the
            samples: for images with many more pixels than map nodes, much cheaper per step, at
            the map's interpolation error).

    Returns:
        a :class:`FitResult`.
    """
    start_time = time.perf_counter()
    check_types(atmosphere, config, units)
    check_solar_irradiance(atmosphere, units)
    atmosphere._check_values()  # values swapped in with eqx.tree_at are checked here, not inside jit
    names = _check_names(parameters)
    if exposure not in EXPOSURES:
        raise ValueError(f"exposure must be one of {EXPOSURES}, got {exposure!r}")
    if residual not in RESIDUALS:
        raise ValueError(f"residual must be one of {RESIDUALS}, got {residual!r}")
    if huber_delta is not None and not (math.isfinite(huber_delta) and huber_delta > 0):
        raise ValueError(f"huber_delta must be a positive number or None, got {huber_delta!r}")
    if on_failure not in ("warn", "raise"):
        raise ValueError(f"on_failure must be 'warn' or 'raise', got {on_failure!r}")
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    if "ground_albedo" in names and not config.scattering.multiple:
        raise ValueError("ground_albedo has no effect with SkyConfig(scattering=SingleScattering()) (black ground); "
                         "use scattering=skyjax.IsotropicMultiple() or ExactOrders() to fit it")
    if fit_exposure and exposure == "none":
        raise ValueError("fit_exposure=True needs exposure='common' or 'per_channel'")
    if "aod_550" in names and "aerosol_density" in names:
        raise ValueError("aod_550 and aerosol_density both set the amount of aerosol; fit one of them")
    if "angstrom_exponent" in names and atmosphere.num_wavelengths < 2:
        raise ValueError("angstrom_exponent needs two or more wavelengths")
    solver = _make_solver(solver, rtol, atol, verbose)
    dtype = jnp.result_type(float)

    # Data, directions and mask as numpy, flattened to [samples, channels].
    data = np.asarray(measured, dtype=np.float64)
    if isinstance(view_directions, (str, PinholeCamera)):
        if data.ndim != 3:
            raise ValueError(f"measured must be an image [rows, cols, C] with a camera, got shape {data.shape}")
        views, camera_mask = camera_directions(view_directions, data.shape[0], data.shape[1])
    else:
        views = np.asarray(view_directions, dtype=np.float64)
        camera_mask = None
    if views.ndim < 2 or views.shape[-1] != 3:
        raise ValueError(f"view_directions must have shape [..., 3], got {views.shape}")
    if data.ndim == views.ndim - 1:
        data = data[..., None]  # one channel
    if data.shape[:-1] != views.shape[:-1]:
        raise ValueError(f"measured {data.shape} must be [..., C] over the view directions {views.shape[:-1]}")
    sample_shape, channels = data.shape[:-1], data.shape[-1]
    num_wavelengths = atmosphere.num_wavelengths
    if channel_matrix is None:
        if channels != num_wavelengths:
            raise ValueError(f"measured has {channels} channels but the atmosphere {num_wavelengths} wavelengths; "
                             "give channel_matrix [L, C]")
        matrix = np.eye(num_wavelengths)
    else:
        matrix = np.asarray(channel_matrix, dtype=np.float64)
        if matrix.shape != (num_wavelengths, channels) or not np.all(np.isfinite(matrix)):
            raise ValueError(f"channel_matrix must be finite with shape [L, C] = ({num_wavelengths}, {channels}), "
                             f"got {matrix.shape}")
    valid = np.ones(data.shape, dtype=bool)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape == sample_shape:
            m = m[..., None]
        try:
            valid = valid & np.broadcast_to(m, data.shape)
        except ValueError:
            raise ValueError(f"mask must have shape {sample_shape} or {data.shape}, got {np.shape(mask)}") from None
    if camera_mask is not None:
        valid &= camera_mask[..., None]
    norms = np.linalg.norm(views, axis=-1)
    bad_views = ~np.isfinite(norms) | (norms < 1e-6)
    if np.any(bad_views & valid.any(axis=-1)):
        raise ValueError(f"view_directions must be finite, non-zero vectors ({int(bad_views.sum())} are not)")
    not_finite = valid & ~np.isfinite(data)
    if np.any(not_finite):
        raise ValueError(f"measured holds {int(not_finite.sum())} non-finite (NaN or inf) values where the mask is "
                         "valid; mask them out (mask=...)")
    if residual == "log" and np.any(valid & (data <= 0)):
        raise ValueError(f"residual='log' needs positive measured values; {int((valid & (data <= 0)).sum())} valid "
                         "values are <= 0 (mask them out or use residual='linear')")
    num_exposures = {"none": 0, "common": 1, "per_channel": channels}[exposure]
    num_valid = int(valid.sum())
    if num_valid <= len(names) + num_exposures:
        raise ValueError(f"{num_valid} valid values cannot determine {len(names)} parameters and {num_exposures} "
                         "exposures; give more data or fewer parameters")
    if exposure == "per_channel" and np.any(valid.reshape(-1, channels).sum(axis=0) == 0):
        raise ValueError("exposure='per_channel' needs valid values in every channel")

    # Pack the samples with at least one valid channel, padded (padded_view_count).
    flat_views = views.reshape(-1, 3)
    flat_data = data.reshape(-1, channels)
    flat_valid = valid.reshape(-1, channels)
    rows = np.flatnonzero(flat_valid.any(axis=1))
    padded = padded_view_count(len(rows))
    pad = padded - len(rows)
    config = _model_config(config, padded, model)
    unit_views = flat_views[rows] / norms.reshape(-1)[rows, None]
    packed_views = np.concatenate([unit_views, np.repeat(unit_views[:1], pad, axis=0)])
    packed_valid = np.concatenate([flat_valid[rows], np.zeros((pad, channels), dtype=bool)])
    packed_data = np.where(packed_valid, np.concatenate([flat_data[rows], np.ones((pad, channels))]), 1.0)
    weights = packed_valid.astype(np.float64)
    count = np.maximum(weights.sum(axis=0), 1.0)
    channel_scale = np.sqrt((weights * packed_data**2).sum(axis=0) / count)
    channel_scale = np.where(channel_scale > 0, channel_scale, 1.0)
    channel_mean = np.abs((weights * packed_data).sum(axis=0) / count)
    log_floor = 1e-6 * np.where(channel_mean > 0, channel_mean, 1.0)

    # Sun and start values.
    sun = np.asarray(checked_sun(sun_direction, dtype), dtype=np.float64)
    flag_twilight(config.scattering, sun)
    altitude = checked_altitude(altitude_m, dtype)
    sun_azimuth = math.atan2(sun[0], sun[1])
    sun_elevation = math.atan2(sun[2], math.hypot(sun[0], sun[1]))
    starts = []
    for name in names:
        if name == "sun_azimuth_offset_deg":
            value = 0.0
        elif name == "sun_elevation_deg":
            value = math.degrees(sun_elevation)
        elif name == "ground_albedo":
            value = float(np.mean(np.asarray(atmosphere.ground_albedo)))
        elif name == "aod_550":
            value = float(aerosol_optical_depth_at(atmosphere, 550.0))
        elif name == "angstrom_exponent":
            value = float(aerosol_angstrom_exponent(atmosphere))
        elif name == "single_scattering_albedo":
            value = float(np.mean(np.asarray(aerosol_single_scattering_albedo(atmosphere))))
        else:
            value = float(np.asarray(getattr(atmosphere, name)))
        _check_start(name, value)
        starts.append(value)

    if model not in ("rays", "map"):
        raise ValueError(f"model must be 'rays' or 'map', got {model!r}")
    moves_shells = any(name in _SHELL_FIELDS for name in names)
    setup = FitSetup(names=names, config=config, units=units, exposure=exposure, fit_exposure=fit_exposure,
                     residual=residual, huber_delta=None if huber_delta is None else float(huber_delta), model=model,
                     descending_shells=None if moves_shells else view_shell_bound(atmosphere, altitude, config))
    arrays = FitData(
        atmosphere=canonical_atmosphere(atmosphere),
        starts=jnp.asarray(starts, dtype=dtype).reshape(len(names)),
        sun_azimuth_rad=jnp.asarray(sun_azimuth, dtype=dtype),
        sun_elevation_rad=jnp.asarray(sun_elevation, dtype=dtype),
        altitude_m=altitude,
        views=jnp.asarray(packed_views, dtype=dtype),
        measured=jnp.asarray(packed_data, dtype=dtype),
        weights=jnp.asarray(weights, dtype=dtype),
        channel_matrix=jnp.asarray(matrix, dtype=dtype),
        channel_scale=jnp.asarray(channel_scale, dtype=dtype),
        log_floor=jnp.asarray(log_floor, dtype=dtype),
        log_exposure_start=jnp.zeros((num_exposures,), dtype=dtype),
    )

    x, log_k, result, num_steps, r, model, jacobian = _solve(setup, arrays, solver, max_steps)
    x, log_k, r, model, jacobian = (np.asarray(a, dtype=np.float64) for a in (x, log_k, r, model, jacobian))
    num_steps = int(num_steps)
    success = bool(result == optx.RESULTS.successful)
    message = "" if success else optx.RESULTS[result]
    finite = all(np.all(np.isfinite(a)) for a in (x, log_k, r, model, jacobian))
    if not finite:
        message = (message + " " if message else "") + "non-finite values in the fitted parameters, residuals or Jacobian"

    # Physical values and their covariance.
    values, start, deriv = {}, {}, []
    for i, name in enumerate(names):
        value = float(_physical(name, x[i], starts[i])) if finite else float(starts[i])
        values[name], start[name] = value, starts[i]
        deriv.append(_derivative(name, value))
    exposure_names = [] if exposure == "none" else (["exposure"] if num_exposures == 1 else
                                                     [f"exposure[{c}]" for c in range(channels)])
    scales = np.exp(log_k) if finite else np.ones(num_exposures)
    for name, k in zip(exposure_names, scales):
        values[name], start[name] = float(k), float("nan")
        deriv.append(float(k))
    all_names = tuple(names) + tuple(exposure_names)
    dof = max(num_valid - len(all_names), 1)
    cost = 0.5 * float(np.sum(r**2))
    rms = math.sqrt(float(np.sum(r**2)) / num_valid)
    covariance, correlation, condition = _covariance(jacobian if finite else None, float(np.sum(r**2)) / dof,
                                                    np.asarray(deriv))
    uncertainty = {n: float(math.sqrt(covariance[i, i])) if np.isfinite(covariance[i, i]) else float("inf")
                   for i, n in enumerate(all_names)}
    pairs = [(all_names[i], all_names[j], float(correlation[i, j]))
             for i in range(len(all_names)) for j in range(i + 1, len(all_names))
             if np.isfinite(correlation[i, j]) and abs(correlation[i, j]) > CORRELATION_LIMIT]

    undetermined = _undetermined(all_names, values, uncertainty, deriv, x if finite else None)

    fitted_atmosphere, fitted_sun = _atmosphere_and_sun(setup, arrays, jnp.asarray(x if finite else np.zeros_like(x), dtype=dtype))
    # The aerosol optical depth at each wavelength (the column, determined even where its split
    # into density and scale height is not) and its 1-sigma, propagated through the Jacobian.
    aod_values = np.asarray(aerosol_optical_depth(fitted_atmosphere), dtype=np.float64)
    aod_gradient = np.zeros((aod_values.shape[0], len(all_names)))
    if finite:
        gradient = jax.jacfwd(lambda xx: aerosol_optical_depth(_atmosphere_and_sun(setup, arrays, xx)[0]))(
            jnp.asarray(x, dtype=dtype))
        aod_gradient[:, : len(names)] = np.asarray(gradient, dtype=np.float64)
    aod_sigma = _propagated_sigma(jacobian if finite else None, float(np.sum(r**2)) / dof, aod_gradient)
    wavelength_keys = [f"{w:g}" for w in np.asarray(atmosphere.wavelengths_nm, dtype=np.float64)]
    for a, b, c in pairs:  # members of a degenerate pair are not determined alone
        for one, other in ((a, b), (b, a)):
            if one in FIT_PARAMETERS:
                undetermined.setdefault(one, f"correlated with {other} ({c:+.4f}): the data fix a combination, not each")
    scale = np.ones(channels) if exposure == "none" else np.broadcast_to(scales, (channels,))
    full_model = np.zeros((flat_data.shape[0], channels))
    full_residuals = np.zeros((flat_data.shape[0], channels))
    full_model[rows] = model[: len(rows)] * scale
    full_residuals[rows] = r.reshape(padded, channels)[: len(rows)]
    full_residuals[~flat_valid] = 0.0
    converged = success and finite
    fit_result = FitResult(
        names=all_names, values=values, start=start, uncertainty=uncertainty, covariance=covariance,
        correlation=correlation, degenerate_pairs=pairs, condition_number=condition, converged=converged,
        result=result, message=message, num_steps=num_steps, cost=cost, rms=rms, num_samples=num_valid,
        atmosphere=fitted_atmosphere, sun_direction=np.asarray(fitted_sun),
        model=full_model.reshape(data.shape), residuals=full_residuals.reshape(data.shape), mask=valid,
        exposure=np.asarray(scale, dtype=np.float64), wall_time_s=time.perf_counter() - start_time,
        aod=dict(zip(wavelength_keys, aod_values.tolist())), aod_uncertainty=dict(zip(wavelength_keys, aod_sigma.tolist())),
        undetermined=undetermined,
    )
    if not converged:
        text = f"skyjax.fit did not converge after {num_steps} steps: {message}"
        if on_failure == "raise":
            raise FitError(text)
        warnings.warn(text, FitWarning, stacklevel=2)
    return fit_result


def _undetermined(names, values, uncertainty, deriv, x):
    """Parameter name -> why the data do not determine it (module docstring), for the requested
    parameters (the exposures are nuisance scales, not reported)."""
    out = {}
    for i, name in enumerate(names):
        if name not in FIT_PARAMETERS:
            continue
        sigma = uncertainty[name]
        if not math.isfinite(sigma):
            out[name] = "the data do not constrain it (singular Jacobian: infinite uncertainty)"
            continue
        if name in _SUN_PARAMETERS:
            if sigma > UNDETERMINED_SIGMA_DEG:
                out[name] = f"1-sigma {sigma:.3g} deg exceeds {UNDETERMINED_SIGMA_DEG:g} deg"
            continue
        sigma_x = sigma / abs(deriv[i]) if deriv[i] != 0 else math.inf
        if sigma_x > UNDETERMINED_SIGMA:
            out[name] = (f"1-sigma {sigma:.3g} {UNITS_OF[name]} is more than its coordinate's scale "
                         f"(value {values[name]:.4g}: not known to within a factor e)")
        elif name in _POSITIVE and x is not None and abs(float(x[i])) > RUNAWAY_LOG_FACTOR:
            out[name] = f"ran from its start {math.exp(-float(x[i])) * values[name]:.4g} to {values[name]:.4g} (a factor > 1000)"
    return out


def _propagated_sigma(jacobian, s2, gradient):
    """1-sigma ``[M]`` of ``M`` derived quantities with gradients ``[M, K]`` in the solver's coordinates.

    ``sigma^2 = g cov_x g^T`` with ``cov_x = s2 (J^T J)^-1``, evaluated in the eigenbasis of
    ``J^T J`` scaled to a unit diagonal: a quantity that does not move along the (numerically)
    null directions, such as the aerosol column when density and scale height trade off, keeps a
    finite uncertainty; one that does is undetermined (``inf``).
    """
    m = gradient.shape[0]
    if jacobian is None:
        return np.full(m, np.inf)
    jtj = jacobian.T @ jacobian
    diag = np.sqrt(np.diag(jtj))
    dead = diag == 0  # coordinates with no effect on any residual
    sigma = np.zeros(m)
    undetermined = np.any(np.abs(gradient[:, dead]) > 0, axis=1)
    live = ~dead
    if np.any(live):
        d = diag[live]
        eig, vec = np.linalg.eigh(jtj[np.ix_(live, live)] / np.outer(d, d))
        null = eig <= 1e-12 * eig[-1]
        projected = (gradient[:, live] / d) @ vec  # [M, K']
        norm = np.linalg.norm(projected, axis=1)
        undetermined |= np.any(np.abs(projected[:, null]) > 1e-6 * norm[:, None], axis=1)
        sigma = np.sqrt(s2 * np.sum(projected[:, ~null] ** 2 / eig[~null], axis=1))
    return np.where(undetermined, np.inf, sigma)


def _covariance(jacobian, s2, deriv):
    """Covariance and correlation in physical units and the condition number (module docstring).

    ``jacobian [n, K]`` in the solver's coordinates; ``s2`` the residual variance; ``deriv [K]``
    the physical derivative ``dp/dx``. A (numerically) singular ``J^T J`` gives infinite
    variances for the coordinates in its null space, never NaN.
    """
    k = deriv.shape[0]
    if jacobian is None:
        full = np.full((k, k), np.inf)
        return full, np.full((k, k), np.nan), float("inf")
    jtj = jacobian.T @ jacobian
    diag = np.sqrt(np.diag(jtj))
    if np.any(diag == 0):  # a parameter with no effect on any residual: infinite variance, and the
        # others as if it were not fitted (a zero column does not change them)
        used = np.flatnonzero(diag > 0)
        cov, corr = np.full((k, k), np.inf), np.full((k, k), np.nan)
        np.fill_diagonal(corr, 1.0)
        if used.size:
            sub_cov, sub_corr, _ = _covariance(jacobian[:, used], s2, deriv[used])
            cov[np.ix_(used, used)], corr[np.ix_(used, used)] = sub_cov, sub_corr
        return cov, corr, float("inf")
    else:
        scaled = jtj / np.outer(diag, diag)
        eig, vec = np.linalg.eigh(scaled)
        condition = float(eig[-1] / eig[0]) if eig[0] > 0 else float("inf")
        singular = eig[0] <= 1e-12 * eig[-1]
        inverse = 1.0 / np.where(singular & (eig <= 1e-12 * eig[-1]), np.inf, eig)  # pseudo-inverse
        cov_scaled = (vec * inverse) @ vec.T
        cov_x = s2 * cov_scaled / np.outer(diag, diag)
        if singular:
            condition = float("inf")
            # The correlations of the pseudo-inverse still name the parameters that trade off.
            sd = np.sqrt(np.maximum(np.diag(cov_scaled), 1e-300))
            return (np.full((k, k), np.inf), np.clip(cov_scaled / np.outer(sd, sd), -1.0, 1.0), condition)
    cov = cov_x * np.outer(deriv, deriv)
    if not np.all(np.isfinite(cov)):
        corr = np.eye(k)
        return cov, corr, condition
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    return cov, corr, condition
