"""Every configuration key with its type, range, unit, default and meaning, read from the
settings classes' :func:`eqscan._settings.setting` metadata (``eqscan config schema``).

``docs/config.md`` is :func:`schema_markdown` of :class:`StudyConfig` (regenerate it with
``eqscan config schema --markdown > docs/config.md``; a test checks that it is current).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any

from eqscan._settings import _type_name
from eqscan.config.schema import StudyConfig


def schema(config: Any | None = None, prefix: str = "") -> list[dict]:
    """One entry per leaf key of ``config`` (default: the default :class:`StudyConfig`):
    ``key, type, default, lo, hi, choices, unit, doc``. Defaults of nested tables are the
    values their parent's default builds (e.g. the continuation's own arclength steps)."""
    config = StudyConfig() if config is None else config
    hints = typing.get_type_hints(type(config))
    out = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out += schema(value, f"{prefix}{f.name}.")
            continue
        meta = dict(f.metadata)
        out.append({"key": prefix + f.name, "type": _type_name(hints[f.name]),
                    "default": list(value) if isinstance(value, tuple) else value,
                    "lo": meta.get("lo"), "hi": meta.get("hi"),
                    "choices": list(meta["choices"]) if meta.get("choices") else None,
                    "unit": meta.get("unit", ""), "doc": meta.get("doc", "")})
    return out


def schema_json(config: Any | None = None) -> str:
    return json.dumps(schema(config), indent=1, ensure_ascii=False)


def _range(entry: dict) -> str:
    if entry["choices"]:
        return " / ".join(f"`{c}`" for c in entry["choices"])
    lo, hi = entry["lo"], entry["hi"]
    if lo is None and hi is None:
        return ""
    return f"[{'−∞' if lo is None else f'{lo:g}'}, {'∞' if hi is None else f'{hi:g}'}]"


def _default(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.10g}"
    return json.dumps(value, ensure_ascii=False)


def schema_markdown(config: Any | None = None) -> str:
    """The schema as a Markdown page, one table per top-level table of the config."""
    lines = ["# Configuration keys", "",
             "Generated from the settings classes by `eqscan config schema --markdown`; do not "
             "edit by hand. Every key can be set in the TOML file (`[table]` then "
             "`key = value`) or with `--set table.key=VALUE`; values outside the range are "
             "refused before any work starts.", ""]
    section = None
    for e in schema(config):
        top = e["key"].split(".")[0] if "." in e["key"] else "(top level)"
        if top != section:
            section = top
            lines += ["", f"## {section}", "", "| key | type | default | range | unit | meaning |",
                      "|---|---|---|---|---|---|"]
        doc = e["doc"].replace("|", "\\|")
        lines.append(f"| `{e['key']}` | {e['type'].replace('|', 'or')} | {_default(e['default'])} "
                     f"| {_range(e)} | {e['unit']} | {doc} |")
    return "\n".join(lines) + "\n"
