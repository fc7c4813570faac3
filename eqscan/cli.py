"""Command line: ``eqscan run|scan|continue|multistart|certify|plot|info|bench`` (see README.md).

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
from eqscan.config.loader import apply_overrides, build_config, parse_sweep
from eqscan.config.schema import StudyConfig
from eqscan.io.checkpoint import CheckpointError
from eqscan.model.tables import TableError


def _load(args) -> tuple[StudyConfig, dict, str]:
    path = Path(args.config)
    if not path.is_file():
        raise ConfigError(f"{path}: configuration file not found")
    try:
        tree = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    overrides = list(args.set or [])
    if args.aerodata:
        overrides.append(f'aero.data_dir="{args.aerodata}"')
    config = build_config(StudyConfig, tree, origin=str(path), overrides=overrides)
    return config, apply_overrides(tree, overrides), str(path)


def _default_out(config_path: str) -> Path:
    return Path("out") / (Path(config_path).stem + ".h5")


def _cmd_run(args, stages=None) -> int:
    from eqscan.study import run_study
    config, tree, origin = _load(args)
    sweeps = [parse_sweep(s, StudyConfig) for s in (args.sweep or [])]
    out = Path(args.output) if args.output else _default_out(args.config)
    path = run_study(config, out, stages=stages, sweeps=sweeps, base_tree=tree, origin=origin,
                     overwrite=args.overwrite, resume=args.resume, quiet=args.quiet,
                     seeds=getattr(args, "seeds", None),
                     branches_file=getattr(args, "branches", None))
    if not args.quiet:
        print(f"wrote {path}", file=sys.stderr)
    if not getattr(args, "no_figures", False):
        from eqscan.plot.all import plot_all
        for png in plot_all(path, args.figures or None):
            if not args.quiet:
                print(f"wrote {png}", file=sys.stderr)
    if not args.quiet:
        from eqscan.info import summary
        print(summary(path))
    return 0


def _cmd_bench(args) -> int:
    root = Path(__file__).resolve().parents[1]
    if not (root / "benchmarks" / "__main__.py").is_file():
        raise FileNotFoundError(f"{root / 'benchmarks'}: the benchmark harness lives in the "
                                f"source checkout; run eqscan bench from an editable install")
    sys.path.insert(0, str(root))
    from benchmarks.__main__ import main as bench_main
    return bench_main(args.rest)


def _cmd_plot(args) -> int:
    from eqscan.plot.all import plot_all
    for png in plot_all(args.file, args.output):
        print(png)
    return 0


def _cmd_info(args) -> int:
    from eqscan.info import summary
    print(summary(args.file))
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
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eqscan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _study_parser(sub, "run", "the whole study: the configured stages, one file, figures"
                  ).set_defaults(func=_cmd_run)
    _study_parser(sub, "scan", "the zero-gravity alpha-beta scan only"
                  ).set_defaults(func=lambda a: _cmd_run(a, stages=("scan",)))
    p = _study_parser(sub, "continue", "continuation in C_W from the zero-gravity equilibria")
    p.add_argument("--seeds", metavar="SCAN.h5",
                   help="take the seeds from this scan file instead of scanning first")
    p.set_defaults(func=lambda a: _cmd_run(
        a, stages=("continuation",) if a.seeds else ("scan", "continuation")))
    p = _study_parser(sub, "multistart", "the 6-D multistart of the complete model")
    p.add_argument("--branches", metavar="FILE.h5",
                   help="cross-check against the continuation branches of this file")
    p.set_defaults(func=lambda a: _cmd_run(a, stages=("multistart",)))
    p = _study_parser(sub, "certify", "interval certificate of the zero-gravity equilibria "
                      "(scan, then branch and prune; docs/certify.md)")
    p.add_argument("--seeds", metavar="SCAN.h5",
                   help="match against the equilibria of this scan file instead of scanning")
    p.set_defaults(func=lambda a: _cmd_run(
        a, stages=("certify",) if a.seeds else ("scan", "certify")))
    p = sub.add_parser("bench", help="benchmark harness (python -m benchmarks); needs a checkout")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of the harness, e.g. --quick")
    p.set_defaults(func=_cmd_bench)
    p = sub.add_parser("plot", help="draw every figure from a result file")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="figure folder (default <file>_figures)")
    p.set_defaults(func=_cmd_plot)
    p = sub.add_parser("info", help="summary of a result file")
    p.add_argument("file")
    p.set_defaults(func=_cmd_info)
    return parser


def enable_compilation_cache() -> None:
    """Persist XLA compilations across runs (a second run skips most of the ~40 s of
    compiling): ``$EQSCAN_JAX_CACHE`` (empty or "off" disables), else ~/.cache/eqscan/jax."""
    import os

    import jax
    path = os.environ.get("EQSCAN_JAX_CACHE", str(Path.home() / ".cache" / "eqscan" / "jax"))
    if path and path.lower() != "off":
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    enable_compilation_cache()
    try:
        return args.func(args)
    except (ConfigError, TableError, CheckpointError, FileExistsError, FileNotFoundError) as exc:
        print(f"eqscan: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("eqscan: interrupted; finished chunks are kept, rerun with --resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
