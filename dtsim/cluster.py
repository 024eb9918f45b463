"""Run the generation on a Dask cluster through joblib's dask backend (dask.distributed).

The engine (:mod:`dtsim.dataset`) is the same as locally: the client plans the shards, each Dask task is one
:class:`~dtsim.dataset.ShardTask` (small and picklable), the worker that runs it builds its own MuJoCo model and
writes its own shard into the output folder, which therefore must be on storage that the client and every worker
see at the same path; the client collects the manifest entries and writes ``manifest.json``. Because every run's
random stream depends on the root seed and the run index only (never on the worker or the order of completion),
the arrays are identical to a local run with the same seed.

A worker lost mid-task (killed, out of memory, node gone) is survived: the scheduler reschedules its task on
another worker (up to ``distributed.scheduler.allowed-failures`` times), and a shard is only ever visible under
its final name once completely written (``*.partial`` + fsync + rename), so no shard is half-written or
duplicated. If the client itself dies, ``--resume`` with the same ``--scheduler`` finishes the dataset.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from dtsim.errors import UsageError


def check_address(address: str) -> str:
    """Return ``address`` if it looks like a Dask scheduler address (``tcp://HOST:PORT`` and the like).

    Raises:
        UsageError: no ``PROTOCOL://`` prefix or no port.
    """
    protocol, sep, rest = address.partition("://")
    if not sep or protocol not in ("tcp", "tls", "inproc", "ws", "wss", "ucx") or not rest:
        raise UsageError(f"--scheduler={address!r} must look like tcp://HOST:PORT (a Dask scheduler address)")
    if protocol in ("tcp", "tls", "ws", "wss"):
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit():
            raise UsageError(f"--scheduler={address!r} must look like tcp://HOST:PORT (a Dask scheduler address)")
    return address


CONNECT_TIMEOUT_S = 20.0  # how long to wait for the scheduler before giving up


@contextlib.contextmanager
def dask_backend(address: str, timeout: float | None = None) -> Iterator[object]:
    """Connect a client to the scheduler at ``address`` and make joblib's dask backend the default inside.

    Args:
        address: scheduler address, e.g. ``tcp://10.0.0.5:8786``.
        timeout: seconds to wait for the connection (None: ``CONNECT_TIMEOUT_S``).

    Yields:
        The ``distributed.Client`` (closed on exit; the cluster itself keeps running).

    Raises:
        UsageError: malformed address, dask.distributed missing, or no scheduler reachable there.
    """
    check_address(address)
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - a dependency; kept for a clear message
        raise UsageError(f"--scheduler needs dask.distributed ({exc}); pip install 'dask[distributed]'") from None
    from joblib import parallel_config

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S if timeout is None else timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        with parallel_config(backend="dask", client=client):
            yield client
    finally:
        client.close()


def n_threads(client: object) -> int:
    """Total worker threads of the cluster the client is connected to (0 while no worker has joined)."""
    return int(sum(client.ncores().values()))


_CHECKED = ("dtsim", "git_commit", "mujoco", "numpy", "h5py", "python")


def _worker_versions() -> dict[str, object]:
    from dtsim import versions

    return versions.collect()


def check_workers(client: object, local: dict[str, object]) -> None:
    """Refuse a cluster whose workers run other software than this machine (their shards would differ).

    Args:
        client: connected ``distributed.Client``.
        local: this machine's :func:`dtsim.versions.collect`.

    Raises:
        UsageError: a worker's dtsim, git commit, MuJoCo, NumPy, h5py or Python version differs from ``local``,
            or a worker cannot import dtsim.
    """
    try:
        remote = client.run(_worker_versions)
    except Exception as exc:  # whatever a worker raised: typically dtsim missing there
        raise UsageError(f"the Dask workers cannot run dtsim ({type(exc).__name__}: {exc}); install the same "
                         "dtsim environment on every worker") from None
    for worker, theirs in sorted(remote.items()):
        diff = [f"{k} {theirs.get(k)} != {local.get(k)}" for k in _CHECKED if theirs.get(k) != local.get(k)]
        if diff:
            raise UsageError(f"Dask worker {worker} runs other software than this machine ({'; '.join(diff)}); "
                             "install the same dtsim checkout and environment on every worker")
