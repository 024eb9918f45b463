"""Export a dataset in LeRobot's dataset layout, format v3.0, one episode per run (docs/export.md).

Example:
    python -m dtsim export data/staubli_tx60 --format lerobot --out /tmp/tx60_lerobot

    >>> LeRobotDataset("dtsim/staubli_tx60", root="/tmp/tx60_lerobot")   # lerobot's own class (not tested here)

The layout follows ``lerobot.datasets`` (codebase version ``v3.0``):

- ``meta/info.json``: ``codebase_version``, ``fps`` (1 / dt, which must be a whole number), ``features``,
  totals, ``splits`` (episode ranges ``"a:b"``: the train runs first, then valid, then test), the path templates;
- ``meta/tasks.parquet``: one task (``"<system> run"``), the pandas index holding the task, column ``task_index``;
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode with its data file, ``length``, ``tasks``,
  ``dataset_from_index`` / ``dataset_to_index`` and dtsim's ``run_index``, ``run_class``, ``run_class_name``,
  ``split``;
- ``meta/stats.json``: ``min``, ``max``, ``mean``, ``std``, ``count`` of every numeric feature over all frames;
- ``data/chunk-CCC/file-FFF.parquet``: one file per shard and split, one row group per episode, columns
  ``observation.state`` (every channel, float32, the channel names as its ``names``, their units in its
  ``info``), ``step_class``, ``timestamp``, ``frame_index``, ``episode_index``, ``index``, ``task_index``.

The data files' schema is ``datasets.Features.arrow_schema`` of the features as LeRobot maps them (a shape ``(1,)``
feature is a ``Value``, a shape ``(n,)`` feature a fixed-length ``List``), so ``datasets`` is needed (the optional
extra ``dtsim[hf]``). The class table, channel table and config are in ``metadata.json`` beside ``meta/``. No
video stream is written.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dtsim.errors import UsageError
from dtsim.export_hf import class_names, import_datasets, runs_of_split, split_counts
from dtsim.system import SPLITS

if TYPE_CHECKING:
    import pyarrow as pa

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
#: The per-frame features every LeRobot dataset has (filled by the writer, not by a recording).
FRAME_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
STATE = "observation.state"


def frame_rate(dt: float) -> int:
    """LeRobot's ``fps``: ``1 / dt`` as a whole number.

    Raises:
        UsageError: ``1 / dt`` is not a positive whole number (LeRobot stores ``fps`` as an integer).
    """
    fps = 1.0 / dt
    if round(fps) < 1 or abs(fps - round(fps)) > 1e-6 * fps:
        raise UsageError(f"--format lerobot needs a whole number of steps per second; dt = {dt} s gives {fps:g}")
    return round(fps)


def check_exportable(header: dict[str, Any]) -> None:
    """Raise UsageError before anything is written when the dataset cannot be a LeRobot dataset."""
    frame_rate(header["dt"])
    class_names(header)


def lerobot_features(header: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The ``features`` of ``meta/info.json``: the state vector, the step class and the frame features."""
    units = [c["unit"] for c in header["channels"]]
    return {
        STATE: {"dtype": "float32", "shape": [len(header["channel_names"])], "names": header["channel_names"],
                "info": {"units": units, "groups": [c["group"] for c in header["channels"]]}},
        "step_class": {"dtype": "int64", "shape": [1], "names": None,
                       "info": {"class_names": class_names(header)}},
        **FRAME_FEATURES,
    }


def data_schema(features: dict[str, dict[str, Any]]) -> pa.Schema:
    """The Arrow schema of the data files: ``datasets.Features`` of ``features`` as LeRobot maps them."""
    datasets = import_datasets("lerobot")
    hf = {}
    for key, ft in features.items():
        value = datasets.Value(ft["dtype"])
        hf[key] = value if ft["shape"] == [1] else datasets.List(value, length=ft["shape"][0])
    return datasets.Features(hf).arrow_schema


def episode_columns(run: Any, episode: int, first_index: int, fps: int) -> dict[str, np.ndarray]:
    """One run as the columns of one episode (``index`` counts frames over the whole dataset from ``first_index``)."""
    n = run.time.shape[0]
    frames = np.arange(n, dtype=np.int64)
    return {
        STATE: run.channels.astype(np.float32, copy=False),
        "step_class": run.step_class.astype(np.int64),
        "timestamp": (frames / fps).astype(np.float32),
        "frame_index": frames,
        "episode_index": np.full(n, episode, dtype=np.int64),
        "index": first_index + frames,
        "task_index": np.zeros(n, dtype=np.int64),
    }


def episode_table(columns: dict[str, np.ndarray], schema: pa.Schema) -> pa.Table:
    """The Arrow table of :func:`episode_columns` (2-D columns as fixed-length lists)."""
    import pyarrow as pa

    def array(values: np.ndarray) -> pa.Array:
        if values.ndim == 1:
            return pa.array(values)
        return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(values).ravel()), values.shape[1])

    return pa.Table.from_arrays([array(columns[f.name]).cast(f.type) for f in schema], schema=schema)


class _Moments:
    """Running min, max, mean and std of a feature's frames (float64 sums, exact over the whole dataset)."""

    def __init__(self) -> None:
        self.count = 0
        self.total: np.ndarray | float = 0.0
        self.squares: np.ndarray | float = 0.0
        self.low: np.ndarray | None = None
        self.high: np.ndarray | None = None

    def update(self, values: np.ndarray) -> None:
        values = values.reshape(len(values), -1).astype(np.float64)
        self.count += len(values)
        self.total = self.total + values.sum(axis=0)
        self.squares = self.squares + (values ** 2).sum(axis=0)
        low, high = values.min(axis=0), values.max(axis=0)
        self.low = low if self.low is None else np.minimum(self.low, low)
        self.high = high if self.high is None else np.maximum(self.high, high)

    def stats(self) -> dict[str, list[float] | list[int]]:
        mean = np.asarray(self.total) / self.count
        std = np.sqrt(np.maximum(np.asarray(self.squares) / self.count - mean ** 2, 0.0))
        return {"min": self.low.tolist(), "max": self.high.tolist(), "mean": mean.tolist(), "std": std.tolist(),
                "count": [self.count]}


def export_lerobot(shards: Sequence[Path], header: dict[str, Any], tmp: Path, progress: bool) -> dict[str, Any]:
    """Write the LeRobot v3.0 layout of ``shards`` into the empty folder ``tmp``; returns frame and episode counts.

    Args:
        shards: the dataset's shards in shard order.
        header: ``read_header`` of the first shard.
        tmp: the (temporary) output folder.
        progress: show a tqdm bar over the runs.

    Returns:
        ``n_rows`` (frames), ``n_episodes`` and ``episode_splits`` (the episode ranges of info.json).
    """
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    fps = frame_rate(header["dt"])
    names = class_names(header)
    features = lerobot_features(header)
    schema = data_schema(features)
    task = f"{header['system']} run"
    moments = {key: _Moments() for key in features}
    episodes: list[dict[str, Any]] = []
    splits: dict[str, str] = {}
    file_number = 0
    with tqdm(total=sum(split_counts(shards).values()), desc="export lerobot", unit="run", disable=not progress) as bar:
        for split in SPLITS:
            first_episode = len(episodes)
            for shard in shards:
                writer = None
                chunk, file = divmod(file_number, CHUNKS_SIZE)
                path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
                for run in runs_of_split([shard], split):
                    start = episodes[-1]["dataset_to_index"] if episodes else 0
                    columns = episode_columns(run, len(episodes), start, fps)
                    table = episode_table(columns, schema)
                    if writer is None:
                        path.parent.mkdir(parents=True, exist_ok=True)
                        writer = pq.ParquetWriter(path, schema, compression="snappy")
                    writer.write_table(table)  # one row group per episode
                    for key, m in moments.items():
                        m.update(columns[key])
                    episodes.append({
                        "episode_index": len(episodes), "tasks": [task], "length": table.num_rows,
                        "data/chunk_index": chunk, "data/file_index": file,
                        "dataset_from_index": start, "dataset_to_index": start + table.num_rows,
                        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                        "run_index": run.run_index, "run_class": run.class_id, "run_class_name": names[run.class_id],
                        "split": split,
                    })
                    bar.update()
                if writer is not None:
                    writer.close()
                    file_number += 1
            splits[split] = f"{first_episode}:{len(episodes)}"
    n_frames = episodes[-1]["dataset_to_index"] if episodes else 0
    (tmp / "meta").mkdir(exist_ok=True)
    episodes_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_path.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episodes), episodes_path)
    pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task")).to_parquet(tmp / "meta" / "tasks.parquet")
    (tmp / "meta" / "stats.json").write_text(json.dumps(
        {key: m.stats() for key, m in moments.items() if m.count}, indent=1) + "\n")
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": header["system"],
        "fps": fps,
        "features": features,
        "total_episodes": len(episodes),
        "total_frames": n_frames,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "data_path": DATA_PATH,
        "video_path": None,
        "splits": splits,
    }
    (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
    return {"n_rows": n_frames, "n_episodes": len(episodes), "episode_splits": splits}
