"""The safe elementary functions at their singular points: finite values and derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from skyjax._safe import arcsin_unit, disk_fraction_above, exprel_nonpositive, loglinear_segment_integral, safe_divide, safe_sqrt


def test_safe_sqrt_at_zero_and_below(x64):
    for x in [0.0, -1e-300, -3.0]:
        assert float(safe_sqrt(x)) == 0.0
        assert float(jax.grad(safe_sqrt)(x)) == 0.0
    assert float(jax.grad(safe_sqrt)(4.0)) == pytest.approx(0.25)


def test_safe_divide_by_zero(x64):
    assert float(safe_divide(1.0, 0.0)) == 0.0
    gx, gy = jax.grad(safe_divide, argnums=(0, 1))(1.0, 0.0)
    assert float(gx) == 0.0 and float(gy) == 0.0
    assert float(safe_divide(6.0, 3.0)) == 2.0


def test_exprel_against_expm1_and_its_derivative(x64):
    x = -np.logspace(-12, 3, 400)
    for dtype, tol in [(jnp.float32, 5e-7), (jnp.float64, 5e-12)]:
        got = np.asarray(exprel_nonpositive(jnp.asarray(x, dtype=dtype)), dtype=np.float64)
        np.testing.assert_allclose(got, np.expm1(x) / x, rtol=tol)
    # d/dx (e^x - 1)/x = (x e^x - e^x + 1) / x^2 -> 1/2 at 0; continuous across the branch switch.
    grad = jax.vmap(jax.grad(exprel_nonpositive))
    xs = jnp.array([0.0, -0.0999999, -0.1, -0.1000001, -5.0])
    expected = np.where(xs == 0, 0.5, (xs * np.exp(xs) - np.exp(xs) + 1) / np.where(xs == 0, 1, xs) ** 2)
    np.testing.assert_allclose(grad(xs), expected, rtol=1e-6)


def test_loglinear_segment_integral_is_exact_for_exponentials(x64):
    # integral_0^L exp(a + (b - a) t / L) dt = L (e^b - e^a) / (b - a), also for huge |b - a|.
    for a, b in [(0.0, -1.0), (-3.0, 2.0), (-700.0, -1.0), (-1.0, -1.0), (5.0, 5.0 + 1e-9)]:
        length = 7.0
        exact = length * np.exp(a) if a == b else length * np.exp(a) * np.expm1(b - a) / (b - a)
        assert float(loglinear_segment_integral(a, b, length)) == pytest.approx(exact, rel=1e-9)
    g = jax.grad(loglinear_segment_integral, argnums=(0, 1))(-2.0, -2.0, 1.0)
    np.testing.assert_allclose(g, [0.5 * np.exp(-2.0)] * 2, rtol=1e-9)


def test_disk_fraction_at_tangent_points(x64):
    assert float(disk_fraction_above(-1.0)) == 0.0 and float(disk_fraction_above(1.0)) == 1.0
    assert float(disk_fraction_above(0.0)) == pytest.approx(0.5)
    for x in [-2.0, -1.0, 1.0, 3.0]:
        assert float(jax.grad(disk_fraction_above)(x)) == 0.0
    # Against the area of a circular segment computed by quadrature.
    y = np.linspace(-1, 1, 200001)
    chord = 2 * np.sqrt(1 - y**2)
    for x in [-0.7, 0.2, 0.95]:
        # The line lies at -x from the centre: area above it over pi.
        area = np.trapezoid(np.where(y > -x, chord, 0), y) / np.pi
        assert float(disk_fraction_above(x)) == pytest.approx(area, abs=1e-5)
    assert float(jax.grad(disk_fraction_above)(0.3)) == pytest.approx(2 / np.pi * np.sqrt(1 - 0.09))


def test_float32_arcsin_is_as_accurate_as_xla():
    """In float32 :func:`arcsin_unit` is Cephes' polynomial: over [-1, 1] (2 million points and the
    branch point 1/2, the ends) within 2e-7 of the float64 arcsin, XLA's own float32 arcsin being
    within 1.8e-7 (float32's spacing near pi/2 is 1.2e-7); odd, and pi/2 at 1. The disk fraction
    built on it, within 3e-7 of the float64 formula."""
    x = np.concatenate([np.linspace(-1.0, 1.0, 2_000_001), [0.5, -0.5, np.nextafter(0.5, 1.0), 1.0, -1.0, 0.0]])
    x32 = jnp.asarray(x, jnp.float32)
    exact = np.arcsin(np.asarray(x32, np.float64))
    got = np.asarray(jax.jit(arcsin_unit)(x32), np.float64)
    assert np.max(np.abs(got - exact)) < 2e-7
    np.testing.assert_array_equal(np.asarray(arcsin_unit(-x32)), -np.asarray(arcsin_unit(x32)))
    assert float(arcsin_unit(jnp.float32(1.0))) == np.float32(np.pi / 2)
    xd = np.asarray(x32, np.float64)
    formula = np.clip(0.5 + (xd * np.sqrt(np.clip(1 - xd * xd, 0, None)) + np.arcsin(xd)) / np.pi, 0.0, 1.0)
    assert np.max(np.abs(np.asarray(jax.jit(disk_fraction_above)(x32), np.float64) - formula)) < 3e-7


def test_float64_arcsin_is_within_two_ulp(x64):
    """In float64 :func:`arcsin_unit` is fdlibm's rational function: over [-1, 1] (2 million points,
    the branch point 1/2, the ends, a tiny value) within 2 units in the last place of NumPy's
    arcsin; odd. The disk fraction built on it, within 4e-16 of the formula with NumPy's arcsin
    (written with ``(1 - x)(1 + x)`` under the root, as the code has it: near ``x = -1`` the sum
    cancels to 1e-10, so the difference is of the rounding of the terms, 2e-16)."""
    x = np.concatenate([np.linspace(-1.0, 1.0, 2_000_001), [0.5, np.nextafter(0.5, 0.0), np.nextafter(0.5, 1.0), 1.0, -1.0,
                                                            1e-300, 0.0]])
    asin = jax.jit(arcsin_unit)
    got = np.asarray(asin(jnp.asarray(x)))
    exact = np.arcsin(x)
    assert np.all(np.abs(got - exact) <= 2 * np.spacing(np.abs(exact)))
    np.testing.assert_array_equal(np.asarray(asin(-jnp.asarray(x))), -got)
    formula = np.clip(0.5 + (x * np.sqrt(np.clip((1 - x) * (1 + x), 0, None)) + np.arcsin(x)) / np.pi, 0.0, 1.0)
    assert np.max(np.abs(np.asarray(jax.jit(disk_fraction_above)(jnp.asarray(x))) - formula)) < 4e-16
