"""Per-start outcome codes of the nonlinear solvers, with the meanings stored beside them.

The codes are small non-negative integers so that a batch stores them as ``int8``; the
HDF5 writer puts :data:`FLAG_VALUES` and :data:`FLAG_MEANINGS` on the dataset as the
CF attributes ``flag_values`` / ``flag_meanings``.
"""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntEnum):
    """Why a solve stopped. Checked in this order of priority (first match wins)."""

    CONVERGED = 0
    """``max_i |f_i(x)| <= tol``."""
    MAX_ITER = 1
    """``max_iter`` reached, or stalled (no decrease possible) away from a stationary point."""
    LOCAL_MIN = 2
    """Stationary point of ``|f|^2`` that is not a root: ``|J^T f|_inf <= gtol |f|_2^2``
    (in scaled variables ``x / x_scale``)."""
    DIVERGED = 3
    """Non-finite residual or Jacobian, or ``max_i |x_i / x_scale_i| > x_max`` (blow-up)."""
    SINGULAR = 4
    """Newton only: Jacobian numerically singular (pivot ratio of its LU below ``sing_tol``)."""
    OUT_OF_RANGE = 5
    """The caller's ``in_range(x)`` was false at the start or for too many trial points."""


STATUS_MEANINGS: dict[int, str] = {
    int(Status.CONVERGED): "converged",
    int(Status.MAX_ITER): "max_iterations",
    int(Status.LOCAL_MIN): "local_minimum_of_residual",
    int(Status.DIVERGED): "diverged",
    int(Status.SINGULAR): "singular_jacobian",
    int(Status.OUT_OF_RANGE): "out_of_range",
}
"""Code -> one-word meaning (no spaces, as CF ``flag_meanings`` requires)."""

FLAG_VALUES = np.array(sorted(STATUS_MEANINGS), dtype=np.int8)
"""The codes, for the ``flag_values`` attribute."""
FLAG_MEANINGS = " ".join(STATUS_MEANINGS[int(v)] for v in FLAG_VALUES)
"""Space-separated meanings in the order of :data:`FLAG_VALUES`, for ``flag_meanings``."""

# Internal lane states of the batched solver; never returned.
RUNNING, FRESH, IDLE = -1, -2, -3


def status_counts(status) -> dict[str, int]:
    """``{"converged": 812, "local_minimum_of_residual": 40, ...}`` for an array of codes."""
    status = np.asarray(status)
    return {STATUS_MEANINGS[v]: int(np.count_nonzero(status == v)) for v in STATUS_MEANINGS}
