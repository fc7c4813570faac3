"""Memory and disk a study will need, estimated from its configuration before any work.

:func:`estimate` counts what the stages keep: the scan's grid fields (per grid point, per
control vector: σ_q, σ_r, p̂, q̂, r̂ for both roots in float64, 2 uint8 flags and Δ:
90 B) held in memory about four times over (the blocks, their concatenation over α, the
stack over cases, the file's image, see :func:`eqscan.io.hdf5.atomic_h5`) and written
twice on disk (the checkpoint store, then the result
file), plus one block's working set (≈ 600 B a point of its
:func:`~eqscan.scan.grid.block_rows` + 1 rows); the
multistart's per-start results (≈ 140 B a start, see :mod:`eqscan.multistart.run`) in
memory and on disk. :func:`check_resources` refuses a study whose estimate exceeds the
limits (default: half the physical memory, and the free space of the output's file
system), with the estimate in the message.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from pathlib import Path

from eqscan.scan.grid import block_rows

FIELD_BYTES_PER_POINT = 2 * 5 * 8 + 2 + 8     # per grid point and control vector
BLOCK_BYTES_PER_POINT = 600                    # working set of one compiled block
START_BYTES = 140                              # per multistart start
DISK_MARGIN_BYTES = 64 * 2**20                 # provenance, config, branches, HDF5 overhead
GIB = 2**30
MAX_CASES = 10_000                             # sweep points of one study (each a config)


class ResourceError(RuntimeError):
    """A study would need more memory or disk than allowed (the message has the estimate)."""


@dataclasses.dataclass(frozen=True)
class Estimate:
    """Bytes of memory and of disk a study needs, and where they come from."""

    memory_bytes: float
    disk_bytes: float
    detail: str


@dataclasses.dataclass(frozen=True)
class Limits:
    """Upper bounds in bytes; None: half the physical memory / the free disk space."""

    max_memory_bytes: float | None = None
    max_disk_bytes: float | None = None


def grid_points(grid) -> tuple[int, int]:
    """(Na, Nb) of a :class:`eqscan.scan.grid.GridSettings` without building the axes."""
    def n(lo, hi):
        return int(round((hi - lo) / grid.step_deg)) + 1
    return n(grid.alpha_min_deg, grid.alpha_max_deg), n(grid.beta_min_deg, grid.beta_max_deg)


def _n_controls(controls) -> int:
    lists = (controls.da_deg, controls.de_deg, controls.dr_deg)
    return len(lists[0]) if controls.combine == "zip" else math.prod(len(v) for v in lists)


def estimate(configs: list, stages: tuple[str, ...]) -> Estimate:
    """The estimate for the study of ``configs`` (one StudyConfig per sweep point)."""
    memory = disk = 0.0
    parts = []
    if "scan" in stages:
        fields = block = 0.0
        for c in configs:
            na, nb = grid_points(c.scan.grid)
            k = _n_controls(c.controls)
            if c.scan.store_fields:
                fields += float(na) * nb * k * FIELD_BYTES_PER_POINT
            rows = block_rows(na, nb, c.scan.grid.chunk_rows)
            block = max(block, float(rows + 1) * nb * k
                        * BLOCK_BYTES_PER_POINT)
        memory += 4 * fields + block
        disk += 2 * fields
        na, nb = grid_points(configs[0].scan.grid)
        parts.append(f"scan grid {na} x {nb} x {len(configs)} case(s): fields "
                     f"{fields / GIB:.3g} GiB")
    if "multistart" in stages:
        starts = float(sum(c.multistart.n_starts * _n_controls(c.controls) for c in configs))
        memory += 2 * starts * START_BYTES
        disk += starts * START_BYTES
        parts.append(f"multistart {starts:.3g} starts: {starts * START_BYTES / GIB:.3g} GiB")
    return Estimate(memory, disk + DISK_MARGIN_BYTES, "; ".join(parts) or "no stage")


def physical_memory_bytes() -> float:
    """Installed memory (POSIX sysconf); inf where unknown."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def check_resources(est: Estimate, out_dir: Path, limits: Limits = Limits()) -> None:
    """Raise :class:`ResourceError` if ``est`` exceeds the memory or disk limit or the free
    space under ``out_dir``."""
    max_mem = limits.max_memory_bytes
    max_mem = physical_memory_bytes() / 2 if max_mem is None else max_mem
    if est.memory_bytes > max_mem:
        raise ResourceError(
            f"the study needs about {est.memory_bytes / GIB:.3g} GiB of memory ({est.detail}), "
            f"more than the limit of {max_mem / GIB:.3g} GiB; coarsen the grid, set "
            f"scan.store_fields = false, or pass --max-memory-gib to raise the limit")
    free = float(shutil.disk_usage(out_dir).free)
    if est.disk_bytes > free:
        raise ResourceError(
            f"{out_dir}: the study needs about {est.disk_bytes / GIB:.3g} GiB of disk "
            f"({est.detail}) but only {free / GIB:.3g} GiB are free")
    if limits.max_disk_bytes is not None and est.disk_bytes > limits.max_disk_bytes:
        raise ResourceError(
            f"the study needs about {est.disk_bytes / GIB:.3g} GiB of disk ({est.detail}), "
            f"more than the limit of {limits.max_disk_bytes / GIB:.3g} GiB; pass "
            f"--max-disk-gib to raise it")
