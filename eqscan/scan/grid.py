"""Chunked evaluation of the reduced-model fields over dense α–β grids, with flags.

The grid is a tensor product of α (rows) and β (columns) in degrees. It is processed in
blocks of :func:`block_rows` α-rows (each block three compiled calls, see
:func:`make_block_fn`; the last block padded so nothing recompiles), vmapped over the
control vectors, so memory is bounded by the block whatever the grid size. The blocks are
of near-equal size (at most ``chunk_rows`` rows; by default as many rows as keep a block
within :data:`BLOCK_POINTS` grid points): the padding is less than one row a block, never
most of the last block. Each block returns the fields of its rows and its crossing cells
(the block carries one extra row so that cells across block borders are seen once).

Flags (uint8 bit mask per grid point and root) say why a field value is not usable:
"""

from __future__ import annotations

import dataclasses
from typing import Iterator

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan._cache import cached, fit_key
from eqscan._devices import assemble, per_device, pieces
from eqscan._traced import persistent_jit
from eqscan._settings import ConfigError, check_settings, setting
from eqscan.model.aero import AeroModel, range_flags
from eqscan.model.aircraft import NondimParams
from eqscan.model.eom import Controls, lef_equilibrium_deg
from eqscan.scan.reduced import grid_axes, grid_reduced

FLAG_NO_ROOT = 1        # Δ < 0: no real root p of Eq. (18)
FLAG_SINGULAR = 2       # |D|, |E| or |L1| vanishing (Eqs. 13-17, 18 ill-conditioned)
FLAG_COS_ALPHA = 4      # |cos α| < 1e-3: C_T = −(Cx + Cy tanβ/cosα + Cz tanα) unbounded
FLAG_OUT_OF_TABLE = 8   # α or β outside the tables (held C¹), see eqscan.model.aero.range_flags
FLAG_NONFINITE = 16     # anything non-finite left (should never be set)
FLAG_MEANINGS = {0: "ok", FLAG_NO_ROOT: "no_real_root", FLAG_SINGULAR: "singular_denominator",
                 FLAG_COS_ALPHA: "cos_alpha_near_zero", FLAG_OUT_OF_TABLE: "outside_tables",
                 FLAG_NONFINITE: "non_finite"}
UNUSABLE = FLAG_NO_ROOT | FLAG_SINGULAR | FLAG_NONFINITE
# grid points a block holds at most when chunk_rows = 0: ≈ 2.2e5 was the fastest block on
# the 2-core CPU for grids of 1e6 to 1e7 points (docs/performance.md); its intermediates
# stay in cache
BLOCK_POINTS = 2 ** 18
__doc__ += "\n".join(f"  {k:3d} {v}" for k, v in FLAG_MEANINGS.items() if k)


@dataclasses.dataclass(frozen=True)
class GridSettings:
    """The α–β grid (deg) and its blocking."""

    alpha_min_deg: float = setting(-20.0, lo=-90.0, hi=180.0, unit="deg")
    alpha_max_deg: float = setting(90.0, lo=-90.0, hi=180.0, unit="deg")
    beta_min_deg: float = setting(-30.0, lo=-89.0, hi=89.0, unit="deg")
    beta_max_deg: float = setting(30.0, lo=-89.0, hi=89.0, unit="deg")
    step_deg: float = setting(0.1, lo=1e-4, hi=10.0, unit="deg")
    chunk_rows: int = setting(0, lo=0, hi=100000,
                              doc="most α-rows per compiled block, the blocks of near-equal "
                                  f"size; 0: as many as keep a block within {BLOCK_POINTS} "
                                  "grid points (one control vector)")

    def __post_init__(self):
        check_settings(self, "scan.grid.")
        if self.alpha_max_deg <= self.alpha_min_deg:
            raise ConfigError(f"scan.grid.alpha_max_deg = {self.alpha_max_deg}: must exceed "
                              f"alpha_min_deg = {self.alpha_min_deg}")
        if self.beta_max_deg <= self.beta_min_deg:
            raise ConfigError(f"scan.grid.beta_max_deg = {self.beta_max_deg}: must exceed "
                              f"beta_min_deg = {self.beta_min_deg}")
        span = min(self.alpha_max_deg - self.alpha_min_deg, self.beta_max_deg - self.beta_min_deg)
        if self.step_deg > span:   # the axis would collapse to one point: nothing to scan
            raise ConfigError(f"scan.grid.step_deg = {self.step_deg}: larger than the "
                              f"smallest range of the grid ({span} deg); need step_deg <= "
                              f"alpha_max_deg - alpha_min_deg and beta_max_deg - beta_min_deg")

    def axes_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """α (Na,) and β (Nb,) in degrees, both ends included (step rounded to fit)."""
        def axis(lo, hi):
            n = int(round((hi - lo) / self.step_deg)) + 1
            return np.linspace(lo, hi, n)
        return axis(self.alpha_min_deg, self.alpha_max_deg), axis(self.beta_min_deg, self.beta_max_deg)


def block_rows(n_alpha: int, n_beta: int, chunk_rows: int = 0) -> int:
    """Rows of cells per block: the C = n_alpha − 1 cell rows in B = ⌈C / cap⌉ blocks of
    ⌈C / B⌉ rows, cap = ``chunk_rows``, or if 0 the most rows with (rows + 1) · n_beta ≤
    :data:`BLOCK_POINTS` (at least 1)."""
    cells = max(n_alpha - 1, 1)
    cap = chunk_rows or max(1, BLOCK_POINTS // max(n_beta, 1) - 1)
    return -(-cells // -(-cells // cap))


def _axis_flags(aero, P, alpha, beta):
    """The flags that depend on α (Na, 1) or β (1, Nb) alone (int32)."""
    lef = lef_equilibrium_deg(P, alpha)[1]
    out_a = (range_flags(aero, alpha, 0.0, lef) & 3) != 0      # β = 0 is inside BETA1
    out_b = (range_flags(aero, 0.0, beta) & 3) != 0            # α = 0 is inside ALPHA1
    fa = (jnp.where(jnp.abs(jnp.cos(alpha)) < 1e-3, FLAG_COS_ALPHA, 0)
          | jnp.where(out_a, FLAG_OUT_OF_TABLE, 0))
    return fa[:, None], jnp.where(out_b, FLAG_OUT_OF_TABLE, 0)[None, :]


def _flags(P, f, fa, fb):
    """uint8 flags (2, Na, Nb) for the two roots."""
    tiny = 1e-10
    sing = ((jnp.abs(f.D) < tiny * 2 * P.mu) | (jnp.abs(f.E) < tiny * 2 * P.mu / P.A)
            | (jnp.abs(f.L1) < 1e-300))
    base = (jnp.where(f.delta < 0, FLAG_NO_ROOT, 0) | jnp.where(sing, FLAG_SINGULAR, 0)
            | fa | fb)
    finite = jnp.isfinite(f.sigma_q) & jnp.isfinite(f.sigma_r) & jnp.isfinite(f.p)
    flags = base[None] | jnp.where(finite, 0, FLAG_NONFINITE)
    return flags.astype(jnp.uint8)


def crossing_cells(sigma_q, sigma_r, usable):
    """Cells (n−1, m−1) of a grid crossed by both zero contours: σ_q and σ_r each take both
    signs over the cell's usable corners (at least two of them, so that cells touching the
    Δ = 0 border are seeded too)."""
    return _sign_change(sigma_q, usable) & _sign_change(sigma_r, usable)


def _sign_change(s, ok):
    """Cells (n-1, m-1) whose usable corners include both signs (≥ 2 usable corners)."""
    corners = [(s[:-1, :-1], ok[:-1, :-1]), (s[1:, :-1], ok[1:, :-1]),
               (s[:-1, 1:], ok[:-1, 1:]), (s[1:, 1:], ok[1:, 1:])]
    lo = jnp.min(jnp.stack([jnp.where(o, v, jnp.inf) for v, o in corners]), axis=0)
    hi = jnp.max(jnp.stack([jnp.where(o, v, -jnp.inf) for v, o in corners]), axis=0)
    n_ok = sum(o.astype(jnp.int32) for _, o in corners)
    return (lo <= 0) & (hi >= 0) & (n_ok >= 2)


def block_axes(aero: AeroModel, P: NondimParams, alpha_rad, beta_rad, u: Controls):
    """Axis stage of :func:`block_fields`: the work on α (n,) and β (Nb,) alone."""
    return grid_axes(aero, P, alpha_rad, beta_rad, u), _axis_flags(aero, P, alpha_rad, beta_rad)


def block_raw(P: NondimParams, axes):
    """Grid stage of :func:`block_fields`, part 1: the fields and their flags, unmasked."""
    red_axes, (fa, fb) = axes
    f = grid_reduced(red_axes, P)
    flags = _flags(P, f, fa, fb)
    return dict(sigma_q=f.sigma_q, sigma_r=f.sigma_r, p_hat=f.p, q_hat=f.q, r_hat=f.r,
                delta=jnp.broadcast_to(f.delta, flags.shape[1:]), flags=flags)


def block_masked(raw):
    """Grid stage, part 2: NaN where a flag makes a value unusable, and the crossing cells."""
    usable = (raw["flags"] & UNUSABLE) == 0
    out = {k: jnp.where(usable, raw[k], jnp.nan)
           for k in ("sigma_q", "sigma_r", "p_hat", "q_hat", "r_hat")}
    out.update(delta=raw["delta"], flags=raw["flags"],
               cells=jax.vmap(crossing_cells)(out["sigma_q"], out["sigma_r"], usable))
    return out


def block_fields(aero: AeroModel, P: NondimParams, alpha_rad, beta_rad, u: Controls):
    """Fields of one block: sigma_q, sigma_r, p (2, n, Nb), delta (n, Nb), flags (2, n, Nb),
    and crossing cells (2, n-1, Nb-1): both σ change sign over the cell's usable corners."""
    return block_masked(block_raw(P, block_axes(aero, P, alpha_rad, beta_rad, u)))


def make_block_fn(aero: AeroModel, mesh=None):
    """Block evaluator ``fn(alpha_rad, beta_rad, U, P)`` vmapped over control vectors
    U (K, 3): fields gain axis 0 = K. One set of compiled functions per table fit.

    The three stages (:func:`block_axes`, :func:`block_raw`, :func:`block_masked`) are
    compiled separately on purpose. In one XLA program the α- and β-only work
    (trigonometry, flap schedule, table brackets) is fused into the loops over the grid
    and redone at every point, and the flags are recomputed inside each masked output:
    split, each is done once (≈ 4× faster on CPU; see docs/performance.md).

    With a ``mesh`` (:func:`eqscan._devices.device_mesh`) the evaluator computes one block
    per device in one call (:func:`dispatch_blocks`): ``alpha_rad`` holds the devices'
    row sets one after another and every field the devices' K rows one after another;
    each device runs the one-device stages on its block (:func:`eqscan._devices.per_device`).
    """
    key = fit_key(aero)
    if mesh is not None:
        return cached("scan.block_fn_on", None if key is None else (*key, mesh),
                      lambda: _build_block_fn_on(aero, mesh))
    return cached("scan.block_fn", key, lambda: _build_block_fn(aero, key))


def block_stages(aero: AeroModel) -> tuple:
    """The three stages of :func:`make_block_fn`, vmapped over the control vectors, not
    jitted: ``axes(alpha_rad, beta_rad, U, P)``, ``raw(P, axes)``, ``masked(raw)``."""
    def axes(alpha_rad, beta_rad, u3, P):
        return block_axes(aero, P, alpha_rad, beta_rad, Controls.from_vector(u3))
    return (jax.vmap(axes, in_axes=(None, None, 0, None)), jax.vmap(block_raw, in_axes=(None, 0)),
            jax.vmap(block_masked))


def _chain(axes_fn, raw_fn, masked_fn):
    def fn(alpha_rad, beta_rad, U, P):
        return masked_fn(raw_fn(P, axes_fn(alpha_rad, beta_rad, U, P)))
    # for cost analysis (benchmarks): the plain jitted stages
    fn.stages = tuple(getattr(f, "jitted", f) for f in (axes_fn, raw_fn, masked_fn))
    return fn


def _build_block_fn(aero: AeroModel, key: tuple | None = None):
    """The three stages; the first two kept traced across processes under the fit's
    ``key`` (:func:`eqscan._traced.persistent_jit`), the third jitted in place."""
    axes, raw, masked = block_stages(aero)
    return _chain(persistent_jit(axes, "scan_axes", key), persistent_jit(raw, "scan_raw", key),
                  jit(masked, donate_argnums=0))         # in place


def _build_block_fn_on(aero: AeroModel, mesh):
    """The three stages, each one ``shard_map`` over ``mesh``: α rows and the fields split
    by device, β, U and P the same on every device."""
    axes, raw, masked = block_stages(aero)
    return _chain(per_device(axes, mesh, {0}), per_device(raw, mesh, {1}),
                  per_device(masked, mesh, {0}, donate_argnums=0))


def iter_blocks(n_alpha: int, rows: int) -> Iterator[tuple[int, int]]:
    """(start, stop) row ranges of blocks of ``rows`` cell rows (:func:`block_rows`); cells
    of a block are rows start…stop−1."""
    for start in range(0, max(n_alpha - 1, 1), rows):
        yield start, min(start + rows, n_alpha - 1)


def _block_rows_rad(alpha_deg: np.ndarray, start: int, stop: int, rows: int):
    """α (rad) of rows start…stop (inclusive), padded to rows + 1 with the last row."""
    part = alpha_deg[start:stop + 1]
    padded = np.concatenate([part, np.full(rows + 1 - part.size, part[-1])])
    return jnp.deg2rad(jnp.asarray(padded))


def dispatch_block(block_fn, P: NondimParams, alpha_deg: np.ndarray, beta_rad, U, start: int,
                   stop: int, rows: int):
    """Start rows start…stop (inclusive, one overlap row, padded to rows + 1) on the
    device and return at once (JAX dispatches asynchronously): ``(outputs, stop − start)``
    for :func:`fetch_block`. Dispatching the next block before fetching this one keeps
    the device busy while the host copies the block before it."""
    return block_fn(_block_rows_rad(alpha_deg, start, stop, rows), beta_rad, U, P), \
        stop - start


def dispatch_blocks(block_fn, mesh, P: NondimParams, alpha_deg: np.ndarray, beta_rad, U,
                    ranges: list[tuple[int, int]], rows: int):
    """:func:`dispatch_block` of the row ranges ``ranges[j]`` on device j of ``mesh``, in
    one call of ``make_block_fn(aero, mesh)``: ``(outputs, [stop − start, …])`` for
    :func:`fetch_blocks`."""
    alpha = assemble(mesh, [_block_rows_rad(alpha_deg, a, b, rows) for a, b in ranges])
    return block_fn(alpha, beta_rad, U, P), [b - a for a, b in ranges]


def fetch_block(pending) -> dict[str, np.ndarray]:
    """Host arrays of a :func:`dispatch_block` result (waits for it), padding dropped."""
    out, n = pending
    res = {k: np.asarray(v)[..., :n + 1, :] for k, v in out.items() if k != "cells"}
    res["cells"] = np.asarray(out["cells"])[..., :n, :]
    return res


def fetch_blocks(pending) -> list[dict[str, np.ndarray]]:
    """:func:`fetch_block` of each device's block of a :func:`dispatch_blocks` result."""
    out, ns = pending
    return [fetch_block((mine, n)) for mine, n in zip(pieces(out, len(ns)), ns)]


def evaluate_blocks(block_fn, P: NondimParams, alpha_deg: np.ndarray, beta_rad, U,
                    chunk_rows: int = 0) -> Iterator[dict[str, np.ndarray]]:
    """Every block of :func:`iter_blocks` (``chunk_rows`` as in :func:`block_rows`) in
    order, each dispatched while the one before is fetched (one block in flight: at most
    two blocks' outputs in memory)."""
    rows = block_rows(alpha_deg.size, np.size(beta_rad), chunk_rows)
    blocks = list(iter_blocks(alpha_deg.size, rows))
    pending = dispatch_block(block_fn, P, alpha_deg, beta_rad, U, *blocks[0], rows)
    for nxt in blocks[1:]:
        ahead = dispatch_block(block_fn, P, alpha_deg, beta_rad, U, *nxt, rows)
        yield fetch_block(pending)
        pending = ahead
    yield fetch_block(pending)
