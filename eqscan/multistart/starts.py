"""Start points for a multistart: tensor grids and scrambled Sobol' points in a named box.

A box is a dict ``{name: (lo, hi, count)}`` (``count`` is ignored by Sobol'); the columns
of every returned array follow the dict's order. Either function returns the whole
(N, d) array, or, with ``chunk=m``, a re-iterable :class:`StartChunks` that yields
(<= m, d) pieces in the same order, so that 10^7 starts never sit in memory at once.

:func:`omega_vertical_rates` and :class:`MultistartGrid` are the aircraft-specific part:
the paper's 6-D grid of speed, angle of attack, sideslip, turn rate and attitude.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Iterator, Mapping

import numpy as np

from eqscan._settings import ConfigError, check_settings, setting

Box = Mapping[str, tuple]


class StartChunks:
    """Starts generated piece by piece; iterate as often as needed (same pieces each time).

    ``n_total`` starts in pieces of at most ``chunk`` rows; ``names`` label the columns.
    """

    def __init__(self, make: Callable[[int, int], np.ndarray], n_total: int, chunk: int,
                 names: tuple[str, ...]):
        if chunk < 1:
            raise ValueError(f"chunk = {chunk}: expected a positive number of starts")
        self._make, self.n_total, self.chunk, self.names = make, int(n_total), int(chunk), names

    @property
    def n_chunks(self) -> int:
        return -(-self.n_total // self.chunk)

    def __iter__(self) -> Iterator[np.ndarray]:
        for lo in range(0, self.n_total, self.chunk):
            yield self._make(lo, min(lo + self.chunk, self.n_total))

    def map(self, fn: Callable[[np.ndarray], np.ndarray],
            names: tuple[str, ...] | None = None) -> StartChunks:
        """The same starts with ``fn`` applied to each (m, d) piece, e.g. box -> state vector."""
        make = self._make
        return StartChunks(lambda lo, hi: fn(make(lo, hi)), self.n_total, self.chunk,
                           self.names if names is None else names)

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Starts ``lo`` to ``hi - 1`` as one (hi - lo, d) array (the same values as the
        pieces hold there)."""
        if not 0 <= lo <= hi <= self.n_total:
            raise IndexError(f"rows {lo}:{hi} outside 0:{self.n_total}")
        return self._make(lo, hi)

    def array(self) -> np.ndarray:
        """All starts as one (n_total, d) array."""
        return self._make(0, self.n_total)


def _check_box(ranges: Box, need_count: bool) -> None:
    if not ranges:
        raise ValueError("start box: no coordinates given")
    for name, spec in ranges.items():
        lo, hi = spec[0], spec[1]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"start box: {name} = {spec!r}: expected finite lo <= hi")
        if need_count and (len(spec) < 3 or int(spec[2]) != spec[2] or spec[2] < 1):
            raise ValueError(f"start box: {name} = {spec!r}: expected (lo, hi, count >= 1)")


def grid_axes(ranges: Box) -> list[np.ndarray]:
    """Per-coordinate grid values: ``count`` points from ``lo`` to ``hi`` inclusive
    (the midpoint when ``count == 1``)."""
    _check_box(ranges, need_count=True)
    return [np.linspace(lo, hi, int(m)) if m > 1 else np.array([0.5 * (lo + hi)])
            for lo, hi, m in (spec[:3] for spec in ranges.values())]


def grid_starts(ranges: Box, *, chunk: int | None = None) -> np.ndarray | StartChunks:
    """Tensor-product grid of ``prod(count)`` starts, last coordinate varying fastest."""
    axes = grid_axes(ranges)
    shape = tuple(a.size for a in axes)

    def make(lo: int, hi: int) -> np.ndarray:
        idx = np.unravel_index(np.arange(lo, hi), shape)
        return np.stack([a[i] for a, i in zip(axes, idx)], axis=1)

    out = StartChunks(make, math.prod(shape), chunk or max(math.prod(shape), 1),
                      tuple(ranges))
    return out if chunk else out.array()


def sobol_starts(ranges: Box, n: int, seed: int, *,
                 chunk: int | None = None) -> np.ndarray | StartChunks:
    """``n`` scrambled Sobol' points (``scipy.stats.qmc.Sobol``, scrambled with ``seed``)
    scaled to ``[lo, hi]`` per coordinate; the same points whatever ``chunk``."""
    from scipy.stats import qmc

    _check_box(ranges, need_count=False)
    if n < 1:
        raise ValueError(f"sobol_starts: n = {n}: expected at least one start")
    lo = np.array([spec[0] for spec in ranges.values()], dtype=float)
    hi = np.array([spec[1] for spec in ranges.values()], dtype=float)

    def make(a: int, b: int) -> np.ndarray:
        sampler = qmc.Sobol(len(lo), scramble=True, rng=np.random.default_rng(seed))
        with warnings.catch_warnings():      # balance warning for n not a power of 2
            warnings.simplefilter("ignore", UserWarning)
            if a:
                sampler.fast_forward(a)
            u = sampler.random(b - a)
        return lo + u * (hi - lo)

    out = StartChunks(make, n, chunk or n, tuple(ranges))
    return out if chunk else out.array()


# --------------------------------------------------------------------------- aircraft part
def omega_vertical_rates(omega, theta, phi):
    """Body rates ``(p, q, r)`` of an angular velocity ``|omega|`` about the Earth vertical.

    ``omega`` (rad/s; its sign is dropped), pitch ``theta`` and roll ``phi`` (rad):
    ``p = -|omega| sin(theta)``, ``q = |omega| sin(phi) cos(theta)``,
    ``r = |omega| cos(phi) cos(theta)`` (the body components of the Earth z axis).
    NumPy or JAX arrays, broadcast together.
    """
    xp = _namespace(omega, theta, phi)
    w = xp.abs(omega)
    return -w * xp.sin(theta), w * xp.sin(phi) * xp.cos(theta), w * xp.cos(phi) * xp.cos(theta)


def _namespace(*arrays):
    if any(type(a).__module__.startswith("jax") for a in arrays):
        import jax.numpy as jnp
        return jnp
    return np


@dataclasses.dataclass(frozen=True)
class MultistartGrid:
    """Start box of the aircraft multistart (TOML table ``[multistart]``): speed, angle of
    attack, sideslip, turn rate about the vertical and attitude, each ``(lo, hi)`` with a
    number of grid points. ``MultistartGrid()`` alone: 6 x 7 x 5 x 6 x 5 x 10 = 63,000 grid
    starts over |ω| (the benchmark's grid, ``omega_sense = "positive"``); the study's default
    (``MultistartSettings().grid``, signed rates) has 73,500."""

    v_range_ft_s: tuple[float, float] = setting((200.0, 900.0), lo=1.0, hi=5000.0, unit="ft/s")
    v_count: int = setting(6, lo=1, hi=10_000)
    alpha_range_deg: tuple[float, float] = setting((-10.0, 80.0), lo=-90.0, hi=90.0, unit="deg")
    alpha_count: int = setting(7, lo=1, hi=10_000)
    beta_range_deg: tuple[float, float] = setting((-30.0, 30.0), lo=-90.0, hi=90.0, unit="deg")
    beta_count: int = setting(5, lo=1, hi=10_000)
    omega_range_rad_s: tuple[float, float] = setting((0.0, 2.5), lo=0.0, hi=20.0, unit="rad/s")
    omega_count: int = setting(6, lo=1, hi=10_000)
    theta_range_deg: tuple[float, float] = setting((-80.0, 80.0), lo=-90.0, hi=90.0,
                                                   unit="deg")
    theta_count: int = setting(5, lo=1, hi=10_000)
    phi_range_deg: tuple[float, float] = setting((-180.0, 144.0), lo=-180.0, hi=180.0,
                                                 unit="deg", doc="phi is periodic: leave out "
                                                 "one end, e.g. -180..144 in 10 steps of 36")
    phi_count: int = setting(10, lo=1, hi=10_000)
    kind: str = setting("grid", choices=("grid", "sobol"), doc="grid, or Sobol' in the box")
    n_sobol: int = setting(65536, lo=1, hi=1 << 30, doc="number of Sobol' starts")
    seed: int = setting(0, lo=0, hi=2**63 - 1, doc="Sobol' scrambling seed")

    NAMES = ("v_ft_s", "alpha_rad", "beta_rad", "omega_rad_s", "theta_rad", "phi_rad")

    def __post_init__(self):
        check_settings(self, "multistart.")
        for f in dataclasses.fields(self):
            if "_range_" in f.name and getattr(self, f.name)[0] > getattr(self, f.name)[1]:
                raise ConfigError(f"multistart.{f.name} = {getattr(self, f.name)!r}: "
                                  f"expected lo <= hi")

    def ranges(self) -> dict[str, tuple[float, float, int]]:
        """``{name: (lo, hi, count)}`` in ft/s, rad and rad/s, keyed by :attr:`NAMES`."""
        d2r = math.pi / 180.0
        spec = [(self.v_range_ft_s, 1.0, self.v_count),
                (self.alpha_range_deg, d2r, self.alpha_count),
                (self.beta_range_deg, d2r, self.beta_count),
                (self.omega_range_rad_s, 1.0, self.omega_count),
                (self.theta_range_deg, d2r, self.theta_count),
                (self.phi_range_deg, d2r, self.phi_count)]
        return {name: (r[0] * k, r[1] * k, m) for name, (r, k, m) in zip(self.NAMES, spec)}

    @property
    def n_starts(self) -> int:
        return (math.prod(s[2] for s in self.ranges().values()) if self.kind == "grid"
                else self.n_sobol)

    def starts(self, chunk: int | None = None) -> np.ndarray | StartChunks:
        """The starts as (N, 6) columns :attr:`NAMES` (whole, or in pieces of ``chunk``)."""
        if self.kind == "grid":
            return grid_starts(self.ranges(), chunk=chunk)
        return sobol_starts(self.ranges(), self.n_sobol, self.seed, chunk=chunk)
