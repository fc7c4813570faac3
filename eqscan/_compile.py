"""The XLA options every compiled kernel of eqscan gets, and :func:`jit`, which applies them.

XLA:CPU (jaxlib 0.10) emits loop fusions through its MLIR *fusion emitters* by default.
For eqscan's kernels (the F-16 model through 43 spline tables, its forward-mode Jacobians,
Newton and Levenberg–Marquardt loops) its older IR emitters
(``xla_cpu_use_fusion_emitters = false``) compile them in 0.5–0.7 of the time, and the
code runs as fast: the multistart's lane pool, the scan's blocks and the refinement
kernels were measured no slower (docs/performance.md, "Round two, 2026-12-24, evening:
XLA's compile options"). A cold study's compilation is about halved (its wall time 72 →
62 s on 2 cores); the test suite, which compiles from an empty cache, is 10 % shorter.

Both emitters produce IEEE float64 arithmetic (no fast-math either way), but they may
expand a function such as ``exp`` or ``atan2`` differently in the last bits, so every
kernel of eqscan is compiled with the same options (the persistent compilation cache keys
on them), whether it is called from the CLI, the API or a test. Operations run eagerly
outside a kernel keep JAX's defaults. Other backends ignore the option; a jaxlib that
does not know it compiles with JAX's defaults (:func:`compiler_options` asks it once).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

import jax
import numpy as np

#: The options of :func:`jit`, where this jaxlib knows them (:func:`compiler_options`).
KERNEL_OPTIONS: dict[str, object] = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict[str, object]:
    """:data:`KERNEL_OPTIONS`, or ``{}`` if this jaxlib rejects them: asked once a process,
    by compiling an identity with them (at the first kernel's compilation, not at import,
    so that the backend starts when the caller first computes)."""
    try:
        jax.jit(lambda x: x, compiler_options=KERNEL_OPTIONS).lower(np.float64(0.0)).compile()
    except Exception:           # XlaRuntimeError "No such compile option: ..."
        return {}
    return dict(KERNEL_OPTIONS)


def jit(fn: Callable | None = None, /, **options) -> Callable:
    """``jax.jit(fn, **options)`` with :func:`compiler_options` merged under the caller's
    ``compiler_options``; usable as ``@jit`` and ``functools.partial(jit, ...)``. The
    ``jax.jit`` with the options is made at the first call or attribute use (``lower``,
    ``trace``).
    Called on tracers (inside another kernel being traced, or under ``vmap``/``grad``
    outside one) it is a plain ``jax.jit`` without compiler options, which JAX accepts
    only at the top level: inside a kernel, the kernel that calls it is the one compiled."""
    if fn is None:
        return functools.partial(jit, **options)
    return _Jit(fn, options)


class _Jit:
    """A :func:`jax.jit` of ``fn`` with eqscan's compiler options, made at first use (the
    options are asked for then), beside a plain one for calls on tracers."""

    def __init__(self, fn: Callable, options: dict):
        options = dict(options)
        self._given = options.pop("compiler_options", None) or {}
        self._fn, self._options, self._top = fn, options, None
        self._inner = jax.jit(fn, **options)   # traced inside another kernel: no options
        self._lock = threading.Lock()       # lane pools' host threads may call it at once
        # name and doc only: a wrapper's __dict__ (functools.wraps copies it) is not ours
        functools.update_wrapper(self, fn, updated=())

    def _get(self):
        if self._top is None:
            with self._lock:
                if self._top is None:
                    self._top = jax.jit(self._fn, **self._options,
                                        compiler_options={**compiler_options(), **self._given})
        return self._top

    def __call__(self, *args, **kwargs):
        nested = any(isinstance(leaf, jax.core.Tracer)
                     for leaf in jax.tree_util.tree_leaves((args, kwargs)))
        return (self._inner if nested else self._get())(*args, **kwargs)

    def __get__(self, obj, objtype=None):
        """Bound as a method, as a function (and ``jax.jit``) is."""
        return self if obj is None else functools.partial(self, obj)

    def __getattr__(self, name: str):
        """``lower``, ``trace``, ``eval_shape``…: those of the top-level ``jax.jit``."""
        if name in _OWN:                    # not set yet (during __init__)
            raise AttributeError(name)
        return getattr(self._get(), name)


_OWN = frozenset({"_fn", "_options", "_given", "_top", "_inner", "_lock"})
