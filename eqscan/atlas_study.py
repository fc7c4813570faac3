"""``eqscan atlas CONFIG``: the equilibrium atlas of the F-16 over the ``[atlas]`` grid, end to end.

The cases are the configuration with each grid point's values set (as ``--set`` would,
so every value is checked with the key's own range). The stages of
:func:`eqscan.atlas.core.atlas_plan` are checkpointed chunk by chunk (one chunk per case
and stage) beside the output (``<out>.partial/``), so ``resume=True`` continues an
interrupted run with the same result; the output's lock is held throughout and the file
(``/atlas``, :mod:`eqscan.io.atlas_file`) is written atomically at the end.
"""

from __future__ import annotations

import logging
import time
import tomllib
from pathlib import Path

from eqscan._settings import ConfigError, settings_to_dict
from eqscan.atlas.core import atlas_plan, drive
from eqscan.atlas.f16 import F16Case, f16_family
from eqscan.atlas.settings import key_unit
from eqscan.atlas_units import AtlasUnits
from eqscan.config.loader import _toml_value, build_config, config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.io.atlas_file import Dimension, write_atlas
from eqscan.io.checkpoint import ChunkStore, partial_path, run_chunks
from eqscan.io.hdf5 import atomic_h5, write_config
from eqscan.io.lock import OutputError, OutputLock, check_output_target, remove_stale_temporaries
from eqscan.io.provenance import provenance, write_provenance
from eqscan.io.signals import deferred_interrupts, raise_if_signalled
from eqscan.progress import Progress
from eqscan.study import load_aero

log = logging.getLogger(__name__)


def atlas_cases(config: StudyConfig, base_tree: dict | None, origin: str) -> list[F16Case]:
    """One :class:`F16Case` per grid point (C order), each built from the configuration with
    that point's values applied (``base_tree``: the configuration as read; None: ``config``
    itself); one control vector only (the grid sweeps the controls)."""
    if base_tree is None:
        base_tree = tomllib.loads(config_to_toml(config))
    if len(config.controls.vectors()) != 1:
        raise ConfigError(f"{origin}: [controls] gives {len(config.controls.vectors())} control "
                          f"vectors; the atlas sweeps the controls through [[atlas.dimensions]], "
                          f"give one value each")
    s = config.atlas
    cases = []
    for j in range(s.n_cases):
        overrides = [f"{k}={_toml_value(v)}" for k, v in s.case_values(j).items()]
        c = build_config(StudyConfig, base_tree, origin=origin, overrides=overrides,
                         override_label="atlas.dimensions")
        cases.append(F16Case(c.aircraft, c.controls.vectors()[0], c.multistart))
    return cases


def dimensions(config: StudyConfig) -> list[Dimension]:
    """The file's case dimensions (name, values, units, the configuration key)."""
    return [Dimension(d.dim_name, d.grid(), key_unit(d.key), d.key)
            for d in config.atlas.dimensions]


def compute_atlas(config: StudyConfig, base_tree: dict | None, origin: str, *, store: ChunkStore | None
                  = None, resume: bool = False, quiet: bool = False,
                  cases: list[F16Case] | None = None, executor=None) -> dict:
    """The atlas as :func:`eqscan.atlas.core.finish` gives it; each stage's chunks through
    ``store`` (checkpointed) when given, else in memory (``cases``: :func:`atlas_cases`'s,
    when already built); ``executor`` (:mod:`eqscan.io.executor`, with a store): where the
    chunks are computed, as :class:`~eqscan.atlas_units.AtlasUnits`."""
    cases = atlas_cases(config, base_tree, origin) if cases is None else cases
    tables, aero = load_aero(config.aero)
    family = f16_family(aero, cases, config.atlas)
    tables_dir = str(Path(tables.directory).resolve())
    units = lambda stage: AtlasUnits.of(stage, config, base_tree, origin, tables_dir,
                                        tables.sha256)
    return drive_plan(atlas_plan(family, config.atlas.axes(), config.atlas), store, resume,
                      quiet, units=units, executor=executor)


def drive_plan(plan, store: ChunkStore | None, resume: bool = False, quiet: bool = False, *,
               units=None, executor=None) -> dict:
    """Run the stages of an atlas plan (:func:`eqscan.atlas.core.atlas_plan`), each through
    :func:`~eqscan.io.checkpoint.run_chunks` on ``store`` (None: in memory), with progress;
    ``units(stage)`` makes the stage's picklable compute for ``executor`` (default: the
    stage's own compute, here); returns the plan's result."""
    def run_stage(stage):
        prog = Progress(stage.n_chunks, stage.name, quiet=quiet, unit=stage.unit)
        if store is None:
            blocks = []
            for i in range(stage.n_chunks):
                blocks.append(stage.compute(i))
                prog.update()
                raise_if_signalled()
        else:
            compute = stage.compute if units is None else units(stage)
            blocks = run_chunks(stage.name, stage.n_chunks, compute, store, resume, prog,
                                executor=executor)
        prog.close()
        return blocks
    return drive(plan, run_stage)


def run_atlas(config: StudyConfig, out_path: str | Path, *, base_tree: dict | None = None,
              origin: str = "configuration", overwrite: bool = False, resume: bool = False,
              quiet: bool = False, executor=None) -> Path:
    """The atlas of ``config`` into ``out_path`` (module docstring); ``executor``: where
    the chunks are computed (:mod:`eqscan.io.executor`; default: this process)."""
    out_path = Path(out_path)
    check_output_target(out_path, overwrite)
    with OutputLock(out_path, quiet=quiet):
        remove_stale_temporaries(out_path, quiet)
        if out_path.exists() and not overwrite:
            raise FileExistsError(f"{out_path} exists; pass --overwrite to replace it")
        tables, _ = load_aero(config.aero)
        cases = atlas_cases(config, base_tree, origin)     # every case's values, before work
        store = ChunkStore(partial_path(out_path),
                           config=config_to_toml(config) + "atlas" + tables.sha256)
        t0 = time.perf_counter()
        atlas = compute_atlas(config, base_tree, origin, store=store, resume=resume,
                              quiet=quiet, cases=cases, executor=executor)
        log.info("atlas: %d cases (%.1f s)", config.atlas.n_cases, time.perf_counter() - t0)
        raise_if_signalled()
        try:
            with deferred_interrupts() as pending:
                with atomic_h5(out_path, overwrite=overwrite) as f:
                    write_provenance(f, provenance(tables.sha256))
                    write_config(f, config_to_toml(config), settings_to_dict(config))
                    f.attrs["stages"] = "atlas"
                    write_atlas(f, atlas, dimensions(config), settings_to_dict(config.atlas))
                    f.flush()
                    pending.raise_if_any()
        except OSError as exc:
            raise OutputError(f"{out_path}: writing the result failed ({exc}); the finished "
                              f"chunks are kept, free space and rerun with --resume") from None
        store.remove()
    return out_path
