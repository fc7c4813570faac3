"""Start equilibria of a continuation read from files: a branch point, multistart clusters, a state.

``start_file`` of a ``[continuation]`` (or ``[[continuation.runs]]``) table names the file;
every problem (missing file, label, point or cluster) is one ConfigError naming the key,
the value and what the file holds.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from eqscan._settings import ConfigError
from eqscan.continuation.equilibrium import EquilibriumContinuationSettings, EquilibriumStart
from eqscan.continuation.f16_starts import start_from_cluster, start_from_columns, start_from_state
from eqscan.io.branches import read_branches
from eqscan.io.multistart_file import read_multistart
from eqscan.model.aircraft import Aircraft
from eqscan.multistart.equilibrium import UNKNOWN_NAMES


def _checked_path(run: EquilibriumContinuationSettings, key: str) -> Path:
    path = Path(run.start_file)
    if not path.is_file():
        raise ConfigError(f"{key}.start_file = {run.start_file!r}: file not found")
    return path


def checked_index(i: int, n: int, key: str, what: str) -> int:
    """``i`` in 0..n-1 (negative: from the end), else a ConfigError naming ``key``."""
    if not -n <= i < n:
        raise ConfigError(f"{key} = {i!r}: {what} has {n} entries (index 0..{n - 1} or "
                          f"negative from the end)")
    return i % n


def branch_point_start(columns: dict, label: str, point: int, key: str,
                       source: str) -> EquilibriumStart:
    """Point ``point`` of the branch ``label`` (file columns)."""
    i = checked_index(point, len(columns["C_W"]), f"{key}.start_point", f"branch {label!r}")
    return start_from_columns(columns, i, description=f"point {i} of branch {label} ({source})",
                              label=f"{label}[{i}]")


def cluster_starts(aircraft: Aircraft, x8: np.ndarray, V_ref_mps: float, u_deg, cluster: int,
                   key: str, source: str) -> list[EquilibriumStart]:
    """Multistart clusters X (K, 8) at V_ref: all (``cluster = -1``) or one."""
    rows = range(len(x8)) if cluster < 0 else [
        checked_index(cluster, len(x8), f"{key}.start_cluster", "the multistart's cluster table")]
    return [start_from_cluster(aircraft, x8[k], V_ref_mps, u_deg, label=f"m{k}",
                               description=f"multistart cluster {k} ({source})") for k in rows]


def starts_from_file(run: EquilibriumContinuationSettings, key: str, aircraft: Aircraft,
                     u_deg) -> list[EquilibriumStart]:
    """The starts of a run whose ``start_file`` is set (start = branch, multistart or state)."""
    path = _checked_path(run, key)
    if run.start == "branch":
        branches = _read(path, key, read_branches)
        if run.start_label not in branches:
            raise ConfigError(f"{key}.start_label = {run.start_label!r}: no such branch in "
                              f"{path} (it holds {', '.join(branches) or 'none'})")
        return [branch_point_start(branches[run.start_label]["columns"], run.start_label,
                                   run.start_point, key, str(path))]
    if run.start == "multistart":
        m = _read(path, key, read_multistart)
        x8 = np.stack([m["clusters"][n] for n in UNKNOWN_NAMES], axis=1)
        u = [float(m["attrs"][n]) for n in ("da_deg", "de_deg", "dr_deg")]
        return cluster_starts(aircraft, x8, float(m["attrs"]["reference_speed_mps"]), u,
                              run.start_cluster, key, str(path))
    if run.start == "state":
        try:
            values = np.loadtxt(path, delimiter=None if "," not in path.read_text() else ",")
        except ValueError as exc:
            raise ConfigError(f"{key}.start_file = {str(path)!r}: not a list of numbers "
                              f"({exc})") from None
        if np.size(values) not in (8, 10):
            raise ConfigError(f"{key}.start_file = {str(path)!r}: expected 10 state values (or "
                              f"8 without the flap), got {np.size(values)}")
        return [start_from_state(aircraft, values, run.start_V_e_mps, u_deg,
                                 description=f"state of {path} at V_e = "
                                             f"{run.start_V_e_mps:g} m/s")]
    raise ConfigError(f"{key}.start_file = {run.start_file!r}: start = {run.start!r} takes no "
                      f"file (use branch, multistart or state)")


def _read(path: Path, key: str, reader):
    try:
        return reader(path)
    except (KeyError, OSError) as exc:
        try:
            with h5py.File(path, "r") as f:
                groups = ", ".join(f) or "none"
        except OSError:
            groups = "not an HDF5 file"
        raise ConfigError(f"{key}.start_file = {str(path)!r}: cannot read the start from it "
                          f"({exc}; top-level groups: {groups})") from None
