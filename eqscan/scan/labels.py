"""The one labelling scheme of equilibria and branches, shared by the API, the CLI and files.

A zero-gravity equilibrium is labelled per control vector by increasing α: ``A``, ``B``, …
(``AA`` after ``Z``), symmetric states (β = p = r = 0) ``S1``, ``S2``, …. A C_W branch
carries its seed's label, ``'`` for the flipped attitude (ω down the vertical), prefixed
``c<case>-`` when the scan has several control vectors (sweep points × control lists).
"""

from __future__ import annotations

import string

import numpy as np


def letters(n: int) -> str:
    """0 → ``A``, 25 → ``Z``, 26 → ``AA``, … (spreadsheet columns)."""
    s = ""
    n += 1
    while n:
        n, r = divmod(n - 1, 26)
        s = string.ascii_uppercase[r] + s
    return s


def equilibrium_labels(eq: dict) -> np.ndarray:
    """Labels of the equilibrium table ``eq`` (``control_index``, ``y`` (N, 7) with α first,
    ``symmetric``): letters per control index by increasing α, ``S1``, … for symmetric ones."""
    labels = np.empty(len(eq["control_index"]), dtype=object)
    for k in np.unique(eq["control_index"]):
        rows = np.flatnonzero(eq["control_index"] == k)
        rows = rows[np.argsort(eq["y"][rows, 0], kind="stable")]
        n_sym = n_asym = 0
        for i in rows:
            if eq["symmetric"][i]:
                n_sym += 1
                labels[i] = f"S{n_sym}"
            else:
                labels[i] = letters(n_asym)
                n_asym += 1
    return labels


def branch_label(seed_label: str, flip: bool, case: int | None = None) -> str:
    """The label of the branch from the equilibrium ``seed_label``: ``"A"``, ``"A'"``
    (flipped), ``"c2-A"`` (case 2 when there are several)."""
    prefix = "" if case is None else f"c{int(case)}-"
    return prefix + str(seed_label) + ("'" if flip else "")
