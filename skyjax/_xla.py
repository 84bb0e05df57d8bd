"""XLA's compiler options for the programs skyjax compiles.

Two CPU options, each measured on this package's programs (separate processes, alternating, a
2-core CPU; docs/speed.md):

- ``xla_cpu_use_fusion_emitters=False``: XLA's elemental emitters in place of its fusion emitters
  (its MLIR code generator for fused loops), which compile these programs 1.7-2.6 times slower for
  the same running time and values (``SkyConfig()`` for 7371 views 7.8-8.7 s -> 4.4-4.7 s of XLA
  compilation; the former ``fast`` preset, 12 layers and 10 shells, 5.6-6.2 -> 3.1-3.5 s; the ``seed`` preset 8.0 -> 3.0-4.5 s).
- ``xla_cpu_experimental_ynn_fusion_type=""``: no YNNPACK fusions. XLA hands element-wise
  reductions to YNNPACK, whose fusions cannot hold a gather: every table lookup's corners are
  then gathered into arrays of their own in memory and read back (the second order's 16 corners
  of 15 directions at every sample point: 16 arrays of 11.6 MB a chunk), where XLA's own loops
  read the table inside the reduction. Without them the ``seed`` preset's sky map runs 2.9-3.1 ->
  0.60-0.73 s, ``SkyConfig()`` 0.32 -> 0.21 s and its gradient 4.6 -> 2.8 s, the former ``fast``
  preset's gradient 0.21-0.22 -> 0.10-0.12 s, the values equal to float32 rounding (1e-5).

The options are CPU ones that other backends ignore; each is probed once (a JAX or XLA that lacks
one compiles without it). Not the elemental emitters with XLA's optimisation level 0
(``XLA_FLAGS=--xla_backend_optimization_level=0``): there they computed 8 exact orders over a
white ground 0.4 % off (docs/speed.md), so with that flag set skyjax leaves XLA's default emitters
on.

A program compiled by the caller (``jax.jit`` of a function that calls skyjax: a gradient, a
batch of one's own) takes the outermost ``jit``'s options, so it takes these with
``jax.jit(f, compiler_options=skyjax.compiler_options())``; or set them for the whole process with
``XLA_FLAGS="--xla_cpu_use_fusion_emitters=false --xla_cpu_experimental_ynn_fusion_type="`` before
JAX starts.
"""

from __future__ import annotations

import functools
import os
import re

import equinox as eqx
import jax

CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def compiler_options() -> dict:
    """XLA's options for skyjax's programs (:data:`CPU_COMPILER_OPTIONS`), each where this JAX
    takes it (checked once per process, by compiling a one-line program), less the fusion
    emitters' where ``XLA_FLAGS`` sets optimisation level 0 (with which the elemental emitters
    are off by 0.4 %)."""
    level_0 = re.search(r"xla_backend_optimization_level=0\b", os.environ.get("XLA_FLAGS", ""))
    options = {}
    for name, value in CPU_COMPILER_OPTIONS.items():
        if level_0 and name == "xla_cpu_use_fusion_emitters":
            continue
        try:
            jax.jit(lambda x: x + 1.0, compiler_options={name: value}).lower(1.0).compile()
        except (TypeError, RuntimeError, ValueError):
            continue
        options[name] = value
    return options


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
