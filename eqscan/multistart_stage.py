"""The study's multistart stage as few lane pools: sweep points and control vectors that
differ only in controls, thrust and aircraft values run as the cases of one
:func:`~eqscan.multistart.cases.multistart_cases_job` (one compiled program, no case run
alone), and the results are laid out along the sweep's named dimensions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from eqscan.io.scan_file import sweep_dim
from eqscan.multistart.cases import Cases, CasesJob, multistart_cases_job


@dataclasses.dataclass
class CaseGroup:
    """Flat case indices (sweep point × control vector, C order), their configurations and
    control vectors, and the one job that solves them all."""

    indices: list[int]
    configs: list
    controls: list[np.ndarray]
    aero: object
    job: CasesJob
    members: list[tuple]        # (config, k) of each case: what rebuilds the job elsewhere


def _job_key(config) -> tuple:
    """What must be equal for cases to share a pool: the fit and the multistart settings
    other than the thrust (which, like the controls and the aircraft, is case data)."""
    return config.aero, dataclasses.replace(config.multistart, thrust_fraction=0.0)


def group_job(members: list[tuple], aero, devices=()) -> CasesJob:
    """The one job of ``members`` (``(config, k)``: control vector k of a sweep point's
    configuration, all with one :func:`_job_key`), each a case of one lane pool."""
    cfgs = [cfg for cfg, _ in members]
    u = [cfg.controls.vectors()[k] for cfg, k in members]
    base = cfgs[0].aircraft
    differ = [f.name for f in dataclasses.fields(base)
              if any(getattr(c.aircraft, f.name) != getattr(base, f.name) for c in cfgs)]
    cases = Cases(np.array(u), [c.multistart.thrust_fraction for c in cfgs],
                  {name: [getattr(c.aircraft, name) for c in cfgs] for name in differ})
    return multistart_cases_job(aero, base, cases, cfgs[0].multistart, devices)


def multistart_groups(configs: list, aero_for: Callable, devices_for: Callable = lambda c: ()
                      ) -> list[CaseGroup]:
    """Group the sweep points' configurations (``configs``, C order) into jobs;
    ``aero_for(config)`` gives the fitted model, ``devices_for(config)`` the local devices
    to split each chunk over."""
    flat = [(cfg, k) for cfg in configs for k in range(len(cfg.controls.vectors()))]
    groups: dict[tuple, list[int]] = {}
    for i, (cfg, _) in enumerate(flat):
        groups.setdefault(_job_key(cfg), []).append(i)
    out = []
    for indices in groups.values():
        members = [flat[i] for i in indices]
        aero = aero_for(members[0][0])
        out.append(CaseGroup(indices, [cfg for cfg, _ in members],
                             [cfg.controls.vectors()[k] for cfg, k in members], aero,
                             group_job(members, aero, devices_for(members[0][0])), members))
    return out


def stacked_dims(sweeps, n_results: int, key_unit: Callable[[str], str]):
    """``(dims, units)`` of the stacked group: one dimension per sweep key, then
    ``control`` (the control vectors of one sweep point)."""
    n_points = int(np.prod([len(v) for _, v in sweeps])) if sweeps else 1
    dims = tuple((sweep_dim(k), np.asarray(v, float)) for k, v in sweeps)
    dims += (("control", np.arange(n_results // n_points)),)
    return dims, tuple(key_unit(k) for k, _ in sweeps) + ("1",)
