"""Checks that run before a generation creates anything: dataset name, seed, output path.

Every check raises :class:`~dtsim.errors.UsageError` with one line naming the field or path, and creates nothing
(the output probe makes and removes one empty folder).
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from pathlib import Path

from dtsim.errors import UsageError

#: A dataset name is one plain path component: letters, digits, ``.``, ``_``, ``-``, not starting with a dot.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,127}")
#: Root seeds are stored as int64 HDF5 attributes.
MAX_SEED = 2**63 - 1
#: File systems that hold no data files (kernel interfaces): an output there is refused up front.
PSEUDO_FS = frozenset({"proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs", "tracefs",
                       "securityfs", "pstore", "bpf", "configfs", "fusectl", "mqueue", "hugetlbfs", "autofs",
                       "binfmt_misc", "efivarfs", "nsfs", "rpc_pipefs"})


def check_dataset_name(name: object) -> str:
    """``name`` if it is a plain folder name (no separator, not empty, not ``.``/``..``), else UsageError."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise UsageError(f"dataset_name={name!r} must be a plain folder name (letters, digits, '.', '_', '-'; "
                         "no path separators, not empty, not starting with a dot)")
    return name


def check_seed(seed: int) -> int:
    """``seed`` if ``0 <= seed <= 2**63 - 1`` (it is stored as an int64), else UsageError."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise UsageError(f"--seed={seed!r} must be an integer in [0, 2**63 - 1]")
    return seed


def _fs_type(path: Path) -> str | None:
    """File system type of the mount holding ``path`` (from /proc/self/mountinfo), None when unknown."""
    try:
        lines = Path("/proc/self/mountinfo").read_text().splitlines()
    except OSError:
        return None
    best, kind = "", None
    target = str(path.resolve())
    for line in lines:
        left, _, right = line.partition(" - ")
        fields = left.split()
        if len(fields) < 5 or not right:
            continue
        mount = fields[4].replace("\\040", " ")
        inside = target == mount or target.startswith(mount.rstrip("/") + "/")
        if inside and len(mount) >= len(best):
            best, kind = mount, right.split()[0]
    return kind


def check_output(out_dir: Path) -> None:
    """Raise UsageError unless ``out_dir`` exists as a writable folder or can be created; creates nothing.

    The nearest existing ancestor must be a folder on a file system that holds files (not /proc, /sys, ...), in
    which this process can create (and removes again) a folder: a real probe, since ``os.access`` says yes to root
    on read-only or pseudo file systems.
    """
    out_dir = Path(out_dir)
    probe = out_dir
    while not probe.exists() and not probe.is_symlink():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"output path {out_dir} is not writable ({probe} is not a folder)")
    kind = _fs_type(probe)
    if kind in PSEUDO_FS:
        raise UsageError(f"output path {out_dir} is not writable (on a {kind} file system: a kernel interface)")
    try:
        made = tempfile.mkdtemp(prefix=".dtsim-probe-", dir=probe)
        os.rmdir(made)
    except OSError as exc:
        why = "read-only file system" if exc.errno == errno.EROFS else os.strerror(exc.errno or 0).lower()
        raise UsageError(f"output path {out_dir} is not writable ({probe}: {why})") from None


def missing_parents(path: Path) -> list[Path]:
    """The folders from ``path`` up that do not exist yet, outermost first (what a generation will create)."""
    out = []
    path = Path(path).absolute()
    while not path.exists():
        out.append(path)
        path = path.parent
    return out[::-1]
