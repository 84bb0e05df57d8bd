"""Phase functions: normalisation and mean cosine against closed forms."""

import functools

import numpy as np
import pytest
import jax.numpy as jnp

import skyjax


@functools.lru_cache(maxsize=None)
def _nodes(n=1500):
    return np.polynomial.legendre.leggauss(n)


def _sphere_integral(f):
    # Gauss-Legendre in cos(theta); the azimuth integral is 2 pi. With 1500 nodes the rule is
    # exact to float64 rounding for these smooth integrands (peak width (1 - g) >= 0.05).
    x, w = _nodes()
    return 2.0 * np.pi * np.sum(w * f(x))


@pytest.mark.parametrize("g", [0.0, 0.5, 0.8, 0.95, -0.5])
def test_phase_functions_integrate_to_one(x64, g):
    hg = _sphere_integral(lambda c: np.asarray(skyjax.henyey_greenstein_phase(jnp.asarray(c), g)))
    cs = _sphere_integral(lambda c: np.asarray(skyjax.cornette_shanks_phase(jnp.asarray(c), g)))
    assert hg == pytest.approx(1.0, abs=1e-9)
    assert cs == pytest.approx(1.0, abs=1e-9)


def test_rayleigh_phase_integrates_to_one(x64):
    assert _sphere_integral(lambda c: np.asarray(skyjax.rayleigh_phase(jnp.asarray(c)))) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("g", [0.3, 0.8, -0.5])
def test_mean_cosines(x64, g):
    # Henyey-Greenstein: <cos> = g by construction. Cornette-Shanks: <cos> = 3 g (4 + g^2) / (5 (2 + g^2))
    # (Cornette and Shanks 1992, eq. 9).
    hg = _sphere_integral(lambda c: c * np.asarray(skyjax.henyey_greenstein_phase(jnp.asarray(c), g)))
    cs = _sphere_integral(lambda c: c * np.asarray(skyjax.cornette_shanks_phase(jnp.asarray(c), g)))
    assert hg == pytest.approx(g, abs=1e-9)
    assert cs == pytest.approx(3 * g * (4 + g * g) / (5 * (2 + g * g)), abs=1e-9)


def test_forward_peak_of_henyey_greenstein():
    # P(1) = (1 + g) / (4 pi (1 - g)^2) in closed form.
    g = 0.8
    assert float(skyjax.henyey_greenstein_phase(1.0, g)) == pytest.approx((1 + g) / (4 * np.pi * (1 - g) ** 2), rel=1e-6)
