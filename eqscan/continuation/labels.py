"""AUTO-style type labels and running labels of special points, beside eqscan's kinds.

The one mapping from eqscan's ``SpecialPoint.kind`` to the two-letter types of AUTO-07p
(Doedel et al., AUTO-07p manual, sec. 6.3) and MatCont:

=====================  =====  ==========================================================
kind                   type   meaning
=====================  =====  ==========================================================
``start``, ``end``,    EP     end point of a branch or curve
``bound``
``fold``               LP     limit point (fold, saddle-node) of equilibria
``hopf``               HB     Hopf bifurcation
``branch_point``       BP     branch point (transcritical, pitchfork) of equilibria or of a curve
``user``               UZ     user value of the parameter (``ContinuationSettings.user_lam``)
``cusp``               CP     cusp on a fold curve
``bogdanov_takens``    BT     Bogdanov–Takens on a fold or Hopf curve
``zero_hopf``          ZH     zero-Hopf (fold–Hopf) on a fold or Hopf curve
``generalized_hopf``   GH     generalised Hopf (Bautin, l1 = 0) on a Hopf curve
``thrust_fold``        LP     aircraft application: the curve turns in thrust
=====================  =====  ==========================================================

Running labels (AUTO's LAB) number the special points 1, 2, ... in the order they are
listed (branch by branch, along each branch).
"""

from __future__ import annotations

from collections.abc import Iterable

AUTO_TYPE: dict[str, str] = {
    "start": "EP", "end": "EP", "bound": "EP", "fold": "LP", "hopf": "HB",
    "branch_point": "BP", "user": "UZ", "cusp": "CP", "bogdanov_takens": "BT",
    "zero_hopf": "ZH", "generalized_hopf": "GH", "thrust_fold": "LP",
}

def auto_type(kind: str) -> str:
    """The AUTO-style type (``"LP"``, ``"HB"``, ...) of an eqscan kind; unknown kinds raise."""
    try:
        return AUTO_TYPE[kind]
    except KeyError:
        raise ValueError(f"special point kind {kind!r}: no AUTO type; known kinds "
                         f"{', '.join(sorted(AUTO_TYPE))}") from None


def running_labels(kinds: Iterable[str], first: int = 1) -> list[tuple[int, str]]:
    """``(label, type)`` for each kind in order: labels ``first, first + 1, ...`` as AUTO's LAB."""
    return [(first + i, auto_type(k)) for i, k in enumerate(kinds)]
