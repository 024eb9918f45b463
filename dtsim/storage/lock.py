"""One writer per dataset folder: an exclusive ``fcntl`` lock on ``<dataset>/.dtsim.lock``.

The lock is taken by :func:`dtsim.generation.dataset.generate` before it looks at what the folder holds and kept until
the dataset is finished (or the generation has failed and cleaned up). The kernel releases it when the holder exits or
dies, so a killed writer never blocks the next one; the file then stays behind, holding the dead writer's pid, and the
next writer takes it over. A finished generation removes it. A second writer is refused with the holder's pid.

``flock`` is local to one machine (and on some network file systems not shared between clients): on a cluster the
lock excludes writers started from the same client machine; the Dask workers write only their own shards.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

from dtsim.errors import UsageError

#: The lock file inside a dataset folder (not part of the dataset: validate and compare ignore it).
LOCK_NAME = ".dtsim.lock"


def holder(folder: Path) -> int | None:
    """The pid recorded in ``folder``'s lock file if some process holds the lock now, else None."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_pid(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int | None:
    """The pid written in an open lock file (the holder may still be writing it: a few short retries)."""
    for _ in range(20):
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if text.isdigit():
            return int(text)
        time.sleep(0.01)
    return None


class DatasetLock:
    """The exclusive lock of one dataset folder (which must exist).

    Example:
        with DatasetLock(out_dir):
            ...  # the only writer of out_dir

    Raises:
        UsageError: another process holds the lock (``... is in use by pid N``).
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.fd: int | None = None

    def acquire(self) -> DatasetLock:
        """Take the lock (non-blocking), write this pid into the file; raise UsageError if someone holds it."""
        for _ in range(10):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _read_pid(fd)
                os.close(fd)
                who = f"pid {pid}" if pid is not None else "another process"
                raise UsageError(f"{self.folder} is in use by {who} (another generation is writing there; "
                                 "wait for it to end)") from None
            try:  # the file we locked must still be the one at the path (a finishing writer removes it)
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self.fd = fd
                return self
            os.close(fd)
        raise UsageError(f"{self.folder}: could not take the lock {LOCK_NAME} (it keeps being replaced)")

    def release(self, remove: bool = True) -> None:
        """Release the lock; with ``remove``, delete the lock file first (while still holding it)."""
        if self.fd is None:
            return
        if remove:
            self.path.unlink(missing_ok=True)
        os.close(self.fd)
        self.fd = None

    def __enter__(self) -> DatasetLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
