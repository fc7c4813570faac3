"""The one-parameter bifurcation diagram connected to a start: continuation plus branch switching.

:func:`bifurcation_diagram` continues the branch through the start both ways, then, breadth
first up to ``depth`` levels, switches at every located simple branch point onto each branch
direction not yet covered and continues it both ways from the branch point
(:mod:`eqscan.continuation.switching`). The two halves of a switched branch are joined into one
:class:`Branch` through the branch point (a ``branch_point`` special point between its two
middle points).

Duplicate detection: branch points of all branches are merged into sites (within
``same_point_tol``, scaled space). At a site each branch through it covers the solution of the
bifurcation equation nearest to its own tangent; only uncovered directions are switched onto.
A branch that reaches a site already known (e.g. the other end of a loop between two
branch points) therefore never starts a second copy of a branch already there. A switched
branch that comes back to the branch point it left (a closed loop, an isola through it) ends
there, and is not continued the other way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from eqscan.continuation.arclength import _checked_scale, continue_branch
from eqscan.continuation.branch import Branch, EndStatus, SpecialPoint
from eqscan.continuation.labels import running_labels
from eqscan.continuation.settings import ContinuationSettings
from eqscan.continuation.switching import branch_directions, nearest_direction

_POINT_FIELDS = ("lam", "x", "tangent", "newton_iters", "residual", "step_status", "n_unstable",
                 "stable", "eigenvalues")


@dataclass(frozen=True)
class Diagram:
    """Branches of one bifurcation diagram and how they connect.

    ``parent[k]`` is the branch on which branch ``k`` was switched from (-1 for the start
    branch), ``site[k]`` the branch-point site it leaves (-1 for the start branch), ``level[k]``
    its switching depth. ``sites[j]`` is ``(lam, x, [(branch, special index), ...])``: every
    branch point found at one location, with the branches and special points that hit it.
    ``not_switched`` lists ``(site, reason)`` where switching was not possible. A hit with
    special index -1 is a branch passing through the site without a branch point of its own.
    """

    branches: tuple[Branch, ...]
    parent: tuple[int, ...]
    site: tuple[int, ...]
    level: tuple[int, ...]
    sites: tuple[tuple[float, np.ndarray, tuple[tuple[int, int], ...]], ...]
    not_switched: tuple[tuple[int, str], ...] = ()

    def labels(self) -> list[tuple[int, int, int, str]]:
        """AUTO-style running labels: ``(label, branch, special index, type)`` over all branches."""
        rows = [(k, i, p.kind) for k, b in enumerate(self.branches) for i, p in enumerate(b.special)]
        return [(lab, k, i, ty) for (lab, ty), (k, i, _) in
                zip(running_labels(kind for *_, kind in rows), rows)]


def _scaled(b: Branch, x_scale: np.ndarray) -> np.ndarray:
    return np.column_stack([b.x / x_scale, b.lam])


def join_branches(first: Branch, second: Branch, x_scale: np.ndarray, *,
                  shared: bool, middle: SpecialPoint | None = None) -> Branch:
    """``first`` followed by ``second``, which starts where ``first`` ends.

    ``shared``: the two share that point (it is kept once); otherwise the step between them
    gets its arclength and ``middle`` (e.g. the branch point they leave) is put between
    them. The end point of ``first`` and the start point of ``second`` are dropped from the
    special points; the result ends as ``second`` ends.
    """
    if not len(first) or not len(second):
        return second if len(second) else first
    cut = 1 if shared else 0
    gap = np.linalg.norm(_scaled(second, x_scale)[0] - _scaled(first, x_scale)[-1])
    cols = {k: np.concatenate([getattr(first, k), getattr(second, k)[cut:]]) for k in _POINT_FIELDS}
    ds = np.concatenate([first.ds, [gap] if not shared else [], second.ds[1:]])
    offset = len(first) - cut
    special = [p for p in first.special if not (p.kind == "end" and p.index == len(first) - 1)]
    if middle is not None:
        special.append(dataclasses.replace(middle, index=len(first) - 1))
    special += [dataclasses.replace(p, index=p.index + offset) for p in second.special
                if not (p.kind == "start" and p.index == 0)]
    return Branch(**cols, ds=ds, special=tuple(special),
                  end_reason=f"backward: {first.end_reason}; forward: {second.end_reason}",
                  end_status=second.end_status)


def _loop_stop(z_bp: np.ndarray, x_scale: np.ndarray, radius: float) -> Callable:
    """``stop_fn`` that ends a branch when it comes back within ``radius`` of ``z_bp``
    after having been farther than ``2 radius`` (a closed loop through the branch point)."""
    left = [False]

    def stop(x, lam):
        d = np.linalg.norm(np.append(x / x_scale, lam) - z_bp)
        left[0] = left[0] or d > 2 * radius
        return "closed loop: back at the branch point it left" if left[0] and d < radius else None
    return stop


def _halves(f, z, t, h, settings, kw, x_scale) -> tuple[Branch, Branch | None]:
    """Branches leaving the branch point ``z`` from ``z + h t`` along ``t`` and from ``z - h t``
    along ``-t`` (scaled space); the second is None when the first closes a loop back to ``z``."""
    def half(sign):
        start = z + sign * h * t
        return continue_branch(f, start[:-1] * x_scale, start[-1], settings, x_scale=x_scale,
                               tangent0=sign * np.append(t[:-1] * x_scale, t[-1]),
                               stop_fn=_loop_stop(z, x_scale, max(settings.ds_max, 2 * h)), **kw)
    plus = half(1.0)
    return plus, (None if plus.end_status == EndStatus.STOP_FN else half(-1.0))


def _nearest_on_polyline(z: np.ndarray, points: np.ndarray) -> tuple[float, int]:
    """Distance from ``z`` to the polyline through ``points`` (M, d) and the nearest segment."""
    if points.shape[0] < 2:
        return (np.linalg.norm(points[0] - z) if points.size else np.inf), 0
    a, d = points[:-1], np.diff(points, axis=0)
    u = np.clip(np.sum((z - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300), 0, 1)
    dist = np.linalg.norm(a + u[:, None] * d - z, axis=1)
    i = int(np.argmin(dist))
    return float(dist[i]), i


@dataclass
class _Sites:
    """Branch-point sites found so far: location, the directions covered, the hits.

    A branch hits a site when it has a located branch point within ``tol`` of it, or when its
    polyline passes within ``pass_tol`` of it (e.g. a pitchfork's side branch, which has a
    fold there, not a branch point); it then covers the direction of its tangent there.
    """

    tol: float
    pass_tol: float
    z: list[np.ndarray] = field(default_factory=list)
    tangents: list[list[np.ndarray]] = field(default_factory=list)
    hits: list[list[tuple[int, int]]] = field(default_factory=list)
    level: list[int] = field(default_factory=list)
    paths: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)

    def _hit(self, j: int, k: int, i: int, tangent: np.ndarray, level: int) -> None:
        self.tangents[j].append(tangent)
        self.hits[j].append((k, i))
        self.level[j] = min(self.level[j], level)

    def _site(self, z: np.ndarray, level: int) -> int:
        """Index of the site at ``z``; a new site is checked against all branches so far."""
        j = next((j for j, zj in enumerate(self.z) if np.linalg.norm(zj - z) <= self.tol), None)
        if j is not None:
            return j
        for column, value in ((self.z, z), (self.tangents, []), (self.hits, []), (self.level, level)):
            column.append(value)
        for k, (points, tangents, lev) in enumerate(self.paths):
            self._pass(len(self.z) - 1, k, points, tangents, lev)
        return len(self.z) - 1

    def _pass(self, j, k, points, tangents, level) -> None:
        if any(h[0] == k for h in self.hits[j]):
            return
        dist, i = _nearest_on_polyline(self.z[j], points)
        if dist <= self.pass_tol:
            self._hit(j, k, -1, tangents[i] + tangents[min(i + 1, len(tangents) - 1)], level)

    def register(self, k: int, b: Branch, level: int, x_scale: np.ndarray) -> None:
        """Record branch ``k``: its located branch points, and the sites it passes through."""
        t_all = b.tangent / np.append(x_scale, 1.0)
        points = _scaled(b, x_scale)
        for i, p in enumerate(b.special):
            if p.kind == "branch_point" and p.status == "located":
                j = self._site(np.append(p.x / x_scale, p.lam), level)
                self._hit(j, k, i, t_all[p.index] + t_all[min(p.index + 1, len(b) - 1)], level)
        for j in range(len(self.z)):
            self._pass(j, k, points, t_all, level)
        self.paths.append((points, t_all, level))


def _uncovered(directions: np.ndarray, covered: list[np.ndarray]) -> list[int]:
    taken = {nearest_direction(directions, t) for t in covered}
    return [i for i in range(directions.shape[0]) if i not in taken]


def bifurcation_diagram(f: Callable, x0, lam0: float, settings: ContinuationSettings, *,
                        depth: int = 1, args: tuple = (), eig_fn: Callable | None = None,
                        x_scale=None, same_point_tol: float = 1e-6,
                        pass_tol: float | None = None) -> Diagram:
    """All branches connected to ``(x0, lam0)`` through up to ``depth`` levels of branch points.

    The start branch is continued both ways from ``(x0, lam0)`` (``settings.direction`` first;
    it is stored in the direction of increasing arclength from its backward end). Each new
    branch leaves its branch point at distance ``settings.switch_ds`` along ``+-t``, ``t`` from
    :func:`~eqscan.continuation.switching.branch_directions`, and is continued both ways.
    ``depth = 0`` gives the start branch only. Arguments as for :func:`continue_branch`;
    ``eig_fn`` must give the eigenvalues of ``df/dx`` (branch points are detected from them).
    Branch points within ``same_point_tol`` are one site; a branch whose polyline passes
    within ``pass_tol`` (default ``switch_ds / 4``) of a site covers its direction there
    (scaled space, see the module docstring).
    """
    if not (isinstance(depth, int) and 0 <= depth <= 20):
        raise ValueError(f"depth = {depth!r}: expected an integer in 0..20")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    scale = _checked_scale(x_scale, x0.size)
    kw = dict(args=args, eig_fn=eig_fn)
    fwd = continue_branch(f, x0, lam0, settings, x_scale=scale, **kw)
    if fwd.end_status == EndStatus.START_FAILED:
        raise ValueError(f"bifurcation_diagram: {fwd.end_reason}")
    back = continue_branch(f, fwd.x[0], fwd.lam[0], dataclasses.replace(
        settings, direction=-settings.direction), x_scale=scale, **kw)
    branches = [join_branches(back.reversed(), fwd, scale, shared=True)]
    parent, site_of, level = [-1], [-1], [0]
    sites, not_switched = _Sites(same_point_tol, pass_tol or 0.25 * settings.switch_ds), []
    sites.register(0, branches[0], 0, scale)
    j = 0
    while j < len(sites.z):
        if sites.level[j] < depth:
            not_switched += _switch_at(f, j, sites, settings, kw, scale, branches, parent,
                                       site_of, level)
        j += 1
    return Diagram(tuple(branches), tuple(parent), tuple(site_of), tuple(level),
                   tuple((float(z[-1]), z[:-1] * scale, tuple(h))
                         for z, h in zip(sites.z, sites.hits)), tuple(not_switched))


def _switch_at(f, j, sites, settings, kw, scale, branches, parent, site_of, level):
    """Switch onto every uncovered direction at site ``j``; returns ``[(j, reason)]`` failures."""
    z = sites.z[j]
    dirs = branch_directions(f, z, scale, kw["args"])
    if not dirs.simple:
        return [(j, f"not a simple branch point (bifurcation coefficients {dirs.coefficients.tolist()})")]
    failures = []
    for i in _uncovered(dirs.directions, sites.tangents[j]):
        t = dirs.directions[i]
        h = settings.switch_ds
        plus, minus = _halves(f, z, t, h, settings, kw, scale)
        if plus.end_status == EndStatus.START_FAILED and (
                minus is None or minus.end_status == EndStatus.START_FAILED):
            failures.append((j, f"switched branch did not start: {plus.end_reason}"))
            continue
        (k0, i0), lev = next(h for h in sites.hits[j] if h[1] >= 0), sites.level[j] + 1
        bp = branches[k0].special[i0]
        middle = dataclasses.replace(bp, detail={**bp.detail, "s": h})
        child = (plus if minus is None else
                 join_branches(minus.reversed(), plus, scale, shared=False, middle=middle))
        sites.tangents[j].append(t)
        for column, value in ((branches, child), (parent, k0), (site_of, j), (level, lev)):
            column.append(value)
        sites.register(len(branches) - 1, child, lev, scale)
    return failures
