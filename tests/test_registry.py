"""Every registered system, through the same checks (dm_control style: tests run over the whole registry)."""

from __future__ import annotations

import numpy as np
import pytest

from dtsim.registry import load_system, preset
from dtsim.seeding import run_rng
from dtsim.shards import iter_dataset, read_header, shard_paths, validate_dataset
from generators import REGISTRY

SYSTEMS = sorted(REGISTRY)


@pytest.fixture(scope="module", params=SYSTEMS)
def system(request):
    module = load_system(REGISTRY, request.param)
    return module, module.Generator(preset(module, "tiny"))


def test_same_seed_same_arrays_and_runs_differ(system):
    _, gen = system
    a = gen.run(3, run_rng(11, 3))
    b = gen.run(3, run_rng(11, 3))
    np.testing.assert_array_equal(a.channels, b.channels)
    np.testing.assert_array_equal(a.step_class, b.step_class)
    # Same class, another run: the randomisation must make them differ.
    other = next((i for i in range(4, gen.n_runs) if gen.class_of(i) == gen.class_of(3)), 4)
    c = gen.run(other, run_rng(11, other))
    assert a.channels.shape != c.channels.shape or not np.allclose(a.channels, c.channels)


def test_runs_are_finite_and_labelled_by_their_fault(system):
    _, gen = system
    for run_index in sorted({next(i for i in range(gen.n_runs) if gen.class_of(i) == k) for k in
                             {gen.class_of(i) for i in range(gen.n_runs)}}):
        run = gen.run(run_index, run_rng(5, run_index))
        assert np.isfinite(run.channels).all()
        assert run.channels.shape == (run.time.size, len(gen.channels))
        assert run.class_id == gen.class_of(run_index)
        if run.fault["kind"] == "none":
            assert (run.step_class == run.class_id).all()
        else:
            onset = run.fault["onset_index"]
            assert onset == round(run.fault["onset_time"] / gen.dt)
            assert (run.step_class[:onset] == 0).all()
            if "events" in run.fault:  # transient faults: labelled over each event's span, nowhere else
                spans = [(e["onset_index"], e["n_samples"]) for e in run.fault["events"]]
                for start, n in spans:
                    assert (run.step_class[start:start + n] == run.class_id).all()
                assert (run.step_class == run.class_id).sum() == sum(n for _, n in spans)
            elif run.fault["kind"] == "recorded":  # real labels: whatever the operator switched on
                assert run.step_class[onset] == run.class_id
            else:
                assert (run.step_class[onset:] == run.class_id).all()


def test_channels_have_names_and_units(system):
    _, gen = system
    names = [c.name for c in gen.channels]
    assert len(set(names)) == len(names)
    assert all(c.unit and c.description and c.source for c in gen.channels)
    assert set(gen.default_inputs) <= set(names)


@pytest.mark.parametrize("name", SYSTEMS)
def test_round_trip_through_writer_reader_validator(tiny_datasets, name):
    folder = tiny_datasets[name]
    assert validate_dataset(folder) == []
    module = load_system(REGISTRY, name)
    gen = module.Generator(preset(module, "tiny"))
    header = read_header(shard_paths(folder)[0])
    assert header["channel_names"] == [c.name for c in gen.channels]
    assert [c["unit"] for c in header["channels"]] == [c.unit for c in gen.channels]
    records = list(iter_dataset(folder))
    assert [r.run_index for r in records] == list(range(gen.n_runs))
    for record in records[:5]:
        run = gen.run(record.run_index, run_rng(7, record.run_index))
        np.testing.assert_array_equal(record.channels, run.channels)
        np.testing.assert_array_equal(record.step_class, run.step_class)
        assert record.fault == run.fault
