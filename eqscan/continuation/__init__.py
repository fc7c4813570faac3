"""Pseudo-arclength continuation of equilibria ``f(x, lam) = 0``, independent of the aircraft model.

Public API: :func:`continue_branch`, :class:`ContinuationSettings`, the results
:class:`Branch` and :class:`SpecialPoint`, and the status codes with their meanings.
"""

from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import (END_STATUS_MEANING, STEP_STATUS_MEANING, Branch,
                                        EndStatus, SpecialPoint, StepStatus)
from eqscan.continuation.settings import ContinuationSettings

__all__ = ["continue_branch", "ContinuationSettings", "Branch", "SpecialPoint", "StepStatus",
           "EndStatus", "STEP_STATUS_MEANING", "END_STATUS_MEANING"]
