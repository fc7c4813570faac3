"""TOML configuration files and ``--set`` / ``--sweep`` overrides onto settings dataclasses.

Works for any nested frozen dataclass built with :func:`eqscan._settings.setting`: a
field whose type is another settings dataclass is a TOML table. Every problem raises
:class:`~eqscan._settings.ConfigError` with a message that names where the value came
from (the file or the ``--set`` option), the full dotted key and what is allowed.

Conventions: TOML arrays become tuples; integers given for float fields become floats;
TOML has no null, so the string ``"none"`` sets an optional (non-string) field to None.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import itertools
import math
import re
import tomllib
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eqscan._settings import ConfigError, _check_value, _type_ok, settings_to_dict, union_args

_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*$")
_NONE = "none"
MAX_SWEEP_POINTS = 10_000   # values of one --sweep (each point is a full configuration)


# ----------------------------------------------------------------------------- overrides

def _parse_value(text: str) -> Any:
    """A TOML value (``0.2``, ``true``, ``"c1"``, ``[1, 2]``), else the bare string."""
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


def _split_override(item: str, label: str = "--set") -> tuple[str, Any]:
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not _KEY_RE.match(key):
        raise ConfigError(f"{label} {item!r}: expected key=value with a dotted key, "
                          f"e.g. scan.grid.step_deg=0.2")
    return key, _parse_value(value.strip())


def _apply(tree: Mapping, overrides: Iterable[str],
           label: str = "--set") -> tuple[dict, dict[str, str]]:
    """Overrides applied to a deep copy of ``tree``, and ``{dotted key: "<label> ..."}``
    (``label``: the option they came from, ``--set`` or ``--sweep``)."""
    out, sources = copy.deepcopy(dict(tree)), {}
    for item in overrides:
        key, value = _split_override(item, label)
        node, parts = out, key.split(".")
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{label} {item}: {'.'.join(parts[:depth + 1])} is a value, "
                                  f"not a table")
        node[parts[-1]] = value
        sources[key] = f"{label} {item}"
    return out, sources


def apply_overrides(tree: Mapping, overrides: Iterable[str]) -> dict:
    """A copy of the nested dict ``tree`` with each ``"dotted.key=value"`` applied in order."""
    return _apply(tree, overrides)[0]


# ----------------------------------------------------------------------------- building

def _is_table(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _table_array_type(tp: Any) -> Any:
    """The element class of ``tuple[SettingsClass, ...]`` (a TOML array of tables), else None."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and len(args) == 2 and args[1] is Ellipsis and _is_table(args[0]):
        return args[0]
    return None


def _coerce(value: Any, tp: Any) -> Any:
    """TOML value → field value: arrays to tuples, int to float, "none" to None."""
    args = union_args(tp)
    if args:
        if value == _NONE and type(None) in args and str not in args:
            return None
        if _type_ok(value, tp) and not isinstance(value, list) and not (
                float in args and int not in args and isinstance(value, int)):
            return value
        for arg in args:
            coerced = _coerce(value, arg)
            if _type_ok(coerced, arg):
                return coerced
        return value
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if (typing.get_origin(tp) is tuple and isinstance(value, (int, float))
            and not isinstance(value, bool) and typing.get_args(tp)[-1:] == (Ellipsis,)):
        return (_coerce(value, typing.get_args(tp)[0]),)   # a scalar for a list: one element
    if typing.get_origin(tp) is tuple and isinstance(value, list):
        elem = typing.get_args(tp)
        if len(elem) == 2 and elem[1] is Ellipsis:
            return tuple(_coerce(v, elem[0]) for v in value)
        if len(elem) == len(value):
            return tuple(_coerce(v, a) for v, a in zip(value, elem))
        return tuple(value)
    return value


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _where(key: str, sources: Mapping[str, str], origin: str) -> str:
    """The option that set ``key`` (or a key below it), else the file ``origin``."""
    if key in sources:
        return sources[key]
    below = [s for k, s in sources.items() if k.startswith(key + ".")]
    return below[0] if below else origin


def _all_keys(cls: type, prefix: str = "") -> list[str]:
    """Every dotted key of the settings class ``cls`` (tables expanded)."""
    out, hints = [], typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.init:
            out += (_all_keys(hints[f.name], prefix + f.name + ".") if _is_table(hints[f.name])
                    else [prefix + f.name])
    return out


def _suggest(name: str, allowed: list[str], table: str, cls: type | None) -> str | None:
    """A key that exists: a close name in this table, else the same or a close name in
    one of its sub-tables (``scan.step_deg`` -> ``scan.grid.step_deg``)."""
    close = difflib.get_close_matches(name, allowed, n=1)
    if close:
        return (table + "." if table else "") + close[0]
    if cls is None:
        return None
    deeper = _all_keys(cls, table + "." if table else "")
    leaves = {k.rsplit(".", 1)[-1]: k for k in deeper}
    close = difflib.get_close_matches(name, list(leaves), n=1)
    return leaves[close[0]] if close else None


def _rekey(message: str, cls: type, prefix: str) -> str:
    """A cross-field error of ``cls`` with its keys under ``prefix``, where the class sits
    in the configuration tree (a class used at several places names one of them)."""
    fields = [f.name for f in dataclasses.fields(cls)]
    m = re.match(r"([A-Za-z_][\w.]*)", message)
    parts = m.group(1).split(".") if m else []
    j = next((n for n, part in enumerate(parts) if part in fields), None)
    if not j or not fields:
        return message
    old = ".".join(parts[:j]) + "."
    if old == prefix:
        return message
    alternatives = "|".join(map(re.escape, fields))
    return re.sub(rf"(?<![\w.]){re.escape(old)}(?=({alternatives})\b)", prefix, message)


def _unknown_key(key: str, name: str, allowed: list[str], table: str, where: str,
                 cls: type | None = None) -> ConfigError:
    close = _suggest(name, allowed, table, cls)
    hint = f"; did you mean {close!r}?" if close else ""
    scope = f"in [{table}]" if table else "at the top level"
    return ConfigError(f"{where}: unknown key {key!r}{hint} "
                       f"(allowed keys {scope}: {', '.join(allowed)})")


def _build(cls: type, tree: Mapping, prefix: str, base: Any, sources: Mapping[str, str],
           origin: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    table = prefix.rstrip(".")
    for name in tree:
        if name not in fields:
            key = prefix + name
            raise _unknown_key(key, name, sorted(fields), table, _where(key, sources, origin),
                               cls)
    kwargs = {}
    for name, f in fields.items():
        key, tp = prefix + name, hints[name]
        default = getattr(base, name) if base is not None else _field_default(f)
        if name not in tree:
            if default is dataclasses.MISSING:
                raise ConfigError(f"{origin}: missing required key {key!r}")
            kwargs[name] = default
        elif _is_table(tp):
            if not isinstance(tree[name], dict):
                raise ConfigError(f"{_where(key, sources, origin)}: {key} = {tree[name]!r}: "
                                  f"expected a table [{key}] of {tp.__name__}")
            sub_base = default if default is not dataclasses.MISSING else None
            kwargs[name] = _build(tp, tree[name], key + ".", sub_base, sources, origin)
        elif _table_array_type(tp) is not None:
            items = tree[name]
            if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
                raise ConfigError(f"{_where(key, sources, origin)}: {key} = {items!r}: expected "
                                  f"an array of tables [[{key}]]")
            kwargs[name] = tuple(_build(_table_array_type(tp), item, f"{key}[{i}].", None,
                                        sources, origin) for i, item in enumerate(items))
        else:
            value = _coerce(tree[name], tp)
            try:
                _check_value(key, value, tp, dict(f.metadata))
            except ConfigError as err:
                raise ConfigError(f"{_where(key, sources, origin)}: {err}") from None
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:  # a cross-field check in __post_init__
        via = [s for k, s in sources.items() if k.startswith(prefix)]
        where = f"{', '.join(via)} (with {origin})" if via else origin
        raise ConfigError(f"{where}: {_rekey(str(err), cls, prefix)}") from None


def build_config(schema_cls: type, tree: Mapping, *, origin: str = "configuration",
                 overrides: Sequence[str] = (), override_label: str = "--set") -> Any:
    """An instance of ``schema_cls`` from a nested dict, with overrides applied (named
    ``override_label`` in messages: ``--set``, or ``--sweep`` for sweep points)."""
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{origin}: expected a table, got {type(tree).__name__}")
    merged, sources = _apply(tree, overrides, override_label)
    return _build(schema_cls, merged, "", None, sources, origin)


def load_config(path: str | Path | None, schema_cls: type, overrides: Sequence[str] = ()) -> Any:
    """Read the TOML file ``path`` (None: defaults only) into ``schema_cls``, then overrides."""
    if path is None:
        return build_config(schema_cls, {}, origin="defaults", overrides=overrides)
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read configuration file: {err}") from None
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    return build_config(schema_cls, tree, origin=str(path), overrides=overrides)


# ----------------------------------------------------------------------------- sweeps

def _field_at(schema_cls: type, key: str) -> tuple[Any, dict]:
    cls, parts = schema_cls, key.split(".")
    for depth, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        if part not in fields:
            table = ".".join(parts[:depth])
            raise _unknown_key(key, part, sorted(fields), table, f"--sweep {key}", cls)
        tp = typing.get_type_hints(cls)[part]
        if depth < len(parts) - 1:
            if not _is_table(tp):
                raise ConfigError(f"--sweep {key}: {'.'.join(parts[:depth + 1])} is not a table")
            cls = tp
    return tp, dict(fields[parts[-1]].metadata)


def parse_sweep(text: str, schema_cls: type | None = None) -> tuple[str, tuple]:
    """``"controls.de_deg=-5:5:11"`` → ``(key, 11 values from -5 to 5)`` (``np.linspace``).

    With ``schema_cls`` the key must name a numeric field (an int field needs integral
    values) and every value is range-checked.
    """
    key, sep, spec = text.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not sep or not _KEY_RE.match(key) or len(parts) != 3:
        raise ConfigError(f"--sweep {text!r}: expected key=start:stop:num, "
                          f"e.g. controls.de_deg=-5:5:11")
    try:
        start, stop, num = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError(f"--sweep {text!r}: start and stop must be numbers and num an "
                          f"integer") from None
    if num > MAX_SWEEP_POINTS:
        raise ConfigError(f"--sweep {text!r}: num = {num}, more than {MAX_SWEEP_POINTS} "
                          f"points; split the study into several runs")
    if not (math.isfinite(start) and math.isfinite(stop)) or num < 1 or (num == 1 and
                                                                          start != stop):
        raise ConfigError(f"--sweep {text!r}: need finite start/stop and num >= 2 "
                          f"(num = 1 only when start == stop)")
    values = tuple(float(v) for v in np.linspace(start, stop, num))
    if schema_cls is not None:
        values = _typed_sweep(text, key, values, schema_cls)
    return key, values


def _typed_sweep(text: str, key: str, values: tuple, schema_cls: type) -> tuple:
    tp, meta = _field_at(schema_cls, key)
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and args[-1:] == (Ellipsis,) and args[0] in (int, float):
        # a list-valued key (e.g. controls.de_deg) sweeps as one-element lists
        for v in values:
            try:
                _check_value(key, (v,), tp, meta)
            except ConfigError as err:
                raise ConfigError(f"--sweep {text}: {err}") from None
        return values
    numeric = [a for a in (union_args(tp) or (tp,)) if a in (int, float)]
    if not numeric:
        raise ConfigError(f"--sweep {text}: {key} is not numeric "
                          f"(type {getattr(tp, '__name__', tp)})")
    if float not in numeric:
        if any(v != round(v) for v in values):
            raise ConfigError(f"--sweep {text}: {key} is an integer but the sweep gives "
                              f"{list(values)}")
        values = tuple(int(round(v)) for v in values)
    for v in values:
        try:
            _check_value(key, v, tp, meta)
        except ConfigError as err:
            raise ConfigError(f"--sweep {text}: {err}") from None
    return values


def sweep_points(sweeps: Sequence[tuple[str, Sequence]]) -> list[tuple[str, ...]]:
    """The cartesian product of sweeps as ``--set`` strings, one tuple per point.

    Order: like nested loops with the first sweep outermost and the last varying fastest
    (``itertools.product``). No sweeps gives one empty point.
    """
    keys = [k for k, _ in sweeps]
    dupes = sorted({k for k in keys if keys.count(k) > 1})
    if dupes:
        raise ConfigError(f"--sweep: {', '.join(dupes)} swept more than once")
    return [tuple(f"{k}={_toml_value(v)}" for k, v in zip(keys, combo))
            for combo in itertools.product(*(vals for _, vals in sweeps))]


# ----------------------------------------------------------------------------- TOML writer

def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_string(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if v is None:
        return _toml_string(_NONE)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) as a TOML value")


def config_to_toml(config: Any) -> str:
    """TOML text of a settings instance or nested dict of scalars, strings and lists."""
    lines: list[str] = []
    tree = (settings_to_dict(config, toml=True) if dataclasses.is_dataclass(config)
            else dict(config))
    _write_table(tree, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def _write_table(tree: Mapping, path: list[str], lines: list[str], header: str = "[{}]") -> None:
    scalars = {k: v for k, v in tree.items()
               if not isinstance(v, Mapping) and not _is_table_array(v)}
    tables = {k: v for k, v in tree.items() if isinstance(v, Mapping)}
    arrays = {k: v for k, v in tree.items() if _is_table_array(v)}
    if path and (scalars or not tables or header != "[{}]"):
        lines += ["", header.format(".".join(_toml_key(p) for p in path))]
    for k, v in scalars.items():
        lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in tables.items():
        _write_table(v, path + [k], lines)
    for k, items in arrays.items():      # [[path.k]] after the tables: TOML arrays of tables
        for item in items:
            _write_table(item, path + [k], lines, header="[[{}]]")
