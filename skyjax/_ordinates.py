"""The diffuse light field by discrete ordinates: a plane-parallel column per sun angle, lit
through the spherical atmosphere (pseudo-spherical), with delta-M scaling of the aerosol peak.

This is the engine of :class:`skyjax.DiscreteOrdinates`. For a table of sun elevations it solves,
for every azimuthal Fourier mode, the plane-parallel radiative transfer equation of a column of
the atmosphere over a Lambertian ground, with the direct sun reaching each level through the
spherical atmosphere (its optical depth from the transmittance table, the planet's shadow
included): the "pseudo-spherical" approximation of DISORT as libRadtran uses it. View rays then
integrate, in their spherical geometry, the source of the diffuse field at each sample point
(its altitude, the sun's local elevation, the local view and sun zenith angles), while the exact
single scattering stays the gathering's own (:mod:`skyjax._gather`).

The equations (Chandrasekhar 1960; Stamnes et al. 1988 and the DISORT report, 2000):

- Radiance ``I(tau, mu, phi) = sum_m I_m(tau, mu) cos(m (phi - phi_0))`` (``mu`` the cosine of the
  propagation direction to the upward vertical, ``phi_0`` the azimuth of the sunbeam), ``2 n``
  streams at the double-Gauss cosines ``+-mu_j`` with weights ``w_j``.
- Source of mode ``m``: ``J_m(mu) = (omega / 2) sum_l (2 l + 1) chi_l Lambda_l^m(mu) sum_j w_j
  Lambda_l^m(mu_j) I_m(mu_j) + (omega / 4 pi) (2 - delta_m0) sum_l (2 l + 1) chi_l Lambda_l^m(mu)
  Lambda_l^m(-mu_s) F``, with ``Lambda_l^m`` the normalised associated Legendre functions, ``chi_l``
  the phase function's Legendre moments and ``F`` the sunlight reaching the level.
- Delta-M (Wiscombe 1977): each scatterer's forward peak ``f = chi_2n`` is taken out of its
  scattering and extinction (``beta_s' = (1 - f) beta_s``, ``beta_e' = beta_e - f beta_s``,
  ``chi_l' = (chi_l - f) / (1 - f)``): the light scattered into the peak counts as unscattered, so a
  few streams carry the aerosol's smooth part. The single scattering is not truncated (it is the
  gathering's exact one, as DISORT's TMS correction makes it), and the light delta-M counts as
  unscattered is added to it: the single scattering of the scaled sunbeam seen through the scaled
  extinction, less the true one (:func:`peak_scattered_segments`).
- Between levels the source is linear in optical depth, and each stream's radiance is carried
  across a layer exactly for that source: ``I(k + 1) = t I(k) + (e - t) J(k) + (1 - e) J(k + 1)``
  (``t = exp(-dtau / mu)``, ``e = (1 - t) / (dtau / mu)``). With the ground's reflection below and
  no light from above, these equations form a two-point boundary-value problem, solved exactly by
  one sweep up (the reflection ``u_k = R_k d_k + s_k`` of everything below level ``k``, the adding
  method's invariant) and one back-substitution down: ``2 K`` solves of ``2 n x 2 n`` systems, no
  iteration over orders, every order of scattering and of ground reflection at once.
- Derivatives by the implicit function theorem (``jax.lax.custom_linear_solve``): the levels solve
  ``J x = r`` with ``J`` and ``r`` functions of the optics, so a tangent is ``J^-1 (dr - dJ x)`` (one
  more sweep per tangent) and the reverse pass one adjoint sweep ``J^-T`` (the sweep as a program
  linear in its right side, transposed by JAX) and the derivative of ``J``'s entries; neither
  differentiates the eliminations.

The sun's factor ``sin^m`` of every mode is divided out analytically (the beam's source uses the
reduced functions ``Lambda_l^m / sin^m``), and the view's with it: the azimuthal sum at a view
sample is ``sum_m C_m ...`` with ``C_m = Re((a + i b)^m) = sin^m(view) sin^m(sun) cos(m dphi)``,
``a = nu - mu_v mu_s``, computed by the recurrence ``C_m = 2 a C_{m-1} - rho^2 C_{m-2}`` with
``rho^2 = (1 - mu_v^2)(1 - mu_s^2)``: no division, no square root, finite gradients at the zenith.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atmosphere import extinction_per_species, scattering_per_species
from ._integrator import RayIntegrals
from ._phase import species_phases
from ._rays import segment_columns, sun_visible_fraction
from ._safe import exprel_nonpositive, loglinear_segment_integral, safe_divide
from ._sun_rows import log_row_slopes, log_rows, log_rows_at
from ._sun_rows import lowest_sun_elevation as lowest_sun_elevation
from ._sun_rows import sun_row_coordinate as sun_row_coordinate
from ._sun_rows import sun_row_elevations as sun_row_elevations
from ._transmittance import TransmittanceTable, lookup_column_to_top

# Quadrature of the phase functions' Legendre moments: Gauss-Legendre in cos(theta). 512 nodes
# resolve a Henyey-Greenstein peak of g = 0.95 (width ~(1-g)^2 / (2g) in cos theta = 1.3e-3,
# against a node spacing of ~2e-5 at the ends) to 1e-7 in every moment up to l = 64.
PHASE_MOMENT_NODES = 512
# Levels at equal steps of exp(-h / (LEVEL_SCALE H_R)): twice the molecular scale height spreads
# them over the sunlit upper air of twilight (with 1, the top layer spans 28-60 km at 32 layers
# and the twilight sky's multiply scattered light came out 35 % too bright at 440 nm), while the
# lowest layer stays ~0.5 km thick.
LEVEL_SCALE = 2.0
# Added to the mean intensity (per unit solar irradiance: ~1e-2 in daylight, ~1e-6 in deep
# twilight) before its logarithm: keeps log and the ratios finite where the field is black, with
# their derivatives (at 1e-20 the ratio's derivative, 1 / floor^2, overflowed float32).
MEAN_FLOOR = 1e-12


def reduced_legendre(mu, degree: int, modes: int | None = None) -> list:
    """Reduced normalised associated Legendre functions as rows ``table[m][l]`` (arrays shaped
    like ``mu``; ``m < modes``, default ``degree + 1``, and ``l <= degree``):
    ``Lambda_l^m(mu) / (1 - mu^2)^(m / 2)`` with ``Lambda_l^m = sqrt((l - m)! / (l + m)!) P_l^m``
    (no Condon-Shortley phase; 0 for ``l < m``), a polynomial in ``mu``. The recurrences of
    DISORT's LEPOLY (Dave and Armstrong 1970). NumPy or JAX, as ``mu`` is."""
    xp = jnp if isinstance(mu, jax.Array) else np
    mu = xp.asarray(mu)
    table = []
    diagonal = xp.ones_like(mu)  # reduced Lambda_m^m
    for m in range(degree + 1 if modes is None else min(modes, degree + 1)):
        if m > 0:
            # Lambda_m^m = sqrt((2m - 1) / (2m)) sin Lambda_{m-1}^{m-1}
            diagonal = diagonal * np.sqrt((2.0 * m - 1.0) / (2.0 * m))
        row = [xp.zeros_like(mu)] * m + [diagonal]
        if m < degree:
            row.append(np.sqrt(2.0 * m + 1.0) * mu * diagonal)
        for k in range(m + 2, degree + 1):
            row.append(((2 * k - 1) * mu * row[k - 1] - np.sqrt((k - 1.0) ** 2 - m * m) * row[k - 2])
                       / np.sqrt(k * k - m * m))
        table.append(row)
    return table


def legendre_array(mu, degree: int, reduced: bool, modes: int | None = None):
    """:func:`reduced_legendre` as an array ``[..., M, degree + 1]`` (entry ``[m, l]``), or with
    ``reduced=False`` times ``(1 - mu^2)^(m / 2)``: ``Lambda_l^m`` itself (NumPy only there: the
    power's derivative is infinite at ``mu = +-1``)."""
    xp = jnp if isinstance(mu, jax.Array) else np
    table = reduced_legendre(mu, degree, modes)
    out = xp.stack([xp.stack(row, axis=-1) for row in table], axis=-2)
    if reduced:
        return out
    if xp is jnp:
        raise TypeError("legendre_array(reduced=False) takes NumPy cosines (static stream nodes)")
    sin2 = (1.0 - mu) * (1.0 + mu)
    power = np.stack([sin2 ** (0.5 * m) for m in range(len(table))], axis=-1)
    return out * power[..., :, None]


def phase_moments(atmosphere, scatterers, count: int):
    """Legendre moments ``chi_l [n, count]`` (``chi_0 = 1``) of the phase functions of the static
    ``scatterers``: ``chi_l = (1 / 2) integral 4 pi p(x) P_l(x) dx`` by Gauss-Legendre quadrature
    through :func:`~skyjax._phase.species_phases`, so any phase function the library offers has
    its moments."""
    x, w = np.polynomial.legendre.leggauss(PHASE_MOMENT_NODES)
    legendre = np.polynomial.legendre.legvander(x, count - 1)  # [q, count]
    dtype = jnp.result_type(atmosphere.mie_g)
    p = species_phases(atmosphere, jnp.asarray(x, dtype), scatterers)  # [q, n]
    return 2.0 * jnp.pi * jnp.einsum("qn,q,ql->nl", p, jnp.asarray(w, dtype), jnp.asarray(legendre, dtype))


def level_altitudes(atmosphere, layers: int):
    """Altitudes of the ``layers + 1`` levels [m], ground to top, at equal steps of
    ``exp(-h / (LEVEL_SCALE H_R))``."""
    top = atmosphere.top_altitude_m
    H = atmosphere.rayleigh_scale_height_m * LEVEL_SCALE
    x = jnp.linspace(0.0, 1.0, layers + 1, dtype=top.dtype)
    h = -H * jnp.log1p(-x * -jnp.expm1(-top / H))
    return h.at[-1].set(top)


def level_coordinate(atmosphere, altitude_m, layers: int):
    """Fractional level index ``[...]`` in [0, layers] of altitudes (the inverse of
    :func:`level_altitudes`)."""
    top = atmosphere.top_altitude_m
    H = atmosphere.rayleigh_scale_height_m * LEVEL_SCALE
    # exp - 1 rather than expm1 at every view sample (XLA vectorises exp on CPU, not expm1): its
    # cancellation near the ground costs an absolute 1e-7 x layers in the level coordinate.
    x = (jnp.exp(-altitude_m / H) - 1.0) / jnp.expm1(-top / H)
    return jnp.clip(x * layers, 0.0, layers)


def eliminate_without_pivoting(A, b):
    """``A^-1 b`` for a batch of small systems ``A [..., N, N]``, ``b [..., N, K]``, by Gauss-Jordan
    elimination without pivoting, the batch as the arrays' last axis (vectorised across systems),
    and the elimination's ``N`` steps for :func:`solve_factored`: step ``p``'s pivot's reciprocal
    and its column less the unit vector ``e_p``, ``[N, B]`` and ``[N, N, B]`` (``B`` the
    flattened batch).

    The adding sweep's matrices are ``I - N`` with ``|N|`` elementwise at most mode 0's matrix
    (``|cos m phi| <= 1`` under a phase function >= 0), whose entries are >= 0 and whose spectral
    radius is below 1 while the layer and what lies below it absorb or let out any light: an
    M-matrix, and every other mode's an H-matrix, for which elimination without pivoting is
    stable (Golub and Van Loan, 4.1-4.2). The batch of the sweep's 10 x 10 systems (10 streams,
    32 sun rows x 3 wavelengths x 10 modes) took 0.7-0.8 ms here against 1.9 ms for LAPACK's
    pivoted solve through XLA on CPU (a factorisation and two triangular solves per system);
    ``SkyConfig()``'s sky 273 -> 156 ms. The tables equal the pivoted solve's to 1e-15 in float64
    (tests/test_ordinates.py)."""
    batch, (n, k) = A.shape[:-2], b.shape[-2:]
    W = jnp.concatenate([A, b], axis=-1).reshape((-1, n, n + k))
    W = jnp.moveaxis(W, 0, -1)  # [N, N + K, B]
    eye = jnp.eye(n, dtype=A.dtype)[:, :, None]
    inverse_pivots, columns = [], []
    for p in range(n):
        inverse_pivot = 1.0 / W[p, p]
        column = W[:, p]  # [N, B]
        row = W[p] * inverse_pivot
        W = (W - column[:, None, :] * row[None]).at[p].set(row)
        inverse_pivots.append(inverse_pivot)
        columns.append(column - eye[p])
    x = jnp.moveaxis(W[:, n:], -1, 0).reshape(batch + (n, k))
    return x, (jnp.stack(inverse_pivots), jnp.stack(columns))


def solve_factored(factors, b):
    """``A^-1 b`` for ``b [..., N, K]`` from :func:`eliminate_without_pivoting`'s ``factors`` of
    ``A [..., N, N]``: the elimination's steps replayed on ``b``. Linear in ``b`` with the factors
    constant (multiplications, no division by ``b``), so that :func:`jax.linear_transpose` can
    transpose it."""
    inverse_pivots, columns = factors
    batch, (n, k) = b.shape[:-2], b.shape[-2:]
    c = jnp.moveaxis(b.reshape((-1, n, k)), 0, -1)  # [N, K, B]
    for p in range(n):
        # Row p divided by the pivot; every other row less its multiple: c - (column - e_p) c_p'.
        pivot_row = c[p] * inverse_pivots[p]  # [K, B]
        c = c - columns[p][:, None, :] * pivot_row[None]
    return jnp.moveaxis(c, -1, 0).reshape(batch + (n, k))


def solve_without_pivoting(A, b):
    """``A^-1 b`` by :func:`eliminate_without_pivoting`."""
    return eliminate_without_pivoting(A, b)[0]


class ScaledOptics(eqx.Module):
    """Delta-M scaled optical properties at unit relative density (per species of the
    computation): ``extinction [species, L]``, ``scattering [n, L]`` of the scatterers,
    truncated moments ``moments [n, streams]`` and the peak fractions ``peak [n]``."""

    extinction: jax.Array
    scattering: jax.Array
    moments: jax.Array
    peak: jax.Array


def scaled_optics(atmosphere, species, scatterers, streams: int, delta_m: bool) -> ScaledOptics:
    """The scaled coefficients and moments of :class:`ScaledOptics` (delta-M with
    ``f = chi_streams`` when ``delta_m``, else ``f = 0``)."""
    chi = phase_moments(atmosphere, scatterers, streams + 1)
    peak = chi[:, streams] if delta_m else jnp.zeros_like(chi[:, 0])
    peak = jnp.clip(peak, 0.0, 0.999)
    moments = (chi[:, :streams] - peak[:, None]) / (1.0 - peak[:, None])
    beta_s = scattering_per_species(atmosphere, species)
    removed = peak[:, None] * beta_s  # [n, L]
    extinction = extinction_per_species(atmosphere, species)
    rows = [extinction[i] - removed[scatterers.index(s)] if s in scatterers else extinction[i] for i, s in enumerate(species)]
    return ScaledOptics(extinction=jnp.stack(rows), scattering=beta_s - removed, moments=moments, peak=peak)


class OrdinateTables(eqx.Module):
    """The diffuse field's tables.

    Fields:
        intensity_moments: ``[K + 1, N_sun, 1 + P, L]``: for each level, sun row and (mode,
            degree) pair ``p`` (``m <= l < 2 n``), ``D_ml = sum_j w_j Lambda_l^m(mu_j) I_m(mu_j) /
            sin^m(sun)`` over the ``2 n`` streams (per unit solar irradiance), stored as
            ``log(D_00 + floor)`` then the ratios ``D_ml / (D_00 + floor)``.
        ground_irradiance: ``[N_sun, L]``: irradiance of the ground, direct (delta-M scaled) and
            diffuse, per unit solar irradiance.
        top_exitance: ``[N_sun, L]``: the upward flux leaving the top of the column, per unit
            solar irradiance (the planetary albedo times the sun's zenith cosine).
        optics: the scaled optics (:class:`ScaledOptics`).
        twilight_share: the share of the sun rows drawn toward civil twilight
            (:func:`~skyjax._sun_rows.sun_row_elevations`; static).
        sun_interpolation: ``"linear"`` or ``"cubic"`` (Catmull-Rom over four rows) across the
            sun rows in :func:`diffuse_source` (static).
    """

    intensity_moments: jax.Array
    ground_irradiance: jax.Array
    top_exitance: jax.Array
    optics: ScaledOptics
    twilight_share: float = eqx.field(static=True, default=0.0)
    sun_interpolation: str = eqx.field(static=True, default="linear")


def mode_degree_pairs(streams: int, modes: int):
    """The (mode, degree) pairs ``m <= l < streams``, ``m < modes``, as two NumPy index arrays."""
    pairs = [(m, k) for m in range(min(modes, streams)) for k in range(m, streams)]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def ordinate_tables(atmosphere, transmittance: TransmittanceTable, *, streams: int, layers: int, sun_rows: int,
                    modes: int, delta_m: bool, species, scatterers, ground: bool, shadow: bool,
                    twilight_share: float = 0.0, sun_interpolation: str = "linear") -> OrdinateTables:
    """Solve the diffuse field for every sun row and Fourier mode (see the module docstring); the
    sun rows of :func:`~skyjax._sun_rows.sun_row_elevations` with ``twilight_share`` (static)."""
    n = streams // 2
    x, w = np.polynomial.legendre.leggauss(n)
    mu_np, w_np = 0.5 * (x + 1.0), 0.5 * w  # double Gauss: Gauss on [0, 1], mirrored
    sigma_np = np.concatenate([mu_np, -mu_np])  # stream cosines: up then down
    weight_np = np.concatenate([w_np, w_np])
    M = min(modes, streams)
    dtype = jnp.result_type(atmosphere.bottom_radius_m)
    lam_streams = jnp.asarray(legendre_array(sigma_np, streams - 1, reduced=False, modes=M), dtype)  # [2n, M, Lm]
    weight = jnp.asarray(weight_np, dtype)
    mu = jnp.asarray(mu_np, dtype)

    optics = scaled_optics(atmosphere, species, scatterers, streams, delta_m)
    h = level_altitudes(atmosphere, layers)  # [K+1]
    log_rho, density, columns = segment_columns(atmosphere, h, h, species)  # columns [K, species]
    dtau = columns @ optics.extinction  # [K, L] scaled vertical optical depth of each layer
    beta_e = density @ optics.extinction  # [K+1, L]
    rho_s = jnp.exp(log_rho)  # [K+1, n] (the scatterers are the exponential species)
    # omega' chi'_l at each level: sum_s beta_s' rho_s chi'_{l,s} / beta_e'  [K+1, L, Lm]
    wchi = safe_divide(jnp.einsum("kn,nL,nl->kLl", rho_s, optics.scattering, optics.moments), beta_e[..., None])
    degree = jnp.arange(streams, dtype=dtype)
    wchi = wchi * (2.0 * degree + 1.0)

    # Scattering matrices Z[k, L, m, i, j] = (1/2) sum_l (2l+1) omega chi_l Lambda_l^m(s_i) Lambda_l^m(s_j) w_j.
    Z = 0.5 * jnp.einsum("iml,kLl,jml,j->kLmij", lam_streams, wchi, lam_streams, weight)

    # Sunlight at each level and sun row: exp(-tau_sun') times the visible fraction.
    mu_s = jnp.sin(sun_row_elevations(atmosphere, sun_rows, twilight_share))  # [N_sun]
    hk, mk = jnp.meshgrid(h, mu_s, indexing="ij")  # [K+1, N_sun]
    column_sun = lookup_column_to_top(transmittance, atmosphere, hk, mk)  # [K+1, N_sun, species]
    sun = jnp.exp(-column_sun @ optics.extinction)  # [K+1, N_sun, L]
    if shadow:
        sun = sun * sun_visible_fraction(atmosphere, hk, mk)[..., None]
    # Beam source b[k, N_sun, L, m, i] = (2 - delta_m0) / (4 pi) sum_l (2l+1) omega chi_l Lambda_l^m(s_i) ~Lambda_l^m(-mu_s) F.
    lam_sun = legendre_array(-mu_s, streams - 1, reduced=True, modes=M)  # [N_sun, M, Lm]
    mode_factor = jnp.asarray(np.where(np.arange(M) == 0, 1.0, 2.0) / (4.0 * np.pi), dtype)
    b = jnp.einsum("iml,kLl,sml,ksL,m->ksLmi", lam_streams, wchi, lam_sun, sun, mode_factor)

    # Layer coefficients per stream: t = exp(-dtau/mu), e = (1 - t) / (dtau / mu).
    xk = dtau[:, :, None] / mu  # [K, L, n]
    t = jnp.exp(-xk)
    e = exprel_nonpositive(-xk)
    alpha = jnp.concatenate([e - t, e - t], axis=-1)[:, None, :, None, :]  # [K, 1, L, 1, 2n]: entry-source weight
    beta = jnp.concatenate([1.0 - e, 1.0 - e], axis=-1)[:, None, :, None, :]  # exit-source weight
    tt = t[:, None, :, None, :]  # [K, 1, L, 1, n]

    # Ground: u_0 = R_0 d_0 + s_0 (Lambertian, mode 0 only).
    albedo = jnp.broadcast_to(atmosphere.ground_albedo, (atmosphere.num_wavelengths,)) if ground else \
        jnp.zeros((atmosphere.num_wavelengths,), dtype)
    is_zero_mode = jnp.asarray(np.arange(M) == 0, dtype)
    R0 = (albedo[:, None, None, None] * is_zero_mode[None, :, None, None] * 2.0 * jnp.asarray(w_np * mu_np, dtype)[None, None, None, :]
          * jnp.ones((1, 1, n, 1), dtype))  # [L, M, n, n]
    direct_ground = sun[0] * jnp.maximum(mu_s, 0.0)[:, None]  # [N_sun, L]
    s0 = (albedo / jnp.pi * direct_ground)[:, :, None, None] * is_zero_mode[None, None, :, None] * jnp.ones((n,), dtype)
    R0 = jnp.broadcast_to(R0[None], (sun_rows,) + R0.shape)  # [N_sun, L, M, n, n]
    eye_n = jnp.eye(n, dtype=dtype)
    # Sources on the right of the layer equations below: the beam's source at both ends of a layer
    # for the rows of u_(k+1) and d_k, the ground's emission s_0 for u_0, nothing for d_K.
    b_up, b_down = b[..., :n], b[..., n:]
    rhs = jnp.concatenate([
        jnp.concatenate([s0[None], alpha[..., :n] * b_up[:-1] + beta[..., :n] * b_up[1:]], axis=0),
        jnp.concatenate([alpha[..., n:] * b_down[1:] + beta[..., n:] * b_down[:-1], jnp.zeros_like(b_down[:1])], axis=0),
    ], axis=-1)  # [K+1, N_sun, L, M, 2n]

    def transfer(x):
        """The layer equations' left side ``J x`` for levels ``x [K+1, N_sun, L, M, 2n]`` (u then
        d): ``u_0 - R_0 d_0``, ``u_(k+1) - t u_k - al Z^u_k x_k - be Z^u_(k+1) x_(k+1)``, ``d_k - t
        d_(k+1) - al Z^d_(k+1) x_(k+1) - be Z^d_k x_k`` and ``d_K``: linear in ``x``."""
        u, d = x[..., :n], x[..., n:]
        Zx = jnp.einsum("kLmij,ksLmj->ksLmi", Z, x)
        ground = u[0] - jnp.einsum("sLmij,sLmj->sLmi", R0, d[0])
        up = u[1:] - tt * u[:-1] - alpha[..., :n] * Zx[:-1, ..., :n] - beta[..., :n] * Zx[1:, ..., :n]
        down = d[:-1] - tt * d[1:] - alpha[..., n:] * Zx[1:, ..., n:] - beta[..., n:] * Zx[:-1, ..., n:]
        return jnp.concatenate([jnp.concatenate([ground[None], up], axis=0), jnp.concatenate([down, d[-1:]], axis=0)], axis=-1)

    def layer_system(R, Zk, Zk1, al, be, tk):
        """A layer's equations for ``u_(k+1)`` and ``d_k`` given the reflection ``R_k`` of all
        below level ``k`` (``x_k = G d_k + g``, ``G = [R; I]``, ``g = [s; 0]``):
        ``A [u_(k+1); d_k] = N d_(k+1) + c``, with
        up rows ``(I - be Z^uu_(k+1)) u_(k+1) - (t R + al Z^u_k G) d_k = be Z^ud_(k+1) d_(k+1) + c_up``,
        down rows ``-al Z^du_(k+1) u_(k+1) + (I - be Z^d_k G) d_k = (t + al Z^dd_(k+1)) d_(k+1) + c_down``.
        Returns ``A`` and ``N`` (they depend on the optics, not on the sources)."""
        Zk, Zk1 = Zk[None], Zk1[None]
        al_u, al_d = al[..., :n], al[..., n:]
        be_u, be_d = be[..., :n], be[..., n:]
        G = jnp.concatenate([R, jnp.broadcast_to(eye_n, R.shape)], axis=-2)  # [.., 2n, n]
        ZG = Zk @ G  # [.., 2n, n]
        top_left = eye_n - be_u[..., :, None] * Zk1[..., :n, :n]
        top_right = -(tk[..., :, None] * R + al_u[..., :, None] * ZG[..., :n, :])
        bottom_left = -al_d[..., :, None] * Zk1[..., n:, :n]
        bottom_right = eye_n - be_d[..., :, None] * ZG[..., n:, :]
        full = R.shape  # [N_sun, L, M, n, n]
        A = jnp.concatenate([jnp.concatenate([jnp.broadcast_to(top_left, full), top_right], axis=-1),
                             jnp.concatenate([jnp.broadcast_to(bottom_left, full), bottom_right], axis=-1)], axis=-2)
        N_up = be_u[..., :, None] * Zk1[..., :n, n:]
        N_down = tk[..., :, None] * eye_n + al_d[..., :, None] * Zk1[..., n:, n:]
        N = jnp.concatenate([jnp.broadcast_to(N_up, full), jnp.broadcast_to(N_down, full)], axis=-2)  # [.., 2n, n]
        return A, N

    def layer_source(s, Zk, al, be, tk, r_u, r_d):
        """The layer equations' ``c = [c_up; c_down]`` from ``s_k`` and the right side ``r``: linear
        in both."""
        Zs = jnp.einsum("Lmij,sLmj->sLmi", Zk[..., :n], s)  # Z_k g, g = [s; 0]
        return jnp.concatenate([tk * s + al[..., :n] * Zs[..., :n] + r_u, be[..., n:] * Zs[..., n:] + r_d], axis=-1)

    def back_substitution(P_low, q_low, R_all, s_all, R_top, s_top, d_top):
        """Levels ``[K+1, N_sun, L, M, 2n]`` from ``d_k = P_k d_(k+1) + q_k`` down from ``d_K`` and
        ``u_k = R_k d_k + s_k``."""
        def down_step(d_above, layer):
            P, q = layer
            d = jnp.einsum("...ij,...j->...i", P, d_above) + q
            return d, d

        _, d_low = jax.lax.scan(down_step, d_top, (P_low, q_low), reverse=True)
        d = jnp.concatenate([d_low, d_top[None]], axis=0)
        R = jnp.concatenate([R_all, R_top[None]], axis=0)
        u = jnp.einsum("ksLmij,ksLmj->ksLmi", R, d) + jnp.concatenate([s_all, s_top[None]], axis=0)
        return jnp.concatenate([u, d], axis=-1)

    # Per-layer inputs, leading axis K; arrays broadcast to [N_sun, L, M, ...] inside the steps.
    layers_in = (Z[:-1], Z[1:], alpha, beta, tt)

    def solve(_, r):
        """``J^-1 r``: the sweep up (the reflection ``u_k = R_k d_k + s_k`` of all below level ``k``,
        the adding method's invariant; each layer's system eliminated with its right sides) and
        the back-substitution down."""
        r_up, r_down = r[..., :n], r[..., n:]

        def up_step(carry, layer):
            R, s = carry
            (Zk, Zk1, al, be, tk), r_u, r_d = layer
            A, N = layer_system(R, Zk, Zk1, al, be, tk)
            y = solve_without_pivoting(A, jnp.concatenate([N, layer_source(s, Zk, al, be, tk, r_u, r_d)[..., None]], axis=-1))
            P, q = y[..., :n], y[..., n]
            return (P[..., :n, :], q[..., :n]), (P[..., n:, :], q[..., n:], R, s)

        (R_top, s_top), (P_low, q_low, R_all, s_all) = jax.lax.scan(up_step, (R0, r_up[0]), (layers_in, r_up[1:], r_down[:-1]))
        return back_substitution(P_low, q_low, R_all, s_all, R_top, s_top, r_down[-1])

    def transpose_solve(_, r):
        """``J^-T r`` for the reverse pass: the sweep's coefficients again, with each layer's
        elimination kept (:func:`eliminate_without_pivoting`), then the sweep as a program linear
        in its right side (:func:`solve_factored`), transposed by :func:`jax.linear_transpose`.
        The coefficients are recomputed here, not kept from :func:`solve`: keeping every
        elimination's steps in the forward pass made the tables' forward 1.2-1.7 times slower
        (docs/method.md), while redoing them costs one forward sweep in reverse mode only."""
        def coefficient_step(R, layer):
            Zk, Zk1, al, be, tk = layer
            P, factors = eliminate_without_pivoting(*layer_system(R, Zk, Zk1, al, be, tk))
            return P[..., :n, :], (P[..., n:, :], factors, R)

        R_top, (P_low, factors, R_all) = jax.lax.scan(coefficient_step, R0, layers_in)

        def linear_solve(v):
            v_up, v_down = v[..., :n], v[..., n:]

            def up_step(s, layer):
                (Zk, _, al, be, tk), Fk, r_u, r_d = layer
                q = solve_factored(Fk, layer_source(s, Zk, al, be, tk, r_u, r_d)[..., None])[..., 0]
                return q[..., :n], (q[..., n:], s)

            s_top, (q_low, s_all) = jax.lax.scan(up_step, v_up[0], (layers_in, factors, v_up[1:], v_down[:-1]))
            return back_substitution(P_low, q_low, R_all, s_all, R_top, s_top, v_down[-1])

        return jax.linear_transpose(linear_solve, r)(r)[0]

    # Gradients by the implicit function theorem (jax.lax.custom_linear_solve): the tangents and
    # the reverse pass differentiate only the optics' entries of J (transfer), not the sweep's
    # eliminations; the reverse pass runs the sweep's adjoint once.
    x_all = jax.lax.custom_linear_solve(transfer, rhs, solve, transpose_solve)  # [K+1, N_sun, L, M, 2n]

    m_idx, l_idx = mode_degree_pairs(streams, modes)
    lam_pairs = lam_streams[:, m_idx, l_idx]  # [2n, P]
    moments = jnp.einsum("ksLpj,jp,j->kspL", x_all[:, :, :, m_idx, :], lam_pairs, weight)
    # Stored as the mean intensity's logarithm and every moment's ratio to it: the field falls
    # about exponentially with the sun's depression in twilight, and so is interpolated across
    # the sun rows (and levels) as magnitude x shape.
    mean = jnp.maximum(moments[:, :, :1, :], 0.0) + MEAN_FLOOR  # [K+1, N_sun, 1, L]
    moments = jnp.concatenate([jnp.log(mean), moments / mean], axis=2)
    # Ground irradiance: direct (scaled) plus 2 pi sum_j w_j mu_j I_0,down(mu_j).
    flux_weights = 2.0 * jnp.pi * jnp.asarray(w_np * mu_np, dtype)
    diffuse_down = jnp.einsum("sLj,j->sL", x_all[0, :, :, 0, n:], flux_weights)
    top_exitance = jnp.einsum("sLj,j->sL", x_all[-1, :, :, 0, :n], flux_weights)
    return OrdinateTables(intensity_moments=moments, ground_irradiance=direct_ground + diffuse_down,
                          top_exitance=top_exitance, optics=optics, twilight_share=twilight_share,
                          sun_interpolation=sun_interpolation)


def _legendre_pairs(mu, streams: int, modes: int):
    """Reduced normalised Legendre functions ``[..., P]`` at the (mode, degree) pairs of
    :func:`mode_degree_pairs` (built pair by pair: no gather)."""
    table = reduced_legendre(mu, streams - 1, modes)
    return jnp.stack([table[m][k] for m, k in zip(*mode_degree_pairs(streams, modes))], axis=-1)


def diffuse_source(tables: OrdinateTables, atmosphere, altitude_m, mu_v, mu_s, nu, *, streams: int, layers: int,
                   modes: int):
    """The diffuse field's source per scatterer and unit scaled scattering coefficient
    ``[..., L, n]`` [1/sr] at points of altitude ``altitude_m [...]``, looking along a view of
    local zenith cosine ``mu_v`` with the sun at local zenith cosine ``mu_s`` and view-sun cosine
    ``nu``: ``(1 / 2) sum_m C_m sum_l (2 l + 1) chi_l' ~Lambda_l^m(-mu_v) D_ml``."""
    K1, sun_rows, P, L = tables.intensity_moments.shape
    u = level_coordinate(atmosphere, altitude_m, layers)
    v = sun_row_coordinate(atmosphere, mu_s, sun_rows, tables.twilight_share)
    i0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, K1 - 2)
    j0 = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, sun_rows - 2)
    fu = (u - i0)[..., None]
    fv = (v - j0)[..., None]
    flat = tables.intensity_moments.reshape(K1 * sun_rows, P * L)
    if tables.sun_interpolation == "cubic":
        # Catmull-Rom across four sun rows (the end rows repeated past the ends), linear across
        # the two levels: at a row it is that row's values, as the linear one.
        t, t2 = fv, fv * fv
        t3 = t2 * t
        weights = (0.5 * (2.0 * t2 - t3 - t), 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0), 0.5 * (4.0 * t2 - 3.0 * t3 + t), 0.5 * (t3 - t2))
        D = 0.0
        for k, w in zip((-1, 0, 1, 2), weights):
            j = jnp.clip(j0 + k, 0, sun_rows - 1)
            D = D + w * ((1 - fu) * flat[i0 * sun_rows + j] + fu * flat[(i0 + 1) * sun_rows + j])
    else:
        row = i0 * sun_rows + j0
        D = ((1 - fu) * ((1 - fv) * flat[row] + fv * flat[row + 1])
             + fu * ((1 - fv) * flat[row + sun_rows] + fv * flat[row + sun_rows + 1]))
    D = D.reshape(D.shape[:-1] + (P, L))  # [..., 1 + pairs, L]
    D = jnp.exp(D[..., :1, :]) * D[..., 1:, :]  # [..., pairs, L]
    m_idx, l_idx = mode_degree_pairs(streams, modes)
    M = int(m_idx.max()) + 1
    # C_m = sin^m(view) sin^m(sun) cos(m dphi), by C_m = 2 a C_{m-1} - rho^2 C_{m-2}.
    a = nu - mu_v * mu_s
    rho2 = (1.0 - mu_v * mu_v) * (1.0 - mu_s * mu_s)
    C = [jnp.ones_like(a), a]
    for _ in range(2, M):
        C.append(2.0 * a * C[-1] - rho2 * C[-2])
    view = _legendre_pairs(-mu_v, streams, modes) * jnp.stack([C[m] for m in m_idx], axis=-1)  # [..., P]
    coefficient = 0.5 * (2.0 * l_idx + 1.0) * tables.optics.moments[:, l_idx]  # [n, P]
    weighted = view[..., None, :] * coefficient  # [..., n, P]
    return jnp.sum(weighted[..., :, :, None] * D[..., None, :, :], axis=-2).swapaxes(-1, -2)


def scaled_view_segments(rays: RayIntegrals, optics: ScaledOptics):
    """``integral rho_s T_view' dt`` over each segment ``[..., S-1, L, n]`` [m], with the view
    ray's transmittance of the scaled extinction (the diffuse light's), from the rays' columns."""
    tau = rays.column_view @ optics.extinction  # [..., S, L]
    g = rays.log_rho[..., None, :] - tau[..., :, None]
    dt = jnp.diff(rays.samples.distance_m, axis=-1)[..., None, None]
    return loglinear_segment_integral(g[..., :-1, :, :], g[..., 1:, :, :], dt)


def peak_scattered_segments(rays: RayIntegrals, optics: ScaledOptics):
    """The single scattering's share of the light that delta-M counts as unscattered, per segment
    ``[..., S-1, L, n]`` [m]: ``integral rho_s V (T_sun' T_view' - T_sun T_view) dt``, the sun's and
    the view's transmittance of the scaled extinction less those of the true one.

    Light scattered into a forward peak goes on as if unscattered in the scaled field, so the
    scaled sunbeam is brighter than the true one, and the light scattered toward the viewer
    reaches it less dimmed; the diffuse field's orders >= 2 leave this light out (its first
    scattering is the single scattering, which the view rays take exactly), so it is added here,
    with the exact phase function: the TMS correction of Nakajima and Tanaka (1988), DISORT's.
    It is the second order of a forward peak scattering followed by a scattering toward the
    viewer, or the reverse; 0 without delta-M or forward peak."""
    tau_view = rays.column_view @ optics.extinction  # [..., S, L]
    tau_sun = rays.column_sun @ optics.extinction
    g = rays.log_rho[..., None, :] - tau_view[..., :, None] - tau_sun[..., :, None]  # as the rays' own sun segments
    dt = jnp.diff(rays.samples.distance_m, axis=-1)[..., None, None]
    mean_visible = 0.5 * (rays.visible[..., :-1] + rays.visible[..., 1:])[..., None, None]
    return loglinear_segment_integral(g[..., :-1, :, :], g[..., 1:, :, :], dt) * mean_visible - rays.sun_segments


def lookup_sun_rows(tables: OrdinateTables, table, atmosphere, mu_s):
    """A table over the sun rows alone, ``table [N_sun, L]`` (non-negative: ``ground_irradiance``
    or ``top_exitance`` of ``tables``), at sun zenith cosines ``mu_s [...]`` -> ``[..., L]``: the
    monotone cubic of its logarithm across the rows (:func:`~skyjax._sun_rows.hermite_log_rows`),
    less the floor. A flux falls exponentially with the sun's depression in twilight and as about
    the sun's zenith cosine by day; rows 8-10 degrees apart high up (a twilight share of the rows)
    took the ground's irradiance 0.14 % off at a sun 60 degrees high when interpolated linearly."""
    stored, floor = log_rows(table)
    coordinate = sun_row_coordinate(atmosphere, mu_s, table.shape[0], tables.twilight_share)
    return log_rows_at(stored, floor, log_row_slopes(stored, 0), coordinate)


def lookup_ground_irradiance(tables: OrdinateTables, atmosphere, mu_s):
    """Irradiance of the ground ``[..., L]`` where the sun's zenith cosine is ``mu_s [...]``
    (:func:`lookup_sun_rows`)."""
    return lookup_sun_rows(tables, tables.ground_irradiance, atmosphere, mu_s)
