"""Direction quadratures on the sphere and the hemisphere (NumPy: static, built at trace time).

- :func:`fibonacci_directions`: ``n`` equal-area, equal-weight directions (the seed's
  ``n_omega`` set and the isotropic table's rays);
- :func:`rotated_fibonacci_directions`: copies of that lattice turned by a low-discrepancy
  sequence of rotations, one per sample point of a ray;
- :func:`gauss_product_directions`: Gauss-Legendre in the polar cosine times uniform azimuths;
- :func:`cosine_hemisphere_rule`: the upper hemisphere with weights ``mu dOmega`` (irradiance).
"""

from __future__ import annotations

import numpy as np

DIRECTION_SETS = ("fibonacci", "gauss")


def fibonacci_directions(count: int) -> np.ndarray:
    """``count`` unit vectors ``[count, 3]`` spread evenly over the sphere (equal-area lattice)."""
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def rotated_fibonacci_directions(count: int, copies: int) -> np.ndarray:
    """``copies`` Fibonacci lattices of ``count`` directions ``[copies, count, 3]``, copy ``k``
    shifted in the zenith cosine by a fraction ``frac(k / golden ratio)`` of its spacing and turned
    about the vertical by ``2 pi frac(k / plastic number)`` (a low-discrepancy sequence of
    rotations): neighbouring sample points of a ray then sample the sphere differently, so the
    quadrature error of a peaked phase function averages out along the ray instead of repeating."""
    k = np.arange(copies)[:, None]
    shift = np.mod(0.5 + k * 0.6180339887498949, 1.0)
    turn = 2.0 * np.pi * np.mod(k * 0.7548776662466927, 1.0)
    i = np.arange(count)[None, :]
    z = 1.0 - 2.0 * (i + shift) / count
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i + turn
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def gauss_product_directions(count: int):
    """A product rule on the sphere: Gauss-Legendre nodes in the polar cosine times ``2 k``
    equally spaced azimuths, ``k = max(1, round(sqrt(count / 2)))`` (``2 k^2`` directions, exact for
    polynomials of degree ``2 k - 1`` in the cosine and trigonometric ones of order ``< 2 k`` in
    the azimuth). Returns directions ``[2 k^2, 3]`` and weights summing to 4 pi."""
    k = max(1, int(round(np.sqrt(count / 2.0))))
    mu, w_mu = np.polynomial.legendre.leggauss(k)
    phi = (np.arange(2 * k) + 0.5) * np.pi / k
    mu_g, phi_g = np.meshgrid(mu, phi, indexing="ij")
    rho = np.sqrt(1.0 - mu_g**2)
    dirs = np.stack([rho * np.cos(phi_g), rho * np.sin(phi_g), mu_g], axis=-1).reshape(-1, 3)
    weights = (w_mu[:, None] * np.full(2 * k, np.pi / k)[None, :]).reshape(-1)
    return dirs, weights


def sphere_rule(direction_set: str, count: int):
    """The directions ``[n, 3]`` and weights ``[n]`` (summing to 4 pi) of a named set:
    ``"fibonacci"`` (``count`` equal-weight directions) or ``"gauss"``
    (:func:`gauss_product_directions`, the nearest ``2 k^2`` to ``count``)."""
    if direction_set == "gauss":
        return gauss_product_directions(count)
    if direction_set == "fibonacci":
        return fibonacci_directions(count), np.full(count, 4.0 * np.pi / count)
    raise ValueError(f"direction_set must be one of {DIRECTION_SETS}, got {direction_set!r}")


def cosine_hemisphere_rule(n_mu: int = 12, n_azimuth: int = 24):
    """Directions of the upper hemisphere ``[n_mu n_azimuth, 3]`` (azimuth 0 along x) and weights
    ``mu dOmega`` summing to pi: Gauss-Legendre in the zenith cosine times uniform azimuths."""
    x, w = np.polynomial.legendre.leggauss(n_mu)
    mu, w_mu = 0.5 * (x + 1.0), 0.5 * w
    phi = (np.arange(n_azimuth) + 0.5) * 2.0 * np.pi / n_azimuth
    m, p = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1.0 - m * m)
    dirs = np.stack([s * np.cos(p), s * np.sin(p), m], axis=-1).reshape(-1, 3)
    weights = (w_mu[:, None] * m * (2.0 * np.pi / n_azimuth)).reshape(-1)
    return dirs, weights
