"""Generic nonlinear solvers for square systems ``f(x) = 0`` (JAX, float64).

:func:`newton` refines or verifies one solution (jittable, vmappable); :func:`solve_batch`
runs many starts through a refilled pool of lanes and returns per-start status codes
(:class:`Status`, with :data:`STATUS_MEANINGS` for files) instead of raising.
"""

from eqscan.solve.batched import BatchResult, BatchSettings, solve_batch
from eqscan.solve.newton import Solution, newton
from eqscan.solve.status import (FLAG_MEANINGS, FLAG_VALUES, STATUS_MEANINGS, Status,
                                 status_counts)

__all__ = ["BatchResult", "BatchSettings", "FLAG_MEANINGS", "FLAG_VALUES",
           "STATUS_MEANINGS", "Solution", "Status", "newton", "solve_batch", "status_counts"]
