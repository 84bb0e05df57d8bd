"""Phase functions [1/sr] of the scattering angle, each normalised to 1 over the sphere.

``cos_theta`` is the cosine of the angle between the propagation directions of the incident
and the scattered light; for sunlight scattered toward a viewer it is ``dot(view, sun)``, where
``view`` points from the viewer into the sky and ``sun`` toward the sun.
"""

from __future__ import annotations

import jax.numpy as jnp

MIE_PHASE_FUNCTIONS = ("henyey_greenstein", "cornette_shanks")


def rayleigh_phase(cos_theta):
    """Rayleigh phase function ``3 / (16 pi) (1 + cos^2 theta)`` (no depolarisation)."""
    return 3.0 / (16.0 * jnp.pi) * (1.0 + cos_theta * cos_theta)


def _hg_denominator(cos_theta, g):
    # (1 + g^2 - 2 g cos)^(3/2): the base is >= (1 - |g|)^2 > 0 for |g| < 1, so no guard is needed.
    base = 1.0 + g * g - 2.0 * g * cos_theta
    return base * jnp.sqrt(base)


def henyey_greenstein_phase(cos_theta, g):
    """Henyey-Greenstein phase function ``(1 - g^2) / (4 pi (1 + g^2 - 2 g cos)^(3/2))``.

    ``g`` in (-1, 1) is the mean cosine of the scattering angle (asymmetry).
    """
    return (1.0 - g * g) / (4.0 * jnp.pi * _hg_denominator(cos_theta, g))


def cornette_shanks_phase(cos_theta, g):
    """Cornette-Shanks phase function (Cornette and Shanks 1992, doi:10.1364/AO.31.003152).

    ``3 (1 - g^2) (1 + cos^2) / (8 pi (2 + g^2) (1 + g^2 - 2 g cos)^(3/2))``: Henyey-Greenstein
    with a Rayleigh-like factor, closer to Mie theory at small g.
    """
    return (
        3.0 * (1.0 - g * g) * (1.0 + cos_theta * cos_theta)
        / (8.0 * jnp.pi * (2.0 + g * g) * _hg_denominator(cos_theta, g))
    )


def mie_phase(name: str, cos_theta, g):
    """The aerosol phase function called ``name`` (one of ``MIE_PHASE_FUNCTIONS``)."""
    if name == "henyey_greenstein":
        return henyey_greenstein_phase(cos_theta, g)
    if name == "cornette_shanks":
        return cornette_shanks_phase(cos_theta, g)
    raise ValueError(f"mie_phase_function must be one of {MIE_PHASE_FUNCTIONS}, got {name!r}")


def species_phases(atmosphere, cos_theta, species=("rayleigh", "aerosol")):
    """Phase functions ``[..., n]`` [1/sr] of the scatterers among the static ``species``
    (``"rayleigh"``, ``"aerosol"``; others ignored), in that order."""
    phases = {
        "rayleigh": lambda: rayleigh_phase(cos_theta),
        "aerosol": lambda: mie_phase(atmosphere.mie_phase_function, cos_theta, atmosphere.mie_g),
    }
    return jnp.stack([phases[s]() for s in species if s in phases], axis=-1)
