"""Static shares of a study's checkpoint units (``--shard I/N``) and their merge.

A share run computes the units numbered ≡ I (mod N) (:class:`~eqscan.io.executor.Share`:
scan α-blocks and multistart chunks, numbered over the run in the order the stages
enumerate them) into its own checkpoint store ``OUT.shard-I-of-N/`` beside the output,
with ``share.json``: its share, the resolved configuration, sweeps and stages, and the
units it owns. Nothing else runs (no refinement, continuation or file); the N runs need
no cluster manager, e.g. one Slurm array task each.

:func:`merge_shares` (``eqscan merge``) checks that the stores given are shares
0 … N−1 of one run, each once and each complete (every owned unit present and
verified), copies their chunks into the output's checkpoint (``OUT.partial/``) and
finishes the study there with ``resume``: refinement, continuation, cross-check and the
file, which is then the single-process file (the chunks are the same bytes).
"""

from __future__ import annotations

import json
import tomllib
from collections import defaultdict
from pathlib import Path

from eqscan.config.loader import build_config, config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.io.checkpoint import partial_path
from eqscan.io.executor import Execution, Share
from eqscan.io.lock import OutputError, OutputLock, check_output_target
from eqscan.study import (_aero_for, default_execution, expand_sweeps, run_multistart_stage,
                          run_scan_stage, run_study, study_store)

MANIFEST = "share.json"


class ShareError(OutputError):
    """The shares given to ``eqscan merge`` are not the complete shares of one run."""


def share_path(out_path: str | Path, share: Share) -> Path:
    """The store of ``share`` for the result file ``out_path``: ``OUT.shard-I-of-N``."""
    out = Path(out_path)
    return out.with_name(f"{out.name}.shard-{share.index}-of-{share.count}")


def run_share(config: StudyConfig, out_path: str | Path, share: Share, *,
              stages: tuple[str, ...] | None = None, sweeps=(), base_tree: dict | None = None,
              origin: str = "configuration", resume: bool = False, quiet: bool = False,
              executor=None) -> Path:
    """Compute ``share`` of the units of the study (module docstring); return its store."""
    store_dir = share_path(out_path, share)
    stages = tuple(config.stages if stages is None else stages)
    with OutputLock(store_dir, quiet=quiet):
        cases = expand_sweeps(config, list(sweeps), base_tree or {}, origin)
        aero_cache: dict = {}
        hashes = sorted({_aero_for(c.config, aero_cache)[0].sha256 for c in cases})
        store = study_store(store_dir, config, sweeps, hashes)
        execution = Execution(executor or default_execution(config).executor, share)
        if "scan" in stages:
            run_scan_stage(cases, store, resume, quiet, aero_cache, execution=execution)
        if "multistart" in stages:
            run_multistart_stage(cases, None, store, resume, quiet, aero_cache,
                                 execution=execution)
        manifest = {"share": share.index, "count": share.count, "config_hash": store.config_hash,
                    "config": config_to_toml(config), "stages": list(stages),
                    "sweeps": [[k, list(v)] for k, v in sweeps], "units": execution.units}
        tmp = store_dir / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        tmp.replace(store_dir / MANIFEST)
    return store_dir


def _read_manifest(path: Path) -> dict:
    try:
        return json.loads((path / MANIFEST).read_text())
    except (OSError, ValueError):
        raise ShareError(f"{path}: not a finished share store (no readable {MANIFEST}); "
                         f"run it with --shard I/N") from None


def _check_set(paths: list[Path], manifests: list[dict]) -> int:
    """N, after checking that ``paths`` are shares 0…N−1 of one run, each once."""
    runs = {(m["config_hash"], m["count"]) for m in manifests}
    if len(runs) > 1:
        raise ShareError("the shares come from different runs (configuration or N differ): "
                         + ", ".join(f"{p} ({m['share']}/{m['count']})"
                                     for p, m in zip(paths, manifests)))
    count = manifests[0]["count"]
    given = defaultdict(list)
    for p, m in zip(paths, manifests):
        given[m["share"]].append(str(p))
    twice = {i: ps for i, ps in given.items() if len(ps) > 1}
    if twice:
        raise ShareError("; ".join(f"share {i}/{count} given {len(ps)} times: {', '.join(ps)}"
                                   for i, ps in sorted(twice.items())))
    missing = sorted(set(range(count)) - set(given))
    if missing:
        out = paths[0].with_name(paths[0].name.rsplit(".shard-", 1)[0])
        raise ShareError(f"missing share(s) of {count}: " + ", ".join(
            f"{i}/{count} ({share_path(out, Share(i, count))})" for i in missing))
    return count


def merge_shares(paths, out_path: str | Path, *, overwrite: bool = False,
                 quiet: bool = False) -> Path:
    """Assemble the shares ``paths`` into ``out_path`` (module docstring); :class:`ShareError`
    (exit status 2) names a missing, duplicated, foreign or incomplete share."""
    paths, out_path = [Path(p) for p in paths], Path(out_path)
    if not paths:
        raise ShareError("eqscan merge: no share stores given")
    manifests = [_read_manifest(p) for p in paths]
    count = _check_set(paths, manifests)
    m0 = manifests[0]
    tree = tomllib.loads(m0["config"])
    config = build_config(StudyConfig, tree, origin=str(paths[0] / MANIFEST))
    sweeps = [(k, tuple(v)) for k, v in m0["sweeps"]]
    check_output_target(out_path, overwrite)
    cases = expand_sweeps(config, sweeps, tree, str(paths[0] / MANIFEST))
    aero_cache: dict = {}
    hashes = sorted({_aero_for(c.config, aero_cache)[0].sha256 for c in cases})
    with OutputLock(out_path, quiet=quiet):
        final = study_store(partial_path(out_path), config, sweeps, hashes)
        for path, m in zip(paths, manifests):
            _copy_share(path, m, study_store(path, config, sweeps, hashes), final, count)
    return run_study(config, out_path, stages=tuple(m0["stages"]), sweeps=sweeps,
                     base_tree=tree, origin=str(paths[0] / MANIFEST), overwrite=overwrite,
                     resume=True, quiet=quiet, execution=Execution(_Nothing()))


def _copy_share(path: Path, manifest: dict, store, final, count: int) -> None:
    """Every unit ``manifest`` owns, verified in ``store``, saved into ``final``."""
    name = f"share {manifest['share']}/{count} ({path})"
    if store.config_hash != manifest["config_hash"]:
        raise ShareError(f"{name}: computed with other tables or configuration than its "
                         f"{MANIFEST} says here")
    for stage, info in manifest["units"].items():
        final.begin(stage, info["n_chunks"], resume=True)
        for i in info["mine"]:
            data = store.load_verified(stage, i)
            if data is None:
                raise ShareError(f"{name}: stage {stage} chunk {i} is missing or damaged; "
                                 f"rerun it with --shard {manifest['share']}/{count} --resume")
            final.save(stage, i, data)


class _Nothing:
    """The merge's executor: every unit must come from a share, none is computed."""

    def map(self, compute, todo, stage="", fingerprint=""):
        if todo:
            raise ShareError(f"stage {stage}: chunk(s) {list(todo)[:5]} are in no share")
        return iter(())
