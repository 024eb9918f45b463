"""Errors that the command-line front ends turn into one line (exit code 2 for bad input, 1 for the rest)."""

from __future__ import annotations

import errno as _errno
import os


class UsageError(Exception):
    """Bad user input (unknown system or preset, bad value, unusable path): reported in one line, exit code 2."""


class ValidationError(Exception):
    """A shard or dataset that breaks the schema, its invariants or its checksums."""


class MachineError(Exception):
    """An error of the machine, not of the input (disk full, permission lost mid-run): one line, exit code 1.

    The finished shards are kept and the partial files removed, so ``--resume`` continues once the cause is fixed.
    """


class UnstableError(Exception):
    """Runs whose physics broke down (``termination.reason == "unstable"``) without ``--allow-unstable``: exit 1."""


def machine_error(exc: OSError, what: str) -> MachineError:
    """A :class:`MachineError` ``<strerror> while writing <what>`` from an ``OSError`` (errno or h5py's text)."""
    code = exc.errno
    if code is None:  # h5py reports HDF5 write failures without errno: recognise the common ones by their text
        text = str(exc).lower()
        code = _errno.ENOSPC if "no space" in text else _errno.EACCES if "permission" in text else None
    why = os.strerror(code).lower() if code else f"cannot write ({exc})"
    return MachineError(f"{why} while writing {what}")
