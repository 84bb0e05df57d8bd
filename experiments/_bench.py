"""Timing helpers shared by the benchmarks: ahead-of-time compile apart from steady state."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time

import jax

import skyjax


def environment() -> dict:
    """Versions and device, recorded beside every result."""
    import equinox
    import numpy

    import skyjax

    device = jax.devices()[0]
    return {
        "skyjax": skyjax.__version__,
        "jax": jax.__version__,
        "equinox": equinox.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "device": f"{device.platform}: {device.device_kind}",
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "x64": bool(jax.config.jax_enable_x64),
    }


def time_jitted(fn, *args, repeats: int = 30, warmup: int = 3) -> dict:
    """Trace/lower, compile (AOT) and steady-state times of ``jax.jit(fn)(*args)`` [s].

    Steady state: ``warmup`` calls, then ``repeats`` calls each timed to ``block_until_ready``;
    median, min and the interquartile range are reported. The jit takes skyjax's compiler options
    (``skyjax.compiler_options()``), as skyjax's own programs do.
    """
    jitted = jax.jit(fn, compiler_options=skyjax.compiler_options())
    t0 = time.perf_counter()
    lowered = jitted.lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    for _ in range(warmup):
        jax.block_until_ready(compiled(*args))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        samples.append(time.perf_counter() - start)
    quartiles = statistics.quantiles(samples, n=4)
    memory = compiled.memory_analysis()
    cost = compiled.cost_analysis()
    if isinstance(cost, list):
        cost = cost[0] if cost else {}
    return {
        "lower_s": t1 - t0,
        "compile_s": t2 - t1,
        "steady_median_s": statistics.median(samples),
        "steady_min_s": min(samples),
        "steady_iqr_s": quartiles[2] - quartiles[0],
        "repeats": repeats,
        "flops": float(cost.get("flops", float("nan"))) if cost else float("nan"),
        # XLA's temporary buffers: the compiled program's working memory [bytes].
        "temp_bytes": float(getattr(memory, "temp_size_in_bytes", float("nan"))) if memory is not None else float("nan"),
    }


def write_json(path: str, payload: dict) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
