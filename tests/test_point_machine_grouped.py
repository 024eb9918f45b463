"""Point machine study, seeds trained together: each grouped member is its ordinary model (forward, dropout masks,
gradients, BatchNorm statistics), a group of seeds trains as the seeds alone and as ``train``, and resumes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.grouped import GroupedLSTM
from training.point_machine import train as deep
from training.point_machine.models import MODELS, build_model, group_models

SHAPES = {"classification": (1, 1000, 5), "regression": (13, 20, 1)}  # a curve of 10 LSTM steps / segments


def _members(name: str, task: str, seeds=(0, 1, 2)):
    """Ordinary models built under their seeds and each one's dropout generator (the global state after it)."""
    channels, length, n_outputs = SHAPES[task]
    models, generators = [], []
    for seed in seeds:
        torch.manual_seed(seed)
        models.append(build_model(name, task, channels, length, n_outputs))
        generators.append(torch.Generator())
        generators[-1].set_state(torch.get_rng_state())
    return models, generators


def _ordinary_name(group, name: str) -> str:
    lstm = {n for n, m in group.named_modules() if isinstance(m, GroupedLSTM)}
    return f"{name}_l0" if name.rsplit(".", 1)[0] in lstm else name


@pytest.fixture
def float64():
    """float64 models: a max pooling's argmax cannot flip on a rounding difference, so gradients compare tightly."""
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(before)


@pytest.mark.parametrize("task", ["classification", "regression"])
@pytest.mark.parametrize("name", MODELS)
def test_grouped_member_is_its_ordinary_model_forward_dropout_and_gradients(name, task, float64):
    torch.set_num_threads(1)
    models, generators = _members(name, task)
    starts = [g.get_state() for g in generators]
    group = group_models(models, generators)
    channels, length, _ = SHAPES[task]
    x = torch.randn(3, 6, channels, length, generator=torch.Generator().manual_seed(5))
    group.eval()
    for m in models:
        m.eval()
    y = group(x)
    for g, m in enumerate(models):
        torch.testing.assert_close(y[g], m(x[g]), atol=1e-10, rtol=1e-10)
    group.train()
    for m in models:
        m.train()
    y = group(x)
    weights = torch.randn(y.shape, generator=torch.Generator().manual_seed(6))
    (y * weights).sum().backward()
    dropped = False
    for g, m in enumerate(models):
        torch.set_rng_state(starts[g])  # the ordinary model's dropout draws from the global generator
        yo = m(x[g])
        torch.testing.assert_close(y[g], yo, atol=1e-10, rtol=1e-10)  # the same dropout masks and batch statistics
        (yo * weights[g]).sum().backward()
        grads = dict(m.named_parameters())
        for pname, p in group.named_parameters():
            torch.testing.assert_close(p.grad[g], grads[_ordinary_name(group, pname)].grad, atol=1e-10, rtol=1e-10,
                                       msg=f"{pname} of member {g}")
        for key, value in group.member(g).state_dict().items():  # running statistics after one training batch
            torch.testing.assert_close(value, m.state_dict()[key], atol=1e-10, rtol=1e-10, msg=key)
        m.eval()
        dropped |= not torch.allclose(yo, m(x[g]))
    assert dropped  # training mode really dropped (the masks compared above were not all ones)


def _data(task: str, n: int = 24, seed: int = 3, dtype=np.float64):
    """Random records and labels, validation records of their own (validation losses soon stop improving)."""
    channels, length, n_outputs = SHAPES[task]
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n + 8, channels, length)).astype(dtype)
    y = rng.integers(0, n_outputs, n + 8) if task == "classification" else rng.random(n + 8)
    return (x[:n], y[:n]), (x[n:], y[n:]), n_outputs


KWARGS = {"max_epochs": 8, "patience": 1, "batch_size": 8, "progress": False}


@pytest.mark.parametrize(("name", "task"), [("cnn", "classification"), ("lstm", "regression"),
                                            ("cnn_lstm", "classification")])
def test_a_group_of_seeds_trains_as_each_seed_alone_and_as_train(name, task, float64):
    torch.set_num_threads(1)
    train_set, valid_set, n_outputs = _data(task)
    together = deep.train_group(name, task, train_set, valid_set, n_outputs=n_outputs, seeds=(0, 1, 2), **KWARGS)
    assert len({len(r.history["valid_loss"]) for r in together}) > 1  # the members stopped at different epochs
    for seed, member in enumerate(together):
        alone = deep.train_group(name, task, train_set, valid_set, n_outputs=n_outputs, seeds=(seed,), **KWARGS)[0]
        ordinary = deep.train(name, task, train_set, valid_set, n_outputs=n_outputs, seed=seed, **KWARGS)
        for other in (alone, ordinary):
            assert other.best_epoch == member.best_epoch
            np.testing.assert_allclose(other.history["valid_loss"], member.history["valid_loss"], rtol=1e-9)
            for (key, a), b in zip(member.model.state_dict().items(), other.model.state_dict().values(),
                                   strict=True):
                torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-9, msg=key)


def test_an_interrupted_group_resumes_to_bit_equal_weights(tmp_path, cut_training):
    torch.set_num_threads(1)
    train_set, valid_set, n_outputs = _data("regression", dtype=np.float32)
    kwargs = {"n_outputs": n_outputs, "seeds": (0, 1), "max_epochs": 3, "patience": 3, "batch_size": 8,
              "progress": False}
    reference = deep.train_group("cnn", "regression", train_set, valid_set, **kwargs)
    state, key = tmp_path / "cnn.state.pt", {"piece": "cnn", "seeds": [0, 1]}
    with pytest.raises(RuntimeError, match="cut after"), cut_training(5):  # three batches an epoch: into the second
        deep.train_group("cnn", "regression", train_set, valid_set, state_path=state, key=key, **kwargs)
    resumed = deep.train_group("cnn", "regression", train_set, valid_set, state_path=state, key=key, resume=True,
                               **kwargs)
    for a, b in zip(reference, resumed, strict=True):
        assert a.history["valid_loss"] == b.history["valid_loss"]
        for (name, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values(), strict=True):
            assert torch.equal(x, y), name  # BatchNorm running statistics included


def test_a_grouped_step_reuses_freed_memory_without_page_faults():
    resource = pytest.importorskip("resource")
    if not deep.keep_freed_memory():
        pytest.skip("not glibc's malloc")
    torch.set_num_threads(1)
    models, generators = _members("cnn", "classification")
    group = group_models(models, generators).train()
    x = torch.randn(3, 64, 1, 1000)  # activations of 6 MB, freed and allocated again in another order each step

    def step() -> int:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        group(x).sum().backward()
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    for _ in range(4):  # the heap grows to what a step needs
        step()
    assert sum(step() for _ in range(4)) < 6000  # glibc's defaults: 17,000-25,000 (freed blocks unmapped)
