"""One self-contained HTML page of a result file (``eqscan report FILE.h5 [-o report.html]``).

The page needs nothing but itself: the figures (every figure :func:`eqscan.plot.all.plot_all`
draws from the file) are embedded as base64 PNG, the styles are inline, there is no script
and no link to anything outside. It holds the tables of equilibria, branches (one row per
branch), special points and multistart clusters, the provenance and the resolved
configuration, so that it can be mailed to a colleague.
"""

from __future__ import annotations

import base64
import html
import os
import tempfile
from pathlib import Path

import h5py
import numpy as np

from eqscan.export import Table, tables
from eqscan.io.hdf5 import check_schema

_STYLE = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1250px;color:#222}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;font-size:.82em;margin:.5em 0}
td,th{border:1px solid #ddd;padding:.2em .5em;text-align:right}th{background:#f3f3f3}
td.t{text-align:left}figure{margin:1em 0}img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.85em;color:#555}pre{background:#f7f7f7;padding:1em;overflow:auto;
font-size:.8em}.stable{color:#1a7f37;font-weight:bold}.unstable{color:#c62828;font-weight:bold}"""
#: Columns shown of each table (all of them are in ``eqscan export --csv``); angles in deg.
_SHOWN = {
    "equilibria": ("label", "control_index", "root", "alpha_deg", "beta_deg", "p_hat", "q_hat",
                   "r_hat", "C_T", "n_unstable", "stable", "residual"),
    "special_points": ("branch", "kind", "index", "parameter", "C_W", "V_e_mps", "T_N", "status",
                       "alpha_rad", "beta_rad", "residual"),
    "clusters": ("group", "cluster", "count", "V_mps", "alpha_rad", "beta_rad", "p_radps",
                 "q_radps", "r_radps", "symmetric", "stable", "n_unstable", "residual"),
}


def _cell(value, name: str) -> str:
    if isinstance(value, (float, np.floating)):
        if name.endswith("_rad"):
            value = np.rad2deg(value)
        return f"<td>{value:.4g}</td>" if np.isfinite(value) else f"<td>{value}</td>"
    if isinstance(value, (int, np.integer)):
        return f"<td>{value}</td>"
    return f'<td class="t">{html.escape(str(value))}</td>'


def _header(name: str, units: str) -> str:
    if name.endswith("_rad"):
        name, units = name[:-4] + "_deg", "deg"
    unit = f"<br><small>{html.escape(units)}</small>" if units != "1" else ""
    return f"<th>{html.escape(name)}{unit}</th>"


def html_table(table: Table, columns: tuple[str, ...] | None = None) -> str:
    """A table (``{name: (values, units)}``) as HTML; radians shown in degrees; rows with a
    ``stable`` column get the class ``stable`` or ``unstable``."""
    names = [c for c in (columns or tuple(table)) if c in table]
    head = "".join(_header(n, table[n][1]) for n in names)
    n_rows = len(table[names[0]][0]) if names else 0
    rows = []
    for i in range(n_rows):
        cls = ""
        if "stable" in table:
            cls = ' class="stable"' if table["stable"][0][i] else ' class="unstable"'
        cells = "".join(_cell(table[n][0][i], n) for n in names)
        rows.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def branch_summary(points: Table) -> Table:
    """One row per branch: points, V_e and T over the feasible points, unstable
    eigenvalues there, stable points, from the stacked branch table of :func:`tables`."""
    labels = list(dict.fromkeys(points["branch"][0].tolist()))
    col = {k: v[0] for k, v in points.items()}
    rows: dict[str, list] = {k: [] for k in ("branch", "points", "feasible", "V_e_min_mps",
                                             "V_e_max_mps", "T_min_N", "T_max_N",
                                             "n_unstable_max", "stable_points")}
    for label in labels:
        on = col["branch"] == label
        ok = on & (col["feasible"] == 1)
        sel = ok if ok.any() else on
        rows["branch"].append(label)
        rows["points"].append(int(on.sum()))
        rows["feasible"].append(int(ok.sum()))
        for key, name in (("V_e", "V_e_mps"), ("T", "T_N")):
            unit = name.split("_")[-1]
            rows[f"{key}_min_{unit}"].append(float(np.min(col[name][sel])) if ok.any() else np.nan)
            rows[f"{key}_max_{unit}"].append(float(np.max(col[name][sel])) if ok.any() else np.nan)
        rows["n_unstable_max"].append(int(np.max(col["n_unstable"][sel])))
        rows["stable_points"].append(int(np.sum(col["stable"][on])))
    units = {"V_e_min_mps": "m/s", "V_e_max_mps": "m/s", "T_min_N": "N", "T_max_N": "N"}
    return {k: (np.asarray(v, dtype=object if k == "branch" else None), units.get(k, "1"))
            for k, v in rows.items()}


def _figures(h5_path: Path) -> list[tuple[str, str]]:
    """(name, base64 PNG) of every figure of the file, drawn into a temporary folder."""
    from eqscan.plot.all import plot_all
    with tempfile.TemporaryDirectory() as tmp:
        return [(p.stem, base64.b64encode(p.read_bytes()).decode("ascii"))
                for p in plot_all(h5_path, tmp)]


def _root_attrs(h5_path: Path) -> tuple[dict, str]:
    with h5py.File(h5_path, "r") as f:
        check_schema(f)
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    return ({k: v for k, v in attrs.items() if k not in ("config_toml", "config_json")},
            str(attrs.get("config_toml", "")))


def render(h5_path: str | os.PathLike) -> str:
    """The report page of ``h5_path`` as one HTML string (module docstring)."""
    h5_path = Path(h5_path)
    attrs, config_toml = _root_attrs(h5_path)
    data = tables(h5_path)
    title = f"eqscan report: {h5_path.name}"
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>stages: {html.escape(str(attrs.get('stages', '-')))}; created "
             f"{html.escape(str(attrs.get('created_utc', '?')))} with eqscan "
             f"{html.escape(str(attrs.get('eqscan_version', '?')))}. Rows in green are "
             f"stable equilibria, red unstable. Angles in degrees.</p>"]
    sections = (("equilibria", "Zero-gravity equilibria", lambda t: html_table(t, _SHOWN["equilibria"])),
                ("branches", "Continuation branches", lambda t: html_table(branch_summary(t))),
                ("special_points", "Special points",
                 lambda t: html_table(t, _SHOWN["special_points"])),
                ("clusters", "Multistart: unique equilibria",
                 lambda t: html_table(t, _SHOWN["clusters"])))
    for key, heading, fmt in sections:
        if key in data:
            parts += [f'<h2 id="{key}">{heading}</h2>', fmt(data[key])]
    figures = _figures(h5_path)
    if figures:
        parts.append('<h2 id="figures">Figures</h2>')
        parts += [f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{b64}">'
                  f"<figcaption>{html.escape(name)}</figcaption></figure>" for name, b64 in figures]
    prov = {k: (str(v), "1") for k, v in attrs.items()}
    parts += ['<h2 id="provenance">Provenance</h2>',
              html_table({"attribute": (np.array(list(prov), dtype=object), "1"),
                          "value": (np.array([v for v, _ in prov.values()], dtype=object), "1")}),
              '<h2 id="config">Resolved configuration</h2>',
              f"<pre>{html.escape(config_toml or '(not stored in this file)')}</pre>"]
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<link rel="icon" href="data:,">'   # no favicon request: the page loads nothing
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
            + "\n".join(parts) + "</body></html>\n")


def write_report(h5_path: str | os.PathLike, out_html: str | os.PathLike) -> Path:
    """Write :func:`render` of ``h5_path`` to ``out_html``; return its path."""
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    out_html.write_text(render(h5_path), encoding="utf-8")
    return out_html
