"""Every registered system, through the same checks (dm_control style: tests run over the whole registry).

Each check is a function of a registry table, a system name and (where it reads data) the folder of that system's
tiny dataset generated with seed 7, so that a system registered only at test time (tests/test_adding_a_system.py)
goes through exactly the same checks. ``SYSTEM_CHECKS`` lists them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import h5py
import mujoco
import numpy as np
import pytest

from dtsim.generation.dataset import make_run
from dtsim.registry import load_system, preset
from dtsim.storage.shards import iter_dataset, read_header, shard_paths, validate_dataset
from dtsim.system import NO_MODEL, check_system
from generators import REGISTRY

SYSTEMS = sorted(REGISTRY)
SEED = 7  # the root seed of the tiny datasets (conftest.tiny_datasets)


def tiny_generator(table: dict[str, str], name: str) -> Any:
    module = load_system(table, name)
    return module.Generator(preset(module, "tiny"))


# ----------------------------------------------------------------------------------------------- the checks


def check_contract(table: dict[str, str], name: str, folder: Path) -> None:
    assert check_system(name, load_system(table, name)) == []


def check_seeded_and_randomised(table: dict[str, str], name: str, folder: Path) -> None:
    """The same seed gives the same arrays; another run of the same planned class differs."""
    gen = tiny_generator(table, name)
    a = make_run(gen, 11, 3)
    b = make_run(gen, 11, 3)
    np.testing.assert_array_equal(a.channels, b.channels)
    np.testing.assert_array_equal(a.step_class, b.step_class)
    # Another run of the same planned class (any other run where classes are known only after simulating): the
    # randomisation must make them differ.
    same_class = [i for i in range(4, gen.n_runs)
                  if gen.split_policy != "stratified" or gen.class_of(i) == gen.class_of(3)]
    c = make_run(gen, 11, same_class[0] if same_class else 4)
    assert a.channels.shape != c.channels.shape or not np.allclose(a.channels, c.channels)


def check_finite_and_labelled(table: dict[str, str], name: str, folder: Path) -> None:
    """No NaN or Inf; the planned class; steps labelled from the onset (permanent) or over each event (transient)."""
    gen = tiny_generator(table, name)
    for run in iter_dataset(folder):
        assert np.isfinite(run.channels).all()
        assert run.channels.shape == (run.time.size, len(gen.channels))
        if gen.split_policy == "stratified":
            assert run.class_id == gen.class_of(run.run_index)
        if run.fault["kind"] == "none":
            assert run.class_id == 0 and (run.step_class == 0).all()
            continue
        onset = run.fault["onset_index"]
        assert onset == round(run.fault["onset_time"] / gen.dt)
        assert (run.step_class[:onset] == 0).all()
        if "events" in run.fault:
            spans = [(e["onset_index"], e["n_samples"]) for e in run.fault["events"]]
            for start, n in spans:
                assert (run.step_class[start:start + n] == run.class_id).all()
            assert (run.step_class == run.class_id).sum() == sum(n for _, n in spans)
        elif run.fault["kind"] != "recorded":
            assert (run.step_class[onset:] == run.class_id).all()


def check_channels_named(table: dict[str, str], name: str, folder: Path) -> None:
    gen = tiny_generator(table, name)
    names = [c.name for c in gen.channels]
    assert len(set(names)) == len(names)
    assert all(c.unit and c.description and c.source and c.group for c in gen.channels)
    assert set(gen.default_inputs) <= set(names)
    assert all(e.unit and e.description for e in gen.extras_spec)


def check_round_trip(table: dict[str, str], name: str, folder: Path) -> None:
    """The validator passes the dataset; the reader gives back the header and the generator's own runs."""
    assert validate_dataset(folder) == []
    gen = tiny_generator(table, name)
    header = read_header(shard_paths(folder)[0])
    assert header["channel_names"] == [c.name for c in gen.channels]
    assert [c["unit"] for c in header["channels"]] == [c.unit for c in gen.channels]
    assert [(e["name"], e["unit"], tuple(e["columns"])) for e in header["extras"]] == sorted(
        (e.name, e.unit, e.columns) for e in gen.extras_spec)
    records = list(iter_dataset(folder))
    assert [r.run_index for r in records] == list(range(gen.n_runs))
    for record in records[:5]:
        run = make_run(gen, SEED, record.run_index)
        np.testing.assert_array_equal(record.channels, run.channels)
        np.testing.assert_array_equal(record.step_class, run.step_class)
        assert record.fault == run.fault
        assert sorted(record.extras) == sorted(run.extras)


def check_stored_model(table: dict[str, str], name: str, folder: Path) -> None:
    """``/meta/mjcf_xml``: the compiled, self-contained model that stepped the shard's runs (or says there was none).

    Every joint a run's ``replay`` names is a joint of that model, and every replayed channel is a channel.
    """
    gen = tiny_generator(table, name)
    records = {r.run_index: r for r in iter_dataset(folder)}
    for path in shard_paths(folder):
        with h5py.File(path, "r") as f:
            xml = f["meta/mjcf_xml"][()].decode()
            n_runs = int(f.attrs["n_runs"])
            assert f.attrs["mjcf_sha256"] == hashlib.sha256(xml.encode()).hexdigest()
            indices = [int(g.attrs["run_index"]) for g in f["runs"].values()]
        assert xml == gen.model_xml(n_runs)
        if xml.startswith(NO_MODEL):
            assert all(records[i].replay == {} for i in indices)
            continue
        assert "<include" not in xml  # self-contained: compiles from the string alone, no files beside it
        model = mujoco.MjModel.from_xml_string(xml)
        assert model.nbody > 1 and model.nu >= 1
        for i in indices:
            assert set(records[i].replay) <= {c.name for c in gen.channels}
            assert all(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0 for j in records[i].replay.values())


SYSTEM_CHECKS = (check_contract, check_seeded_and_randomised, check_finite_and_labelled, check_channels_named,
                 check_round_trip, check_stored_model)


@pytest.mark.parametrize("check", SYSTEM_CHECKS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("name", SYSTEMS)
def test_every_system_passes_the_system_checks(tiny_datasets, name, check):
    check(REGISTRY, name, tiny_datasets[name])


def test_the_contract_check_catches_a_broken_system():
    module = load_system(REGISTRY, "staubli_tx60")
    fake = SimpleNamespace(SYSTEM="other", Config=module.Config, PRESETS=module.PRESETS, DATASETS=("huge",),
                           Generator=module.Generator)
    problems = check_system("staubli_tx60", fake)
    assert any("SYSTEM" in p for p in problems) and any("'huge'" in p for p in problems)
