"""Results of a continuation: a branch stored as columns plus a table of special points.

Point ``i`` of a :class:`Branch` holds ``lam[i]``, ``x[i]``, the arclength ``ds[i]`` of the
step that reached it from point ``i - 1`` (0 for the first point), the Newton iterations and
the status of that step, and the stability of the equilibrium (eigenvalues, number of
unstable ones). Status codes and their meanings are plain ``{int: str}`` dicts so that they
can be stored beside the data (e.g. as HDF5 attributes).
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field

import numpy as np


class StepStatus(enum.IntEnum):
    """Outcome of one continuation step (stored per point) or of one corrector attempt."""

    OK = 0
    STEP_REDUCED = 1
    START = 2
    BOUND = 3
    CORRECTOR_MAX_ITER = 4
    CORRECTOR_NONFINITE = 5
    TURN_TOO_LARGE = 6


STEP_STATUS_MEANING: dict[int, str] = {
    StepStatus.OK: "accepted at the first try",
    StepStatus.STEP_REDUCED: "accepted after reducing the step",
    StepStatus.START: "start point, corrected at fixed lam (or normal to tangent0)",
    StepStatus.BOUND: "end point put on a lam bound, corrected at fixed lam",
    StepStatus.CORRECTOR_MAX_ITER: "corrector did not converge within newton_max_iter",
    StepStatus.CORRECTOR_NONFINITE: "corrector met a non-finite residual, Jacobian or tangent",
    StepStatus.TURN_TOO_LARGE: "tangent turned by more than max_turn_deg",
}


class EndStatus(enum.IntEnum):
    """Why a branch ended."""

    LAM_MIN = 0
    LAM_MAX = 1
    MAX_STEPS = 2
    DS_MIN = 3
    STOP_FN = 4
    NONFINITE = 5
    START_FAILED = 6
    BOUND_FAILED = 7


END_STATUS_MEANING: dict[int, str] = {
    EndStatus.LAM_MIN: "reached lam_min (last point exactly on it)",
    EndStatus.LAM_MAX: "reached lam_max (last point exactly on it)",
    EndStatus.MAX_STEPS: "took max_steps steps",
    EndStatus.DS_MIN: "step fell below ds_min after corrector failures",
    EndStatus.STOP_FN: "stop_fn asked to stop",
    EndStatus.NONFINITE: "non-finite eigenvalues at an accepted point",
    EndStatus.START_FAILED: "the start point did not converge at fixed lam0",
    EndStatus.BOUND_FAILED: "the point on the lam bound could not be converged",
}

#: Special points between points ``index`` and ``index + 1``; the others lie on point ``index``.
INTERVAL_KINDS = ("fold", "hopf", "branch_point", "user")


@dataclass(frozen=True)
class SpecialPoint:
    """A fold, Hopf or branch point (between ``index`` and ``index + 1``) or a start/end/bound point.

    ``residual`` is ``||f(x, lam)||_inf`` there; ``status`` is ``"located"`` or
    ``"not located"`` (then ``lam`` and ``x`` are the best estimate). ``detail`` holds
    kind-specific floats, e.g. ``omega`` (rad per unit time) of a Hopf point and ``s``, the
    arclength from point ``index``.
    """

    kind: str
    index: int
    lam: float
    x: np.ndarray
    status: str
    residual: float
    detail: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Branch:
    """A continued branch of ``f(x, lam) = 0``; N points, n unknowns, m eigenvalues.

    ``tangent[i]`` is the unit tangent ``(dx/ds, dlam/ds)`` in the scaled space, here
    multiplied back by ``x_scale`` so that it is in the units of ``(x, lam)`` per unit arclength.
    """

    lam: np.ndarray            # (N,)
    x: np.ndarray              # (N, n)
    tangent: np.ndarray        # (N, n + 1)
    ds: np.ndarray             # (N,)
    newton_iters: np.ndarray   # (N,) int
    residual: np.ndarray       # (N,)  ||f||_inf
    step_status: np.ndarray    # (N,) int, StepStatus
    n_unstable: np.ndarray     # (N,) int
    stable: np.ndarray         # (N,) bool
    eigenvalues: np.ndarray    # (N, m) complex, sorted by real part
    special: tuple[SpecialPoint, ...]
    end_reason: str
    end_status: int

    def __len__(self) -> int:
        return self.lam.shape[0]

    @property
    def arclength(self) -> np.ndarray:
        """Cumulative arclength ``s[i] = sum(ds[:i + 1])`` (scaled space), shape (N,)."""
        return np.cumsum(self.ds)

    def special_of(self, kind: str) -> tuple[SpecialPoint, ...]:
        """The special points of one kind, in branch order."""
        return tuple(p for p in self.special if p.kind == kind)

    def reversed(self) -> Branch:
        """The same branch traversed backwards.

        Point columns are reversed, tangents negated, ``ds`` re-shifted so that ``ds[i]`` is
        still the arclength from point ``i - 1`` to ``i``; the step columns (iterations, status)
        stay with their points. Start and end special points swap kinds.
        """
        n = len(self)
        ds = np.concatenate([[0.0], self.ds[1:][::-1]]) if n else self.ds
        swap = {"start": "end", "end": "start"}

        def flip(p: SpecialPoint) -> SpecialPoint:
            if p.kind not in INTERVAL_KINDS:
                return dataclasses.replace(p, kind=swap.get(p.kind, p.kind), index=n - 1 - p.index)
            detail = dict(p.detail)
            if "s" in detail:  # arclength is now measured from the other end of the interval
                detail["s"] = float(self.ds[p.index + 1] - detail["s"])
            return dataclasses.replace(p, index=n - 2 - p.index, detail=detail)

        special = tuple(flip(p) for p in reversed(self.special))
        return dataclasses.replace(
            self, lam=self.lam[::-1], x=self.x[::-1], tangent=-self.tangent[::-1], ds=ds,
            newton_iters=self.newton_iters[::-1], residual=self.residual[::-1],
            step_status=self.step_status[::-1], n_unstable=self.n_unstable[::-1],
            stable=self.stable[::-1], eigenvalues=self.eigenvalues[::-1], special=special)
