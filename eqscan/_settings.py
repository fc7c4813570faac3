"""Typed, range-checked fields for the frozen configuration dataclasses of eqscan.

Every settings class in eqscan is a ``@dataclass(frozen=True)`` whose fields are made by
:func:`setting` and which calls :func:`check_settings` in ``__post_init__``. The checks
run once, at construction, with messages that name the key, the value and what is
allowed, so that a TOML file, a ``--set key=value`` override and a Python call all get
the same errors.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any


class ConfigError(ValueError):
    """A configuration value is of the wrong type or out of range."""


def setting(default: Any, *, lo: float | None = None, hi: float | None = None,
            choices: tuple | None = None, unit: str = "", doc: str = "") -> Any:
    """A dataclass field with bounds ``lo <= value <= hi`` or a set of ``choices``."""
    return dataclasses.field(default=default, metadata=dict(
        lo=lo, hi=hi, choices=choices, unit=unit, doc=doc))


def _type_ok(value: Any, tp: Any) -> bool:
    origin = typing.get_origin(tp)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp in (bool, str):
        return isinstance(value, tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_type_ok(v, args[0]) for v in value)
        return len(args) == len(value) and all(_type_ok(v, a) for v, a in zip(value, args))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return any(_type_ok(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if dataclasses.is_dataclass(tp):
        return isinstance(value, tp)
    return True


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is not None:  # tuple[float, ...], float | None: say it all
        return str(tp).replace("typing.", "")
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _check_value(key: str, value: Any, tp: Any, meta: dict) -> None:
    if not _type_ok(value, tp):
        raise ConfigError(f"{key} = {value!r}: expected {_type_name(tp)}, "
                          f"got {type(value).__name__}")
    items = value if isinstance(value, tuple) else (value,)
    for v in items:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v):
                raise ConfigError(f"{key} = {value!r}: expected a finite number")
            lo, hi = meta.get("lo"), meta.get("hi")
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                rng = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
                unit = f" {meta['unit']}" if meta.get("unit") else ""
                raise ConfigError(f"{key} = {value!r}: out of range, allowed {rng}{unit}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key} = {value!r}: expected one of {', '.join(map(repr, choices))}")


def check_settings(obj: Any, prefix: str = "") -> None:
    """Check every field of the dataclass ``obj``; raise :class:`ConfigError` on the first bad one.

    ``prefix`` (e.g. ``"scan."``) is prepended to the key in messages.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        _check_value(prefix + f.name, getattr(obj, f.name), hints[f.name], dict(f.metadata))


def settings_to_dict(obj: Any, *, toml: bool = False) -> dict:
    """Nested plain dict of a settings dataclass (tuples become lists): the one serialiser
    of settings, for the files' ``config_json``/``settings_json`` and for TOML.

    JSON keeps None. TOML has no null: eqscan writes None as the string "none", which a
    field that also accepts strings would read back as that string, so ``toml=True``
    leaves such fields out (their default, None, applies on reload).
    """
    hints = typing.get_type_hints(type(obj)) if toml else {}
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = settings_to_dict(v, toml=toml)
        elif isinstance(v, tuple):
            v = [settings_to_dict(x, toml=toml) if dataclasses.is_dataclass(x) else x for x in v]
        elif v is None and toml and str in union_args(hints[f.name]):
            continue
        out[f.name] = v
    return out


def union_args(tp: Any) -> tuple:
    """The members of a ``Union``/``X | Y`` type, () for any other type."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return typing.get_args(tp)
    return ()
