"""The zero-gravity scan end to end: grid blocks → crossing cells → verified equilibria.

:func:`scan` is the one entry point. The work is split into α-blocks (see
:mod:`eqscan.scan.grid`); ``compute_block`` is exposed so that the CLI can checkpoint
blocks and resume (:func:`eqscan.io.checkpoint.run_chunks`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp
import numpy as np

from eqscan._devices import device_mesh
from eqscan._settings import check_settings, setting
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.scan.grid import (GridSettings, block_rows, dispatch_block, dispatch_blocks,
                              fetch_block, fetch_blocks, iter_blocks, make_block_fn)
from eqscan.scan.refine import RefineSettings, make_refiner, refine_candidates


@dataclasses.dataclass(frozen=True)
class ScanSettings:
    """Grid, refinement, and whether to keep the fields (they are 2 × 6 values a point)."""

    grid: GridSettings = dataclasses.field(default_factory=GridSettings)
    refine: RefineSettings = dataclasses.field(default_factory=RefineSettings)
    store_fields: bool = setting(True, doc="keep σ_q, σ_r, p, Δ and flags on the grid")

    def __post_init__(self):
        check_settings(self, "scan.")


@dataclasses.dataclass
class ScanResult:
    """Grid fields (K controls, 2 roots, Na, Nb) and the equilibrium table of refine."""

    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    controls: np.ndarray          # (K, 3) δa, δe, δr (deg)
    fields: dict[str, np.ndarray]  # empty when store_fields is False
    equilibria: dict[str, np.ndarray]


class ScanJob:
    """The blocks of one scan, computable one by one (for checkpointing) then finished.

    With several ``devices`` (:func:`eqscan._devices.local_devices`) :meth:`compute_blocks`
    computes up to ``width = len(devices)`` blocks in one call, one per device, each by the
    one-device programs (:func:`eqscan.scan.grid.make_block_fn` with a mesh): the same bits.
    ``mesh`` is that mesh (None on one device)."""

    def __init__(self, aero: AeroModel, aircraft: Aircraft, controls, settings: ScanSettings,
                 devices=()):
        self.aero, self.aircraft, self.settings = aero, aircraft, settings
        self.controls = np.atleast_2d(np.asarray(controls, dtype=float))
        if self.controls.shape[1] != 3:
            raise ValueError(f"controls: expected (K, 3) rows of (δa, δe, δr) deg, "
                             f"got shape {self.controls.shape}")
        self.alpha_deg, self.beta_deg = settings.grid.axes_deg()
        self.rows = block_rows(self.alpha_deg.size, self.beta_deg.size, settings.grid.chunk_rows)
        self.blocks = list(iter_blocks(self.alpha_deg.size, self.rows))
        self.mesh = device_mesh(devices) if len(devices) > 1 else None
        self.width = len(devices) if self.mesh is not None else 1
        self._block_fn = make_block_fn(aero, self.mesh)
        self._P0 = aircraft.nondim(0.0)
        self._ahead: dict[tuple, tuple] = {}    # the next group, dispatched while one is fetched

    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    def _dispatch(self, ids: tuple[int, ...]):
        args = (self._P0, self.alpha_deg, jnp.deg2rad(self.beta_deg), jnp.asarray(self.controls))
        if self.mesh is None:
            return dispatch_block(self._block_fn, *args, *self.blocks[ids[0]], self.rows)
        padded = list(ids) + [ids[-1]] * (self.width - len(ids))   # every device computes
        return dispatch_blocks(self._block_fn, self.mesh, *args,
                               [self.blocks[i] for i in padded], self.rows)

    def _fetch(self, pending) -> list[dict[str, np.ndarray]]:
        return [fetch_block(pending)] if self.mesh is None else fetch_blocks(pending)

    def compute_block(self, i: int) -> dict[str, np.ndarray]:
        """Fields of block i (rows start…stop, one overlap row) and its candidate starts."""
        return self.compute_blocks([i])[0]

    def compute_blocks(self, ids) -> list[dict[str, np.ndarray]]:
        """:meth:`compute_block` of each of the blocks ``ids`` (at most ``width``), in one
        call. The next group (as many blocks, following ``ids[-1]``) is dispatched before
        this one is fetched (it runs meanwhile), and used if it is the next one asked for."""
        ids = tuple(ids)
        if not 1 <= len(ids) <= self.width:
            raise ValueError(f"compute_blocks: {len(ids)} blocks, expected 1 to {self.width}")
        pending = self._ahead.pop(ids, None) or self._dispatch(ids)
        nxt = tuple(range(ids[-1] + 1, min(ids[-1] + 1 + len(ids), self.n_blocks)))
        self._ahead = {nxt: self._dispatch(nxt)} if nxt else {}
        return [self._block_result(i, out) for i, out in zip(ids, self._fetch(pending))]

    def _block_result(self, i: int, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Block i's candidates (crossing cells, their midpoints and corner starts) and
        fields from its fetched outputs."""
        start, stop = self.blocks[i]
        k, root, ii, jj = np.nonzero(out["cells"])
        a, b = np.deg2rad(self.alpha_deg), np.deg2rad(self.beta_deg)
        rows = start + ii
        ab0 = np.stack([(a[rows] + a[rows + 1]) / 2, (b[jj] + b[jj + 1]) / 2], axis=1)
        corner_y = self._corner_starts(out, k, root, ii, jj, start)
        cand = dict(ab0=ab0, control_index=k, root_index=root, corner_y=corner_y)
        fields = {}
        if self.settings.store_fields:
            last = None if stop == self.alpha_deg.size - 1 else -1   # drop the overlap row
            fields = {n: out[n][..., :last, :] for n in
                      ("sigma_q", "sigma_r", "p_hat", "q_hat", "r_hat", "delta", "flags")}
        return {"candidates": cand, "fields": fields}

    def _corner_starts(self, out, k, root, ii, jj, start):
        """7th-order starts at the first usable corner of each cell (fallback starts)."""
        n = k.size
        y = np.full((n, 7), np.nan)
        a, b = np.deg2rad(self.alpha_deg), np.deg2rad(self.beta_deg)
        P = self.aircraft.nondim(0.0)
        for di, dj in ((0, 0), (1, 0), (0, 1), (1, 1)):
            p = out["p_hat"][k, root, ii + di, jj + dj]
            todo = np.isnan(y[:, 0]) & np.isfinite(p)
            alpha = a[start + ii + di]
            y[todo] = np.stack([alpha, b[jj + dj], p, out["q_hat"][k, root, ii + di, jj + dj],
                                out["r_hat"][k, root, ii + di, jj + dj],
                                float(P.k2) * np.rad2deg(alpha),
                                float(P.k2) * np.rad2deg(alpha) + float(P.k5)], 1)[todo]
        return y

    def finish(self, block_results: list[dict]) -> ScanResult:
        """Refine all candidates and assemble the result."""
        cand = {key: np.concatenate([r["candidates"][key] for r in block_results])
                for key in block_results[0]["candidates"]}
        g = self.settings.grid
        box = (g.alpha_min_deg, g.alpha_max_deg, g.beta_min_deg, g.beta_max_deg)
        refiner = make_refiner(self.aero, self.aircraft, self.settings.refine)
        eq = refine_candidates(refiner, self.settings.refine, cand["ab0"], self.controls,
                               cand["control_index"], cand["root_index"], cand["corner_y"], box)
        fields = {}
        if self.settings.store_fields:
            fields = {n: np.concatenate([r["fields"][n] for r in block_results], axis=-2)
                      for n in block_results[0]["fields"]}
        return ScanResult(self.alpha_deg, self.beta_deg, self.controls, fields, eq)


def scan(aero: AeroModel, aircraft: Aircraft, controls=(0.0, 0.0, 0.0),
         settings: ScanSettings = ScanSettings(),
         progress: Callable[[int, int], None] | None = None) -> ScanResult:
    """All zero-gravity equilibria for each control vector (K, 3) over the α–β grid."""
    job = ScanJob(aero, aircraft, controls, settings)
    results = []
    for i in range(job.n_blocks):
        results.append(job.compute_block(i))
        if progress is not None:
            progress(i + 1, job.n_blocks)
    return job.finish(results)
