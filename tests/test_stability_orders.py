"""Hard cases of the multiple-scattering methods: twilight, space, float32 against float64, the sun
at the zenith (the single-scattering hard cases are in test_stability.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax

from helpers import HARD_VIEWS as VIEWS, finite_nonnegative as _finite_nonnegative, views_from_zenith_azimuth, with_method

# Suns down to -18 deg, flagged (skyjax.AccuracyWarning): what these tests check is that they stay finite.
pytestmark = pytest.mark.filterwarnings("ignore::skyjax.AccuracyWarning")

SMALL = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12)

SECOND = skyjax.SkyConfig(shell_count=8, scattering=skyjax.ExactOrders(orders=2, n_omega=8, table_shape=(6, 8, 6, 4), shells=6))
ISOTROPIC = SMALL.replace(scattering=skyjax.IsotropicMultiple(table_shape=(6, 8), directions=8, shells=6))


# With the geometric tail: its ratio of the last two orders meets tables that are 0 in deep
# twilight (the planet's shadow), where its division must not see a zero.
FOURTH = with_method(SECOND, orders=4, tail="geometric")
# The horizon sun rows: a log, its floor and a monotone cubic across rows, and suns below the
# lowest row (-9.9 deg for the Earth, held there).
HORIZON = with_method(SECOND, sun_axis="horizon")


# Four orders (72 s, mostly compiling their gradient), the second order (57 s: a ground and a
# space viewer compile apart, their rays' layouts differ) and the second order on the horizon sun
# rows (96 s, most of it compiling the gradient) and the isotropic table (41 s; its twilight is
# checked against the Monte Carlo in test_multiple) are marked slow, as is the exact orders' sun
# near the zenith (below); the default run keeps the horizon rows' gradient through
# test_second's lookup gradient.
@pytest.mark.parametrize("config", [pytest.param(SECOND, marks=pytest.mark.slow), pytest.param(ISOTROPIC, marks=pytest.mark.slow),
                                    pytest.param(FOURTH, marks=pytest.mark.slow),
                                    pytest.param(HORIZON, marks=pytest.mark.slow)], ids=["second", "isotropic", "fourth", "horizon"])
def test_higher_orders_at_twilight_and_from_space(config):
    atm = skyjax.Atmosphere.earth()

    def total(a, el, altitude):
        return jnp.sum(skyjax.radiance(a, skyjax.sun_direction(30.0, el), VIEWS, config, altitude_m=altitude))

    grad = jax.jit(jax.grad(total))
    # Four orders cost the most to differentiate: the horizon and the deepest twilight only.
    for el in ([0.0, -18.0] if config is FOURTH else [0.0, -6.0, -18.0]):
        for altitude in [10.0, 1_000_000.0]:
            L = skyjax.radiance(atm, skyjax.sun_direction(30.0, el), VIEWS, config, altitude_m=altitude)
            assert _finite_nonnegative(L), (el, altitude)
            g = grad(atm, el, altitude)
            assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g)), (el, altitude)


# Four orders read the same tables and gathering as the second order (test_orders checks their
# float64 physics); in float32 vs float64 the second order and the isotropic table are checked.
# The second order (12 s) is slow: the isotropic table keeps the check in the default run, and the
# exact orders run in float32 there (finite, non-negative) in test_higher_orders_at_twilight_and_from_space
# and test_exact_orders_with_the_sun_near_the_zenith_are_finite.
@pytest.mark.parametrize("config", [pytest.param(SECOND, marks=pytest.mark.slow), ISOTROPIC,
                                    pytest.param(HORIZON, marks=pytest.mark.slow)], ids=["second order", "isotropic", "horizon"])
def test_higher_orders_float32_agrees_with_float64(config):
    # Same tolerance as single scattering (1e-4 relative): the tables add interpolation, not
    # cancellation (the horizon rows' log and cubic: measured 4e-6).
    views = views_from_zenith_azimuth(np.array([0.0, 45.0, 85.0, 120.0])[:, None], np.array([0.0, 90.0, 180.0])[None, :])
    out = {}
    for x64 in (False, True):
        with jax.enable_x64(x64):
            atm = skyjax.Atmosphere.earth()
            out[x64] = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 20.0), views, config), dtype=np.float64)
    rel = np.abs(out[False] / out[True] - 1)
    assert rel.max() < 1e-4, rel.max()


# 18 s (36 viewer and sun cases, twice): slow. The default run keeps float32 against float64 for
# the isotropic table (above) and the gradients (test_gradients), and the hard grid's finiteness
# (test_stability.test_sun_elevations_and_viewer_altitudes).
@pytest.mark.slow
def test_float32_agrees_with_float64_over_the_hard_grid():
    # Sun from 90 to -18 degrees, viewers from the ground to 1000 km, views at the horizon and
    # +-1e-4 rad around it: measured 1.6e-4 relative at most (median 2e-7) wherever the radiance
    # is above 1e-7 of the grid's maximum; below that, absolute agreement to 1e-7 of the maximum.
    out = {}
    for x64 in (False, True):
        with jax.enable_x64(x64):
            atm = skyjax.Atmosphere.earth()
            out[x64] = np.array([
                np.asarray(skyjax.radiance(atm, skyjax.sun_direction(30.0, el), VIEWS, SMALL, altitude_m=alt), dtype=np.float64)
                for el in (90.0, 0.0, -0.25, -6.0, -12.0, -18.0)
                for alt in (0.0, 10.0, 8_000.0, 60_000.0, 100_000.0, 1_000_000.0)
            ])
    lo, hi = out[False], out[True]
    big = hi > 1e-7 * hi.max()
    assert np.max(np.abs(lo[big] / hi[big] - 1)) < 1e-3
    assert np.max(np.abs(lo - hi)[~big]) < 1e-7 * hi.max()


def test_from_space_the_limb_is_bright_and_empty_space_dark():
    atm = skyjax.Atmosphere.earth()
    R, h0 = 6.36e6, 1.0e6
    r0 = R + h0
    mu_limb = -np.sqrt(1.0 - ((R + 20_000.0) / r0) ** 2)  # grazing 20 km above the ground
    views = jnp.array([[0.0, np.sqrt(1 - mu_limb**2), mu_limb], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    L = np.asarray(skyjax.radiance(atm, skyjax.sun_direction(0.0, 20.0), views, SMALL, altitude_m=h0))
    limb, nadir, space = L
    assert np.all(space == 0.0)
    assert np.all(limb > 3 * nadir) and np.all(nadir > 0)


# 17 s: slow, with the exact orders' other hard cases (above). The default run keeps the sun at the
# zenith for the rays and the single scattering (test_stability.test_sun_elevations_and_viewer_altitudes).
@pytest.mark.slow
def test_exact_orders_with_the_sun_near_the_zenith_are_finite():
    # A sun within a fraction of a degree of the zenith leaves sin(sun zenith) ~ 1e-4 in float32:
    # the local frame of the gathered directions must stay a unit vector there (it did not, and
    # the aerosol's phase function of a cosine > 1 was NaN).
    views = skyjax.SkyConfig(map_shape=(16, 32))
    from skyjax._sky import map_directions

    dirs = map_directions(views, jnp.float32)[2]
    config = with_method(SECOND, orders=3, n_omega=6).replace(shell_count=12)
    for aerosol in (0.0,):  # the aerosol's phase is computed (and was NaN) even without aerosol
        atm = skyjax.Atmosphere.earth(aerosol_density=aerosol, ground_albedo=0.3)
        for elevation in (89.99,):
            L = skyjax.radiance(atm, skyjax.sun_direction(180.0, elevation), dirs, config)
            assert _finite_nonnegative(L), (aerosol, elevation)
