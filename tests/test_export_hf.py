"""``--format hf`` and ``--format lerobot``: what they write loads back equal to the shards, split by the shard masks.

The LeRobot export is checked against LeRobot's v3.0 layout by reading it the way ``lerobot.datasets`` does
(``datasets.Dataset.from_parquet`` with the features of ``meta/info.json``, the tasks through pandas); loading it
with ``lerobot``'s own ``LeRobotDataset`` runs only where lerobot is installed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dtsim.export import export
from dtsim.storage.shards import iter_dataset, read_header, shard_paths
from dtsim.system import SPLITS

datasets = pytest.importorskip("datasets", reason="the hf and lerobot exports need the optional datasets package")


def _dtsim(capsys, *args: str) -> tuple[int, str]:
    from dtsim.__main__ import main

    capsys.readouterr()
    code = main(list(args))
    return code, capsys.readouterr().err


def _runs_by_split(dataset: Path) -> dict[str, list]:
    runs = {s: [] for s in SPLITS}
    for r in iter_dataset(dataset):
        runs[r.split].append(r)
    return runs


@pytest.mark.parametrize("system", ["staubli_tx60", "armpi_fpv"])
def test_hf_export_loads_into_three_splits_with_class_names(tiny_datasets, tmp_path, system):
    dataset = tiny_datasets[system]
    header = read_header(shard_paths(dataset)[0])
    export(dataset, tmp_path / "hf", fmt="hf", progress=False)
    dd = datasets.load_from_disk(str(tmp_path / "hf"))
    assert isinstance(dd, datasets.DatasetDict) and list(dd) == list(SPLITS)
    names = [c["name"] for c in sorted(header["classes"], key=lambda c: c["class_id"])]
    expected = _runs_by_split(dataset)
    for split in SPLITS:
        part = dd[split]
        assert part.features["run_class"].names == names
        assert part.features["step_class"].feature.names == names
        assert len(part) == len(expected[split]) > 0
        assert part.data.schema.field("time").type.value_type == "double"  # (the numpy format would give float32)
        for row, r in zip(part, sorted(expected[split], key=lambda r: r.run_index), strict=True):
            assert row["run_index"] == r.run_index and row["run_class"] == r.class_id
            np.testing.assert_array_equal(np.asarray(row["time"]), r.time)
            np.testing.assert_array_equal(np.asarray(row["step_class"]), r.step_class)
            for j, name in enumerate(header["channel_names"]):
                np.testing.assert_array_equal(np.asarray(row[name], dtype=np.float32), r.channels[:, j])
        assert part.features["run_class"].int2str(int(part[0]["run_class"])) == names[expected[split][0].class_id]
        meta = json.loads(part.info.description)
        assert {c["name"]: c["unit"] for c in meta["channels"]} == {c["name"]: c["unit"] for c in header["channels"]}
        assert meta["config"] == header["config"] and meta["classes"] == header["classes"]
    assert json.loads((tmp_path / "hf" / "metadata.json").read_text())["runs_per_split"] == {
        s: len(v) for s, v in expected.items()}


def _lerobot_info(root: Path) -> dict:
    return json.loads((root / "meta" / "info.json").read_text())


def _load_like_lerobot(root: Path) -> tuple[dict, object, object, object]:
    """(info, frames, episodes, tasks) read as lerobot.datasets reads a v3.0 dataset."""
    import pandas as pd

    info = _lerobot_info(root)
    hf = {}
    for key, ft in info["features"].items():
        value = datasets.Value(ft["dtype"])
        hf[key] = value if ft["shape"] == [1] else datasets.List(value, length=ft["shape"][0])
    frames = datasets.Dataset.from_parquet([str(p) for p in sorted((root / "data").glob("*/*.parquet"))],
                                           features=datasets.Features(hf))
    episodes = datasets.Dataset.from_parquet([str(p) for p in sorted((root / "meta/episodes").glob("*/*.parquet"))])
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    return info, frames, episodes, tasks


@pytest.mark.parametrize("system", ["staubli_tx60", "armpi_fpv"])
def test_lerobot_export_follows_the_v3_layout_and_holds_the_runs(tiny_datasets, tmp_path, system):
    dataset = tiny_datasets[system]
    header = read_header(shard_paths(dataset)[0])
    root = tmp_path / "lr"
    export(dataset, root, fmt="lerobot", progress=False)
    info, frames, episodes, tasks = _load_like_lerobot(root)
    runs = _runs_by_split(dataset)
    ordered = [r for s in SPLITS for r in runs[s]]
    assert info["codebase_version"] == "v3.0" and info["fps"] == round(1 / header["dt"])
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        assert info["features"][key] == {"dtype": dtype, "shape": [1], "names": None}
    state = info["features"]["observation.state"]
    assert state["names"] == header["channel_names"] and state["shape"] == [len(header["channel_names"])]
    assert state["info"]["units"] == [c["unit"] for c in header["channels"]]
    assert info["total_episodes"] == len(ordered) == len(episodes)
    assert info["total_frames"] == sum(r.time.size for r in ordered) == len(frames)
    assert tasks.index.tolist() == [f"{header['system']} run"] and tasks["task_index"].tolist() == [0]
    start = 0
    for s in SPLITS:  # splits are contiguous episode ranges in split order
        assert info["splits"][s] == f"{start}:{start + len(runs[s])}"
        assert set(episodes.select(range(start, start + len(runs[s])))["split"]) <= {s}
        start += len(runs[s])
    frames = frames.with_format("numpy")
    np.testing.assert_array_equal(frames["index"], np.arange(len(frames)))
    for ep, r in zip(episodes, ordered, strict=True):
        assert (ep["run_index"], ep["run_class"], ep["length"]) == (r.run_index, r.class_id, r.time.size)
        path = root / info["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
        assert path.exists()
        part = frames[ep["dataset_from_index"]:ep["dataset_to_index"]]
        assert (part["episode_index"] == ep["episode_index"]).all()
        np.testing.assert_array_equal(part["frame_index"], np.arange(r.time.size))
        np.testing.assert_allclose(part["timestamp"], r.time, atol=1e-4)
        np.testing.assert_array_equal(part["observation.state"], r.channels.astype(np.float32))
        np.testing.assert_array_equal(part["step_class"], r.step_class)
    stats = json.loads((root / "meta" / "stats.json").read_text())
    all_states = np.concatenate([r.channels for r in ordered]).astype(np.float64)
    np.testing.assert_allclose(stats["observation.state"]["mean"], all_states.mean(axis=0), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(stats["observation.state"]["max"], all_states.max(axis=0).astype(np.float32))
    assert stats["observation.state"]["count"] == [len(all_states)]


def test_lerobot_export_loads_with_lerobots_dataset_class(tiny_datasets, tmp_path):
    lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset",
                                          reason="lerobot is not installed (it needs Python >= 3.12 or torch < 2.11)")
    dataset = tiny_datasets["staubli_tx60"]
    export(dataset, tmp_path / "lr", fmt="lerobot", progress=False)
    ds = lerobot_dataset.LeRobotDataset("dtsim/staubli_tx60", root=tmp_path / "lr")
    runs = [r for s in SPLITS for r in _runs_by_split(dataset)[s]]
    assert ds.num_episodes == len(runs) and ds.num_frames == sum(r.time.size for r in runs)
    item = ds[0]
    np.testing.assert_array_equal(item["observation.state"].numpy(), runs[0].channels[0].astype(np.float32))
    assert item["task"] == "staubli_tx60 run"


def test_lerobot_refuses_a_frame_rate_that_is_not_whole(tiny_datasets, tmp_path, capsys):
    dataset = tiny_datasets["point_machine_degradation"]  # dt = 4320 s
    code, err = _dtsim(capsys, "export", str(dataset), "--format", "lerobot", "--out", str(tmp_path / "lr"))
    assert code == 2 and "whole number of steps per second" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "lr").exists() and not list(tmp_path.iterdir())


def test_cli_hf_export_and_missing_datasets_package(tiny_datasets, tmp_path, capsys, monkeypatch):
    dataset = tiny_datasets["staubli_tx60"]
    code, _ = _dtsim(capsys, "export", str(dataset), "--format", "hf", "--out", str(tmp_path / "hf"),
                     "--no-progress")
    assert code == 0 and (tmp_path / "hf" / "dataset_dict.json").exists()
    monkeypatch.setitem(__import__("sys").modules, "datasets", None)  # as if it were not installed
    code, err = _dtsim(capsys, "export", str(dataset), "--format", "lerobot", "--out", str(tmp_path / "lr"))
    assert code == 2 and "pip install 'dtsim[hf]'" in err and not (tmp_path / "lr").exists()
