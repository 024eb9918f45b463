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
