"""The F-16 bifurcation study (``eqscan bifurcation CONFIG``): one-parameter diagrams of the
configured start equilibria in each control, with branch switching, and fold/Hopf curves in
two controls from the located points, at fixed thrust; one HDF5 file and its figures.

Every start is checked for every control first (:func:`control_problem`: a ConfigError
naming the start when it is not an equilibrium), before any continuation.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from eqscan.continuation.aircraft_bifurcation import (control_diagram, control_problem,
                                                      diagram_curves, make_starts)
from eqscan.continuation.equilibrium import make_problem
from eqscan.io.bifurcation_file import (CURVES, DIAGRAMS, write_control_curve,
                                        write_control_diagram)
from eqscan.io.hdf5 import atomic_h5, set_attrs, write_config
from eqscan.io.provenance import provenance, write_provenance

log = logging.getLogger(__name__)


@dataclass
class BifurcationResult:
    """What one study computed: diagram and curve names per start, failures, timings (s)."""

    diagrams: dict = field(default_factory=dict)      # name -> (Diagram, ControlProblem, start)
    curves: dict = field(default_factory=dict)        # name -> (Curve, ControlProblem, p2, start)
    planes: dict = field(default_factory=dict)        # (start, p2) -> [curve names]
    failed: list = field(default_factory=list)        # (name, reason)
    seconds: dict = field(default_factory=dict)


def run_bifurcation(config, out_path: str | Path, *, overwrite: bool = False) -> BifurcationResult:
    """Compute the study of ``config.bifurcation`` and write ``out_path`` (atomically)."""
    from eqscan.study import load_aero
    s = config.bifurcation
    if not s.start_states:
        from eqscan._settings import ConfigError
        raise ConfigError("bifurcation.start_states is empty: give at least one start "
                          "(10 values) and its start_V_e_mps")
    tables, aero = load_aero(config.aero)
    problem = make_problem(aero, config.aircraft)
    starts = make_starts(s, config.aircraft)
    params = tuple(dict.fromkeys((*s.parameters, s.curve_from)))
    cps = {(st.label, p): control_problem(problem, st, p, s.start_residual_max)
           for st in starts for p in params}
    res = BifurcationResult()
    for st in starts:
        for p in params:
            t0, name = time.perf_counter(), f"{st.label}_{p}"
            res.diagrams[name] = (control_diagram(cps[st.label, p], s), cps[st.label, p], st)
            res.seconds[name] = time.perf_counter() - t0
            log.info("%s: %d branches in %.1f s", name, len(res.diagrams[name][0].branches),
                     res.seconds[name])
        _curves_of(res, cps[st.label, s.curve_from], st, s)
    _write(out_path, overwrite, res, starts, config, tables.sha256)
    return res


def _curves_of(res: BifurcationResult, cp, start, s) -> None:
    diagram = res.diagrams[f"{start.label}_{cp.parameter}"][0]
    for p2 in s.curve_parameters:
        t0, prefix = time.perf_counter(), f"{start.label}_{cp.parameter}_{p2}"
        curves, failed = diagram_curves(cp, diagram, p2, s)
        res.curves.update({f"{prefix}_{n}": (c, cp, p2, start) for n, c in curves})
        res.planes[start.label, p2] = [f"{prefix}_{n}" for n, _ in curves]
        res.failed += [(f"{prefix}_{n}", why) for n, why in failed]
        res.seconds[prefix] = time.perf_counter() - t0


def _write(out_path, overwrite, res: BifurcationResult, starts, config, table_hash) -> None:
    from eqscan._settings import settings_to_dict
    from eqscan.config.loader import config_to_toml
    with atomic_h5(out_path, overwrite=overwrite) as f:
        write_provenance(f, provenance(table_hash))
        write_config(f, config_to_toml(config), settings_to_dict(config))
        f.attrs["stages"] = "bifurcation"
        for name, (d, cp, st) in res.diagrams.items():
            write_control_diagram(f, name, cp, d, st.label, st.u_deg)
        for name, (c, cp, p2, st) in res.curves.items():
            write_control_curve(f, name, cp, p2, c, st.label, st.u_deg)
        set_attrs(f.require_group("bifurcation"), {
            "eqscan_kind": "bifurcation_study", "starts": [st.label for st in starts],
            "planes": [f"{a}:{p2}:" + ",".join(n) for (a, p2), n in res.planes.items()],
            "failed": [f"{n}: {why}" for n, why in res.failed],
            "seconds": {k: round(v, 3) for k, v in res.seconds.items()}})


def plot_bifurcation(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Every diagram (α and |β| against the control) and parameter plane, from the file."""
    import h5py

    from eqscan.plot.curves import plot_diagram, plot_parameter_plane
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "r") as f:
        diagrams = list(f[DIAGRAMS]) if DIAGRAMS in f else []
        curves = set(f[CURVES]) if CURVES in f else set()
        planes = [p.split(":") for p in f["bifurcation"].attrs.get("planes", [])]
    pngs = [plot_diagram(path, f"{DIAGRAMS}/{n}", state, out_dir / f"{n}_{state}.png")
            for n in diagrams for state in ("alpha", "v")]
    for label, p2, names in planes:
        kept = [f"{CURVES}/{n}" for n in names.split(",") if n in curves]
        if kept:
            pngs.append(plot_parameter_plane(path, kept, out_dir / f"{label}_plane_{p2}.png"))
    return pngs
