"""Where a result came from: versions, source commit, device, host and time.

Collecting provenance never fails: anything that cannot be found is ``"unknown"``.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import platform
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py

from eqscan.io.hdf5 import CONVENTIONS, SCHEMA_VERSION, set_attrs

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str:
    out = subprocess.run(["git", "-C", str(_PACKAGE_DIR), *args], capture_output=True,
                         text=True, timeout=5, check=True)
    return out.stdout.strip()


def git_commit() -> tuple[str, str]:
    """``(commit, dirty)`` of the git checkout holding eqscan's source, else ``"unknown"``.

    Only a checkout that contains this package counts: an installed copy inside some
    other repository (e.g. a venv in a project) reports ``"unknown"``.
    """
    try:
        top = Path(_git("rev-parse", "--show-toplevel")).resolve()
        if "site-packages" in _PACKAGE_DIR.parts or top not in _PACKAGE_DIR.parents:
            return "unknown", "unknown"
        commit = _git("rev-parse", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no", "--", str(_PACKAGE_DIR))
        return commit, "true" if dirty else "false"
    except Exception:  # no git, not a checkout, no commits yet, timeout...
        return "unknown", "unknown"


def _version(module: str) -> str:
    """``module.__version__`` if it is imported, else its distribution's version (read
    from the installed metadata: importing matplotlib to ask took 0.15 s of the write)."""
    try:
        if module in sys.modules:
            return str(sys.modules[module].__version__)
        return importlib.metadata.version(module)
    except Exception:
        return "unknown"


def _devices() -> str:
    try:
        import jax
        return ", ".join(f"{d.platform}:{d.device_kind}" for d in jax.devices())
    except Exception:
        return "unknown"


def provenance(table_hash: str | None) -> dict[str, Any]:
    """Provenance of a run, as flat ``{name: str}`` ready for root attributes.

    ``table_hash`` identifies the aerodynamic tables used (``"none"`` when there are none).
    """
    commit, dirty = git_commit()
    return {
        "eqscan_version": _version("eqscan"),
        "git_commit": commit,
        "git_dirty": dirty,
        "python_version": platform.python_version(),
        "jax_version": _version("jax"),
        "jaxlib_version": _version("jaxlib"),
        "numpy_version": _version("numpy"),
        "h5py_version": _version("h5py"),
        "scipy_version": _version("scipy"),
        "matplotlib_version": _version("matplotlib"),
        "jax_devices": _devices(),
        "platform": platform.platform(),
        "hostname": socket.gethostname(),
        "created_utc": datetime.datetime.now(datetime.timezone.utc)
                               .isoformat(timespec="seconds"),
        "table_hash": table_hash if table_hash is not None else "none",
        "command_line": " ".join(sys.argv),
    }


def write_provenance(h5file: h5py.Group, prov: dict[str, Any]) -> None:
    """Write ``prov`` (from :func:`provenance`) as attributes of the root group, with the
    file's ``Conventions`` (CF) and ``eqscan_schema_version`` (checked by the readers)."""
    set_attrs(h5file.file, {"Conventions": CONVENTIONS, "eqscan_schema_version": SCHEMA_VERSION,
                            **prov})
