"""Which local accelerator devices a run uses (TOML table ``[execution]``), and the
``jax.sharding`` helpers that run one compiled program on each of them.

JAX lists the devices of this process (``jax.devices()``: GPUs, or CPU devices, one unless
``XLA_FLAGS=--xla_force_host_platform_device_count=N``). With several, the work is split
by unit, never inside one unit's arrays: device j computes whole pieces of work (a scan
α-block, its share of a multistart chunk) with the shapes one device uses. :func:`on_mesh` wraps such a
function in ``jax.shard_map`` over a one-axis :class:`jax.sharding.Mesh` ("devices"):
the pieces are concatenated along axis 0 of every argument and result, so each device's
program sees exactly the one-device shapes and, with no collective in it, runs alone.
:func:`assemble` and :func:`pieces` build and take apart such arrays without copying.
Compiled with :data:`SAME_PROGRAM`, each device's program is the one-device program (its
optimised HLO compared, docs/scaling.md), so the results are bitwise those of one device
(tests/test_devices.py). There is no other multi-device path.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Collection, Sequence
from typing import Any

from eqscan._settings import ConfigError, check_settings, setting

AXIS = "devices"            # the name of the mesh axis
# XLA options of every on_mesh program. With several devices XLA runs its SPMD
# partitioner and then a clean-up pipeline (dce, tuple-simplifier, cse) that the
# one-device pipeline lacks; its early CSE changes which intermediates the later fusion
# pass materialises, and XLA:CPU contracts a * b + c into one FMA inside a fusion only,
# so the fields changed in the last bits. Without that pipeline the optimised per-device
# program is the one-device program (docs/scaling.md); DCE and CSE still run after it.
SAME_PROGRAM = {"xla_disable_hlo_passes": "spmd-cleanup"}


@dataclasses.dataclass(frozen=True)
class ExecutionSettings:
    """Settings of ``[execution]``: how many local devices the stages use, and whether the
    multistart runs beside the scan and continuation (neither changes a result)."""

    devices: int | str = setting("auto", doc='"auto": every device jax.devices() lists; '
                                             'N: the first N (1: no device parallelism)')
    overlap: bool = setting(True, doc="compute the multistart in a second host thread while "
                                      "the scan and continuation run, when the units are "
                                      "computed here (same results; false: one stage after "
                                      "the other)")

    def __post_init__(self):
        check_settings(self, "execution.")
        if self.devices != "auto" and not (isinstance(self.devices, int) and self.devices >= 1):
            raise ConfigError(f"execution.devices = {self.devices!r}: expected \"auto\" or a "
                              f"whole number >= 1")


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where the
    platform has none), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                       # not Linux
        return max(1, os.cpu_count() or 1)


def local_devices(devices: int | str = "auto") -> list:
    """The devices of ``ExecutionSettings.devices``: all of ``jax.devices()`` for "auto",
    else the first N (:class:`ConfigError` if fewer exist)."""
    import jax
    found = jax.devices()
    if devices == "auto":
        return list(found)
    if devices > len(found):
        raise ConfigError(f"execution.devices = {devices}: this process has {len(found)} "
                          f"{found[0].platform} device(s)")
    return list(found[:devices])


def device_mesh(devices: Sequence):
    """The one-axis mesh (axis :data:`AXIS`) over ``devices``, in their order."""
    import jax
    import numpy as np
    return jax.sharding.Mesh(np.array(list(devices), dtype=object), (AXIS,))


def on_mesh(fn: Callable, mesh, split: Collection[int]) -> Callable:
    """``fn`` run on every device of ``mesh`` at once (``jax.shard_map``; jit it with
    ``compiler_options=SAME_PROGRAM``, as :func:`per_device` does).

    The arguments at positions ``split`` are the devices' pieces concatenated along axis 0
    (every leaf; :func:`assemble`), the others are the same on every device (replicated);
    every result leaf is the devices' results concatenated along axis 0. Device j thus
    calls ``fn`` on its own piece with the shapes of a one-device call."""
    import jax
    P = jax.sharding.PartitionSpec

    def call(*args):
        specs = tuple(P(AXIS) if i in split else P() for i in range(len(args)))
        return jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=P(AXIS))(*args)
    return call


def per_device(fn: Callable, mesh, split: Collection[int], **jit_options) -> Callable:
    """:func:`on_mesh` of ``fn``, jitted with ``jit_options`` and :data:`SAME_PROGRAM`."""
    from eqscan._compile import jit
    return jit(on_mesh(fn, mesh, split), compiler_options=SAME_PROGRAM, **jit_options)


def assemble(mesh, parts: Sequence[Any]):
    """One PyTree of global arrays from ``parts[j]`` (PyTrees of one structure, piece j
    for device j): each leaf concatenated along axis 0 and sharded along :data:`AXIS`.
    A piece already on its device is used in place (no copy)."""
    import jax
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(AXIS))
    devices = list(mesh.devices.flat)

    def leaf(*xs):
        xs = [jax.device_put(x, d) for x, d in zip(xs, devices)]
        shape = (sum(x.shape[0] for x in xs),) + xs[0].shape[1:]
        return jax.make_array_from_single_device_arrays(shape, sharding, xs)
    return jax.tree.map(leaf, *parts)


def pieces(tree, n: int) -> list:
    """The ``n`` per-device pieces of a PyTree of :func:`assemble`-d arrays (views, not
    copies; piece j on device j)."""
    import jax
    leaves, treedef = jax.tree.flatten(tree)
    per = [[s.data for s in sorted(x.addressable_shards, key=lambda s: s.index[0].start or 0)]
           for x in leaves]
    return [jax.tree.unflatten(treedef, [p[j] for p in per]) for j in range(n)]


def replicate(mesh, tree):
    """``tree`` placed once on every device of ``mesh`` (for the unsplit arguments)."""
    import jax
    return jax.device_put(tree, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
