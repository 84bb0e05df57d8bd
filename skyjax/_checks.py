"""Validation rules, each written once and applied both ways.

A :class:`Rule` names a parameter, says what its values must satisfy (a function written with
``jnp`` that works on concrete and traced arrays alike) and how to say it. :func:`enforce`
applies a list of rules: when every value is known (no tracer) it raises a ``ValueError`` that
names the parameter, its valid range and the value, before any work; when a value is traced
(inside a user's ``jax.jit``, or a fit) it attaches the same rules as one runtime check
(``eqx.branched_error_if``), whose error message starts with the same sentence for the first rule
broken (``EQX_ON_ERROR=nan`` gives NaNs instead).

The checks of the call arguments every entry point shares (viewer altitude, sun direction, view
directions, scene distances) are here, so each exists once.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from typing import Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._safe import array_module
from ._safe import is_concrete as is_concrete


class Rule(NamedTuple):
    """``name`` must satisfy ``valid(subject) -> bool array`` (``subject``: the value, or the
    module whose field it is); ``requirement`` completes "``name`` must be ..."."""

    name: str
    valid: Callable
    requirement: str


def check_integer(name: str, value, minimum: int = 1) -> None:
    """Refuse anything but an integer ``>= minimum`` (structure: checked at construction)."""
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def concrete(x):
    """``x`` as a numpy array when its value is known (not traced), else None."""
    return np.asarray(x) if is_concrete(x) else None


def _describe(value) -> str:
    value = np.asarray(value)
    return str(value.tolist()) if value.size <= 8 else f"an array of shape {value.shape}"


def enforce(rules, subject, value_of=None):
    """``subject`` after applying ``rules``: a ``ValueError`` for the first broken rule when the
    values are concrete, else the same rules as runtime errors on the traced values.

    ``value_of(subject, name)``: the value a rule is about (default: ``subject`` itself, or its
    field ``name`` when ``subject`` is an ``eqx.Module``); on traced values the whole ``subject``
    passes through one check.
    """
    module = isinstance(subject, eqx.Module)
    if value_of is None:
        def value_of(s, name):
            return getattr(s, name) if module else s
    if is_concrete(subject):
        # Known values are checked now, in NumPy (no program to compile for each little check,
        # and nothing staged out while a caller's jit is tracing): the rules use operators and
        # finite(), which work on NumPy and JAX arrays alike.
        values = jax.tree_util.tree_map(np.asarray, subject)
        for rule in rules:
            if not bool(np.all(rule.valid(values))):
                raise ValueError(f"{rule.name} must be {rule.requirement}, got {_describe(value_of(subject, rule.name))}")
        return subject
    # Traced: every rule in one runtime check (naming the first broken rule), not one check per
    # rule. Each check is a conditional around a host callback that the rest of the program
    # waits for: the 20 rules of an Atmosphere, one by one, doubled the fast preset's sky inside
    # a caller's jit (14.5 against 6.7 ms for 7371 views; docs/speed.md).
    bad = jnp.stack([jnp.logical_not(jnp.all(rule.valid(subject))) for rule in rules])
    messages = [f"{rule.name} must be {rule.requirement}" for rule in rules]
    return eqx.branched_error_if(subject, jnp.any(bad), jnp.argmax(bad), messages)


def finite(x):
    """``isfinite`` of a NumPy or a JAX array (the rules run on both: see :func:`enforce`)."""
    return array_module(x).isfinite(x)


def _squared_norm(v):
    return (v * v).sum(axis=-1)


ALTITUDE_RULES = (Rule("altitude_m", lambda h: finite(h) & (h >= 0), "finite and >= 0 (above the ground) [m]"),)
# |norm - 1| <= 1e-3 (NaN fails every comparison)
SUN_RULES = (Rule("sun_direction", lambda s: ((_squared_norm(s) >= (1 - 1e-3) ** 2) & (_squared_norm(s) <= (1 + 1e-3) ** 2)).all(),
                  "a finite unit ENU vector (norm 1 within 1e-3; skyjax.sun_direction makes one)"),)
VIEW_RULES = (Rule("view_directions", lambda v: finite(v).all() & (_squared_norm(v) >= 1e-12).all(),
                   "finite, non-zero vectors"),)
DISTANCE_RULES = (Rule("distances_m", lambda d: (d >= 0).all(), ">= 0 [m] (inf: to the end of the ray)"),)


def checked_altitude(altitude_m, dtype):
    """The viewer altitude as a scalar of ``dtype`` [m], >= 0."""
    altitude = jnp.asarray(altitude_m, dtype=dtype)
    if altitude.shape != ():
        raise ValueError(f"altitude_m must be a scalar [m], got shape {altitude.shape}")
    return enforce(ALTITUDE_RULES, altitude)


def checked_sun(sun_direction, dtype):
    """The sun direction as an ENU unit vector ``[3]`` of ``dtype``."""
    sun = jnp.asarray(sun_direction, dtype=dtype)
    if sun.shape != (3,):
        raise ValueError(f"sun_direction must be an ENU vector of shape (3,), got shape {sun.shape}")
    return enforce(SUN_RULES, sun)


def checked_suns(sun_directions, dtype):
    """Sun directions of a batch as ENU unit vectors ``[count >= 1, 3]`` of ``dtype``."""
    suns = jnp.asarray(sun_directions, dtype=dtype)
    if suns.ndim != 2 or suns.shape[1] != 3 or suns.shape[0] == 0:
        raise ValueError(f"sun_directions must have shape [count >= 1, 3], got {suns.shape}")
    return enforce((SUN_RULES[0]._replace(name="sun_directions"),), suns)


class AccuracyWarning(UserWarning):
    """A result outside the range its configuration is validated for (computed, but not vouched
    for): the message names the value, the range and what is known beyond it."""


# The deepest twilight an independent reference covers: the spherical Monte Carlo's sun 3 degrees
# below the horizon (tests/data/ordinates_reference.npz, docs/accuracy.md).
VALIDATED_SUN_ELEVATION_DEG = -3.0
# Below it by more than a float32 unit vector's rounding (1e-5 deg) counts as below.
_ELEVATION_TOLERANCE_DEG = 1e-3
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def _outside_package_stacklevel() -> int:
    """The ``stacklevel`` of the first caller outside skyjax (a warning points at user code)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == _PACKAGE_DIR:
        frame, level = frame.f_back, level + 1
    return level


def sun_elevation_deg(sun_direction) -> float | None:
    """The lowest elevation above the viewer's horizon [deg] of known ENU sun directions
    ``[..., 3]``; None when they are traced."""
    sun = concrete(sun_direction)
    if sun is None:
        return None
    sun = np.asarray(sun, dtype=float).reshape(-1, 3)
    return math.degrees(float(np.min(np.arctan2(sun[:, 2], np.hypot(sun[:, 0], sun[:, 1])))))


def twilight_flag(method, sun_direction) -> str | None:
    """Why ``method`` cannot vouch for the sky of known sun directions ``[..., 3]`` (the lowest
    below :data:`VALIDATED_SUN_ELEVATION_DEG`), or None (validated, traced suns, or a method
    without a twilight limit)."""
    note = method.twilight_note()
    elevation = sun_elevation_deg(sun_direction)
    if note is None or elevation is None or elevation >= VALIDATED_SUN_ELEVATION_DEG - _ELEVATION_TOLERANCE_DEG:
        return None
    return (f"the sun at {elevation:.1f} deg elevation is below {VALIDATED_SUN_ELEVATION_DEG:g} deg, the deepest "
            f"twilight {type(method).__name__} is validated for (a spherical Monte Carlo): {note}")


def flag_twilight(method, sun_direction) -> None:
    """Warn (:class:`AccuracyWarning`) with :func:`twilight_flag`'s reason, if any."""
    reason = twilight_flag(method, sun_direction)
    if reason is not None:
        warnings.warn(reason, AccuracyWarning, stacklevel=_outside_package_stacklevel())


def checked_views(view_directions, dtype):
    """View directions as an array ``[..., 3]`` of ``dtype``: at least one, finite and non-zero
    (normalised where they are used)."""
    views = jnp.asarray(view_directions, dtype=dtype)
    if views.ndim < 1 or views.shape[-1] != 3:
        raise ValueError(f"view_directions must have shape [..., 3], got {views.shape}")
    if views.size == 0:
        raise ValueError(f"view_directions must hold at least one direction, got shape {views.shape}")
    return enforce(VIEW_RULES, views)


def checked_distances(distances_m, dtype):
    """Distances along view rays [m], >= 0 (``inf``: to the end of the ray)."""
    return enforce(DISTANCE_RULES, jnp.asarray(distances_m, dtype=dtype))
