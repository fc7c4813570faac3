"""Result files given as input (``info``, ``plot``, ``--seeds``, ``--branches``): checked
before use, and any failure while reading them turned into one :class:`ResultFileError`
naming the file, never a traceback."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import h5py

from eqscan.model.tables import regular_file_problem

#: What a command needs from the file -> (HDF5 path that must exist, how to make one).
NEEDS = {
    "results": (("scan", "continuation", "multistart", "cases", "census", "atlas"),
                "the results of a stage"),
    "multistart": ("multistart/clusters", "a multistart (eqscan multistart ... -o FILE)"),
    "scan": ("scan/equilibria", "a scan (eqscan scan ... -o FILE)"),
    "branches": ("continuation/branches", "continuation branches (eqscan run or continue)"),
}


class ResultFileError(ValueError):
    """A file given as an eqscan result is missing, foreign, damaged or lacks a group."""


def check_result_file(path: str | os.PathLike, need: str | None = None) -> Path:
    """Raise :class:`ResultFileError` unless ``path`` is a readable HDF5 file written by
    eqscan (``eqscan_version`` on its root) holding what ``need`` (a key of
    :data:`NEEDS`) asks for. Returns the path."""
    path = Path(path)
    problem = regular_file_problem(path, "result file")
    if problem:
        raise ResultFileError(f"{path}: {problem}")
    with reading(path):
        if not h5py.is_hdf5(path):
            raise ResultFileError(f"{path}: not an HDF5 file")
        with h5py.File(path, "r") as f:
            if "eqscan_version" not in f.attrs:
                raise ResultFileError(f"{path}: an HDF5 file, but not an eqscan result "
                                      f"(no eqscan_version attribute on its root)")
            groups, what = NEEDS[need] if need is not None else ((), "")
            groups = (groups,) if isinstance(groups, str) else groups
            if groups and not any(g in f for g in groups):
                raise ResultFileError(f"{path}: has no {' or '.join('/' + g for g in groups)}; "
                                      f"expected a file with {what}")
    return path


@contextlib.contextmanager
def reading(path: str | os.PathLike) -> Iterator[None]:
    """Turn any error met while reading the result file ``path`` into
    :class:`ResultFileError` (a damaged, truncated or hand-edited file)."""
    try:
        yield
    except ResultFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ResultFileError(f"{path}: damaged or incomplete eqscan result file "
                              f"({type(exc).__name__}: {why})") from None
