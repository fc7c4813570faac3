"""The F-16 branch census (``eqscan census CONFIG``): the multistart at one control setting
(or the clusters of a multistart file), every equilibrium continued in thrust and in C_W
(or V_e) both ways, the connectivity written to ``/census`` of one HDF5 file, and the
census graph drawn from it (docs/census.md).

Inputs are checked before any long work: one control vector only, the files given exist
and hold a ``/multistart`` (``--multistart``) or a ``/scan`` (``--seeds``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from eqscan._settings import ConfigError, settings_to_dict
from eqscan.continuation.census import Census, aircraft_census
from eqscan.io.census_file import write_census
from eqscan.io.hdf5 import atomic_h5, write_config
from eqscan.io.multistart_file import read_multistart, write_multistart
from eqscan.io.provenance import provenance, write_provenance
from eqscan.io.result_check import check_result_file, reading
from eqscan.io.scan_file import read_seeds
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.augment import augment
from eqscan.multistart.run import aircraft_system, multistart_job, refiner
from eqscan.progress import Progress

log = logging.getLogger(__name__)


def _controls(config) -> np.ndarray:
    u = config.controls.vectors()
    if len(u) != 1:
        raise ConfigError(f"controls: the census is at one control setting, the configuration "
                          f"gives {len(u)} vectors; set one value of da_deg, de_deg, dr_deg")
    return u[0]


def _from_file(path) -> tuple[np.ndarray, float, np.ndarray, float]:
    """(X (K, 8), V_ref, controls (3,), T/T_max) of a multistart file."""
    with reading(path):
        m = read_multistart(path)
    a = m["attrs"]
    x8 = np.stack([m["clusters"][n] for n in eq.UNKNOWN_NAMES], axis=1)
    u = np.array([a["da_deg"], a["de_deg"], a["dr_deg"]], dtype=float)
    return x8, float(a["reference_speed_mps"]), u, float(a["thrust_fraction"])


def _seeds_at(path, u) -> np.ndarray:
    """Zero-gravity equilibria y7 (S, 7) of a scan file at controls ``u``."""
    with reading(path):
        controls, seeds = read_seeds(path)
    here = np.flatnonzero(np.all(np.isclose(controls, u, atol=1e-9), axis=1))
    return seeds["y"][np.isin(seeds["control_index"], here)]


def run_census(config, out_path: str | Path, *, overwrite: bool = False,
               multistart_file=None, seeds_file=None, quiet: bool = False) -> Census:
    """Compute the census of ``config`` (``[census]``, ``[multistart]``, ``[continuation]``'s
    arclength settings) and write ``out_path`` atomically."""
    from eqscan.study import cached_problem, load_aero
    for path, kind in ((multistart_file, "multistart"), (seeds_file, "scan")):
        if path is not None:
            check_result_file(path, kind)
    u = _controls(config) if multistart_file is None else None
    tables, aero = load_aero(config.aero)
    ms, result = config.multistart, None
    if multistart_file is not None:
        x8, V_ref, u, frac = _from_file(multistart_file)
        ms = dataclasses.replace(ms, thrust_fraction=frac, reference_speed_mps=V_ref)
    else:
        job = multistart_job(aero, config.aircraft, u, ms)
        prog = Progress(job.n_blocks, "multistart", quiet=quiet, unit="chunks")
        result = augment(job, job.run(prog))
        prog.close()
        x8 = result["clusters"]["x"]
    seeds = _seeds_at(seeds_file, u) if seeds_file is not None else None
    t0 = time.perf_counter()
    prog = Progress(2 * len(x8), "census", quiet=quiet, unit="branches")
    census = aircraft_census(cached_problem(aero, config.aircraft), x8, ms.reference_speed_mps,
                             u, ms.thrust_fraction * config.aircraft.T_max_N, config.census,
                             config.continuation,
                             refine=refiner(aircraft_system(aero, config.aircraft, u, ms), ms),
                             seeds=seeds, progress=prog.update)
    prog.close()
    log.info("census: %d equilibria, %d components, %.1f s", len(x8), census.n_components,
             time.perf_counter() - t0)
    _write(out_path, overwrite, config, tables.sha256, census, result, u, seeds is not None)
    return census


def _write(out_path, overwrite, config, table_hash, census, result, u, compared) -> None:
    from eqscan.config.loader import config_to_toml
    with atomic_h5(out_path, overwrite=overwrite) as f:
        write_provenance(f, provenance(table_hash))
        write_config(f, config_to_toml(config), settings_to_dict(config))
        f.attrs["stages"] = "census"
        if result is not None:
            write_multistart(f, result)
        write_census(f, census, eq.UNKNOWN_NAMES, eq.UNKNOWN_UNITS, value_units="N",
                     attrs={"da_deg": u[0], "de_deg": u[1], "dr_deg": u[2],
                            "speed_parameter": config.census.speed_parameter,
                            "compared_with_scan": bool(compared),
                            "settings_json": settings_to_dict(config.census)})
