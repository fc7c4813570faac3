"""One writer per output: the checks and the exclusive lock taken before any work.

Every command that writes a result file ``X.h5`` first holds :class:`OutputLock`, an
exclusive ``flock`` on ``X.h5.lock`` beside it, for the whole run: the checkpoint store
``X.h5.partial/`` and the temporary ``.X.h5.tmp*`` files are then touched by one process
only. The lock file records its holder (pid, host, start time) so that a second run fails
at once naming it. ``flock`` locks die with their process, so the lock of a killed run
is simply taken over (and reported); the file it left names the previous holder.
"""

from __future__ import annotations

import datetime
import fcntl
import glob
import json
import os
import socket
import sys
from pathlib import Path


class OutputError(RuntimeError):
    """The output cannot be written (directory, permissions, free space, another writer)."""


class LockError(OutputError):
    """Another live process holds the output's lock."""


def lock_path(out_path: str | os.PathLike) -> Path:
    """The lock file of the result file ``out_path``."""
    out = Path(out_path)
    return out.with_name(out.name + ".lock")


def check_output_target(out_path: Path, overwrite: bool) -> None:
    """Refuse, before any work, an output that is a directory or exists without overwrite,
    and create its directory (one clear error if that is impossible)."""
    if out_path.is_dir():
        raise OutputError(f"{out_path}: is a directory; -o takes the result file's name, "
                          f"e.g. {out_path / 'result.h5'}")
    if out_path.exists() and not overwrite:
        raise FileExistsError(f"{out_path} exists; pass --overwrite to replace it")
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_path.parent}: cannot create the output directory "
                          f"({exc.strerror})") from None
    if not os.access(out_path.parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out_path.parent}: cannot write in the output directory "
                          f"(permission denied)")


def _holder() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds")}


def _describe(text: str) -> str:
    try:
        h = json.loads(text)
        return f"pid {h['pid']} on {h['host']}, started {h['started_utc']}"
    except (ValueError, KeyError, TypeError):
        return "holder unknown"


class OutputLock:
    """Context manager: hold the exclusive lock of ``out_path`` (see the module docstring).

    Raises :class:`OutputError` when the directory is not writable (the lock file is the
    probe: read-only directories and mounts fail here, before any work) and
    :class:`LockError` when another process holds the lock. ``took_over`` names the
    previous holder when a stale lock (its process gone) was taken over.
    """

    def __init__(self, out_path: str | os.PathLike, *, quiet: bool = False):
        self.out_path, self.path, self.quiet = Path(out_path), lock_path(out_path), quiet
        self.fd: int | None = None
        self.took_over: str | None = None

    def __enter__(self) -> "OutputLock":
        while self.fd is None:
            fd = self._open()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _describe(os.pread(fd, 4096, 0).decode("utf-8", "replace"))
                os.close(fd)
                raise LockError(f"{self.out_path}: another eqscan run is writing this output "
                                f"({holder}; lock {self.path}); wait for it or choose another "
                                f"-o") from None
            if self._same_file(fd):
                self.fd = fd
            else:              # unlinked by a finishing holder between open and flock: retry
                os.close(fd)
        self._record()
        return self

    def _open(self) -> int:
        try:
            return os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(f"{self.out_path.parent}: cannot write in the output directory "
                              f"({exc.strerror})") from None

    def _same_file(self, fd: int) -> bool:
        try:
            return os.fstat(fd).st_ino == os.stat(self.path).st_ino
        except FileNotFoundError:
            return False

    def _record(self) -> None:
        previous = os.pread(self.fd, 4096, 0).decode("utf-8", "replace").strip()
        if previous:
            self.took_over = _describe(previous)
            if not self.quiet:
                print(f"eqscan: took over the stale lock {self.path} "
                      f"({self.took_over}, no longer running)", file=sys.stderr)
        text = json.dumps(_holder()).encode()
        try:
            os.ftruncate(self.fd, 0)
            os.pwrite(self.fd, text, 0)
        except OSError as exc:
            self.__exit__(None, None, None)
            raise OutputError(f"{self.path}: cannot write the lock file ({exc.strerror})") \
                from None

    def __exit__(self, *exc) -> None:
        if self.fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)   # still locked: no one else can hold it now
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None


def remove_stale_temporaries(out_path: Path, quiet: bool = False) -> list[Path]:
    """Delete ``.X.h5.tmp*`` files left by a run killed during its final write of
    ``out_path`` (call while holding the lock: no live writer owns them). Returns them."""
    removed = []
    for tmp in out_path.parent.glob(f".{glob.escape(out_path.name)}.tmp*"):
        try:
            tmp.unlink()
        except OSError:
            continue
        removed.append(tmp)
        if not quiet:
            print(f"eqscan: removed {tmp}, left by an interrupted write", file=sys.stderr)
    return removed
