"""Command line: ``eqscan run|scan|continue|certify|multistart|census|atlas|merge|plot|info|report|
export|config|bench``
(see README.md).

Errors in the input (configuration, tables, existing outputs) end the program with exit
status 2 and one line that names the file, key or value; nothing computed is lost (chunks
are checkpointed, results written atomically).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

from eqscan._settings import ConfigError
from eqscan.config.loader import _toml_value, apply_overrides, build_config, parse_sweep
from eqscan.config.schema import StudyConfig
from eqscan.io.checkpoint import CheckpointError
from eqscan.io.hdf5 import SchemaError
from eqscan.io.lock import OutputError, OutputLock, check_output_target
from eqscan.io.result_check import ResultFileError, check_result_file, reading
from eqscan.io.signals import Terminated, clear_signals, raise_terminated
from eqscan.limits import GIB, Limits, ResourceError
from eqscan.model.tables import TableError, read_text_limited
from eqscan.solve.batched import env_threads


def _load(args) -> tuple[StudyConfig, dict, str]:
    path = Path(args.config)
    try:
        tree = tomllib.loads(read_text_limited(path, "configuration file"))
    except TableError as exc:
        raise ConfigError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    overrides = list(args.set or [])
    if args.aerodata:
        overrides.append(f"aero.data_dir={_toml_value(args.aerodata)}")
    config = build_config(StudyConfig, tree, origin=str(path), overrides=overrides)
    env_threads()                  # a bad $EQSCAN_SOLVE_THREADS fails here, not mid-run
    return config, apply_overrides(tree, overrides), str(path)


def _default_out(config_path: str) -> Path:
    return Path("out") / (Path(config_path).stem + ".h5")


def _cmd_run(args, stages=None) -> int:
    import time

    from eqscan.timings import Timings, process_age_s
    age = process_age_s()
    timings = Timings(origin=time.perf_counter() - age)     # start_s from the process start
    with timings.phase("imports + configuration") as p:
        p.wall_s, p.start_s = age, 0.0  # the interpreter's start and `import eqscan.cli`
        from eqscan.study import run_study
        config, tree, origin = _load(args)
    if stages == ("scan", "continuation"):     # eqscan continue: scan only for scan seeds
        from eqscan.continuation_runs import needs_scan
        stages = stages if needs_scan(config.continuation) else ("continuation",)
    sweeps = [parse_sweep(s, StudyConfig) for s in (args.sweep or [])]
    out = Path(args.output) if args.output else _default_out(args.config)
    if args.dry_run:
        return _dry_run(config, tree, origin, sweeps, stages)
    limits = Limits(max_memory_bytes=args.max_memory_gib and args.max_memory_gib * GIB,
                    max_disk_bytes=args.max_disk_gib and args.max_disk_gib * GIB)
    if args.shard:
        return _cmd_share(args, config, out, stages, sweeps, tree, origin)
    check_output_target(out, args.overwrite)      # before the log file is opened beside it
    _start_logging(args, out)
    if not getattr(args, "no_figures", False):
        from eqscan.plot.parallel import start_workers
        start_workers()             # the figure workers' imports overlap the stages
    from eqscan.study import default_execution
    execution = default_execution(config)
    executor = _executor(args) or execution.executor
    execution.executor = executor
    try:
        path = run_study(config, out, limits=limits, stages=stages, sweeps=sweeps,
                         base_tree=tree, origin=origin,
                         overwrite=args.overwrite, resume=args.resume, quiet=args.quiet,
                         seeds=getattr(args, "seeds", None),
                         branches_file=getattr(args, "branches", None), execution=execution,
                         timings=timings)
    finally:
        getattr(executor, "shutdown", lambda: None)()
    return _finish(args, path, timings)


def _executor(args):
    """The Ray executor of ``--executor ray`` (None: the local default)."""
    if args.executor != "ray":
        return None
    from eqscan.io.executor import RayExecutor
    return RayExecutor(args.address, num_cpus=args.task_cpus, num_gpus=args.task_gpus,
                       max_retries=args.max_retries)


def _cmd_share(args, config, out, stages, sweeps, tree, origin) -> int:
    """``--shard I/N``: this share of the units into its store; ``eqscan merge`` finishes."""
    from eqscan.io.executor import Share
    from eqscan.shards import run_share
    try:
        share = Share.parse(args.shard)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    executor = _executor(args)
    try:
        path = run_share(config, out, share, stages=stages, sweeps=sweeps, base_tree=tree,
                         origin=origin, resume=args.resume, quiet=args.quiet, executor=executor)
    finally:
        getattr(executor, "shutdown", lambda: None)()
    if not args.quiet:
        print(f"wrote share {share.name} to {path}; assemble with eqscan merge", file=sys.stderr)
    return 0


def _cmd_merge(args) -> int:
    """``eqscan merge SHARE... -o OUT``: the shares' chunks into the finished study."""
    from eqscan.shards import merge_shares
    from eqscan.timings import Timings
    path = merge_shares(args.shares, args.output, overwrite=args.overwrite, quiet=args.quiet)
    return _finish(args, path, Timings())


def _finish(args, path: Path, timings) -> int:
    """After a study: say so, draw its figures, print its summary (and, with ``--timings``,
    the time of every phase). The summary is read from the file in a thread of this
    process while the figure workers draw (it took 0.5-0.9 s after them)."""
    if not args.quiet:
        print(f"wrote {path}", file=sys.stderr)
        from eqscan.background import Background
        from eqscan.info import summary
        text = Background(lambda stop: summary(path), "eqscan-summary")
    if not getattr(args, "no_figures", False):
        _figures(path, args, timings)
    if not args.quiet:
        print(text.result())
    if getattr(args, "timings", False):
        print(timings.table(), file=sys.stderr)
    return 0


def _figures(path: Path, args, timings) -> None:
    """Every figure of the written file, then its ``/timings`` with the figures' row."""
    from eqscan.io.timings_file import replace_timings
    from eqscan.timings import COLUMNS
    with timings.phase("figures"):
        from eqscan.plot.all import plot_all
        for png in plot_all(path, args.figures or None, workers=None):
            if not args.quiet:
                print(f"wrote {png}", file=sys.stderr)
    replace_timings(path, timings.columns(), COLUMNS)


def _cmd_bifurcation(args) -> int:
    """``eqscan bifurcation CONFIG``: the ``[bifurcation]`` study, one file, its figures."""
    from eqscan.bifurcation_study import plot_bifurcation, run_bifurcation
    config, _, _ = _load(args)
    out = Path(args.output) if args.output else _default_out(args.config)
    check_output_target(out, args.overwrite)
    with OutputLock(out):
        res = run_bifurcation(config, out, overwrite=args.overwrite)
    say = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    say(f"wrote {out}: {len(res.diagrams)} diagram(s), {len(res.curves)} curve(s)")
    if not args.no_figures:
        for png in plot_bifurcation(out, args.figures or out.with_name(out.stem + "_figures")):
            say(f"wrote {png}")
    return 0


def _cmd_census(args) -> int:
    """``eqscan census CONFIG``: the branch census at one control setting, one file, its graph."""
    from eqscan.census_study import run_census
    config, _, _ = _load(args)
    out = Path(args.output) if args.output else _default_out(args.config)
    check_output_target(out, args.overwrite)
    with OutputLock(out):
        c = run_census(config, out, overwrite=args.overwrite, multistart_file=args.multistart,
                       seeds_file=args.seeds, quiet=args.quiet)
    print(f"wrote {out}: {len(c.x)} equilibria, {len(c.branches)} branches, "
          f"{c.n_components} component(s), {int(c.zero_gravity.sum())} reach zero gravity",
          file=sys.stderr)
    if not args.no_figures:
        from eqscan.plot.census import plot_census
        png = plot_census(out, Path(args.figures or out.with_name(out.stem + "_figures"))
                          / "census_graph.png")
        print(f"wrote {png}", file=sys.stderr)
    return 0


def _job_parser(sub, name: str, help_text: str, func):
    """A command that computes one result file (and its figures) from a configuration, with
    the options every such command shares (bifurcation, census, atlas)."""
    p = sub.add_parser(name, help=help_text)
    p.add_argument("config")
    p.add_argument("-o", "--output", help="result file (default out/<config>.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--aerodata", help="table directory")
    p.add_argument("--figures", help="figure folder (default <output>_figures)")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress")
    p.set_defaults(func=func)
    return p


def _add_job_commands(sub) -> None:
    _job_parser(sub, "bifurcation", "one- and two-parameter bifurcation diagrams of the "
                                    "[bifurcation] starts in the controls", _cmd_bifurcation)
    p = _job_parser(sub, "census", "branch census at one control setting: every multistart "
                                   "equilibrium continued in thrust and C_W, connectivity",
                    _cmd_census)
    p.add_argument("--multistart", metavar="FILE.h5",
                   help="take the equilibria from this multistart file instead of running one")
    p.add_argument("--seeds", metavar="SCAN.h5",
                   help="compare the zero-gravity ends with this scan's equilibria")
    p = _job_parser(sub, "atlas", "every equilibrium over the [atlas] grid of controls, "
                                  "thrust and aircraft parameters (docs/atlas.md)", _cmd_atlas)
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its last finished case")
    _add_execution_options(p)


def _cmd_atlas(args) -> int:
    """``eqscan atlas CONFIG``: every equilibrium over the ``[atlas]`` grid, one file, figures."""
    from eqscan.atlas_study import run_atlas
    if args.shard:
        raise ConfigError(f"eqscan atlas --shard {args.shard}: each tracking round reads the "
                          f"results of the one before, so the atlas has no static shares; "
                          f"use --executor ray (docs/atlas.md)")
    config, tree, origin = _load(args)
    out = Path(args.output) if args.output else _default_out(args.config)
    check_output_target(out, args.overwrite)
    executor = _executor(args)
    try:
        path = run_atlas(config, out, base_tree=tree, origin=origin, overwrite=args.overwrite,
                         resume=args.resume, quiet=args.quiet, executor=executor)
    finally:
        getattr(executor, "shutdown", lambda: None)()
    if not args.quiet:
        print(f"wrote {path}", file=sys.stderr)
    if not args.no_figures:
        from eqscan.plot.atlas import plot_atlas
        for png in plot_atlas(path, args.figures or path.with_name(path.stem + "_figures")):
            if not args.quiet:
                print(f"wrote {png}", file=sys.stderr)
    return 0


def _cmd_bench(args) -> int:
    from eqscan.bench.__main__ import main as bench_main
    return bench_main(args.rest)


def _cmd_plot(args) -> int:
    from eqscan.plot.all import plot_all
    check_result_file(args.file, "results")
    with reading(args.file):
        pngs = plot_all(args.file, args.output, workers=None)
    if not pngs:
        raise ResultFileError(f"{args.file}: holds no scan fields, branches or multistart "
                              f"to draw")
    for png in pngs:
        print(png)
    return 0


def _cmd_info(args) -> int:
    from eqscan.info import summary
    check_result_file(args.file, "results")
    with reading(args.file):
        text = summary(args.file)
    print(text)
    return 0


def _study_parser(sub, name: str, help_text: str):
    p = sub.add_parser(name, help=help_text)
    p.add_argument("config", help="TOML configuration (e.g. configs/paper.toml)")
    p.add_argument("-o", "--output", help="result file (default out/<config name>.h5)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a configuration key (repeatable), e.g. aircraft.x_cg=0.3")
    p.add_argument("--sweep", action="append", metavar="KEY=START:STOP:COUNT",
                   help="sweep a numeric key; several sweeps form a grid (first outermost)")
    p.add_argument("--aerodata", metavar="DIR", help="directory of the TP-1538 tables")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result file")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its last finished chunk")
    p.add_argument("--figures", metavar="DIR", help="figure folder (default <output>_figures)")
    p.add_argument("--no-figures", action="store_true", help="do not draw figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    p.add_argument("--timings", action="store_true",
                   help="print the time of every phase (always stored in /timings)")
    p.add_argument("--max-memory-gib", type=float, metavar="GIB",
                   help="refuse a study estimated to need more memory (default: half the RAM)")
    p.add_argument("--max-disk-gib", type=float, metavar="GIB",
                   help="refuse a study estimated to need more disk (default: the free space)")
    _add_run_conveniences(p)
    _add_execution_options(p)
    return p


def _add_execution_options(p) -> None:
    """Where the checkpoint units run: here, a Ray cluster, or one static share."""
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: this process and its devices ([execution] devices); ray: "
                        "each unit a Ray task (pip install \"eqscan[ray]\")")
    p.add_argument("--address", metavar="ADDR",
                   help="Ray cluster to join (host:port, or auto); default: start one here")
    p.add_argument("--task-cpus", type=float, default=1.0, metavar="N",
                   help="CPUs each Ray task declares (default 1)")
    p.add_argument("--task-gpus", type=float, default=0.0, metavar="N",
                   help="GPUs each Ray task declares (default 0; 1 on a GPU cluster)")
    p.add_argument("--max-retries", type=int, default=3, metavar="N",
                   help="times a Ray task is retried when its worker dies (default 3)")
    p.add_argument("--shard", metavar="I/N",
                   help="compute only share I of N (0 <= I < N) of the units into "
                        "OUT.shard-I-of-N; assemble the N shares with eqscan merge")


def _add_run_conveniences(p) -> None:
    """--dry-run and the logging options of the study commands."""
    p.add_argument("--dry-run", action="store_true",
                   help="print the resolved config, the cases, blocks, starts and a time "
                        "estimate, then stop")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="log more (-v: INFO, -vv: DEBUG) to stderr")
    p.add_argument("--log-level", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="log level for stderr (overrides -v); the log file beside the "
                        "result (OUT.log) always gets INFO")


def _start_logging(args, out: Path) -> None:
    from eqscan.logs import setup_logging
    level = args.log_level or ("DEBUG" if args.verbose > 1 else "INFO" if args.verbose else
                               "WARNING")
    setup_logging(level, out.with_suffix(out.suffix + ".log"))


def _dry_run(config, tree, origin, sweeps, stages) -> int:
    from eqscan.dryrun import describe, plan
    from eqscan.study import expand_sweeps
    cases = expand_sweeps(config, sweeps, tree, origin)
    stages = tuple(config.stages if stages is None else stages)
    print(describe(config, plan([c.config for c in cases], stages)))
    return 0


def _cmd_info_json(args) -> int:
    import json

    from eqscan.export import info_dict
    print(json.dumps(info_dict(args.file), indent=1, ensure_ascii=False, default=str))
    return 0


def _cmd_export(args) -> int:
    from eqscan.export import export_csv
    for path in export_csv(args.file, args.csv):
        print(path)
    return 0


def _cmd_report(args) -> int:
    from eqscan.report import write_report
    out = Path(args.output) if args.output else Path(args.file).with_suffix(".html")
    print(write_report(args.file, out))
    return 0


def _cmd_config(args) -> int:
    from eqscan.config.describe import schema_json, schema_markdown
    from eqscan.config.loader import config_to_toml
    if args.action == "schema":
        print(schema_markdown() if args.markdown else schema_json(), end="")
        return 0
    if args.config is None:
        print(config_to_toml(StudyConfig()), end="")
        return 0
    args.aerodata = None
    print(config_to_toml(_load(args)[0]), end="")
    return 0


def _add_share_commands(sub) -> None:
    """report, export and config: results and settings in forms people can share."""
    p = sub.add_parser("report", help="one self-contained HTML page of a result file")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="HTML file (default FILE.html)")
    p.set_defaults(func=_cmd_report)
    p = sub.add_parser("export", help="tables of a result file as CSV (units in the header)")
    p.add_argument("file")
    p.add_argument("--csv", metavar="DIR", required=True, help="folder for the CSV files")
    p.set_defaults(func=_cmd_export)
    p = sub.add_parser("config", help="the resolved configuration, or every key's schema")
    p.add_argument("action", choices=("show", "schema"))
    p.add_argument("config", nargs="?", help="TOML configuration (show; default: defaults)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override (show)")
    p.add_argument("--markdown", action="store_true", help="schema as Markdown (docs/config.md)")
    p.set_defaults(func=_cmd_config)


def _version() -> str:
    from eqscan.io.provenance import _version as module_version
    return f"eqscan {module_version('eqscan')}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eqscan", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)
    _study_parser(sub, "run", "the whole study: the configured stages, one file, figures"
                  ).set_defaults(func=_cmd_run)
    _study_parser(sub, "scan", "the zero-gravity alpha-beta scan only"
                  ).set_defaults(func=lambda a: _cmd_run(a, stages=("scan",)))
    p = _study_parser(sub, "continue", "continuation of the equilibria in C_W or any parameter "
                                       "([continuation], [[continuation.runs]])")
    p.add_argument("--seeds", metavar="SCAN.h5",
                   help="take the seeds from this scan file instead of scanning first")
    p.set_defaults(func=lambda a: _cmd_run(
        a, stages=("continuation",) if a.seeds else ("scan", "continuation")))
    p = _study_parser(sub, "certify", "interval proof: every zero-gravity equilibrium in "
                                      "the domain, each unique ([certify], docs/certify.md)")
    p.add_argument("--seeds", metavar="SCAN.h5",
                   help="match with the equilibria of this scan file instead of scanning first")
    p.set_defaults(func=lambda a: _cmd_run(
        a, stages=("certify",) if a.seeds else ("scan", "certify")))
    p = _study_parser(sub, "multistart", "the 6-D multistart of the complete model")
    p.add_argument("--branches", metavar="FILE.h5",
                   help="cross-check against the continuation branches of this file")
    p.set_defaults(func=lambda a: _cmd_run(a, stages=("multistart",)))
    _add_job_commands(sub)
    p = sub.add_parser("bench", help="benchmark harness (= python -m eqscan.bench)")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of the harness, e.g. --quick")
    p.set_defaults(func=_cmd_bench)
    p = sub.add_parser("plot", help="draw every figure from a result file")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="figure folder (default <file>_figures)")
    p.set_defaults(func=_cmd_plot)
    p = sub.add_parser("info", help="summary of a result file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="everything as JSON (attributes, tables)")
    p.set_defaults(func=lambda a: _cmd_info_json(a) if a.json else _cmd_info(a))
    _add_share_commands(sub)
    p = sub.add_parser("merge", help="assemble the --shard stores of one run into its file")
    p.add_argument("shares", nargs="+", metavar="SHARD", help="OUT.shard-I-of-N directories")
    p.add_argument("-o", "--output", required=True, help="result file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result file")
    p.add_argument("--figures", metavar="DIR", help="figure folder (default <output>_figures)")
    p.add_argument("--no-figures", action="store_true", help="do not draw figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    p.set_defaults(func=_cmd_merge)
    return parser


def enable_compilation_cache() -> None:
    """Persist XLA compilations across runs (a second run skips most of the ~40 s of
    compiling): ``$EQSCAN_JAX_CACHE`` (empty or "off" disables), else ~/.cache/eqscan/jax.
    Compilations shorter than ``$EQSCAN_JAX_CACHE_MIN_COMPILE_S`` (default 0: every one)
    are not stored. JAX's own default, 1 s, left the scan's, the fits' and the small eager
    kernels to be compiled again by every run: a warm paper study took 18.5-19.4 s with
    it against 17.6-18.1 s (three alternating pairs; the cache grows from 4.7 to 5.1 MB)."""
    import os

    import jax
    path = os.environ.get("EQSCAN_JAX_CACHE", str(Path.home() / ".cache" / "eqscan" / "jax"))
    if path and path.lower() != "off":
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs",
                          float(os.environ.get("EQSCAN_JAX_CACHE_MIN_COMPILE_S", "0")))


# OSError last: any file-system failure not met by a check (it names the file), never a
# traceback
_INPUT_ERRORS = (ConfigError, TableError, CheckpointError, FileExistsError, FileNotFoundError,
                 OutputError, ResourceError, ResultFileError, SchemaError, OSError)


def main(argv: list[str] | None = None) -> int:
    """Exit 0 on success; 2 with one ``eqscan: error:`` line for bad input, an unusable
    output or a failed write; 130 on SIGINT, 143 on SIGTERM (finished chunks kept)."""
    args = build_parser().parse_args(argv)
    enable_compilation_cache()
    import signal
    clear_signals()
    try:
        previous = {s: signal.signal(s, raise_terminated) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:          # not the main thread: leave the handlers alone
        previous = {}
    try:
        return args.func(args)
    except _INPUT_ERRORS as exc:
        print(f"eqscan: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"eqscan: {what}; finished chunks are kept, rerun with --resume",
              file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        from eqscan.logs import close_logging
        close_logging()
        for s, handler in previous.items():
            signal.signal(s, handler)


def entry() -> None:
    """The ``eqscan`` console script and ``python -m eqscan.cli``: :func:`main`, then out of
    the process without tearing the interpreter down. Destroying XLA's runtime and the
    loaded kernels took 0.5-0.6 s after a study (measured), for nothing: when ``main``
    returns every result is written and closed, the figure workers have stopped and the log
    is closed; stdout and stderr are flushed here. And a run stopped by SIGTERM or Ctrl-C
    may leave a daemon thread inside XLA (a kernel compiled ahead for the refinement):
    finalising the interpreter then unwinds that thread through C++ and aborts the process
    (seen once in CI: "FATAL: exception not rethrown", exit -6 instead of 143)."""
    import os
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    entry()
