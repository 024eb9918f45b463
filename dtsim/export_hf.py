"""Export a dataset as a Hugging Face ``datasets.DatasetDict`` saved to disk, one row per run (docs/export.md).

Example:
    python -m dtsim export data/staubli_tx60 --format hf --out /tmp/tx60_hf

    >>> dd = datasets.load_from_disk("/tmp/tx60_hf")       # DatasetDict with train, valid, test
    >>> dd["train"].features["run_class"].names[:2]        # ['nominal', 'J1@0.1s']
    >>> json.loads(dd["train"].info.description)["channels"][0]["unit"]

The splits are the runs' ``split`` attributes (the shard masks). Columns: ``run_index`` (int64), ``run_class``
(``ClassLabel`` with the class names), ``time`` (list of float64, s), one list of float32 per channel (named as in
the shards), ``step_class`` (list of the same ``ClassLabel``). Every split's ``info.description`` is the export
metadata as JSON (channels with units, classes, config, versions: the keys of the Parquet export's
``metadata.json``), which is also written to ``metadata.json`` in the output folder.

The rows are built by ``datasets.Dataset.from_generator`` (one shard in memory at a time, Arrow cache files in a
temporary folder beside ``--out``) and written by ``DatasetDict.save_to_disk``. ``datasets`` is the optional
extra ``dtsim[hf]``; it is imported by the functions here, never by ``dtsim.export``.
"""

from __future__ import annotations

import json
import shutil
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py

from dtsim.errors import UsageError
from dtsim.system import SPLITS

if TYPE_CHECKING:
    import datasets

    from dtsim.storage.shards import RunRecord

#: Columns of the HF export besides the channels (channels go between ``time`` and ``step_class``).
HF_FIXED_COLUMNS = ("run_index", "run_class", "time", "step_class")
INSTALL_HINT = "pip install 'dtsim[hf]' (or: pip install datasets)"


def import_datasets(fmt: str) -> Any:
    """The ``datasets`` module; UsageError naming the install command when it is absent."""
    try:
        import datasets
    except ImportError:
        raise UsageError(f"--format {fmt} needs the Hugging Face datasets package: {INSTALL_HINT}") from None
    return datasets


def class_names(header: dict[str, Any]) -> list[str]:
    """The class names in class-id order (a ``ClassLabel``'s ``names``).

    Raises:
        UsageError: the class ids are not 0, 1, ..., K - 1.
    """
    classes = sorted(header["classes"], key=lambda c: c["class_id"])
    if [c["class_id"] for c in classes] != list(range(len(classes))):
        raise UsageError(f"class ids {[c['class_id'] for c in classes]} are not 0..K-1: no ClassLabel for them")
    return [c["name"] for c in classes]


def split_counts(shards: Sequence[Path]) -> dict[str, int]:
    """Runs per split over ``shards``, from the run groups' attributes only."""
    counts = dict.fromkeys(SPLITS, 0)
    for path in shards:
        with h5py.File(path, "r") as f:
            for g in f["runs"].values():
                counts[str(g.attrs["split"])] += 1
    return counts


def runs_of_split(shards: Sequence[Path], split: str) -> Iterator[RunRecord]:
    """The runs of ``split`` in shard order, run-index order within a shard, reading only their groups."""
    from dtsim.storage.shards import read_run_group

    for path in shards:
        with h5py.File(path, "r") as f:
            groups = sorted((g for g in f["runs"].values() if str(g.attrs["split"]) == split),
                            key=lambda g: int(g.attrs["run_index"]))
            for g in groups:
                yield read_run_group(g)


def hf_features(header: dict[str, Any]) -> datasets.Features:
    """The ``datasets.Features`` of one row (one run).

    Raises:
        UsageError: a channel is named like a fixed column, or the class ids are not 0..K-1.
    """
    datasets = import_datasets("hf")
    clash = sorted(set(header["channel_names"]) & set(HF_FIXED_COLUMNS))
    if clash:
        raise UsageError(f"channels {clash} clash with the export's own columns")
    label = datasets.ClassLabel(names=class_names(header))
    return datasets.Features({
        "run_index": datasets.Value("int64"),
        "run_class": label,
        "time": datasets.List(datasets.Value("float64")),
        **{name: datasets.List(datasets.Value("float32")) for name in header["channel_names"]},
        "step_class": datasets.List(label),
    })


def _rows(shards: list[str], split: str, channel_names: tuple[str, ...]) -> Iterator[dict[str, Any]]:
    """The rows of one split (a generator for ``Dataset.from_generator``; shards as strings to hash them)."""
    for r in runs_of_split([Path(s) for s in shards], split):
        yield {"run_index": r.run_index, "run_class": r.class_id, "time": r.time,
               **{name: r.channels[:, j] for j, name in enumerate(channel_names)}, "step_class": r.step_class}


def export_hf(shards: list[Path], header: dict[str, Any], meta: dict[str, Any], tmp: Path, base: Path,
              progress: bool) -> dict[str, Any]:
    """Write the ``DatasetDict`` of ``shards`` into the empty folder ``tmp``; returns row counts.

    Args:
        shards: the dataset's shards in shard order.
        header: ``read_header`` of the first shard.
        meta: the export metadata (:func:`dtsim.export.export_metadata`), stored as every split's description.
        tmp: the (temporary) output folder.
        base: existing writable folder for the Arrow cache (removed at the end).
        progress: show ``datasets``' progress bars.

    Returns:
        ``n_rows`` (runs), ``n_steps`` and ``runs_per_split``.
    """
    import pyarrow.compute as pc

    datasets = import_datasets("hf")
    features = hf_features(header)
    counts = split_counts(shards)
    description = json.dumps(meta, sort_keys=True)
    cache = base / f".{tmp.name}.{uuid.uuid4().hex[:8]}.cache"
    was_enabled = datasets.is_progress_bar_enabled()
    if not progress:
        datasets.disable_progress_bars()
    try:
        parts = {}
        for split in SPLITS:
            if counts[split]:
                parts[split] = datasets.Dataset.from_generator(
                    _rows, features=features, cache_dir=str(cache), split=datasets.NamedSplit(split),
                    gen_kwargs={"shards": [str(s) for s in shards], "split": split,
                                "channel_names": tuple(header["channel_names"])})
            else:
                parts[split] = datasets.Dataset.from_dict({k: [] for k in features}, features=features,
                                                          split=datasets.NamedSplit(split))
            parts[split].info.description = description
        dd = datasets.DatasetDict(parts)
        dd.save_to_disk(str(tmp))
        n_steps = sum(pc.sum(pc.list_value_length(part.data.column("time"))).as_py() or 0 for part in parts.values())
    finally:
        if was_enabled:
            datasets.enable_progress_bars()
        shutil.rmtree(cache, ignore_errors=True)
    return {"n_rows": sum(counts.values()), "n_steps": n_steps, "runs_per_split": counts}
