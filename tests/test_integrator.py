"""The ray integrator: rays seen under several suns are traced once and broadcast."""

import jax
import jax.numpy as jnp
import numpy as np

import skyjax
from skyjax._direction_table import node_directions
from skyjax._integrator import trace_rays
from skyjax._rays import Shells
from skyjax._transmittance import transmittance_table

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
