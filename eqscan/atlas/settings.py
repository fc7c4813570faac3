"""Settings of the atlas (TOML table ``[atlas]``): the case grid and how it is filled.

The grid is the product of named dimensions (``[[atlas.dimensions]]``), each over one
configuration key that the atlas may sweep: a control (``controls.da_deg``,
``controls.de_deg``, ``controls.dr_deg``, deg), the thrust fraction
(``multistart.thrust_fraction``, T / T_max) or a numeric aircraft field (``aircraft.x_cg``,
``aircraft.mass_kg``, …). Each dimension gives ``range = "START:STOP:COUNT"`` (``np.linspace``)
or a list ``values``; the values must be strictly monotone so that neighbours on the grid
are neighbours in the parameter. Cases are numbered in C order (the last dimension varies
fastest).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from eqscan._settings import ConfigError, _check_value, check_settings, setting
from eqscan.continuation.aircraft_parameters import CONTROL_RANGE_DEG, NOT_IN_EQUATIONS
from eqscan.model.aircraft import Aircraft

CONTROL_KEYS = tuple(f"controls.{c}" for c in CONTROL_RANGE_DEG)
THRUST_KEY = "multistart.thrust_fraction"
MAX_CASES = 100_000


def _aircraft_keys() -> dict[str, dataclasses.Field]:
    return {f"aircraft.{f.name}": f for f in dataclasses.fields(Aircraft)
            if f.type in (float, "float") and f.name not in NOT_IN_EQUATIONS}


def sweepable_keys() -> tuple[str, ...]:
    """Every key an atlas dimension may sweep."""
    return CONTROL_KEYS + (THRUST_KEY,) + tuple(_aircraft_keys())


def _key_meta(key: str) -> dict:
    if key in CONTROL_KEYS:
        lo, hi = CONTROL_RANGE_DEG[key.split(".")[1]]
        return dict(lo=lo, hi=hi, unit="deg")
    if key == THRUST_KEY:
        return dict(lo=-1.0, hi=2.0, unit="1")
    return dict(_aircraft_keys()[key].metadata)


def key_unit(key: str) -> str:
    """UDUNITS string of a sweepable key ("1" when it has none)."""
    unit = _key_meta(key).get("unit") or "1"
    return "1" if unit == "cbar" else unit


def parse_range(text: str, key: str) -> tuple[float, ...]:
    """``"START:STOP:COUNT"`` → COUNT values from START to STOP (``np.linspace``)."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError(f"{key} = {text!r}: expected START:STOP:COUNT, e.g. "
                          f"\"-25:25:21\"") from None
    if not (math.isfinite(start) and math.isfinite(stop)) or count < 1 or (
            count == 1 and start != stop) or (count > 1 and start == stop):
        raise ConfigError(f"{key} = {text!r}: need finite START != STOP and COUNT >= 2 "
                          f"(COUNT = 1 only with START = STOP)")
    return tuple(float(v) for v in np.linspace(start, stop, count))


@dataclasses.dataclass(frozen=True)
class AtlasDimension:
    """One named dimension of the case grid (TOML ``[[atlas.dimensions]]``)."""

    key: str = setting("", doc="swept key: controls.da_deg|de_deg|dr_deg, "
                               "multistart.thrust_fraction or a numeric aircraft.<field>")
    range: str = setting("", doc="START:STOP:COUNT (np.linspace), or give values")
    values: tuple[float, ...] = setting((), doc="the values, strictly monotone (instead of range)")
    name: str = setting("", doc="dimension name in the file (default: the key's last part)")

    def __post_init__(self) -> None:
        check_settings(self, "atlas.dimensions.")
        if self.key not in sweepable_keys():
            raise ConfigError(f"atlas.dimensions.key = {self.key!r}: expected one of "
                              f"{', '.join(sweepable_keys())}")
        if bool(self.range) == bool(self.values):
            raise ConfigError(f"atlas.dimensions.range = {self.range!r}: give exactly one of "
                              f"range (START:STOP:COUNT) and values (got values = "
                              f"{list(self.values)!r})")
        grid = self.grid()
        meta = _key_meta(self.key)
        _check_value(f"atlas.dimensions.values ({self.key})", grid, tuple[float, ...], meta)
        steps = np.diff(grid)
        if steps.size and not (np.all(steps > 0) or np.all(steps < 0)):
            raise ConfigError(f"atlas.dimensions.values = {list(grid)!r}: must be strictly "
                              f"monotone (neighbours on the grid are neighbours in {self.key})")
        if self.name and not self.name.isidentifier():
            raise ConfigError(f"atlas.dimensions.name = {self.name!r}: expected an identifier")

    def grid(self) -> tuple[float, ...]:
        """The values of this dimension."""
        if self.range:
            return parse_range(self.range, "atlas.dimensions.range")
        return tuple(float(v) for v in self.values)

    @property
    def dim_name(self) -> str:
        return self.name or self.key.rsplit(".", 1)[1]


@dataclasses.dataclass(frozen=True)
class AtlasSettings:
    """How the atlas fills its case grid (docs/atlas.md).

    A multistart runs at every ``multistart_stride``-th value of each dimension (both ends
    included; 0: only at the grid's centre case); the equilibria are then tracked to the
    neighbours of each case, Newton first (accepted when the converged state lies within
    ``jump_tol`` of the neighbour's and no other equilibrium of that neighbour claimed it),
    pseudo-arclength continuation in the changing parameter otherwise (``arclength_*``), until
    nothing new appears (at most ``max_rounds``). Cases where a continuation failed get a
    multistart of their own and the tracking runs again (at most ``max_passes`` passes).
    """

    dimensions: tuple[AtlasDimension, ...] = setting(
        (), doc="the case grid: [[atlas.dimensions]] tables of key, range or values, name "
                "(docs/atlas.md)")
    multistart_stride: int = setting(0, lo=0, hi=100_000,
                                     doc="multistart at every k-th case along each dimension "
                                         "(ends included); 0: at the centre case only")
    track_group: int = setting(32, lo=1, hi=100_000,
                               doc="target cases per tracking chunk (their Newton solves in "
                                   "one batch; the checkpoint and executor unit)")
    max_rounds: int = setting(200, lo=1, hi=100_000, doc="tracking rounds per pass, at most")
    max_passes: int = setting(2, lo=1, hi=100, doc="multistart + tracking passes, at most")
    jump_tol: float = setting(1.0, lo=1e-6, hi=100.0,
                              doc="Newton from a neighbour: max |dX / X_SCALE| to its start")
    arclength_ds: float = setting(0.1, lo=1e-6, hi=10.0, doc="first arclength step (scaled)")
    arclength_ds_max: float = setting(0.25, lo=1e-6, hi=10.0, doc="largest arclength step")
    arclength_max_steps: int = setting(200, lo=2, hi=100_000,
                                       doc="steps of one neighbour continuation, at most")
    fold_tol: float = setting(1e-10, lo=1e-16, hi=1e-2,
                              doc="arclength tolerance when locating a fold")
    spin_alpha_deg: float = setting(25.0, lo=0.0, hi=90.0, unit="deg",
                                    doc="spin: alpha above this (beyond stall) ...")
    spin_omega_radps: float = setting(0.1, lo=0.0, hi=100.0, unit="rad/s",
                                      doc="... and |omega| above this")

    def __post_init__(self) -> None:
        check_settings(self, "atlas.")
        keys = [d.key for d in self.dimensions]
        names = [d.dim_name for d in self.dimensions]
        for what, items in (("key", keys), ("name", names)):
            dupes = sorted({k for k in items if items.count(k) > 1})
            if dupes:
                raise ConfigError(f"atlas.dimensions: {what} {', '.join(dupes)} given twice")
        if self.n_cases > MAX_CASES:
            raise ConfigError(f"atlas.dimensions: {self.n_cases} cases, more than {MAX_CASES}")
        if self.arclength_ds > self.arclength_ds_max:
            raise ConfigError(f"atlas.arclength_ds = {self.arclength_ds!r}: must not exceed "
                              f"arclength_ds_max = {self.arclength_ds_max!r}")

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(d.grid()) for d in self.dimensions)

    @property
    def n_cases(self) -> int:
        return int(np.prod(self.shape)) if self.dimensions else 1

    def case_values(self, j: int) -> dict[str, float]:
        """``{key: value}`` of case ``j`` (C order)."""
        if not self.dimensions:
            return {}
        idx = np.unravel_index(j, self.shape)
        return {d.key: d.grid()[i] for d, i in zip(self.dimensions, idx)}

    def axes(self) -> tuple[np.ndarray, ...]:
        """The values of every dimension."""
        return tuple(np.asarray(d.grid()) for d in self.dimensions)


def multistart_cases(shape: tuple[int, ...], stride: int) -> list[int]:
    """The cases (C order) of the first multistart pass: every ``stride``-th index along
    each dimension with both ends, or the centre case when ``stride`` is 0."""
    axes = [[n // 2] if stride == 0 else sorted(set(range(0, n, stride)) | {n - 1})
            for n in shape]
    if not axes:
        return [0]
    mesh = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(shape), -1)
    return sorted(int(np.ravel_multi_index(tuple(ix), shape)) for ix in mesh.T)
