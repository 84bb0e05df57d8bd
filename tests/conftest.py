"""Shared fixtures. A non-Earth planet is used wherever a test does not compare with Earth data,
so that no Earth constant can hide in the code."""

import atexit
import os
import shutil
import tempfile

# Most of the tests' time is XLA compiling small programs: its backend's optimisation level 0
# compiles them faster (the run 585 -> about 440 s on a 2-core machine). With level 0 skyjax keeps
# XLA's default (fusion) emitters (skyjax._xla: the elemental ones it takes otherwise put 8 exact
# orders 0.4 % off there; YNNPACK's fusions stay off), so these tests check the fusion emitters'
# programs; tests/test_xla.py checks the elemental emitters' own, in a process at the default
# level. Set before JAX is imported; a caller's own XLA_FLAGS are kept.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax
import pytest

# The command line turns on JAX's persistent compilation cache in the user's cache folder; the
# tests must neither write there nor load programs from there. They share one of their own instead,
# new for each run: the same program compiled in several test files, or by the command line's
# processes, compiles once per run (the run about 530 -> 490 s). The process that starts the run
# (pytest's, or xdist's controller) makes the folder and removes it when it exits; its workers
# inherit the name.
if "SKYJAX_TEST_CACHE_DIR" not in os.environ:
    os.environ["SKYJAX_TEST_CACHE_DIR"] = tempfile.mkdtemp(prefix="skyjax-tests-")
    atexit.register(shutil.rmtree, os.environ["SKYJAX_TEST_CACHE_DIR"], ignore_errors=True)
os.environ["SKYJAX_CACHE_DIR"] = os.environ["SKYJAX_TEST_CACHE_DIR"]

import skyjax

skyjax.enable_compilation_cache(min_compile_time_s=1.0)  # not the many tiny programs


@pytest.fixture
def x64():
    """Run the test body in float64 (reference comparisons)."""
    with jax.enable_x64(True):
        yield


def alien_atmosphere(**overrides):
    """A small, thin-aired planet: radius 3390 km, atmosphere 80 km deep, H_R 11 km, H_M 2 km."""
    params = dict(
        wavelengths_nm=[450.0, 600.0, 750.0],
        bottom_radius_m=3_390_000.0,
        top_radius_m=3_470_000.0,
        rayleigh_scattering=[4.0e-6, 1.3e-6, 0.53e-6],
        rayleigh_scale_height_m=11_000.0,
        mie_scattering=[2.0e-6, 1.9e-6, 1.8e-6],
        mie_extinction=[2.6e-6, 2.5e-6, 2.4e-6],
        mie_scale_height_m=2_000.0,
        mie_g=0.6,
        ground_albedo=0.25,
        solar_irradiance=[1.0, 1.0, 1.0],
    )
    params.update(overrides)
    return skyjax.Atmosphere(**params)


@pytest.fixture
def alien():
    return alien_atmosphere()
