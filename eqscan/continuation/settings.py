"""Settings of the pseudo-arclength continuation (one frozen, range-checked object).

Arclength is measured in the scaled space ``z = (x / x_scale, lam)``, so ``ds``, ``ds_min``,
``ds_max`` and ``locate_tol`` are nondimensional when ``x_scale`` carries the units of ``x``
and ``lam`` is itself of order one.

Step-size rule (see :func:`eqscan.continuation.arclength.continue_branch`):

* the corrector fails (no convergence within ``newton_max_iter`` iterations, a non-finite
  residual, or a tangent that turns by more than ``max_turn_deg``): ``ds <- shrink * ds`` and
  the step is retried from the same point; below ``ds_min`` the branch ends;
* the corrector converges at the first try in at most ``fast_newton_iter`` iterations:
  the next step is ``ds <- min(grow * ds, ds_max)``;
* otherwise the next step keeps the current ``ds``.
"""

from __future__ import annotations

from dataclasses import dataclass

from eqscan._settings import ConfigError, check_settings, setting


@dataclass(frozen=True)
class ContinuationSettings:
    """Pseudo-arclength continuation of ``f(x, lam) = 0`` (all lengths in scaled ``(x, lam)``)."""

    ds: float = setting(0.05, lo=1e-12, hi=1e6, doc="initial arclength step")
    ds_min: float = setting(1e-7, lo=1e-14, hi=1e6, doc="the branch ends when the step falls below this")
    ds_max: float = setting(0.2, lo=1e-12, hi=1e6, doc="largest arclength step")
    max_steps: int = setting(1000, lo=1, hi=10_000_000, doc="most accepted steps after the start point")
    direction: int = setting(1, choices=(-1, 1), doc="initial sign of d(lam)/ds")
    lam_min: float = setting(-1e9, doc="lower bound of lam; the last point is put exactly on it")
    lam_max: float = setting(1e9, doc="upper bound of lam; the last point is put exactly on it")
    newton_tol: float = setting(1e-10, lo=1e-15, hi=1.0, doc="converged when ||f||_inf <= this")
    newton_max_iter: int = setting(10, lo=1, hi=200, doc="most Newton iterations of one corrector")
    fast_newton_iter: int = setting(3, lo=0, hi=200, doc="grow the step after at most this many iterations")
    grow: float = setting(1.3, lo=1.0, hi=10.0, doc="step growth factor after a fast corrector")
    shrink: float = setting(0.5, lo=0.01, hi=0.99, doc="step reduction factor after a failed corrector")
    max_turn_deg: float = setting(30.0, lo=0.1, hi=90.0, unit="deg",
                                  doc="reject a step whose tangent turns by more than this")
    detect_folds: bool = setting(True, doc="detect and locate folds (sign change of d(lam)/ds)")
    detect_hopf: bool = setting(True, doc="detect and locate Hopf points (complex pair crossing Re=0)")
    detect_branch_points: bool = setting(True, doc="detect real eigenvalues crossing 0 away from folds")
    locate_tol: float = setting(1e-12, lo=1e-16, hi=1.0, doc="arclength tolerance when locating points")
    locate_max_iter: int = setting(60, lo=1, hi=1000, doc="most corrector solves to locate one point")
    unstable_tol: float = setting(1e-9, lo=0.0, hi=1e3, doc="Re(eig) > this counts as unstable")
    imag_tol: float = setting(1e-8, lo=0.0, hi=1e3, doc="|Im(eig)| > this counts as complex")
    user_lam: tuple[float, ...] = setting((), doc="user values of lam located on the branch (AUTO's UZ)")
    hopf_l1: bool = setting(False, doc="first Lyapunov coefficient l1 of x' = f(x, lam) at each located "
                                       "Hopf point (third derivatives by autodiff)")
    switch_ds: float = setting(0.02, lo=1e-8, hi=1e3,
                               doc="distance from a branch point to the first point of a switched branch")

    def __post_init__(self) -> None:
        check_settings(self, "continuation.")
        if not self.ds_min <= self.ds <= self.ds_max:
            raise ConfigError(f"continuation.ds = {self.ds!r}: must lie in "
                              f"[ds_min, ds_max] = [{self.ds_min!r}, {self.ds_max!r}]")
        if not self.lam_min < self.lam_max:
            raise ConfigError(f"continuation.lam_min = {self.lam_min!r}: must be below "
                              f"lam_max = {self.lam_max!r}")
