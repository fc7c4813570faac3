"""HDF5 layout of many multistart cases stacked along named dimensions (``/multistart_cases``).

Written beside the per-case groups (``/cases/caseNNNN/multistart``, full per-start data)
when a run has more than one case; xarray opens it as one dataset::

    /multistart_cases            attrs: eqscan_kind = "multistart_cases", case_dims (JSON)
      <dim> (<dim>)              one dimension per swept key (e.g. sw_aircraft_x_cg, control)
      equilibrium (equilibrium)  slot of an equilibrium in its case (padded to the most found)
      mode (mode)                eigenvalue index (10)
      status (status)            solver status code (flag_values / flag_meanings)
      da_deg, de_deg, dr_deg, thrust_fraction, thrust_N, n_starts, n_equilibria, n_stable
                                 (<dims>)
      status_count (<dims>, status)        starts ending with each status
      present (<dims>, equilibrium)        uint8: slot holds an equilibrium
      count, n_unstable (<dims>, equilibrium)   basin size, unstable eigenvalues (-1: empty)
      stable, symmetric (<dims>, equilibrium)   uint8 masks (0 in empty slots)
      residual, v, alpha_rad, …, phi_rad, V_mps, p_radps, q_radps, r_radps
                                 (<dims>, equilibrium), NaN in empty slots
      eig_real, eig_imag (<dims>, equilibrium, mode)   1/t_hat, NaN in empty slots

Slots follow each case's cluster order (descending basin size).
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from eqscan.io.hdf5 import make_dimension, set_attrs, write_array, write_mask
from eqscan.io.multistart_file import _LONG, _SI, _unknowns
from eqscan.solve.status import STATUS_MEANINGS, status_counts

GROUP = "multistart_cases"
_FLAG01 = {0: "false", 1: "true"}


def _padded(results: list[dict], key: str, fill, k_max: int, dtype=None) -> np.ndarray:
    """(C, k_max, ...) of cluster column ``key``, ``fill`` in empty slots."""
    cols = [np.asarray(r["clusters"][key]) for r in results]
    tail = next((c.shape[1:] for c in cols if c.shape[0]), ())
    out = np.full((len(results), k_max) + tail, fill, dtype=dtype or np.result_type(
        *[c.dtype for c in cols], np.asarray(fill).dtype))
    for i, c in enumerate(cols):
        out[i, :c.shape[0]] = c
    return out


def write_multistart_cases(root: h5py.Group, results: list[dict],
                           dims: tuple[tuple[str, np.ndarray], ...],
                           units: tuple[str, ...]) -> h5py.Group:
    """Write ``results`` (one :func:`~eqscan.multistart.run.multistart_job` result per case,
    case-major over ``dims`` = ``(name, values)`` pairs, ``units`` per dimension)."""
    shape = tuple(len(v) for _, v in dims)
    if int(np.prod(shape)) != len(results):
        raise ValueError(f"write_multistart_cases: {len(results)} results for dimensions "
                         f"of shape {shape}")
    g = root.create_group(GROUP)
    names = tuple(n for n, _ in dims)
    for (name, values), unit in zip(dims, units):
        make_dimension(g, name, np.asarray(values), unit, f"case dimension {name}")
    k_max = max(len(r["clusters"]["count"]) for r in results)
    make_dimension(g, "equilibrium", np.arange(k_max, dtype=np.int64), "1",
                   "equilibrium slot in its case (cluster order)")
    make_dimension(g, "mode", np.arange(10, dtype=np.int64), "1", "eigenvalue index")
    codes = np.array(sorted(STATUS_MEANINGS), dtype=np.int64)
    write_mask(g, "status", codes, STATUS_MEANINGS, long_name="solver status code")
    g["status"].make_scale("status")
    _write_case_columns(g, results, shape, names)
    counts = np.array([[status_counts(r["per_start"]["status"])[STATUS_MEANINGS[c]]
                        for c in codes] for r in results], dtype=np.int64)
    write_array(g, "status_count", counts.reshape(shape + (len(codes),)), units="1",
                dims=names + ("status",), long_name="starts ending with each status")
    _write_equilibria(g, results, shape, names, k_max)
    set_attrs(g, {"eqscan_kind": GROUP, "case_dims": json.dumps(list(names))})
    return g


def _write_case_columns(g, results, shape, names) -> None:
    u = np.array([r["controls_deg"] for r in results], dtype=float)
    cols = {"da_deg": (u[:, 0], "deg", "aileron deflection"),
            "de_deg": (u[:, 1], "deg", "elevator deflection"),
            "dr_deg": (u[:, 2], "deg", "rudder deflection"),
            "thrust_fraction": ([r["settings"].thrust_fraction for r in results], "1", "T/T_max"),
            "thrust_N": ([r["thrust_N"] for r in results], "N", "thrust"),
            "n_starts": ([r["per_start"]["x"].shape[0] for r in results], "1", "starts"),
            "n_equilibria": ([len(r["clusters"]["count"]) for r in results], "1",
                             "unique equilibria found"),
            "n_stable": ([int(np.sum(r["clusters"]["stable"])) for r in results], "1",
                         "stable equilibria found")}
    for name, (v, unit, long_name) in cols.items():
        write_array(g, name, np.asarray(v).reshape(shape), units=unit, long_name=long_name,
                    dims=names)


def _write_equilibria(g, results, shape, names, k_max) -> None:
    dims = names + ("equilibrium",)
    lead = shape + (k_max,)
    present = np.zeros((len(results), k_max), np.uint8)
    for i, r in enumerate(results):
        present[i, :len(r["clusters"]["count"])] = 1
    write_mask(g, "present", present.reshape(lead), _FLAG01, dims=dims,
               long_name="slot holds an equilibrium")
    for name, fill, long_name in (("count", 0, "basin count: starts converged to it"),
                                  ("n_unstable", -1, "eigenvalues with Re > unstable_tol")):
        write_array(g, name, _padded(results, name, fill, k_max, np.int64).reshape(lead),
                    units="1", dims=dims, long_name=long_name)
    for name in ("stable", "symmetric"):
        write_mask(g, name, _padded(results, name, 0, k_max, np.uint8).reshape(lead), _FLAG01,
                   dims=dims, long_name=name)
    x = _padded(results, "x", np.nan, k_max, float)
    x_names, x_units = _unknowns(results[0])
    cols = [("residual", "1", "max |weighted residual|", _padded(results, "residual", np.nan,
                                                                  k_max, float))]
    cols += [(n, un, _LONG.get(n, n), x[..., j]) for j, (n, un) in enumerate(zip(x_names,
                                                                                 x_units))]
    cols += [(n, un, ln, _padded(results, n, np.nan, k_max, float)) for n, un, ln in _SI]
    for name, unit, long_name, v in cols:
        write_array(g, name, v.reshape(lead), units=unit, long_name=long_name, dims=dims)
    ev = _padded(results, "eig", np.nan + 0j, k_max, complex)
    if ev.ndim == 2:                       # no case found an equilibrium
        ev = np.full(ev.shape + (10,), np.nan + 0j)
    for part in ("real", "imag"):
        write_array(g, f"eig_{part}", getattr(ev, part).reshape(lead + (10,)),
                    units="1/t_hat", dims=dims + ("mode",),
                    long_name=f"{part} part of the complete-model eigenvalues")
