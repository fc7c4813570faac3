"""The continuations of a study beyond the paper's C_W branches (``[continuation]`` when it is
not the paper's stage, and every ``[[continuation.runs]]`` table).

Each run continues ``parameter`` from its starts (``start`` = scan, multistart, branch or
state, see :class:`~eqscan.continuation.equilibrium.EquilibriumContinuationSettings`) and
yields one branch per start, labelled ``<name or parameter>@<start label>`` (e.g.
``de_deg@A'``, ``x_cg@A[12]``, ``thrust_N@m3``). Starts that need nothing of this run
(files, user states) are resolved and checked by :func:`preflight` before any long work;
scan seeds whose C_W branch never reaches the chosen V_e or thrust are skipped with a
message.
"""

from __future__ import annotations

import sys

import numpy as np

from eqscan._settings import ConfigError
from eqscan.continuation.equilibrium import (EquilibriumBranch, EquilibriumContinuationSettings,
                                             EquilibriumStart, checked_formulation, continue_from)
from eqscan.continuation.f16_starts import (start_from_branch, start_from_state,
                                            start_from_zero_gravity)
from eqscan.io.starts import checked_index, cluster_starts, starts_from_file

Run = tuple[str, EquilibriumContinuationSettings]


def parameter_runs(settings: EquilibriumContinuationSettings) -> list[Run]:
    """``[(config key, settings)]``: ``[continuation]`` unless it is the paper's C_W stage
    from the scan, then each ``[[continuation.runs]]``."""
    runs = [] if settings.is_paper_stage else [("continuation", settings)]
    return runs + [(f"continuation.runs[{k}]", r) for k, r in enumerate(settings.runs)]


def needs_scan(settings: EquilibriumContinuationSettings) -> bool:
    """Whether the continuation stage starts from zero-gravity seeds of a scan."""
    return settings.is_paper_stage or any(needs_this_run(r, "scan")
                                          for _, r in parameter_runs(settings))


def needs_this_run(run: EquilibriumContinuationSettings, what: str) -> bool:
    return run.start == what and not run.start_file


def _known_value(run: EquilibriumContinuationSettings, aircraft, u_deg) -> float | None:
    """The start value of the parameter when the configuration alone fixes it."""
    name = run.parameter
    if run.start == "scan" and name in ("da_deg", "de_deg", "dr_deg"):
        return float(u_deg[("da_deg", "de_deg", "dr_deg").index(name)])
    if run.start in ("scan", "state") and name == "V_e_mps" and run.start_V_e_mps > 0:
        return run.start_V_e_mps
    if run.start == "scan" and name == "thrust_N" and not run.start_V_e_mps > 0:
        return run.start_thrust_frac * aircraft.T_max_N
    if name in ("C_W", "V_e_mps", "thrust_N", "da_deg", "de_deg", "dr_deg"):
        return None
    return aircraft.rho_kgm3 if name == "density_kgm3" else float(getattr(aircraft, name))


def preflight(runs: list[Run], problem, u_deg) -> dict[str, list[EquilibriumStart]]:
    """Starts from files and user states, resolved and checked (residual, parameter range),
    and the start values the configuration fixes, checked against the range: every error
    before the long stages. Returns ``{config key: starts}`` of the resolved runs."""
    out = {}
    for key, run in runs:
        value = _known_value(run, problem.aircraft, u_deg)
        lo, hi = run.range(problem.aircraft)
        if value is not None and not lo <= value <= hi:
            raise ConfigError(f"{key}: the start's {run.parameter} = {value!r} lies outside "
                              f"param_min/param_max = [{lo!r}, {hi!r}]")
        if run.start_file:
            starts = starts_from_file(run, key, problem.aircraft, u_deg)
        elif run.start == "state":
            starts = [start_from_state(problem.aircraft, run.start_state, run.start_V_e_mps,
                                       u_deg, description=f"{key}.start_state at V_e = "
                                                          f"{run.start_V_e_mps:g} m/s")]
        else:
            continue
        for st in starts:
            checked_formulation(problem, st, run, f"{key}: {st.description}")
        out[key] = starts
    return out


def _scan_starts(key, run, seeds, problem_for, say) -> list[EquilibriumStart]:
    """Zero-gravity seeds (both attitudes) brought to the complete model (module docstring).

    ``seeds``: [(label, y7, controls (3,), config, seed index)].
    """
    out = []
    for label, y, u, config, i in seeds:
        for flip in (False, True):
            name = str(label) + ("'" if flip else "")
            if run.start_label and run.start_label != name:
                continue
            start, why = start_from_zero_gravity(problem_for(config), y, u, run, flip=flip,
                                                 label=name, seed_index=i)
            if start is None:
                say(f"{key}: seed {name} skipped: {why}")
            else:
                out.append(start)
    if not out:
        raise ConfigError(f"{key}: no scan seed reaches the start (start_V_e_mps = "
                          f"{run.start_V_e_mps!r}, start_thrust_frac = {run.start_thrust_frac!r}"
                          f", start_label = {run.start_label!r})")
    return out


def _own_starts(key, run, branches, multistart, aircraft) -> list[EquilibriumStart]:
    """Starts from this run's branches or multistart."""
    if run.start == "branch":
        mine = {b.label: b for b in branches}
        if run.start_label not in mine:
            raise ConfigError(f"{key}.start_label = {run.start_label!r}: no branch of this run "
                              f"has that label (labels: {', '.join(mine) or 'none'})")
        b = mine[run.start_label]
        i = checked_index(run.start_point, len(b), f"{key}.start_point", f"branch {b.label!r}")
        return [start_from_branch(b, i, f"point {i} of branch {b.label} (this run)",
                                  f"{b.label}[{i}]")]
    if not multistart:
        raise ConfigError(f"{key}.start = 'multistart': this run has no multistart stage; add "
                          f"it to stages or give start_file")
    _, result, _ = multistart[0]
    return cluster_starts(aircraft, result["clusters"]["x"], result["reference_speed_mps"],
                          result["controls_deg"], run.start_cluster, key, "this run")


def run_continuations(runs: list[Run], preflighted: dict, *, seeds, problem_for, base_config,
                      branches: list, multistart, quiet: bool) -> list[EquilibriumBranch]:
    """Every run of ``runs``, from its starts; labels made unique over ``branches`` too."""
    say = (lambda msg: None) if quiet else (lambda msg: print(f"eqscan: {msg}", file=sys.stderr))
    taken = {b.label for b in branches}
    out: list[EquilibriumBranch] = []
    for key, run in runs:
        problem = problem_for(base_config)
        if key in preflighted:
            starts = preflighted[key]
        elif run.start == "scan":
            starts = _scan_starts(key, run, seeds, problem_for, say)
        else:
            starts = _own_starts(key, run, [*branches, *out], multistart, problem.aircraft)
        for st in starts:
            label = _unique(f"{run.name or run.parameter}@{st.label or 'start'}", taken)
            pb = problem if run.start != "scan" else problem_for(_config_of(st, seeds, base_config))
            b = continue_from(pb, st, run, label=label)
            say(f"{key}: {label}: {len(b)} points, {run.parameter} "
                f"{np.nanmin(b.parameter_value):.6g} … {np.nanmax(b.parameter_value):.6g}; "
                f"{b.end_reason}")
            out.append(b)
    return out


def _config_of(start: EquilibriumStart, seeds, base_config):
    for _, _, _, config, i in seeds:
        if i == start.seed_index:
            return config
    return base_config


def _unique(label: str, taken: set) -> str:
    out, k = label.replace("/", "_"), 2
    while out in taken:
        out, k = f"{label}#{k}", k + 1
    taken.add(out)
    return out
