"""Many multistart cases in one compiled lane pool: controls, thrust and aircraft as data.

A *case* is one multistart problem: a control vector u = (δa, δe, δr) (deg), a thrust
T = (T/T_max)·T_max and, optionally, its own values of any numeric field of
:class:`~eqscan.model.aircraft.Aircraft` (c.g. ``x_cg``, ``altitude_m``, ``density_kgm3``,
``mass_kg``, …). Everything a case changes enters the residual through
:class:`~eqscan.multistart.equilibrium.CaseParams` (the groups μ, I, h, C_W, x_cg at V_ref,
the controls and C_T), stacked along a leading case axis; every start carries its case
index and each solver lane reads its case's row (:func:`eqscan.solve.batched.solve_batch`'s
``case_args``). So the C·N (case, start) pairs of C cases run in one pool compiled once:
another case, other values or another number of cases up to the same power of two, never
recompiles. Each case's result is bitwise the one of its own single-case run (the lanes'
arithmetic depends on their own start and case only; tested).

:class:`Cases` also names the swept dimensions, so the results stack along them
(:mod:`eqscan.io.multistart_cases_file`).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.run import (MultistartJob, MultistartSettings, aircraft_systems,
                                   describe_case)

_CONTROLS = ("da_deg", "de_deg", "dr_deg")


def _aircraft_fields() -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(Aircraft) if f.type in (float, "float")}


@dataclasses.dataclass(frozen=True, eq=False)
class Cases:
    """C multistart cases, case-major over the named dimensions ``dims``.

    ``controls_deg`` (C, 3) δa, δe, δr; ``thrust_fraction`` (C,) T/T_max;
    ``aircraft`` maps numeric :class:`Aircraft` field names to (C,) values that replace
    the base aircraft's per case; ``dims`` are ``(name, values)`` pairs whose product of
    lengths is C (the first outermost), ``units`` their units (default: one dimension
    ``case`` = 0..C-1). Build with :meth:`single` or :meth:`grid`.
    """

    controls_deg: np.ndarray
    thrust_fraction: np.ndarray
    aircraft: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    dims: tuple[tuple[str, np.ndarray], ...] = ()
    units: tuple[str, ...] = ()

    def __post_init__(self):
        u = np.asarray(self.controls_deg, dtype=float)
        if u.ndim != 2 or u.shape[0] < 1 or u.shape[1] != 3 or not np.all(np.isfinite(u)):
            raise ValueError(f"Cases.controls_deg: expected finite (C, 3) values in deg, got "
                             f"shape {u.shape}")
        c = u.shape[0]
        tf = np.asarray(self.thrust_fraction, dtype=float)
        tf = np.full(c, float(tf)) if tf.ndim == 0 else tf
        if tf.shape != (c,) or not np.all(np.isfinite(tf)):
            raise ValueError(f"Cases.thrust_fraction: expected {c} finite values, got "
                             f"{np.shape(self.thrust_fraction)}")
        known = _aircraft_fields()
        ac = {}
        for name, v in self.aircraft.items():
            if name not in known:
                raise ValueError(f"Cases.aircraft: {name!r} is not a numeric Aircraft field "
                                 f"(known: {', '.join(sorted(known))})")
            v = np.broadcast_to(np.asarray(v, dtype=float), (c,)).copy()
            ac[name] = v
        dims = tuple((str(n), np.asarray(v)) for n, v in self.dims) or (("case", np.arange(c)),)
        if int(np.prod([len(v) for _, v in dims])) != c:
            raise ValueError(f"Cases.dims: lengths {[len(v) for _, v in dims]} do not multiply "
                             f"to the {c} cases")
        units = tuple(self.units) or tuple("1" for _ in dims)
        if len(units) != len(dims):
            raise ValueError(f"Cases.units: {len(units)} units for {len(dims)} dimensions")
        for name, value in (("controls_deg", u), ("thrust_fraction", tf), ("aircraft", ac),
                            ("dims", dims), ("units", units)):
            object.__setattr__(self, name, value)

    @property
    def size(self) -> int:
        return self.controls_deg.shape[0]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.dims)

    @classmethod
    def single(cls, controls_deg, thrust_fraction: float) -> Cases:
        """One case (dimension ``case`` of length 1)."""
        return cls(np.asarray(controls_deg, dtype=float).reshape(1, 3), [thrust_fraction])

    @classmethod
    def grid(cls, axes: Mapping[str, Sequence[float]], controls_deg=(0.0, 0.0, 0.0),
             thrust_fraction: float = 0.2) -> Cases:
        """The tensor product of ``axes`` (first outermost), each key one of ``da_deg``,
        ``de_deg``, ``dr_deg``, ``thrust_fraction`` or a numeric Aircraft field; what the
        axes leave out is ``controls_deg`` and ``thrust_fraction``."""
        known = _aircraft_fields()
        for key in axes:
            if key not in _CONTROLS + ("thrust_fraction",) and key not in known:
                raise ValueError(f"Cases.grid: unknown axis {key!r}: expected da_deg, de_deg, "
                                 f"dr_deg, thrust_fraction or an Aircraft field")
        values = [np.asarray(v, dtype=float).reshape(-1) for v in axes.values()]
        points = np.array(list(itertools.product(*values)), dtype=float).reshape(-1, len(axes))
        col = {key: points[:, j] for j, key in enumerate(axes)}
        c = points.shape[0]
        u = np.tile(np.asarray(controls_deg, dtype=float).reshape(1, 3), (c, 1))
        for j, key in enumerate(_CONTROLS):
            if key in col:
                u[:, j] = col[key]
        tf = col.get("thrust_fraction", np.full(c, float(thrust_fraction)))
        unit = lambda k: ("deg" if k in _CONTROLS else "1" if k == "thrust_fraction"
                          else known[k].metadata.get("unit") or "1")
        return cls(u, tf, {k: v for k, v in col.items() if k in known},
                   tuple(zip(axes, values)), tuple(unit(k) for k in axes))

    def aircraft_at(self, base: Aircraft, k: int) -> Aircraft:
        """The base aircraft with case k's overrides (validated by Aircraft itself)."""
        if not self.aircraft:
            return base
        return dataclasses.replace(base, **{n: float(v[k]) for n, v in self.aircraft.items()})


class CasesJob:
    """Blocks of a :class:`Cases` multistart (``n_blocks``, ``compute_block(i)``) and
    ``finish(blocks)``: one dict per case, each with exactly the keys and shapes of
    :func:`~eqscan.multistart.run.multistart_job`'s result. ``job`` is the underlying
    :class:`~eqscan.multistart.run.MultistartJob`."""

    def __init__(self, job: MultistartJob, cases: Cases):
        self.job, self.cases = job, cases

    @property
    def n_blocks(self) -> int:
        return self.job.n_blocks

    def compute_block(self, i: int) -> dict[str, np.ndarray]:
        return self.job.compute_block(i)

    def finish(self, blocks: list[dict]) -> list[dict]:
        return self.job.finish_cases(blocks)

    def run(self, progress=None) -> list[dict]:
        """Every block in memory, then :meth:`finish`; ``progress(done, total)`` per block."""
        return self.job.run(progress) if self.cases.size > 1 else [self.job.run(progress)]


def multistart_cases_job(aero: AeroModel, aircraft: Aircraft, cases: Cases,
                         settings: MultistartSettings = MultistartSettings(),
                         devices=()) -> CasesJob:
    """Every case of ``cases`` from the same ``settings.n_starts`` starts, in one lane pool.

    ``settings.thrust_fraction`` is replaced by each case's; each case's result holds that
    case's ``settings``, ``controls_deg``, ``thrust_N`` and (with aircraft overrides) the
    values of its own aircraft (``T_max_N``, eigenvalues at its density, …). ``devices``:
    local devices to split each chunk over (:class:`~eqscan.multistart.run.MultistartJob`).
    """
    V_ref = settings.reference_speed_mps
    planes = [cases.aircraft_at(aircraft, k) for k in range(cases.size)]
    params = [eq.case_params(a, u, tf, V_ref)
              for a, u, tf in zip(planes, cases.controls_deg, cases.thrust_fraction)]
    systems = aircraft_systems(aero, planes, params, V_ref)
    per_case = [dataclasses.replace(settings, thrust_fraction=float(tf))
                for tf in cases.thrust_fraction]

    def describe(out: dict, k: int) -> None:
        describe_case(out, aero, planes[k], cases.controls_deg[k].copy(), per_case[k])

    job = MultistartJob(systems, settings.starts(chunk=settings.chunk_size), settings, describe,
                        devices)
    return CasesJob(job, cases)
