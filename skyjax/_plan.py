"""Planning: the cheapest configuration that meets an accuracy target over a scene.

:func:`plan` reads a measured error model (``skyjax/data/planner_model.json``, written by
``experiments/planner_model.py``): each candidate configuration was run over a grid of scenes

- sun elevation -4, -2, 0, 3, 10, 30, 60, 90 deg;
- aerosol density 0, 1, 8 (multiples of :meth:`skyjax.Atmosphere.earth`'s aerosol);
- viewer altitude 10 m and 10 km;
- wavelengths 380, 440, 500, 580, 680, 800 nm;

in Earth's sky with 300 DU of ozone and a ground albedo of 0.3, against the float64 reference
configuration (``SkyConfig.preset("reference")``, validated against DISORT and Monte Carlo). Its
error is the relative radiance error ``|L / L_ref - 1|`` over the sky above the astronomical
horizon (the 16 x 32 views of ``SkyConfig(map_shape=(16, 32))``), per wavelength: the median, the
95th percentile (``"p95"``) or the maximum over the views. Its time is the measured steady-state and
compile time on those 512 views for 1, 3 and 8 wavelengths (2-core CPU).

The prediction for a scene is the largest error measured at the grid points that bracket it: on
each axis, every grid value inside the scene's range and the nearest one on either side (each
wavelength of the scene is bracketed by its two neighbours of the grid), times a margin for the
sun elevation, the axis along which the error changes fastest (horizon, twilight): between two
grid elevations the error can peak above both ends, and how far it does is estimated from the
grid itself by leaving each interior elevation out (:func:`elevation_margins`; at most 1.0-8.3
across the candidates, the largest for the exact orders near sunset, where the error peaks). The tests check the
predictions on scenes off the grid (``tests/test_plan.py``), and
``experiments/results/planner_heldout.json`` compares every prediction with the measured error on
those scenes.

The model covers sun elevations in [-4, 90] deg, aerosol densities in [0, 8], viewer altitudes
in [0, 10 000] m (below 10 m as at 10 m), wavelengths in [380, 800] nm, ground albedos up to 0.3
(a brighter ground feeds more multiple scattering than was measured) and sky images
(``Scene.output="sky_image"``); scenes outside raise a ``ValueError`` naming the parameter. The
times are those of the 512-view map: a program's time grows with the number of views for the
view-ray work (order 1 and the second order's gathering) but not for the tables.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import resources

import numpy as np

from ._config import SkyConfig
from ._scene import Scene

METRICS = ("median", "p95", "max")
_MIN_ALTITUDE_M = 10.0  # below the lowest grid altitude the sky is as at 10 m (the air's scale height is 8 km)


@functools.lru_cache(maxsize=1)
def load_model() -> dict:
    text = resources.files("skyjax").joinpath("data").joinpath("planner_model.json").read_text()
    model = json.loads(text)
    for candidate in model["candidates"]:
        candidate["_errors"] = {m: np.asarray(v, dtype=float) for m, v in candidate["errors"].items()}
        candidate["_margins"] = {m: elevation_margins(e) for m, e in candidate["_errors"].items()}
    return model


def elevation_margins(errors: np.ndarray) -> np.ndarray:
    """Per interval between neighbouring sun elevations of the grid ``[E - 1]``: how much the error
    can exceed both ends inside it, from the grid itself (leave one out).

    At each interior elevation ``i`` the ratio ``errors[i] / max(errors[i - 1], errors[i + 1])``
    (the largest over the other axes) says how far the error rose above what its neighbours
    would predict; an interval's margin is the largest ratio of its two ends and their outer
    neighbours (those that are interior), and at least 1: a peak near sunset sits between grid
    elevations, and the ratio at the nearest grid elevation alone underestimated it (the exact
    orders at sun -1 deg: 1.2-1.3 times the bound from the interval's two ends). ``errors``:
    ``[E, A, H, W]``.
    """
    n = errors.shape[0]
    ratio = np.ones(n)
    for i in range(1, n - 1):
        neighbours = np.maximum(errors[i - 1], errors[i + 1])
        r = np.where(neighbours > 0, errors[i] / np.where(neighbours > 0, neighbours, 1.0), 1.0)
        ratio[i] = max(float(np.max(r)), 1.0)
    return np.array([ratio[max(k - 1, 0):k + 3].max() for k in range(n - 1)])


def _candidate(name: str) -> dict:
    for candidate in load_model()["candidates"]:
        if candidate["name"] == name:
            return candidate
    raise ValueError(f"candidate must be one of {planner_candidates()}, got {name!r}")


def planner_candidates() -> tuple[str, ...]:
    """Names of the configurations :func:`plan` chooses from, by increasing cost."""
    return tuple(c["name"] for c in load_model()["candidates"])


def candidate_config(name: str) -> SkyConfig:
    """The :class:`SkyConfig` of candidate ``name`` (its dtype: :func:`candidate_dtype`)."""
    return SkyConfig.from_dict(_candidate(name)["changes"])


def candidate_dtype(name: str) -> str:
    """``"float32"`` or ``"float64"``: the dtype candidate ``name`` was measured in."""
    return _candidate(name)["dtype"]


def bracket(grid, low, high) -> list[int]:
    """Indices of the grid values inside [low, high] and of the nearest one on either side."""
    grid = np.asarray(grid)
    first = int(np.searchsorted(grid, low, side="right")) - 1  # last value <= low
    last = int(np.searchsorted(grid, high, side="left"))  # first value >= high
    return list(range(max(first, 0), min(last, len(grid) - 1) + 1))


def _check_scene(scene: Scene, model: dict) -> None:
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a skyjax.Scene, got {type(scene).__name__}")
    grid = model["grid"]

    def inside(name, values, axis, unit):
        low, high = grid[axis][0], grid[axis][-1]
        if min(values) < low or max(values) > high:
            raise ValueError(f"Scene.{name} must lie in [{low:g}, {high:g}] {unit} for the planner's measured error model, "
                             f"got {tuple(values) if len(values) > 1 else values[0]!r}")

    inside("sun_elevation_deg_range", scene.sun_elevation_deg_range, "sun_elevation_deg", "deg")
    inside("aerosol_density_range", scene.aerosol_density_range, "aerosol_density", "(multiples of Earth's aerosol)")
    inside("wavelengths_nm", scene.wavelengths_nm, "wavelengths_nm", "nm")
    if scene.viewer_altitude_m > grid["viewer_altitude_m"][-1]:
        raise ValueError(f"Scene.viewer_altitude_m must lie in [0, {grid['viewer_altitude_m'][-1]:g}] m for the planner's "
                         f"measured error model, got {scene.viewer_altitude_m!r}")
    if scene.ground_albedo_max > model["ground_albedo"]:
        raise ValueError(f"Scene.ground_albedo_max must be <= {model['ground_albedo']:g} for the planner's measured error "
                         f"model (measured with that albedo), got {scene.ground_albedo_max!r}")
    if scene.output != "sky_image":
        raise ValueError(f"Scene.output must be 'sky_image' for the planner (its errors are those of sky radiance), "
                         f"got {scene.output!r}")


def _check_metric(metric: str) -> None:
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")


def predicted_error(name: str, scene: Scene, metric: str = "p95") -> float:
    """The model's bound on candidate ``name``'s relative error over ``scene`` [-]: the largest
    ``metric`` measured at the grid scenes that bracket it (module docstring)."""
    _check_metric(metric)
    model = load_model()
    _check_scene(scene, model)
    grid = model["grid"]
    i = bracket(grid["sun_elevation_deg"], *scene.sun_elevation_deg_range)
    j = bracket(grid["aerosol_density"], *scene.aerosol_density_range)
    altitude = max(scene.viewer_altitude_m, _MIN_ALTITUDE_M)
    k = bracket(grid["viewer_altitude_m"], altitude, altitude)
    w = sorted({index for wl in scene.wavelengths_nm for index in bracket(grid["wavelengths_nm"], wl, wl)})
    candidate = _candidate(name)
    error = float(candidate["_errors"][metric][np.ix_(i, j, k, w)].max())
    # Between two grid elevations the error may rise above both ends: the margin of the intervals
    # the scene spans (none when its range is one grid elevation).
    margin = float(candidate["_margins"][metric][i[0]:i[-1]].max()) if len(i) > 1 else 1.0
    return error * margin


def predicted_time(name: str, n_wavelengths: int) -> tuple[float, float]:
    """Candidate ``name``'s measured ``(steady-state, compile)`` time [s] on 512 views, at
    ``n_wavelengths`` wavelengths: linear between the measured counts (1, 3, 8), extrapolated
    linearly (never decreasing) beyond."""
    if not (isinstance(n_wavelengths, (int, np.integer)) and n_wavelengths >= 1):
        raise ValueError(f"n_wavelengths must be an integer >= 1, got {n_wavelengths!r}")
    timing = _candidate(name)["timing"]
    counts = np.asarray(timing["wavelength_counts"], dtype=float)

    def at(values):
        values = np.asarray(values, dtype=float)
        if n_wavelengths <= counts[-1]:
            return float(np.interp(n_wavelengths, counts, values))
        slope = max((values[-1] - values[-2]) / (counts[-1] - counts[-2]), 0.0)
        return float(values[-1] + slope * (n_wavelengths - counts[-1]))

    return at(timing["steady_s"]), at(timing["compile_s"])


@dataclasses.dataclass(frozen=True)
class Option:
    """One candidate as :func:`plan` saw it."""

    name: str
    config: SkyConfig
    dtype: str
    predicted_error: float
    steady_s: float
    compile_s: float
    cost_s: float
    meets_target: bool


@dataclasses.dataclass(frozen=True)
class Plan:
    """What :func:`plan` chose, and why.

    Attributes:
        config: the chosen configuration.
        dtype: ``"float32"`` or ``"float64"`` (float64: enable ``jax_enable_x64`` and pass
            float64 inputs).
        name: the chosen candidate's name.
        target: the accuracy target [-] and ``metric`` it applies to.
        metric: ``"median"``, ``"p95"`` or ``"max"`` of the relative error over the sky.
        predicted_error: the model's bound on the chosen configuration's error over the scene [-].
        steady_s, compile_s: its measured times [s] (512 views, the scene's wavelength count).
        options: every candidate, by increasing cost: what each would cost and reach.
    """

    config: SkyConfig
    dtype: str
    name: str
    target: float
    metric: str
    predicted_error: float
    steady_s: float
    compile_s: float
    options: tuple[Option, ...]


def plan(target: float = 0.01, scene: Scene = Scene(sun_elevation_deg_range=(0.0, 90.0)), *, metric: str = "p95",
         calls: int | None = None) -> Plan:
    """The cheapest measured configuration whose error over ``scene`` meets ``target``.

    Args:
        target: relative radiance error to meet [-], in (0, 1) (0.01: one per cent).
        scene: sun elevation range, viewer altitude, aerosol range, wavelengths and ground
            albedo of the skies to compute (module docstring: the range the model covers).
        metric: which statistic of the error over the sky must meet ``target``: ``"median"``,
            ``"p95"`` (95th percentile, the default) or ``"max"`` (the worst view: near the
            horizon toward a low sun).
        calls: ``None`` ranks by steady-state time; a number of calls ranks by
            ``compile + calls x steady`` (one compile, then that many renders).

    Returns:
        A :class:`Plan`: the configuration, its dtype, the predicted error and times, and every
        option considered. A tighter target never gives a cheaper plan.

    Raises:
        ValueError: on a bad argument, a scene outside the model, or a target no measured
            configuration meets (the message gives the best one and its error).
    """
    if not (isinstance(target, (int, float)) and not isinstance(target, bool) and 0.0 < target < 1.0):
        raise ValueError(f"target must be a relative error in (0, 1), got {target!r}")
    _check_metric(metric)
    if calls is not None and not (isinstance(calls, (int, np.integer)) and calls >= 1):
        raise ValueError(f"calls must be None or an integer >= 1, got {calls!r}")
    n_wavelengths = len(scene.wavelengths_nm) if isinstance(scene, Scene) else 0
    options = []
    for name in planner_candidates():
        error = predicted_error(name, scene, metric)
        steady, compile_ = predicted_time(name, n_wavelengths)
        cost = steady if calls is None else compile_ + calls * steady
        options.append(Option(name, candidate_config(name), candidate_dtype(name), error, steady, compile_, cost,
                              error <= target))
    options.sort(key=lambda o: (o.cost_s, o.predicted_error))
    meeting = [o for o in options if o.meets_target]
    if not meeting:
        best = min(options, key=lambda o: o.predicted_error)
        raise ValueError(f"no measured configuration meets a {metric} error of {target:g} over this scene: the most accurate, "
                         f"{best.name!r}, reaches {best.predicted_error:.3g}; use SkyConfig.preset('reference') in float64 "
                         f"(experiments/results/accuracy_vs_time.json gives its own convergence) or a looser target")
    best = meeting[0]
    return Plan(best.config, best.dtype, best.name, float(target), metric, best.predicted_error, best.steady_s,
                best.compile_s, tuple(options))


def describe_plan(p: Plan) -> str:
    """A table of a plan's options: predicted error, times, the choice marked ``->`` and those
    that miss the target ``x``."""
    lines = [f"target: {p.metric} relative error <= {p.target:g}; chosen: {p.name} ({p.dtype})",
             f"{'':3s}{'candidate':36s} {'error':>9s} {'steady':>9s} {'compile':>9s}"]
    for o in p.options:
        mark = "-> " if o.name == p.name else ("   " if o.meets_target else " x ")
        lines.append(f"{mark}{o.name:36s} {o.predicted_error:9.3g} {o.steady_s:8.3g}s {o.compile_s:8.3g}s")
    return "\n".join(lines)
