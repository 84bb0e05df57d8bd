"""skyjax's programs compile with XLA's elemental emitters on the CPU (skyjax._xla), and still
compose with a caller's own jit, which JAX lets hold compiler options only at the top."""

import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import skyjax

CONFIG = skyjax.SkyConfig(shell_count=8, transmittance_shape=(16, 32), scattering=skyjax.SingleScattering())
SUN = skyjax.sun_direction(30.0, 20.0)
VIEWS = np.asarray(skyjax.direction(np.deg2rad([0.0, 90.0, 200.0]), np.deg2rad([5.0, 30.0, 70.0])), np.float32)


def test_this_jax_takes_the_options():
    # The installed JAX and XLA know the option; a version without it would compile with XLA's
    # defaults (compiler_options() == {}), which this test reports.
    assert skyjax.compiler_options() == {"xla_cpu_use_fusion_emitters": False}


def test_inside_a_callers_jit_grad_and_closure():
    atmosphere = skyjax.Atmosphere.earth(aod_550=0.1)
    top = np.asarray(skyjax.radiance(atmosphere, SUN, VIEWS, CONFIG))
    assert np.all(top > 0)
    nested = np.asarray(jax.jit(lambda a: skyjax.radiance(a, SUN, VIEWS, CONFIG))(atmosphere))
    closed = np.asarray(jax.jit(lambda: skyjax.radiance(atmosphere, SUN, VIEWS, CONFIG))())
    # The same computation compiled with other emitters, in another program: float32 rounding.
    np.testing.assert_allclose(nested, top, rtol=1e-5)
    np.testing.assert_allclose(closed, top, rtol=1e-5)
    def total(density):
        return skyjax.radiance(eqx.tree_at(lambda a: a.aerosol_density, atmosphere, density), SUN, VIEWS, CONFIG).sum()

    grad = jax.grad(total)(jnp.asarray(atmosphere.aerosol_density))
    assert np.isfinite(grad) and grad > 0  # more aerosol brightens these sunlit views
    # A caller's jit takes the same options at the top.
    with_options = jax.jit(lambda a: skyjax.radiance(a, SUN, VIEWS, CONFIG), compiler_options=skyjax.compiler_options())
    np.testing.assert_allclose(np.asarray(with_options(atmosphere)), top, rtol=1e-5)


def test_a_batch_inside_a_callers_jit():
    atmosphere = skyjax.Atmosphere.earth(aod_550=0.1)
    suns = np.asarray([skyjax.sun_direction(0.0, 20.0), skyjax.sun_direction(90.0, 40.0)])
    config = CONFIG.replace(map_shape=(4, 8))
    top = np.asarray(skyjax.sky_map_batch(atmosphere, suns, config).radiance)
    nested = np.asarray(jax.jit(lambda a: skyjax.sky_map_batch(a, suns, config).radiance)(atmosphere))
    np.testing.assert_allclose(nested, top, rtol=1e-5)


def test_no_elemental_emitters_at_optimisation_level_0():
    # With XLA's optimisation level 0 the elemental emitters computed 8 exact orders 0.4 % off
    # (docs/speed.md): skyjax then leaves XLA's default emitters on.
    env = dict(os.environ, XLA_FLAGS="--xla_backend_optimization_level=0", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", "import skyjax; print(skyjax.compiler_options())"], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "{}"
