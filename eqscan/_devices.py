"""Which local accelerator devices a run uses (TOML table ``[execution]``).

JAX lists the devices of this process (``jax.devices()``: GPUs, or CPU devices, one unless
``XLA_FLAGS=--xla_force_host_platform_device_count=N``). With several, the work is split
by unit, never inside one compiled call: each device runs the same compiled programs on
whole pieces of work of the same shapes (scan α-blocks, shares of a multistart chunk),
so every result is bitwise the one a single device gives. Splitting a block's arrays
over a ``jax.sharding.Mesh`` was measured and rejected: XLA compiles the partitioned
program differently and the fields change in the last bits (docs/scaling.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from eqscan._settings import ConfigError, check_settings, setting


@dataclasses.dataclass(frozen=True)
class ExecutionSettings:
    """Settings of ``[execution]``: how many local devices the stages use."""

    devices: int | str = setting("auto", doc='"auto": every device jax.devices() lists; '
                                             'N: the first N (1: no device parallelism)')

    def __post_init__(self):
        check_settings(self, "execution.")
        if self.devices != "auto" and not (isinstance(self.devices, int) and self.devices >= 1):
            raise ConfigError(f"execution.devices = {self.devices!r}: expected \"auto\" or a "
                              f"whole number >= 1")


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


def on_devices(fn: Callable[[Any], Any], parts: Sequence[Any], devices: Sequence) -> list:
    """``[fn(part) for part in parts]``, part j computed on ``devices[j % len(devices)]``
    (one thread per device; JAX releases the GIL while a device computes)."""
    import jax

    def run(j):
        with jax.default_device(devices[j % len(devices)]):
            return fn(parts[j])
    if len(devices) <= 1 or len(parts) <= 1:
        return [run(j) for j in range(len(parts))]
    with ThreadPoolExecutor(max_workers=len(devices), thread_name_prefix="eqscan-device") as pool:
        return list(pool.map(run, range(len(parts))))
