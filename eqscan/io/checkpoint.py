"""Resumable chunked work: each finished chunk is saved at once, a rerun skips it.

A :class:`ChunkStore` is a side directory ``<final>.partial/`` (see
:func:`partial_path`) holding, per stage, ``stage.json`` and one small HDF5 file per
finished chunk. Each chunk file is written through :func:`~eqscan.io.hdf5.atomic_h5`
(temporary file, then rename) and carries ``complete = 1`` as its last attribute, so a
crash or kill loses at most the chunk being written, and a torn or foreign chunk file is
ignored and recomputed. A single HDF5 side file could not promise that: a process killed
while HDF5 updates its metadata can leave the whole file unreadable.

Each stage records a fingerprint (SHA-256 of the resolved configuration, which the
caller makes include the table hash, and of :data:`LAYOUT`, the stage name and the number
of chunks); resuming with a different one is refused. Each chunk carries a SHA-256 of its index, its
fingerprint and every array (name, dtype, shape, bytes), verified whenever it is read: a
chunk with flipped bytes, truncated, or copied under another index is reported (one
stderr line, and in :attr:`ChunkStore.rejected`) and recomputed, never used.

The store has one writer: callers hold :class:`eqscan.io.lock.OutputLock` on the result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import sys
import threading
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from eqscan.io.hdf5 import atomic_h5
from eqscan.io.signals import raise_if_signalled

_MARKER = "eqscan-checkpoint.json"
# what a chunk holds for a given configuration; raised whenever that changes, so that a
# checkpoint of an earlier eqscan is refused on resume, not misread (2: the scan's α-blocks
# of near-equal size, eqscan.scan.grid.block_rows)
LAYOUT = 2
_STAGE_RE = re.compile(r"^[A-Za-z0-9_-]+$")


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used for this run (different configuration, corrupt...)."""


class Cancelled(RuntimeError):
    """:func:`run_chunks` was asked to stop (its ``stop`` event set); the finished chunks
    are saved."""


def config_fingerprint(config: Any) -> str:
    """SHA-256 of a configuration: a settings dataclass, a nested dict, or a string."""
    if dataclasses.is_dataclass(config):
        from eqscan._settings import settings_to_dict
        config = settings_to_dict(config)
    text = config if isinstance(config, str) else json.dumps(config, sort_keys=True,
                                                            default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def partial_path(final_path: str | os.PathLike) -> Path:
    """The checkpoint directory used for the result file ``final_path``."""
    final = Path(final_path)
    return final.with_name(final.name + ".partial")


def _to_numpy(arrays: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in arrays.items():
        if isinstance(value, Mapping):
            out[key] = _to_numpy(value)
        else:
            arr = np.asarray(value)
            out[key] = arr.astype(object) if arr.dtype.kind == "U" else arr
    return out


def _write_tree(group: h5py.Group, arrays: Mapping[str, Any]) -> None:
    for key, value in arrays.items():
        if isinstance(value, Mapping):
            _write_tree(group.create_group(key), value)
        elif value.dtype.kind == "O":
            group.create_dataset(key, data=value.astype(h5py.string_dtype()))
        else:
            group.create_dataset(key, data=value)


def _read_tree(group: h5py.Group) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, obj in group.items():
        if isinstance(obj, h5py.Group):
            out[key] = _read_tree(obj)
        elif h5py.check_string_dtype(obj.dtype) is not None:
            out[key] = np.asarray(obj.asstr()[()], dtype=object)
        else:
            out[key] = np.asarray(obj[()])
    return out


def chunk_checksum(stage: str, i: int, fingerprint: str, arrays: Mapping[str, Any]) -> str:
    """SHA-256 of a chunk: its stage, index and fingerprint, then every array of the
    (nested) dict in sorted key order as name, dtype, shape and bytes (strings as UTF-8)."""
    digest = hashlib.sha256(f"{stage}\0{int(i)}\0{fingerprint}".encode())
    _hash_tree(digest, "", arrays)
    return digest.hexdigest()


def _hash_tree(digest, prefix: str, arrays: Mapping[str, Any]) -> None:
    for key in sorted(arrays):
        value = arrays[key]
        if isinstance(value, Mapping):
            _hash_tree(digest, f"{prefix}{key}/", value)
            continue
        arr = np.asarray(value)
        kind = "str" if arr.dtype.kind in "OU" else arr.dtype.str
        digest.update(f"\0{prefix}{key}\0{kind}\0{arr.shape}\0".encode())
        if kind == "str":
            digest.update("\0".join(str(v) for v in arr.ravel()).encode())
        else:
            digest.update(np.ascontiguousarray(arr).tobytes())


class ChunkStore:
    """Finished chunks of one run, keyed by ``(stage, i)``.

    ``path`` is a directory (created on first use; an existing non-empty directory that
    is not a checkpoint is refused). ``config`` is hashed into each stage's fingerprint.
    """

    def __init__(self, path: str | os.PathLike, config: Any = ""):
        self.path = Path(path)
        self.config_hash = config_fingerprint(f"chunk layout {LAYOUT}\0"
                                              + config_fingerprint(config))
        self.rejected: list[tuple[str, int, str]] = []   # (stage, chunk, why) recomputed
        if self.path.exists() and not (self.path / _MARKER).is_file():
            if not self.path.is_dir() or any(self.path.iterdir()):
                raise CheckpointError(f"{self.path} exists and is not an eqscan checkpoint")

    def fingerprint(self, stage: str, n_chunks: int) -> str:
        text = f"{self.config_hash}\0{stage}\0{n_chunks}"
        return hashlib.sha256(text.encode()).hexdigest()

    def _stage_dir(self, stage: str) -> Path:
        if not _STAGE_RE.match(stage):
            raise ValueError(f"stage name {stage!r}: use letters, digits, '_' or '-'")
        return self.path / stage

    def _chunk_path(self, stage: str, i: int) -> Path:
        return self._stage_dir(stage) / f"chunk_{int(i):06d}.h5"

    def _meta(self, stage: str) -> dict | None:
        try:
            return json.loads((self._stage_dir(stage) / "stage.json").read_text())
        except (OSError, ValueError):
            return None

    def begin(self, stage: str, n_chunks: int, *, resume: bool) -> int:
        """Prepare ``stage``; return how many of its chunks are already done.

        With ``resume`` an existing stage must have the same fingerprint (else
        :class:`CheckpointError`); without it, any earlier chunks of the stage are deleted.
        """
        fp = self.fingerprint(stage, n_chunks)
        meta = self._meta(stage)
        if meta is not None and resume and meta.get("fingerprint") != fp:
            why = (f"{meta.get('n_chunks')} chunks, now {n_chunks}"
                   if meta.get("config_hash") == self.config_hash
                   else "a different configuration or eqscan chunk layout")
            raise CheckpointError(
                f"{self.path}: stage {stage!r} was checkpointed with {why} "
                f"(fingerprint {str(meta.get('fingerprint'))[:12]}, now {fp[:12]}); "
                f"rerun without --resume to start over")
        if meta is not None and not resume:
            self._clear_stage(stage)
        self._stage_dir(stage).mkdir(parents=True, exist_ok=True)
        for tmp in self._stage_dir(stage).glob(".chunk_*.tmp*"):   # a write cut by a kill
            tmp.unlink(missing_ok=True)
        marker = self.path / _MARKER
        if not marker.exists():
            marker.write_text(json.dumps({"format": 1}))
        if meta is None or not resume:
            meta = {"fingerprint": fp, "config_hash": self.config_hash, "n_chunks": n_chunks}
            tmp = self._stage_dir(stage) / "stage.json.tmp"
            tmp.write_text(json.dumps(meta))
            os.replace(tmp, self._stage_dir(stage) / "stage.json")
        return sum(self.done(stage, i) for i in range(n_chunks))

    def _expected(self, stage: str) -> str | None:
        meta = self._meta(stage)
        return None if meta is None else meta.get("fingerprint")

    def done(self, stage: str, i: int) -> bool:
        """Whether chunk ``i`` of ``stage`` was saved completely under this fingerprint and
        its checksum verifies (a chunk that fails is reported once, see :meth:`load_verified`)."""
        return self.load_verified(stage, i) is not None

    def load_verified(self, stage: str, i: int) -> dict[str, Any] | None:
        """The arrays of chunk ``i`` if it is there, whole and verified, else None.

        A chunk file that exists but fails (unreadable, incomplete, other fingerprint,
        other index, checksum mismatch) is reported on stderr once and recorded in
        :attr:`rejected`; the caller recomputes it.
        """
        path, fp = self._chunk_path(stage, i), self._expected(stage)
        if fp is None or not path.is_file():
            return None
        try:
            with h5py.File(path, "r") as h5:
                attrs = dict(h5.attrs)
                data = _read_tree(h5)
        except Exception as exc:  # torn or foreign file: recompute the chunk
            return self._reject(stage, i, f"unreadable ({type(exc).__name__})")
        if int(attrs.get("complete", 0)) != 1:
            return self._reject(stage, i, "incomplete")
        if attrs.get("fingerprint") != fp:
            return None             # an older run's chunk: silently superseded
        if int(attrs.get("chunk", -1)) != int(i):
            return self._reject(stage, i, f"holds chunk {attrs.get('chunk')}")
        if attrs.get("sha256") != chunk_checksum(stage, i, fp, data):
            return self._reject(stage, i, "checksum mismatch")
        return data

    def _reject(self, stage: str, i: int, why: str) -> None:
        if (stage, int(i), why) not in self.rejected:
            self.rejected.append((stage, int(i), why))
            print(f"eqscan: checkpoint {self._chunk_path(stage, i)} failed verification "
                  f"({why}); recomputing it", file=sys.stderr)
        return None

    def save(self, stage: str, i: int, arrays: Mapping[str, Any]) -> dict[str, Any]:
        """Save chunk ``i`` (a possibly nested dict of arrays); return it as numpy arrays."""
        fp = self._expected(stage)
        if fp is None:
            raise CheckpointError(f"{self.path}: call begin({stage!r}, ...) before save")
        data = _to_numpy(arrays)
        try:
            with atomic_h5(self._chunk_path(stage, i), overwrite=True) as h5:
                _write_tree(h5, data)
                h5.attrs["fingerprint"] = fp
                h5.attrs["chunk"] = int(i)
                h5.attrs["sha256"] = chunk_checksum(stage, i, fp, data)
                h5.attrs["complete"] = 1       # last: marks the chunk as whole
        except OSError as exc:   # a full disk: the chunks saved so far stay usable
            raise CheckpointError(f"{self._chunk_path(stage, i)}: saving the chunk failed "
                                  f"({exc}); free space and rerun with --resume") from None
        return data

    def load(self, stage: str, i: int) -> dict[str, Any]:
        """The verified arrays of chunk ``i``; :class:`CheckpointError` if it is not done."""
        data = self.load_verified(stage, i)
        if data is None:
            raise CheckpointError(f"{self.path}: chunk {i} of stage {stage!r} is not done")
        return data

    def _clear_stage(self, stage: str) -> None:
        d = self._stage_dir(stage)
        for f in d.iterdir():
            if f.name.startswith(("chunk_", ".chunk_", "stage.json")):
                f.unlink()
        _rmdir_quietly(d)

    def remove(self) -> None:
        """Delete the checkpoint (only the files it made); call once the result is in place."""
        if not (self.path / _MARKER).is_file():
            return
        for d in self.path.iterdir():
            if d.is_dir() and _STAGE_RE.match(d.name):
                self._clear_stage(d.name)
        (self.path / _MARKER).unlink()
        _rmdir_quietly(self.path)


def _rmdir_quietly(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:  # holds files we did not write: leave them
        pass


def run_chunks(stage: str, n_chunks: int, compute: Callable[[int], Mapping[str, Any]],
               store: ChunkStore, resume: bool, progress: Any = None, *, executor: Any = None,
               only: Collection[int] | None = None,
               stop: threading.Event | None = None) -> list[dict[str, Any] | None]:
    """Run ``compute(i)`` for every chunk not yet in ``store``; return all chunks in order.

    Each result is saved as soon as it is computed, so an interrupted run resumes where it
    stopped. ``progress`` is a :class:`~eqscan.progress.Progress` (resumed chunks are then
    kept out of the rate) or any ``progress(done, total)`` callback. Results are numpy
    arrays whether computed now or loaded, so a resumed run returns the same as a fresh one.
    ``executor`` (:mod:`eqscan.io.executor`; default: one after another here) computes the
    missing chunks, in any order; ``only`` restricts the run to those chunk indices (a
    ``--shard`` run), the others are returned as None. When ``stop`` is set, the run ends
    with :class:`Cancelled` before its next chunk (checked between chunks).
    """
    wanted = range(n_chunks) if only is None else sorted(only)
    store.begin(stage, n_chunks, resume=resume)
    results: list[dict[str, Any] | None] = [None] * n_chunks
    todo = []
    for i in wanted:
        results[i] = store.load_verified(stage, i)
        if results[i] is None:
            todo.append(i)
    total = len(wanted)
    n_done = total - len(todo)
    report = progress.as_callback() if hasattr(progress, "as_callback") else progress
    if hasattr(progress, "resumed"):
        progress.total = total
        progress.resumed(n_done)
    elif report is not None and n_done:
        report(n_done, total)
    raise_if_signalled()                # a SIGINT/SIGTERM swallowed inside a callback
    _raise_if_stopped(stop, stage)
    units = (executor.map(compute, todo, stage, store.fingerprint(stage, n_chunks))
             if executor is not None else ((i, compute(i)) for i in todo))
    for count, (i, arrays) in enumerate(units, start=n_done + 1):
        if not isinstance(arrays, Mapping):
            raise TypeError(f"stage {stage!r}: compute({i}) must return a dict of arrays, "
                            f"got {type(arrays).__name__}")
        results[i] = store.save(stage, i, arrays)
        if report is not None:
            report(count, total)
        raise_if_signalled()
        _raise_if_stopped(stop, stage)
    return results


def _raise_if_stopped(stop: threading.Event | None, stage: str) -> None:
    if stop is not None and stop.is_set():
        raise Cancelled(f"stage {stage!r} stopped between chunks")
