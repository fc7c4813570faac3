"""The one process-wide cache of fitted models and compiled kernels.

Fitting the 43 TP-1538 tables and compiling the scan and refinement kernels take seconds
to a minute; every study, API call and test in one process reuses them. Entries are keyed
by what they are built from, never by object identity: ``(kind, table hash, fit
settings, other settings…)``, with the fit key of :func:`fit_key` (table hash, method, LEF blend and
the dtype of the fitted arrays: a float32 copy gets its own kernels). A model without a
table hash is not cached: a model whose arrays are changed by hand must drop its hash
(``dataclasses.replace(aero, table_hash="")``). :func:`clear` empties the cache (e.g.
after editing the tables on disk within one process).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")
_ENTRIES: dict[tuple, Any] = {}


def fit_key(aero: Any) -> tuple | None:
    """(table hash, method, LEF blend, dtype) of a fitted model, or None without a hash."""
    table_hash = getattr(aero, "table_hash", "")
    if not table_hash:
        return None
    return (table_hash, aero.method, float(aero.lef_blend_deg), str(aero.t2_a1.dtype))


def cached(kind: str, key: tuple[Hashable, ...] | None, build: Callable[[], T]) -> T:
    """The entry ``(kind, *key)``, built once by ``build()``; ``key = None``: not cached."""
    if key is None:
        return build()
    full = (kind, *key)
    if full not in _ENTRIES:
        _ENTRIES[full] = build()
    return _ENTRIES[full]


def clear() -> None:
    """Forget every fitted model and compiled kernel."""
    _ENTRIES.clear()
