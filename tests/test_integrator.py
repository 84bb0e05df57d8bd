"""The ray integrator: rays seen under several suns are traced once and broadcast; the table nodes'
layout (the suns last) gives the same integrals."""

import jax
import jax.numpy as jnp
import numpy as np

import skyjax
from skyjax._direction_table import node_directions
from skyjax._integrator import direct_ground_irradiance, ground_reflection, node_single_scattering, trace_rays
from skyjax._rays import Shells
from skyjax._transmittance import lookup_column_to_top, lookup_column_to_top_rows, transmittance_table

FIELDS = ("log_rho", "density", "column_view", "tau_view", "mu_s", "column_sun", "tau_sun", "visible", "sun_segments",
          "view_segments")


def _fields(rays):
    samples = rays.samples
    return {"distance_m": samples.distance_m, "altitude_m": samples.altitude_m, "hits_ground": samples.hits_ground,
            **{name: getattr(rays, name) for name in FIELDS}}


def _cases(dtype):
    # A direction table's nodes (one view per zenith cosine, every sun against it), and the
    # isotropic table's layout (one set of directions for every sun row), each at a height.
    view, sun = node_directions(skyjax.Atmosphere.earth(), jnp.asarray(3000.0, dtype), (4, 8, 5, 4))  # [8, 1, 1, 3]
    yield "table nodes", view, sun, jnp.asarray(3000.0, dtype)
    rng = np.random.default_rng(3)
    views = rng.normal(size=(1, 12, 3))
    views /= np.linalg.norm(views, axis=-1, keepdims=True)
    elevation = np.deg2rad(np.array([-4.0, 0.5, 20.0, 70.0]))
    suns = np.stack([np.cos(elevation), np.zeros(4), np.sin(elevation)], axis=-1)[:, None, :]
    yield "directions x sun rows", jnp.asarray(views, dtype), jnp.asarray(suns, dtype), jnp.asarray(0.0, dtype)
    # One start altitude per ray (broadcast against the suns as the views are).
    starts = jnp.asarray([0.0, 1500.0, 12000.0, 60000.0], dtype)[None, :, None]  # [1, 4, 1]
    yield "starts per ray", jnp.asarray(views[:, :4, None, :], dtype), jnp.asarray(suns.reshape(1, 1, 4, 3), dtype), starts


def test_rays_under_several_suns_equal_the_rays_traced_for_each_sun(x64):
    """Each field of :func:`trace_rays` for rays broadcast against a batch of suns (the rays'
    samples and columns computed once) equals the same rays traced once per sun: the same
    arithmetic element by element, so equal to float64 rounding (1e-13 of each field's largest
    value); and every field has the whole batch's shape. With the planet's shadow (the visible
    fraction of the sun read at every sample)."""
    atm = skyjax.Atmosphere.earth(aod_550=0.3, ground_albedo=0.3)
    config = skyjax.SkyConfig()
    table = jax.jit(lambda a: transmittance_table(a, config.transmittance_shape, config.transmittance_steps,
                                                  config.species))(atm)
    trace = jax.jit(lambda sun, view, start: _fields(trace_rays(atm, table, sun, view, start, Shells(12), config.species,
                                                                True)))
    for name, view, sun, start in _cases(jnp.float64):
        batch = jnp.broadcast_shapes(view.shape[:-1], sun.shape[:-1], jnp.shape(start))
        shared = trace(sun, view, start)
        each = trace(sun, jnp.broadcast_to(view, batch + (3,)), jnp.broadcast_to(start, batch))
        for field, expected in each.items():
            got = shared[field]
            assert got.shape == expected.shape == batch + expected.shape[len(batch):], (name, field)
            expected, got = np.asarray(expected, np.float64), np.asarray(got, np.float64)
            scale = max(float(np.max(np.abs(expected))), 1e-300)
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * scale, err_msg=f"{name}: {field}")


def test_node_rays_with_the_suns_last_equal_the_traced_rays(x64):
    """:func:`node_single_scattering` (the single-scattering table's layout: samples, then rays,
    then the suns last) gives each ray's ``sun_segments`` summed along it, and the direct sun
    reflected by the ground at its end, as :func:`trace_rays` with
    :func:`direct_ground_irradiance` and :func:`ground_reflection` do in their own layout: the
    same arithmetic in another order, so equal to float64 rounding (1e-12 of the largest value).
    The nodes of a direction table at two altitudes (rays to the ground and to space, suns from
    below the horizon, in the planet's shadow, to the zenith), over a ground of an albedo per
    wavelength."""
    atm = skyjax.Atmosphere.earth(aod_550=0.3, ground_albedo=[0.1, 0.2, 0.3])
    config = skyjax.SkyConfig()
    table = jax.jit(lambda a: transmittance_table(a, config.transmittance_shape, config.transmittance_steps,
                                                  config.species))(atm)
    shape = (4, 8, 5, 4)

    @jax.jit
    def both(h):
        view, sun = node_directions(atm, h, shape)  # [8, 1, 1, 3], [8, 5, 4, 3]
        rays = trace_rays(atm, table, sun, view, h, Shells(12), config.species, True)
        along = jnp.sum(rays.sun_segments, axis=-3)  # [8, 5, 4, L, n]
        reflected = ground_reflection(rays, direct_ground_irradiance(rays), atm.ground_albedo)  # [8, 5, 4, L]
        nu = jnp.clip(jnp.sum(view * sun, axis=-1), -1.0, 1.0).reshape(8, 20)
        scattered, ground = node_single_scattering(atm, table, h, view[:, 0, 0, 2], sun[..., 2].reshape(8, 20), nu,
                                                   Shells(12), config.species, True, atm.ground_albedo)
        return (along, jnp.transpose(scattered, (2, 3, 0, 1)).reshape(along.shape),
                reflected, jnp.transpose(ground, (1, 2, 0)).reshape(reflected.shape))

    for h in (0.0, 8000.0):
        along, nodes, reflected, ground = (np.asarray(x) for x in both(jnp.asarray(h, jnp.float64)))
        assert np.max(along) > 0 and np.max(reflected) > 0 and np.min(reflected) == 0  # sunlit, and rays that miss the ground
        np.testing.assert_allclose(nodes, along, rtol=0, atol=1e-12 * np.max(along), err_msg=f"h = {h}: scattered")
        np.testing.assert_allclose(ground, reflected, rtol=0, atol=1e-12 * np.max(reflected), err_msg=f"h = {h}: ground")


def test_rows_lookup_equals_the_transmittance_lookup(x64):
    """:func:`lookup_column_to_top_rows` (each point's two table rows interpolated once, then read
    at each of its directions) equals :func:`lookup_column_to_top` to float64 rounding, over
    altitudes from the ground to above the top and zenith cosines from below the horizon to 1."""
    atm = skyjax.Atmosphere.earth()
    table = transmittance_table(atm, (32, 64), 32)
    altitude = jnp.asarray([0.0, 10.0, 1500.0, 33333.0, 99999.0, 120000.0])
    mu = jnp.linspace(-1.0, 1.0, 41)[None, :] * jnp.ones((6, 1))
    expected = np.moveaxis(np.asarray(lookup_column_to_top(table, atm, altitude[:, None], mu)), -1, 0)
    got = np.asarray(lookup_column_to_top_rows(table, atm, altitude, mu))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.max(expected))
