"""skyjax's programs compile with XLA's elemental emitters and without YNNPACK's fusions on the CPU
(skyjax._xla), and still compose with a caller's own jit, which JAX lets hold compiler options
only at the top.

The test session runs XLA at optimisation level 0 (tests/conftest.py), where skyjax keeps XLA's
default emitters: the elemental emitters' programs are checked here in a process of their own at
XLA's default level, as users run them."""

import os
import subprocess
import sys

SCRIPT = """
import equinox as eqx, jax, jax.numpy as jnp, numpy as np, skyjax
assert skyjax.compiler_options() == {"xla_cpu_use_fusion_emitters": False, "xla_cpu_experimental_ynn_fusion_type": ""}, \
    skyjax.compiler_options()
config = skyjax.SkyConfig(shell_count=8, transmittance_shape=(16, 32), scattering=skyjax.SingleScattering())
sun = skyjax.sun_direction(30.0, 20.0)
views = np.asarray(skyjax.direction(np.deg2rad([0.0, 90.0, 200.0]), np.deg2rad([5.0, 30.0, 70.0])), np.float32)
atmosphere = skyjax.Atmosphere.earth(aod_550=0.1)
top = np.asarray(skyjax.radiance(atmosphere, sun, views, config))  # elemental emitters
assert np.all(top > 0)
# The same computation in a caller's jit, with XLA's defaults (fusion emitters, YNNPACK's
# fusions) and with the options.
fusion = np.asarray(jax.jit(lambda a: skyjax.radiance(a, sun, views, config))(atmosphere))
closed = np.asarray(jax.jit(lambda: skyjax.radiance(atmosphere, sun, views, config))())
elemental = np.asarray(jax.jit(lambda a: skyjax.radiance(a, sun, views, config),
                               compiler_options=skyjax.compiler_options())(atmosphere))
for other in (fusion, closed, elemental):
    np.testing.assert_allclose(other, top, rtol=1e-5)  # float32 rounding of other programs
def total(density):
    a = eqx.tree_at(lambda a: a.aerosol_density, atmosphere, density)
    return skyjax.radiance(a, sun, views, config).sum()
grad = jax.grad(total)(jnp.asarray(atmosphere.aerosol_density))
assert np.isfinite(grad) and grad > 0, grad  # more aerosol brightens these sunlit views
suns = np.asarray([skyjax.sun_direction(0.0, 20.0), skyjax.sun_direction(90.0, 40.0)])
single = config.replace(map_shape=(4, 8))
batch = np.asarray(skyjax.sky_map_batch(atmosphere, suns, single).radiance)
nested = np.asarray(jax.jit(lambda a: skyjax.sky_map_batch(a, suns, single).radiance)(atmosphere))
np.testing.assert_allclose(nested, batch, rtol=1e-5)
print("ok")
"""


def _run(script, xla_flags):
    env = dict(os.environ, XLA_FLAGS=xla_flags, JAX_PLATFORMS="cpu", SKYJAX_CACHE_DIR="")
    return subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)


def test_elemental_emitters_inside_and_outside_a_callers_jit():
    # At XLA's default level: the options taken (this JAX knows them), the elemental emitters'
    # radiance equal to the default emitters' (a caller's jit without the options), and skyjax
    # inside a caller's jit (arguments or closure), grad and a batch inside a caller's jit.
    out = _run(SCRIPT, "")
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")


def test_no_elemental_emitters_at_optimisation_level_0():
    # With XLA's optimisation level 0 the elemental emitters computed 8 exact orders 0.4 % off
    # (docs/speed.md): skyjax then leaves XLA's default emitters on, and keeps YNNPACK's fusions off.
    out = _run("import skyjax; print(skyjax.compiler_options())", "--xla_backend_optimization_level=0")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "{'xla_cpu_experimental_ynn_fusion_type': ''}"
