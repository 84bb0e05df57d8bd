"""Safe elementary functions for differentiable code.

Every function here is finite, and has a finite derivative, at the points where the naive
form would not (``sqrt`` at 0, ``expm1(x) / x`` at 0, the fraction of a disk above a line at
its tangent points). The trick is the "double where": make the input safe first, compute,
then select, so that the branch a ``where`` discards never sees a singular value.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def safe_sqrt(x):
    """``sqrt(max(x, 0))`` with derivative ``1 / (2 sqrt(x))`` for ``x > 0`` and 0 for ``x <= 0``.

    Used for ray-sphere discriminants: at tangency the discriminant is 0 (or a rounding error
    either side of it) and the plain ``sqrt`` would have an infinite derivative.
    """
    positive = x > 0
    x_safe = jnp.where(positive, x, 1.0)
    return jnp.where(positive, jnp.sqrt(x_safe), 0.0)


def safe_divide(numerator, denominator):
    """``numerator / denominator``, 0 where ``denominator == 0`` (value and derivative)."""
    nonzero = denominator != 0
    denominator_safe = jnp.where(nonzero, denominator, 1.0)
    return jnp.where(nonzero, numerator / denominator_safe, 0.0)


def exprel_nonpositive(x):
    """``(exp(x) - 1) / x`` for ``x <= 0``, equal to 1 at ``x = 0``.

    For ``|x| < 0.1`` the Taylor polynomial to ``x^6`` (truncation ``|x|^7 / 8! < 3e-12``
    relative); beyond it ``(exp(x) - 1) / x``, whose cancellation costs at most ``eps / 0.1``
    (6e-7 in float32). ``exp`` rather than ``expm1``: XLA vectorises it on CPU, ``expm1`` it does
    not (20 x slower here).
    """
    small = x > -0.1
    x_safe = jnp.where(small, -1.0, x)
    taylor = 1.0 + x * (1 / 2 + x * (1 / 6 + x * (1 / 24 + x * (1 / 120 + x * (1 / 720 + x / 5040)))))
    return jnp.where(small, taylor, (jnp.exp(x_safe) - 1.0) / x_safe)


def loglinear_segment_integral(log_f0, log_f1, length):
    """Integral over a segment of ``length`` of a function whose logarithm is linear.

    With ``f(0) = exp(log_f0)`` and ``f(length) = exp(log_f1)`` the integral is
    ``length * (f1 - f0) / (log_f1 - log_f0)``; written as
    ``length * exp(max) * exprel(-|log_f1 - log_f0|)`` it never overflows, is exact for an
    exponential integrand and reduces to ``length * f0`` when ``f0 == f1``.
    """
    gap = jnp.abs(log_f1 - log_f0)
    # max(a, b) written as (a + b + |a - b|) / 2: at a tie its derivative splits 1/2 : 1/2 (as
    # the true partial derivatives e^a / 2 do), where jnp.maximum would give all of it to one side.
    upper = 0.5 * (log_f0 + log_f1 + gap)
    return length * jnp.exp(upper) * exprel_nonpositive(-gap)


# asin's rational approximation in float64, ``asin(x) = x + x t R(t)`` with ``t = x^2``, from fdlibm's
# e_asin.c: "Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved. Developed at SunSoft,
# a Sun Microsystems, Inc. business. Permission to use, copy, modify, and distribute this software
# is freely granted, provided that this notice is preserved."
_ASIN_P = (1.66666666666666657415e-01, -3.25565818622400915405e-01, 2.01212532134862925881e-01,
           -4.00555345006794114027e-02, 7.91534994289814532176e-04, 3.47933107596021167570e-05)
_ASIN_Q = (-2.40339491173441421878e+00, 2.02094576023350569471e+00, -6.88283971605453293030e-01,
           7.70381505559019352791e-02)
_PIO2_HI, _PIO2_LO = 1.57079632679489655800e+00, 6.12323399573676603587e-17


def arcsin_unit(x):
    """``asin(x)`` for ``x`` in [-1, 1], as polynomials XLA's CPU loops vectorise (its own ``asin``
    is a call per element: 25 ms for 2.9 million float32 points against 1 ms here, 48 against 10 ms
    in float64; it is most of the time of the sun's visible fraction at every sample of a table's
    rays). Both use ``asin(x) = pi/2 - 2 asin(sqrt((1 - |x|) / 2))`` past ``|x| = 1/2``. In
    float32 (and narrower) Cephes' ``asinf`` polynomial: within 1.7e-7 of the exact value over the
    interval, as XLA's own (1.8e-7). In float64 fdlibm's rational function (``_ASIN_P``,
    ``_ASIN_Q``): within 2 units in the last place of NumPy's. No derivative: for use inside a
    custom JVP (:func:`disk_fraction_above`)."""
    a = jnp.abs(x)
    big = a > 0.5
    if jnp.finfo(jnp.result_type(x)).bits > 32:
        t = jnp.where(big, 0.5 * (1.0 - a), a * a)
        p = t * (_ASIN_P[0] + t * (_ASIN_P[1] + t * (_ASIN_P[2] + t * (_ASIN_P[3] + t * (_ASIN_P[4] + t * _ASIN_P[5])))))
        w = p / (1.0 + t * (_ASIN_Q[0] + t * (_ASIN_Q[1] + t * (_ASIN_Q[2] + t * _ASIN_Q[3]))))
        s = jnp.sqrt(t)
        return jnp.copysign(jnp.where(big, _PIO2_HI - (2.0 * (s + s * w) - _PIO2_LO), a + a * w), x)
    z = jnp.where(big, 0.5 * (1.0 - a), a * a)
    s = jnp.where(big, jnp.sqrt(z), a)
    p = ((((4.2163199048e-2 * z + 2.4181311049e-2) * z + 4.5470025998e-2) * z + 7.4953002686e-2) * z
         + 1.6666752422e-1) * z * s + s
    return jnp.copysign(jnp.where(big, 0.5 * jnp.pi - 2.0 * p, p), x)


@jax.custom_jvp
def disk_fraction_above(x):
    """Fraction of a disk's area above a straight line, ``x`` = (centre height) / (disk radius).

    ``f(x) = 1/2 + (x sqrt(1 - x^2) + asin(x)) / pi`` for ``|x| <= 1``, 0 below, 1 above. Its
    derivative ``(2/pi) sqrt(1 - x^2)`` is finite everywhere (the separate derivatives of the
    two terms are not at ``x = +-1``, hence the custom JVP).
    """
    xc = jnp.clip(x, -1.0, 1.0)
    root = safe_sqrt((1.0 - xc) * (1.0 + xc))
    fraction = jnp.clip(0.5 + (xc * root + arcsin_unit(xc)) / jnp.pi, 0.0, 1.0)
    # Exactly 0 and 1 beyond the tangent points (the formula leaves rounding residues there).
    return jnp.where(x <= -1.0, 0.0, jnp.where(x >= 1.0, 1.0, fraction))


@disk_fraction_above.defjvp
def _disk_fraction_above_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    xc = jnp.clip(x, -1.0, 1.0)
    slope = (2.0 / jnp.pi) * safe_sqrt((1.0 - xc) * (1.0 + xc))
    return disk_fraction_above(x), slope * dx


def is_concrete(*values) -> bool:
    """Whether every leaf of ``values`` is known (not a tracer)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(values))


def array_module(*values):
    """``numpy`` when every value is a NumPy array or a Python number (known values: computed on
    the host, with no program to compile), else ``jax.numpy`` (JAX arrays, tracers)."""
    host = (np.ndarray, np.generic, float, int)
    return np if all(isinstance(x, host) for x in jax.tree_util.tree_leaves(values)) else jnp


def horizon_dip(radius, height):
    """Depression of the geometric horizon [rad] seen from ``height`` above a sphere of ``radius``:
    ``acos(radius / (radius + height))`` as ``atan(sqrt(height (2 radius + height)) / radius)``, with
    no cancellation for small heights and a finite derivative at height 0."""
    return jnp.arctan2(safe_sqrt(height * (2.0 * radius + height)), radius)
