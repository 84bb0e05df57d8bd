"""Batches over sun directions: equal to a loop of single renders, on one device and on four."""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._cli import main
from skyjax._batch import batch_trace_count

CONFIG = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), map_shape=(12, 16), shell_count=16)
SUNS = [(0.0, 30.0), (45.0, 5.0), (90.0, -3.0), (200.0, 60.0), (300.0, 0.5), (10.0, 85.0)]


def _suns():
    return jnp.stack([skyjax.sun_direction(az, el) for az, el in SUNS])


def test_sky_map_batch_equals_a_loop_and_does_not_retrace():
    atm = skyjax.Atmosphere.earth()
    batch = skyjax.sky_map_batch(atm, _suns(), CONFIG, altitude_m=120.0, batch_size=4)
    loop = np.stack([np.asarray(skyjax.sky_map(atm, s, CONFIG, altitude_m=120.0).radiance) for s in _suns()])
    assert batch.radiance.shape == (6, 12, 16, 3)
    np.testing.assert_allclose(batch.radiance, loop, rtol=2e-5, atol=1e-12)
    before = batch_trace_count()
    skyjax.sky_map_batch(atm, _suns()[::-1], CONFIG, altitude_m=3.0, batch_size=4)
    assert batch_trace_count() == before


# 16 s: slow. The default run keeps a batch over suns equal to a loop
# (test_sky_map_batch_equals_a_loop_and_does_not_retrace).
@pytest.mark.slow
def test_stacked_atmospheres_and_render_batch():
    densities = [0.0, 0.5, 1.0, 2.0, 4.0, 8.0]
    atms = [skyjax.Atmosphere.earth(aerosol_density=d) for d in densities]
    batch = skyjax.sky_map_batch(skyjax.stack_atmospheres(atms), _suns(), CONFIG, batch_size=2, units="absolute")
    loop = np.stack([np.asarray(skyjax.sky_map(a, s, CONFIG, units="absolute").radiance) for a, s in zip(atms, _suns())])
    np.testing.assert_allclose(batch.radiance, loop, rtol=2e-5, atol=1e-12)
    with pytest.raises(ValueError, match="one entry per sun direction"):
        skyjax.sky_map_batch(skyjax.stack_atmospheres(atms[:2]), _suns(), CONFIG)
    images = skyjax.render_batch(atms[2], _suns()[:3], CONFIG, projection="fisheye", height=20, method="pixel", sun_disk=True)
    for i, sun in enumerate(_suns()[:3]):
        single = skyjax.render_image(atms[2], sun, CONFIG, projection="fisheye", height=20, method="pixel", sun_disk=True)
        np.testing.assert_allclose(images.radiance[i], single.radiance, rtol=2e-5, atol=1e-12)


# 14 s (a subprocess with four host devices): slow. The default run keeps the batch equal to a
# loop of sky_map on one device (test_sky_map_batch_equals_a_loop_and_does_not_retrace).
@pytest.mark.slow
def test_four_simulated_devices_match_one(tmp_path):
    atm = skyjax.Atmosphere.earth()
    one = np.asarray(skyjax.sky_map_batch(atm, _suns(), CONFIG, batch_size=1).radiance)
    script = textwrap.dedent(
        f"""
        import jax, jax.numpy as jnp, numpy as np, skyjax
        assert len(jax.devices()) == 4, jax.devices()
        config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), map_shape=(12, 16), shell_count=16)
        suns = jnp.stack([skyjax.sun_direction(az, el) for az, el in {SUNS!r}])
        out = skyjax.sky_map_batch(skyjax.Atmosphere.earth(), suns, config, batch_size=1)
        np.save({str(tmp_path / "four.npy")!r}, np.asarray(out.radiance))
        """
    )
    # The parent's XLA flags too (tests/conftest.py's optimisation level).
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    result = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    four = np.load(tmp_path / "four.npy")
    # Equal up to rounding: the sharded program is another program (measured 1.4e-6 relative at
    # most, float32's epsilon is 1.2e-7); a wrong sun or a mixed-up batch is off by percents.
    np.testing.assert_allclose(four, one, rtol=3e-6, atol=1e-14)


def test_cli_batch_resumes_after_an_interrupt(tmp_path, monkeypatch):
    out = tmp_path / "skies"
    argv = ["batch", "--sun-elevation=-2:30:3", "--sun-azimuth", "90:270:2", "--width", "24", "--height", "12",
            "--batch-size", "2", "--shells", "12", "--contact-sheet", "-o", str(out)]
    real_write = skyjax.write_exr
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_write(*args, **kwargs)

    monkeypatch.setattr(skyjax, "write_exr", interrupted)
    assert main(argv) == 130  # Ctrl-C: the command line's exit code for an interrupt
    monkeypatch.setattr(skyjax, "write_exr", real_write)
    written = sorted(p.name for p in out.iterdir())
    assert written == ["manifest.json", "sky_00000.exr", "sky_00001.exr"]  # no partial or temporary file
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["done"] for s in manifest["skies"]] == [True, True, False, False, False, False]

    assert main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["skies"]) == 6 and all(s["done"] for s in manifest["skies"])
    for sky in manifest["skies"]:
        channels, header = skyjax.read_exr(out / sky["file"])
        assert header["sun_elevation_deg"] == sky["sun_elevation_deg"]
        assert channels["RGB"].shape == (12, 24, 3) and np.all(np.isfinite(channels["RGB"]))
    assert (out / "contact_sheet.png").is_file()
    # Another run with other settings into the same folder is refused, and nothing is lost.
    assert main([*argv[:-2], "--aerosol-density", "3", "-o", str(out)]) == 2
    assert len(list(out.glob("sky_*.exr"))) == 6
