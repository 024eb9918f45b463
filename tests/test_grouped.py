"""Seed-grouped layers and training (training.grouped): each member computes what its ordinary layer computes,
forward and backward; fit_group stops, restores and resumes per member; a group of seeds trains as its seeds alone."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from training import grouped

G = 3


def _members(make, seeds=range(G)):
    out = []
    for s in seeds:
        torch.manual_seed(s)
        out.append(make())
    return out


def _compare(ordinary: list[nn.Module], layer: nn.Module, x: torch.Tensor, run_ordinary, run_grouped,
             atol: float = 1e-5) -> None:
    """Member g's output and the gradients of its input and parameters equal its ordinary layer's on x[g]."""
    xg = x.clone().requires_grad_(True)
    y = run_grouped(layer, xg)
    weights = torch.randn_like(y)  # a random linear loss reaches every output element
    (y * weights).sum().backward()
    names = [n for n, _ in layer.named_parameters()]
    for g, module in enumerate(ordinary):
        xo = x[g].clone().requires_grad_(True)
        yo = run_ordinary(module, xo)
        torch.testing.assert_close(y[g], yo, atol=atol, rtol=1e-5)
        (yo * weights[g]).sum().backward()
        torch.testing.assert_close(xg.grad[g], xo.grad, atol=atol, rtol=1e-5)
        grads = {n: p.grad for n, p in module.named_parameters()}
        for name in names:
            mine = getattr(layer, name).grad[g]
            theirs = grads.get(name, grads.get(f"{name}_l0"))
            torch.testing.assert_close(mine, theirs, atol=atol, rtol=1e-5, msg=f"{name} of member {g}")


def test_grouped_linear_member_equals_its_linear():
    torch.manual_seed(10)
    ordinary = _members(lambda: nn.Linear(7, 5))
    layer = grouped.GroupedLinear.from_modules(ordinary)
    assert layer.weight.shape == (G, 5, 7) and layer.bias.shape == (G, 5)
    x = torch.randn(G, 4, 6, 7)
    _compare(ordinary, layer, x, lambda m, v: m(v), lambda m, v: m(v))
    back = layer.member(1)
    assert torch.equal(back.weight, ordinary[1].weight) and torch.equal(back.bias, ordinary[1].bias)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_grouped_recurrent_member_equals_its_layer_forward_and_backward(cell):
    ordinary_cls, grouped_cls = {"gru": (nn.GRU, grouped.GroupedGRU), "lstm": (nn.LSTM, grouped.GroupedLSTM)}[cell]
    ordinary = _members(lambda: ordinary_cls(5, 8, batch_first=True))
    layer = grouped_cls.from_modules(ordinary)
    n_gates = 3 if cell == "gru" else 4
    assert layer.weight_ih.shape == (G, n_gates * 8, 5) and layer.weight_hh.shape == (G, n_gates * 8, 8)
    torch.manual_seed(11)
    x = torch.randn(G, 6, 7, 5)
    _compare(ordinary, layer, x, lambda m, v: m(v)[0], lambda m, v: m(v)[0])
    assert layer(x)[1] is None
    back = layer.member(2)
    assert isinstance(back, ordinary_cls) and back.batch_first
    assert all(torch.equal(a, b) for a, b in zip(back.state_dict().values(), ordinary[2].state_dict().values(),
                                                 strict=True))


def test_grouped_recurrent_reset_initialises_member_after_member():
    torch.manual_seed(3)
    layer = grouped.GroupedGRU(4, 6, 2)
    torch.manual_seed(3)
    first, second = nn.GRU(4, 6, batch_first=True), nn.GRU(4, 6, batch_first=True)
    for g, m in enumerate((first, second)):
        assert torch.equal(layer.weight_hh[g], m.weight_hh_l0) and torch.equal(layer.bias_ih[g], m.bias_ih_l0)


def test_grouped_conv1d_member_equals_its_conv():
    ordinary = _members(lambda: nn.Conv1d(2, 4, 5, stride=2, padding=2))
    layer = grouped.GroupedConv1d.from_modules(ordinary)
    assert layer.weight.shape == (G, 4, 2, 5)
    torch.manual_seed(12)
    x = torch.randn(G, 3, 2, 31)
    _compare(ordinary, layer, x, lambda m, v: m(v), lambda m, v: m(v))
    assert isinstance(layer.member(0), nn.Conv1d) and torch.equal(layer.member(0).weight, ordinary[0].weight)
    with pytest.raises(ValueError, match="differ in kernel_size"):
        grouped.GroupedConv1d.from_modules([nn.Conv1d(2, 4, 5), nn.Conv1d(2, 4, 3)])


@pytest.mark.parametrize("shape", [(G, 8, 4, 9), (G, 8, 4)])
def test_grouped_batch_norm_member_equals_its_batch_norm(shape):
    ordinary = _members(lambda: nn.BatchNorm1d(4))
    for g, m in enumerate(ordinary):  # distinct affine parameters and running statistics per member
        with torch.no_grad():
            m.weight.uniform_(0.5, 1.5), m.bias.uniform_(-1, 1), m.running_mean.fill_(0.1 * g)
    layer = grouped.GroupedBatchNorm1d.from_modules(ordinary)
    torch.manual_seed(13)
    x = torch.randn(*shape) * torch.arange(1.0, G + 1).view(G, *[1] * (len(shape) - 1))  # per-member scales
    _compare(ordinary, layer, x, lambda m, v: m(v), lambda m, v: m(v))
    for g, m in enumerate(ordinary):  # running statistics updated per member in training
        torch.testing.assert_close(layer.running_mean[g], m.running_mean)
        torch.testing.assert_close(layer.running_var[g], m.running_var)
        assert int(layer.num_batches_tracked[g]) == int(m.num_batches_tracked) == 1
    layer.eval()
    for m in ordinary:
        m.eval()
    y = layer(x)
    for g, m in enumerate(ordinary):
        torch.testing.assert_close(y[g], m(x[g]))
    back = layer.member(1)
    assert torch.equal(back.running_var, ordinary[1].running_var) and back.num_batches_tracked.dim() == 0


def test_grouped_dropout_mask_of_a_member_comes_only_from_its_generator():
    x = torch.ones(G, 50, 20)
    layer = grouped.GroupedDropout(0.3, [torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    y = layer(x)
    alone = grouped.GroupedDropout(0.3, [torch.Generator().manual_seed(6)])(x[1:2])
    assert torch.equal(y[1], alone[0])  # the other members' draws do not shift member 1's mask
    assert not torch.equal(y[0], y[1])
    kept = (y > 0).float().mean().item()
    assert 0.6 < kept < 0.8 and torch.allclose(y[y > 0], torch.tensor(1 / 0.7))
    layer.eval()
    assert torch.equal(layer(x), x)
    again = grouped.GroupedDropout.from_modules([nn.Dropout(0.3)] * G,
                                                [torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    assert torch.equal(again(x), y) and isinstance(again.member(0), nn.Dropout)


def _regression(groups: int, seed: int = 0):
    """A grouped linear model, its Adam, a train_epoch drawing its batches from a generator, and fixed data."""
    torch.manual_seed(seed)
    model = grouped.GroupedLinear(4, 1, groups)
    optimiser = torch.optim.Adam(model.parameters(), lr=0.05)
    draw = torch.Generator().manual_seed(seed)
    x, w = torch.randn(64, 4), torch.tensor([[1.0], [-2.0], [0.5], [3.0]])
    y = x @ w
    calls = []

    def train_epoch(epoch: int) -> dict:
        calls.append(epoch)
        idx = torch.randint(0, 64, (groups, 16), generator=draw)
        each = ((model(x[idx]) - y[idx]) ** 2).mean(dim=(1, 2))
        optimiser.zero_grad()
        each.sum().backward()
        optimiser.step()
        return {"train_loss": each.detach()}

    return model, optimiser, train_epoch, draw, calls


def test_fit_group_stops_each_member_on_its_own_and_restores_its_best_weights():
    model, optimiser, train_epoch, draw, calls = _regression(2)
    # member 0's validation loss only gets worse after epoch 1; member 1's improves every epoch
    schedule = {0: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], 1: [8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0]}
    best_states, moved = {}, {}

    def validate() -> dict:
        epoch = len(calls)
        moved[epoch] = grouped.member_state(model, 0)
        return {"valid_loss": [schedule[0][epoch - 1], schedule[1][epoch - 1]]}

    def on_best(g: int, result) -> None:
        best_states[(g, result.best_epoch)] = grouped.member_state(model, g)

    results = grouped.fit_group(model, optimiser, train_epoch, validate, groups=2, max_epochs=8, patience=3,
                                generators={"draw": draw}, on_best=on_best)
    first, second = results
    assert (first.best_epoch, first.epochs_run, first.stopped_early) == (1, 4, True)
    assert (second.best_epoch, second.epochs_run, second.stopped_early) == (8, 8, False)
    assert first.history["valid_loss"] == schedule[0][:4] and len(second.history["valid_loss"]) == 8
    assert calls == list(range(1, 9))  # the group trains until its last member stops
    final = grouped.member_state(model, 0)
    assert torch.equal(final["weight"], best_states[(0, 1)]["weight"])  # member 0 keeps its epoch-1 weights
    assert not torch.equal(final["weight"], moved[8]["weight"])  # though it rode along (and moved) until epoch 8
    assert torch.equal(grouped.member_state(model, 1)["weight"], best_states[(1, 8)]["weight"])
    assert not model.training


def test_fit_group_ends_when_every_member_has_stopped():
    model, optimiser, train_epoch, _, calls = _regression(2)
    results = grouped.fit_group(model, optimiser, train_epoch, lambda: {"valid_loss": [1.0 + len(calls)] * 2},
                                groups=2, max_epochs=20, patience=2)
    assert calls == [1, 2, 3] and [r.epochs_run for r in results] == [3, 3]


def test_fit_group_resumes_bit_equal_after_an_interruption(tmp_path):
    x_valid = torch.randn(32, 4)

    def run(state, cut_at=None, resume=False):
        model, optimiser, train_epoch, draw, calls = _regression(3, seed=4)

        def epoch_or_cut(epoch: int) -> dict:
            if epoch == cut_at:
                raise RuntimeError("cut")
            return train_epoch(epoch)

        def validate() -> dict:
            with torch.no_grad():
                return {"valid_loss": (model(x_valid.expand(3, -1, -1)) ** 2).mean(dim=(1, 2))}

        results = grouped.fit_group(model, optimiser, epoch_or_cut, validate, groups=3, max_epochs=6, patience=6,
                                    generators={"draw": draw}, state_path=state, resume=resume, key={"k": 1})
        return model, results

    reference, ref_results = run(None)
    state = tmp_path / "state.pt"
    with pytest.raises(RuntimeError, match="cut"):
        run(state, cut_at=4)
    resumed, results = run(state, resume=True)
    assert [r.resumed_from for r in results] == [3, 3, 3]
    assert torch.equal(resumed.weight, reference.weight) and torch.equal(resumed.bias, reference.bias)
    for mine, theirs in zip(results, ref_results, strict=True):
        assert mine.history["valid_loss"] == theirs.history["valid_loss"] and mine.best_epoch == theirs.best_epoch
    with pytest.raises(ValueError, match="leading member axis"):
        grouped.fit_group(nn.Linear(2, 2), None, None, None, groups=3, max_epochs=1, patience=1)
