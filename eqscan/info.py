"""Text summary of a result file (``eqscan info``): provenance, equilibria, branches, clusters."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from eqscan.io.hdf5 import check_schema
from eqscan.io.scan_file import read_equilibria


def summary(h5_path) -> str:
    h5_path = Path(h5_path)
    lines = [f"# {h5_path}"]
    with h5py.File(h5_path, "r") as f:
        check_schema(f)
        a = dict(f.attrs)
        for key in ("eqscan_version", "git_commit", "jax_version", "jax_devices", "devices",
                    "table_hash", "created_utc", "stages", "Conventions", "eqscan_schema_version"):
            if key in a:
                lines.append(f"{key}: {a[key]}")
        has_scan = "scan" in f
        has_branches = "continuation/branches" in f
    if has_scan:
        lines += _cases(h5_path)
        eq = read_equilibria(h5_path)
        lines.append(f"\n## zero-gravity equilibria ({len(eq['root'])})")
        lines.append("case label root  alpha_deg  beta_deg     p_hat     q_hat     r_hat"
                     "      C_T  n_unst  residual")
        for i in range(len(eq["root"])):
            lines.append(f"{eq['control_index'][i]:4d} {eq['label'][i]:>5s} {eq['root'][i]:4d} "
                         f"{eq['alpha_deg'][i]:10.4f} {eq['beta_deg'][i]:9.4f} "
                         f"{eq['p_hat'][i]:9.5f} {eq['q_hat'][i]:9.5f} {eq['r_hat'][i]:9.5f} "
                         f"{eq['C_T'][i]:8.4f} {eq['n_unstable'][i]:7d} {eq['residual'][i]:9.1e}")
    if has_branches:
        lines += _branches(h5_path)
    lines += _multistart(h5_path)
    lines += _census(h5_path)
    lines += _certify(h5_path)
    lines += _atlas(h5_path)
    return "\n".join(lines)


def _atlas(h5_path) -> list[str]:
    """Totals of ``/atlas`` (docs/atlas.md)."""
    with h5py.File(h5_path, "r") as f:
        if "atlas" not in f:
            return []
        g = f["atlas"]
        dims = [str(d) for d in np.atleast_1d(g.attrs["dimensions"])]
        shape = " x ".join(f"{d} {g[d].shape[0]}" for d in dims) or "one case"
        n = {k: int(g[k][()].sum()) for k in ("n_equilibria", "n_stable", "n_spin",
                                               "n_multistart", "n_continuation")}
        outcome = g["tracks/outcome"][()]
        lines = [f"\n## atlas ({shape}; {int(g['multistarted'][()].sum())} multistarts, "
                 f"{int(g.attrs['rounds'])} tracking rounds)",
                 f"equilibria {n['n_equilibria']} (stable {n['n_stable']}, spin {n['n_spin']}; "
                 f"by multistart {n['n_multistart']}, by continuation {n['n_continuation']})",
                 f"tracks: present {int(np.sum(np.isin(outcome, (0, 1, 4))))}, ends at fold "
                 f"{int(np.sum(outcome == 2))}, leaves range {int(np.sum(outcome == 5))}, "
                 f"unresolved {int(np.sum(outcome == 3))}; "
                 f"folds located {g['folds/s'].shape[0]}"]
    return lines


def _cases(h5_path) -> list[str]:
    """One line per case (control vector and swept values), when there is more than one."""
    with h5py.File(h5_path, "r") as f:
        g = f["scan"]
        n = g["case"].shape[0]
        if n == 1:
            return []
        cols = {k: g[k][()] for k in ("da_deg", "de_deg", "dr_deg")}
        cols.update({k[len("sweep_"):]: g[k][()] for k in g if k.startswith("sweep_")})
    out = ["\n## cases", "case " + " ".join(f"{k:>16s}" for k in cols)]
    out += [f"{i:4d} " + " ".join(f"{v[i]:16.6g}" for v in cols.values()) for i in range(n)]
    return out


def _branches(h5_path) -> list[str]:
    """One line per continuation branch: helix sense, speeds and thrusts in the feasible
    window, stability, special points, end reason."""
    import numpy as np

    from eqscan.io.branches import read_branches
    out = ["\n## continuation branches",
           "label  points  helix       V_e feasible (m/s)   T feasible (kN)  unstable  special  end"]
    for label, br in read_branches(h5_path).items():
        c = br["columns"]
        ok = c["feasible"].astype(bool)
        gamma = np.nanmedian(c["gamma_rad"][1:]) if len(c["gamma_rad"]) > 1 else 0.0
        helix = "climbing" if gamma > 0 else "descending"
        if ok.any():
            V = f"{c['V_e_mps'][ok].min():7.1f} … {c['V_e_mps'][ok].max():6.1f}"
            T = f"{c['T_N'][ok].min() / 1e3:6.1f} … {c['T_N'][ok].max() / 1e3:6.1f}"
            nu = f"{c['n_unstable'][ok].min()}–{c['n_unstable'][ok].max()}"
        else:
            V, T, nu = "      none      ", "     none      ", "-"
        kinds = br["special"].get("kind", []) if br["special"] else []
        special = ",".join(k for k in kinds if k not in ("start", "end", "bound")) or "-"
        out.append(f"{label:5s} {len(ok):7d}  {helix:10s} {V:>20s} {T:>17s} {nu:>9s}  "
                   f"{special:7s}  {br['attrs']['end_reason']}")
    return out


def _multistart(h5_path) -> list[str]:
    """Unique equilibria of each multistart: basin, speed, state, stability, branch match."""
    import numpy as np

    from eqscan.io.multistart_file import read_multistart
    from eqscan.plot.all import multistart_groups
    out = []
    with h5py.File(h5_path, "r") as f:
        for parent in multistart_groups(f):
            m = read_multistart(f[parent])
            a, c = m["attrs"], m["clusters"]
            cc = m["crosscheck"]
            branch = cc["equilibria"]["branch"] if cc is not None else [""] * len(c["count"])
            out += [f"\n## multistart {parent if parent != '/' else ''}".rstrip(),
                    f"T = {a['thrust_N'] / 1e3:.2f} kN, u = ({a['da_deg']:g}, {a['de_deg']:g}, "
                    f"{a['dr_deg']:g}) deg, {a['n_starts']} starts: {a['status_counts']}",
                    *_completeness(f, parent),
                    "cluster  basin   V (m/s)  alpha_deg  beta_deg  symmetric  n_unst  branch"]
            for k in range(len(c["count"])):
                out.append(f"{k:7d} {c['count'][k]:6d} {c['V_mps'][k]:9.2f} "
                           f"{np.rad2deg(c['alpha_rad'][k]):10.3f} "
                           f"{np.rad2deg(c['beta_rad'][k]):9.3f} "
                           f"{int(c['symmetric'][k]):10d} {c['n_unstable'][k]:7d}  "
                           f"{branch[k] or '-'}"
                           + ("  (found by deflation)" if c.get("found_by", [0] * (k + 1))[k]
                              else ""))
    return out


def _completeness(f, parent: str) -> list[str]:
    """The completeness report of one multistart (docs/multistart.md), when the file has it."""
    from eqscan.io.completeness_file import read_completeness
    r = read_completeness(f, parent)
    if r is None:
        return []
    added = ", ".join(f"{k[6:]} {v}" for k, v in r.items()
                      if k.startswith("added_") and k != "added_total") or "none"
    return [f"completeness: {r['n_converged']} converged, {r['local_minimum_of_residual']} "
            f"local minima, {r['max_iterations']} max-iter, {r['diverged']} diverged; "
            f"{r['n_clusters']} equilibria (basins {r['basin_min']}..{r['basin_max']}), "
            f"f1 = {r['f1']}, f2 = {r['f2']}; P(next converged start finds a new one) ~ "
            f"{r['good_turing_missing']:.3g} (Good-Turing; 95 % bound "
            f"{r['good_turing_bound_95']:.3g}), missing equilibria ~ {r['chao1_unseen']:.3g} "
            f"(Chao1); basins above {r['basin_fraction_95']:.2%} of the converged starts seen "
            f"with 95 % confidence; added: {added}"]


def _census(h5_path) -> list[str]:
    """The branch census: equilibria by component, zero-gravity reach, edges with folds."""
    from eqscan.io.census_file import read_census
    with h5py.File(h5_path, "r") as f:
        if "census" not in f:
            return []
    c = read_census(h5_path)
    e, a = c["equilibria"], c["attrs"]
    out = [f"\n## branch census at T* = {a['value_star'] / 1e3:.2f} kN: {a['n_equilibria']} "
           f"equilibria, {a['n_components']} component(s), {a['n_branches']} branches",
           "equilibrium  component  zero_gravity  zero_seed"]
    out += [f"{k:11d} {e['component'][k]:10d} {int(e['zero_gravity'][k]):13d} "
            f"{e['zero_seed'][k]:10d}" for k in range(len(e["component"]))]
    edges = c["edges"]
    out += [f"  m{edges['a'][i]} -> m{edges['b'][i]} along {edges['parameter'][i]}: "
            f"{edges['folds'][i] or 'no fold'}" for i in range(len(edges["a"]))]
    return out


def _certify(h5_path) -> list[str]:
    """Per case of the interval certificate: boxes by status, certified equilibria, match."""
    import numpy as np

    from eqscan.io.certify_file import read_certify
    with h5py.File(h5_path, "r") as f:
        if "certify" not in f:
            return []
    c = read_certify(h5_path)
    b, e, cases = c["boxes"], c["equilibria"], c["cases"]
    out = ["\n## interval certificate (docs/certify.md)"]
    for k in range(len(cases["n_unique"])):
        here = b["case"] == k
        counts = ", ".join(f"{name} {int(np.sum(here & (b['status'] == code)))}"
                           for code, name in c["status_meanings"].items())
        out.append(f"case {k}: {counts}; undecided area {cases['undecided_area_deg2'][k]:.4g} deg2; "
                   f"contradictions {cases['contradictions'][k]}; complete {bool(cases['complete'][k])}")
        for i in np.flatnonzero(e["case"] == k):
            out.append(f"  unique p{e['root'][i]}  alpha {e['alpha_deg'][i]:9.4f}  beta "
                       f"{e['beta_deg'][i]:9.4f}  scan row {e['scan_index'][i]}")
    return out
