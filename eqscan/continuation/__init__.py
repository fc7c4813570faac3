"""Pseudo-arclength continuation of equilibria ``f(x, lam) = 0``, independent of the aircraft model.

Public API: :func:`continue_branch`, :class:`ContinuationSettings`, the results
:class:`Branch` and :class:`SpecialPoint`, and the status codes with their meanings;
bifurcation analysis: :func:`bifurcation_diagram` (branch switching, :class:`Diagram`),
:func:`continue_fold` / :func:`continue_hopf` (two-parameter curves, :class:`Curve`),
:func:`first_lyapunov`, and the AUTO-style labels :func:`auto_type`, :func:`running_labels`.
"""

from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import (END_STATUS_MEANING, STEP_STATUS_MEANING, Branch,
                                        EndStatus, SpecialPoint, StepStatus)
from eqscan.continuation.curves import Curve, continue_fold, continue_hopf
from eqscan.continuation.diagram import Diagram, bifurcation_diagram
from eqscan.continuation.labels import AUTO_TYPE, auto_type, running_labels
from eqscan.continuation.lyapunov import first_lyapunov
from eqscan.continuation.settings import ContinuationSettings

__all__ = ["continue_branch", "ContinuationSettings", "Branch", "SpecialPoint", "StepStatus",
           "EndStatus", "STEP_STATUS_MEANING", "END_STATUS_MEANING", "bifurcation_diagram",
           "Diagram", "continue_fold", "continue_hopf", "Curve", "first_lyapunov", "AUTO_TYPE",
           "auto_type", "running_labels"]
