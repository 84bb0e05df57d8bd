"""XLA's compiler options for the programs skyjax compiles.

On a CPU, XLA's fusion emitters (its MLIR code generator for fused loops) compile this package's
programs 1.7-2.6 times slower than its elemental emitters, for the same running time and the same
values (measured in separate processes, alternating, on a 2-core CPU: ``SkyConfig()`` for 7371
views 7.8-8.7 s -> 4.4-4.7 s of XLA compilation, 0.47-0.51 s -> 0.51-0.54 s a call, the values
equal to 2.4e-7; the ``fast`` preset 5.6-6.2 -> 3.1-3.5 s, 0.021-0.023 -> 0.014-0.020 s; the
``seed`` preset 8.0 -> 3.0-4.5 s, 5.4-5.5 -> 5.1-5.6 s). So every program of the package is
compiled with the fusion emitters off (:func:`filter_jit`). The option is a CPU one that other
backends ignore; a JAX or XLA that lacks it compiles with its defaults.

Not with XLA's optimisation level 0 (``XLA_FLAGS=--xla_backend_optimization_level=0``): there the
elemental emitters computed 8 exact orders over a white ground 0.4 % off (docs/speed.md), so with
that flag set skyjax leaves XLA's default emitters on.

A program compiled by the caller (``jax.jit`` of a function that calls skyjax: a gradient, a
batch of one's own) takes the outermost ``jit``'s options, so it takes these with
``jax.jit(f, compiler_options=skyjax.compiler_options())``; or set them for the whole process with
``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` before JAX starts.
"""

from __future__ import annotations

import functools
import os
import re

import equinox as eqx
import jax

CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict:
    """XLA's options for skyjax's programs (:data:`CPU_COMPILER_OPTIONS`), or ``{}`` where this JAX
    does not take them (checked once per process, by compiling a one-line program), or where
    ``XLA_FLAGS`` sets optimisation level 0 (with which the elemental emitters are off by 0.4 %)."""
    if re.search(r"xla_backend_optimization_level=0\b", os.environ.get("XLA_FLAGS", "")):
        return {}
    try:
        jax.jit(lambda x: x + 1.0, compiler_options=CPU_COMPILER_OPTIONS).lower(1.0).compile()
    except (TypeError, RuntimeError):
        return {}
    return dict(CPU_COMPILER_OPTIONS)


class _Jit:
    """``make(fun)`` (``eqx.filter_jit`` or ``jax.jit``) with :func:`compiler_options` where it is
    the outermost program.

    JAX takes compiler options on the outermost ``jit`` only: called inside another
    transformation (an argument is a tracer: the caller's ``jit``, ``grad`` or ``vmap``) it is the
    plain ``make(fun)``, whose program becomes part of the caller's. Both are built at the first
    call, so that importing skyjax starts no JAX backend.
    """

    def __init__(self, fun, make):
        functools.update_wrapper(self, fun)
        self._fun = fun
        self._make = make
        self._plain = None
        self._top = None

    def __call__(self, *args, **kwargs):
        if self._plain is None:
            self._plain = self._make(self._fun)
            options = compiler_options()
            self._top = self._make(self._fun, compiler_options=options) if options else self._plain
        if self._top is self._plain or _has_tracer((args, kwargs)):
            return self._plain(*args, **kwargs)
        try:
            return self._top(*args, **kwargs)
        except ValueError as error:  # inside a caller's jit that closes over the arguments
            if "top-level" not in str(error):
                raise
            return self._plain(*args, **kwargs)


def _has_tracer(tree) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


def filter_jit(fun):
    """``eqx.filter_jit`` with skyjax's compiler options where outermost (:class:`_Jit`)."""
    return _Jit(fun, eqx.filter_jit)


def jit(fun):
    """``jax.jit`` with skyjax's compiler options where outermost (:class:`_Jit`)."""
    return _Jit(fun, jax.jit)
