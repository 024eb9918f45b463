"""Software versions and the git commit, recorded in every shard, manifest and checkpoint."""

from __future__ import annotations

import functools
import platform
import subprocess
from pathlib import Path

import h5py
import numpy as np

import dtsim

_REPO = Path(dtsim.__file__).resolve().parent.parent  # the checkout around the dtsim package


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(_REPO), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def first_commit(path: Path) -> str | None:
    """The commit that first added ``path`` to the checkout, following renames (None outside git or untracked)."""
    added = _git("log", "--follow", "--diff-filter=A", "--format=%H", "--", str(Path(path).resolve()))
    return added.splitlines()[-1] if added else None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what ``platform`` knows), for benchmark records."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


@functools.lru_cache(maxsize=1)
def git_state() -> dict[str, object]:
    """The git commit of the dtsim checkout and whether its tracked files were modified (None when unknown).

    Changes under ``reports/`` do not count: they are the published results ``make reproduce`` itself rewrites
    piece after piece, not code.
    """
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)reports")
    dirty = bool(status) if status is not None else None
    return {"git_commit": _git("rev-parse", "HEAD") or "unknown", "git_dirty": dirty}


@functools.lru_cache(maxsize=1)
def collect() -> dict[str, object]:
    """Versions of dtsim, mujoco, numpy, h5py and Python, the git commit and whether the tree was dirty."""
    import mujoco  # imported here so that training (which never imports mujoco) can use the rest of dtsim

    return {
        "dtsim": dtsim.__version__,
        **git_state(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "h5py": h5py.__version__,
        "python": platform.python_version(),
    }
