"""The seed-grouped layers (:mod:`training.grouped`).

Each holds G ordinary layers' parameters on a leading member axis.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.autograd.function import once_differentiable
from torch.nn import functional as F  # noqa: N812 (torch's own alias)


def _stack(tensors: Sequence[torch.Tensor]) -> nn.Parameter:
    return nn.Parameter(torch.stack([t.detach() for t in tensors]).clone())


def _untouched_rng(device: torch.device) -> contextlib.AbstractContextManager:
    """A context whose draws (an ordinary layer's throw-away initialisation) leave torch's generators as they were."""
    return torch.random.fork_rng(devices=[device] if device.type == "cuda" else [])


def _same(modules: Sequence[nn.Module], *names: str) -> None:
    """Raise ValueError unless every module has the same value of every attribute in ``names``."""
    if not modules:
        raise ValueError("from_modules needs at least one module")
    for name in names:
        values = {repr(getattr(m, name)) for m in modules}
        if len(values) > 1:
            raise ValueError(f"from_modules: the modules differ in {name} ({', '.join(sorted(values))})")


# ------------------------------------------------------------------------------------------------ linear


class GroupedLinear(nn.Module):
    """G ``nn.Linear(in_features, out_features)``: weight (G, out, in), bias (G, out).

    Input (G, B, ..., in) -> (G, B, ..., out), one batched matmul.
    """

    def __init__(self, in_features: int, out_features: int, groups: int, bias: bool = True):
        super().__init__()
        self.in_features, self.out_features, self.groups = in_features, out_features, groups
        self.weight = nn.Parameter(torch.empty(groups, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(groups, out_features)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Each member initialised as ``nn.Linear.reset_parameters`` does, member after member."""
        with torch.no_grad():
            for g in range(self.groups):
                nn.init.kaiming_uniform_(self.weight[g], a=math.sqrt(5))
                if self.bias is not None:
                    bound = 1 / math.sqrt(self.in_features) if self.in_features > 0 else 0.0
                    nn.init.uniform_(self.bias[g], -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, B, ..., in) -> (G, B, ..., out)."""
        flat = x.reshape(self.groups, -1, self.in_features)
        w = self.weight.transpose(1, 2)
        y = torch.bmm(flat, w) if self.bias is None else torch.baddbmm(self.bias.unsqueeze(1), flat, w)
        return y.view(*x.shape[:-1], self.out_features)

    @classmethod
    def from_modules(cls, modules: Sequence[nn.Linear]) -> GroupedLinear:
        """G ordinary linear layers stacked (their weights copied)."""
        _same(modules, "in_features", "out_features")
        has_bias = modules[0].bias is not None
        if any((m.bias is not None) != has_bias for m in modules):
            raise ValueError("from_modules: the modules differ in bias")
        layer = cls(modules[0].in_features, modules[0].out_features, len(modules), has_bias)
        layer.weight = _stack([m.weight for m in modules])
        if has_bias:
            layer.bias = _stack([m.bias for m in modules])
        return layer.to(modules[0].weight.device)

    def member(self, g: int) -> nn.Linear:
        """An ordinary ``nn.Linear`` holding member g's weights (a copy)."""
        with _untouched_rng(self.weight.device):
            layer = nn.Linear(self.in_features, self.out_features, bias=self.bias is not None,
                              device=self.weight.device)
        layer.load_state_dict(member_state(self, g))
        return layer

    def extra_repr(self) -> str:
        """The sizes shown by ``repr``."""
        return f"{self.in_features}, {self.out_features}, groups={self.groups}, bias={self.bias is not None}"


# --------------------------------------------------------------------------------------------- recurrent


class _GroupedRecurrent(nn.Module):
    """Shared parts of GroupedGRU and GroupedLSTM: parameters in PyTorch's gate order, stacking, members."""

    n_gates = 0
    ordinary: type[nn.RNNBase] = nn.RNNBase

    def __init__(self, input_size: int, hidden_size: int, groups: int):
        super().__init__()
        self.input_size, self.hidden_size, self.groups = input_size, hidden_size, groups
        width = self.n_gates * hidden_size
        self.weight_ih = nn.Parameter(torch.empty(groups, width, input_size))
        self.weight_hh = nn.Parameter(torch.empty(groups, width, hidden_size))
        self.bias_ih = nn.Parameter(torch.empty(groups, width))
        self.bias_hh = nn.Parameter(torch.empty(groups, width))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Each member initialised as ``nn.GRU`` / ``nn.LSTM`` does (uniform +-1/sqrt(hidden)), member after member."""
        bound = 1.0 / math.sqrt(self.hidden_size) if self.hidden_size > 0 else 0.0
        with torch.no_grad():
            for g in range(self.groups):
                for p in (self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh):
                    nn.init.uniform_(p[g], -bound, bound)

    @classmethod
    def from_modules(cls, modules: Sequence[nn.RNNBase]) -> _GroupedRecurrent:
        """G ordinary one-layer, unidirectional recurrent layers with biases, stacked (their weights copied)."""
        _same(modules, "input_size", "hidden_size")
        for m in modules:
            if not isinstance(m, cls.ordinary) or m.num_layers != 1 or m.bidirectional or not m.bias or m.proj_size:
                raise ValueError(f"from_modules: {cls.__name__} stacks one-layer, unidirectional "
                                 f"{cls.ordinary.__name__} layers with biases and no projection, not {m}")
        layer = cls(modules[0].input_size, modules[0].hidden_size, len(modules))
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            setattr(layer, name, _stack([getattr(m, f"{name}_l0") for m in modules]))
        return layer.to(modules[0].weight_ih_l0.device)

    def member(self, g: int) -> nn.RNNBase:
        """An ordinary batch-first layer (``nn.GRU`` / ``nn.LSTM``) holding member g's weights (a copy)."""
        with _untouched_rng(self.weight_ih.device):
            layer = self.ordinary(self.input_size, self.hidden_size, batch_first=True, device=self.weight_ih.device)
        layer.load_state_dict({f"{k}_l0": v for k, v in member_state(self, g).items()})
        return layer

    def extra_repr(self) -> str:
        """The sizes shown by ``repr``."""
        return f"{self.input_size}, {self.hidden_size}, groups={self.groups}"


class _GRUSequence(torch.autograd.Function):
    """One GRU layer of G members over a whole sequence, forward and backward written out (no autograd graph).

    Forward: the input projection of every step in one batched matmul, then one batched matmul per step, every
    elementwise step in place into (G, T, B, .) buffers. ``tanh(a)`` is computed as ``2 * sigmoid(2 a) - 1`` (the
    new-gate rows doubled once per call): on the CPU torch's ``sigmoid`` is several times faster than its ``tanh``
    at these sizes, and the two agree to float32 rounding. Backward: backpropagation through time with one batched
    matmul per step; each weight gradient of the whole sequence in one batched matmul at the end. The step
    gradients sit in one (G, T, B, 4h) buffer ordered (new * reset, reset, update, new), so that its first 3h
    columns are the gradient of ``W_hh h`` (with ``W_hh``'s rows in the order new, reset, update) and its last 3h
    the gradient of ``W_ih x`` in PyTorch's order, both without a copy.
    """

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh):  # noqa: ANN001, ANN205, D102 (torch's protocol)
        g, b, t_len, n_in = x.shape
        n_h = w_hh.shape[2]
        scale = x.new_ones(3 * n_h, 1)
        scale[2 * n_h:] = 2.0
        xs = x.transpose(1, 2).reshape(g, t_len * b, n_in)
        gi = torch.baddbmm(b_ih.unsqueeze(1) * scale.T, xs, (w_ih * scale).transpose(1, 2)).view(g, t_len, b, -1)
        w, bias = (w_hh * scale).transpose(1, 2), b_hh.unsqueeze(1) * scale.T
        rz, new, ghn, diff, y = (x.new_empty(g, t_len, b, k * n_h) for k in (2, 1, 1, 1, 1))
        gi_rz, gi_n = gi[..., :2 * n_h].unbind(1), gi[..., 2 * n_h:].unbind(1)
        rz_t, r_t, z_t = rz.unbind(1), rz[..., :n_h].unbind(1), rz[..., n_h:].unbind(1)
        new_t, ghn_t, diff_t, y_t = new.unbind(1), ghn.unbind(1), diff.unbind(1), y.unbind(1)
        minus_one = x.new_full((), -1.0)
        h = x.new_zeros(g, b, n_h)
        for t in range(t_len):
            gh_rz, gh_n = torch.baddbmm(bias, h, w).split((2 * n_h, n_h), dim=-1)
            torch.add(gi_rz[t], gh_rz, out=rz_t[t]).sigmoid_()
            ghn_t[t].copy_(gh_n)
            torch.addcmul(gi_n[t], r_t[t], gh_n, out=new_t[t]).sigmoid_()
            torch.add(minus_one, new_t[t], alpha=2.0, out=new_t[t])  # tanh of the new gate's input
            torch.sub(h, new_t[t], out=diff_t[t])
            h = torch.addcmul(new_t[t], z_t[t], diff_t[t], out=y_t[t])
        ctx.save_for_backward(xs, w_ih, w_hh, y, rz, new, ghn, diff)
        ctx.x_shape = x.shape
        return y

    @staticmethod
    @once_differentiable
    def backward(ctx, dy):  # noqa: ANN001, ANN205, D102
        xs, w_ih, w_hh, y, rz, new, ghn, diff = ctx.saved_tensors
        g, t_len, b, n_h = y.shape
        dy_t = dy.contiguous().unbind(1)
        z = rz[..., n_h:]
        dsig = torch.addcmul(rz, rz, rz, value=-1.0)  # sigmoid' = s (1 - s)
        d_new = ((1.0 - z) * torch.addcmul(torch.ones_like(new), new, new, value=-1.0)).unbind(1)
        d_z = (diff * dsig[..., n_h:]).unbind(1)  # dh / d(update gate input)
        d_r = (ghn * dsig[..., :n_h]).mul_(0.5).unbind(1)  # d(new gate input) / d(reset); ghn is 2 (W_hn h + b_hn)
        r_t, z_t = rz[..., :n_h].unbind(1), z.unbind(1)
        steps = y.new_empty(g, t_len, b, 4 * n_h)  # (new * reset, reset, update, new) gate-input gradients
        s_nr, s_r, s_z, s_n = (steps[..., k * n_h:(k + 1) * n_h].unbind(1) for k in range(4))
        s_hh = steps[..., :3 * n_h].unbind(1)
        w_nrz = torch.cat((w_hh[:, 2 * n_h:], w_hh[:, :2 * n_h]), dim=1)
        dh = dy_t[t_len - 1]
        for t in range(t_len - 1, -1, -1):
            torch.mul(dh, d_new[t], out=s_n[t])
            torch.mul(dh, d_z[t], out=s_z[t])
            torch.mul(s_n[t], d_r[t], out=s_r[t])
            torch.mul(s_n[t], r_t[t], out=s_nr[t])
            if t:
                dh = torch.baddbmm(torch.addcmul(dy_t[t - 1], dh, z_t[t]), s_hh[t], w_nrz)
        flat = steps.view(g, t_len * b, 4 * n_h)
        dgi = flat[..., n_h:]
        # h_0 = 0: the gradient of W_hh is the sum over steps 2..T of (step gradient)^T h_{t-1}
        later = steps[:, 1:, :, :3 * n_h].reshape(g, (t_len - 1) * b, 3 * n_h)
        dw_nrz = torch.bmm(later.transpose(1, 2), y[:, :-1].reshape(g, (t_len - 1) * b, n_h))
        db_nrz = flat[..., :3 * n_h].sum(1)
        dw_hh = torch.cat((dw_nrz[:, n_h:], dw_nrz[:, :n_h]), dim=1)
        db_hh = torch.cat((db_nrz[:, n_h:], db_nrz[:, :n_h]), dim=1)
        dw_ih = torch.bmm(xs.transpose(1, 2), dgi).transpose(1, 2)  # (x^T dgi)^T: the fast order for a narrow x
        dx = None
        if ctx.needs_input_grad[0]:
            dx = torch.bmm(dgi, w_ih).view(g, t_len, b, -1).transpose(1, 2).reshape(ctx.x_shape)
        return dx, dw_ih, dw_hh, dgi.sum(1), db_hh


class GroupedGRU(_GroupedRecurrent):
    """G one-layer ``nn.GRU(input_size, hidden_size, batch_first=True)``.

    Parameters ``weight_ih`` (G, 3h, in), ``weight_hh`` (G, 3h, h), ``bias_ih`` and ``bias_hh`` (G, 3h), gates in
    PyTorch's order (reset, update, new): member g's slices are an ``nn.GRU`` layer's ``*_l0`` parameters.
    Input (G, B, T, in) -> (y (G, B, T, h), None); the initial state is zero. Forward and backward of the whole
    sequence are written out (the input projection in one batched matmul, then one per step).
    """

    n_gates = 3
    ordinary = nn.GRU

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, None]:
        """(G, B, T, in) -> (outputs of every step (G, B, T, h), None)."""
        y = _GRUSequence.apply(x, self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh)
        return y.transpose(1, 2), None


class GroupedLSTM(_GroupedRecurrent):
    """G one-layer ``nn.LSTM(input_size, hidden_size, batch_first=True)``.

    Parameters ``weight_ih`` (G, 4h, in), ``weight_hh`` (G, 4h, h), ``bias_ih`` and ``bias_hh`` (G, 4h), gates in
    PyTorch's order (input, forget, cell, output): member g's slices are an ``nn.LSTM`` layer's ``*_l0`` parameters.
    Input (G, B, T, in) -> (y (G, B, T, h), None); the initial states are zero.

    Each member's whole sequence goes through PyTorch's own LSTM kernel (``torch.lstm``: one fused oneDNN op on the
    CPU, cuDNN on CUDA), one call per member; everything around it is grouped. On the project's CPU this measured
    faster than an LSTM written out as :class:`GroupedGRU` is (batched matmuls over the members, about 34,700 against
    25,800 member-samples/s for the TX60 classifier at G = 3, one thread), which is not so for the GRU, whose
    PyTorch CPU kernel is not fused.
    """

    n_gates = 4
    ordinary = nn.LSTM

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, None]:
        """(G, B, T, in) -> (outputs of every step (G, B, T, h), None)."""
        h0 = x.new_zeros(1, x.shape[1], self.hidden_size)
        weights = zip(self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh, strict=True)
        outputs = [torch.lstm(x[g], (h0, h0), params, True, 1, 0.0, self.training, False, True)[0]
                   for g, params in enumerate(weights)]
        return torch.stack(outputs), None


# ---------------------------------------------------------------------------------------------- conv / bn


class GroupedConv1d(nn.Module):
    """G ``nn.Conv1d(in_channels, out_channels, kernel_size, stride, padding, bias=bias)``.

    Weight (G, out, in, kernel), bias (G, out). Input (G, B, C, L) -> (G, B, C', L'): one convolution with
    ``groups=G`` over the members' channels side by side (a grouped convolution is G independent ones).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int | str = 0, bias: bool = True, groups: int = 1):
        super().__init__()
        self.in_channels, self.out_channels, self.kernel_size = in_channels, out_channels, kernel_size
        self.stride, self.padding, self.groups = stride, padding, groups
        self.weight = nn.Parameter(torch.empty(groups, out_channels, in_channels, kernel_size))
        self.bias = nn.Parameter(torch.empty(groups, out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Each member initialised as ``nn.Conv1d.reset_parameters`` does, member after member."""
        fan_in = self.in_channels * self.kernel_size
        with torch.no_grad():
            for g in range(self.groups):
                nn.init.kaiming_uniform_(self.weight[g], a=math.sqrt(5))
                if self.bias is not None and fan_in:
                    nn.init.uniform_(self.bias[g], -1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, B, C, L) -> (G, B, C', L')."""
        g, b, c, length = x.shape
        side = x.transpose(0, 1).reshape(b, g * c, length)
        weight = self.weight.reshape(g * self.out_channels, self.in_channels, self.kernel_size)
        bias = None if self.bias is None else self.bias.reshape(-1)
        y = F.conv1d(side, weight, bias, self.stride, self.padding, 1, g)
        return y.view(b, g, self.out_channels, -1).transpose(0, 1)

    @classmethod
    def from_modules(cls, modules: Sequence[nn.Conv1d]) -> GroupedConv1d:
        """G ordinary ``nn.Conv1d`` (zero padding mode, no dilation, no channel groups) stacked (weights copied)."""
        _same(modules, "in_channels", "out_channels", "kernel_size", "stride", "padding")
        first = modules[0]
        has_bias = first.bias is not None
        for m in modules:
            if m.dilation != (1,) or m.groups != 1 or m.padding_mode != "zeros" or (m.bias is not None) != has_bias:
                raise ValueError(f"from_modules: GroupedConv1d stacks equal Conv1d layers with zero padding, no "
                                 f"dilation and no channel groups, not {m}")
        padding = first.padding if isinstance(first.padding, str) else first.padding[0]
        layer = cls(first.in_channels, first.out_channels, first.kernel_size[0], first.stride[0], padding,
                    has_bias, len(modules))
        layer.weight = _stack([m.weight for m in modules])
        if has_bias:
            layer.bias = _stack([m.bias for m in modules])
        return layer.to(first.weight.device)

    def member(self, g: int) -> nn.Conv1d:
        """An ordinary ``nn.Conv1d`` holding member g's weights (a copy)."""
        with _untouched_rng(self.weight.device):
            layer = nn.Conv1d(self.in_channels, self.out_channels, self.kernel_size, self.stride, self.padding,
                              bias=self.bias is not None, device=self.weight.device)
        layer.load_state_dict(member_state(self, g))
        return layer

    def extra_repr(self) -> str:
        """The sizes shown by ``repr``."""
        return (f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, stride={self.stride}, "
                f"padding={self.padding}, bias={self.bias is not None}, groups={self.groups}")


class GroupedBatchNorm1d(nn.Module):
    """G ``nn.BatchNorm1d(num_features, eps, momentum)``: per-member batch statistics and running statistics.

    Input (G, B, C, L) or (G, B, C). Parameters ``weight``, ``bias`` and buffers ``running_mean``, ``running_var``
    (G, C), ``num_batches_tracked`` (G,). One ``batch_norm`` over the members' channels side by side.
    """

    def __init__(self, num_features: int, groups: int, eps: float = 1e-5, momentum: float | None = 0.1,
                 affine: bool = True, track_running_stats: bool = True):
        super().__init__()
        self.num_features, self.groups, self.eps, self.momentum = num_features, groups, eps, momentum
        self.affine, self.track_running_stats = affine, track_running_stats
        self.weight = nn.Parameter(torch.ones(groups, num_features)) if affine else None
        self.bias = nn.Parameter(torch.zeros(groups, num_features)) if affine else None
        if track_running_stats:
            self.register_buffer("running_mean", torch.zeros(groups, num_features))
            self.register_buffer("running_var", torch.ones(groups, num_features))
            self.register_buffer("num_batches_tracked", torch.zeros(groups, dtype=torch.long))
        else:
            self.running_mean = self.running_var = self.num_batches_tracked = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, B, C, L) or (G, B, C) -> the same shape, each member normalised with its own statistics."""
        if x.dim() not in (3, 4):
            raise ValueError(f"GroupedBatchNorm1d expects (G, B, C) or (G, B, C, L), got {tuple(x.shape)}")
        g, b = x.shape[:2]
        side = x.transpose(0, 1).reshape(b, g * self.num_features, *x.shape[3:])
        momentum = 0.0 if self.momentum is None else self.momentum
        if self.training and self.track_running_stats:
            self.num_batches_tracked.add_(1)
            if self.momentum is None:  # cumulative average, as nn.BatchNorm1d (members step together)
                momentum = 1.0 / float(self.num_batches_tracked[0])
        use_batch = self.training or not self.track_running_stats
        y = F.batch_norm(side, None if self.running_mean is None else self.running_mean.view(-1),
                         None if self.running_var is None else self.running_var.view(-1),
                         None if self.weight is None else self.weight.reshape(-1),
                         None if self.bias is None else self.bias.reshape(-1), use_batch, momentum, self.eps)
        return y.view(b, g, *x.shape[2:]).transpose(0, 1)

    @classmethod
    def from_modules(cls, modules: Sequence[nn.BatchNorm1d]) -> GroupedBatchNorm1d:
        """G ordinary ``nn.BatchNorm1d`` stacked (parameters and running statistics copied)."""
        _same(modules, "num_features", "eps", "momentum", "affine", "track_running_stats")
        first = modules[0]
        layer = cls(first.num_features, len(modules), first.eps, first.momentum, first.affine,
                    first.track_running_stats)
        state = first.state_dict()
        if state:
            layer.to(next(iter(state.values())).device)
        with torch.no_grad():
            for name, value in layer.state_dict().items():
                value.copy_(torch.stack([m.state_dict()[name] for m in modules]))
        return layer

    def member(self, g: int) -> nn.BatchNorm1d:
        """An ordinary ``nn.BatchNorm1d`` holding member g's parameters and running statistics (a copy)."""
        layer = nn.BatchNorm1d(self.num_features, self.eps, self.momentum, self.affine, self.track_running_stats)
        state = member_state(self, g)
        layer.load_state_dict(state)
        return layer.to(next(iter(state.values())).device) if state else layer

    def extra_repr(self) -> str:
        """The sizes shown by ``repr``."""
        return f"{self.num_features}, groups={self.groups}, eps={self.eps}, momentum={self.momentum}"


class GroupedDropout(nn.Module):
    """Dropout with one ``torch.Generator`` per member: member g's mask is drawn only from ``generators[g]``.

    Input (G, B, ...); in training each kept element is scaled by 1 / (1 - p), as ``nn.Dropout``; identity in eval.
    The generators are the caller's (save and restore their states with the training state: ``fit_group``'s
    ``generators``); each must live on the input's device.
    """

    def __init__(self, p: float, generators: Sequence[torch.Generator]):
        super().__init__()
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"dropout probability {p!r} is out of range [0, 1]")
        self.p, self.generators = p, list(generators)
        self.groups = len(self.generators)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, B, ...) -> the same shape, member g masked with generator g's draws."""
        if not self.training or self.p == 0.0:
            return x
        if self.p == 1.0:
            return x * 0.0
        keep = torch.empty_like(x)
        for g, generator in enumerate(self.generators):
            keep[g].bernoulli_(1.0 - self.p, generator=generator)
        return x * keep.div_(1.0 - self.p)

    @classmethod
    def from_modules(cls, modules: Sequence[nn.Dropout], generators: Sequence[torch.Generator]) -> GroupedDropout:
        """G ordinary ``nn.Dropout`` of one probability, member g's masks drawn from ``generators[g]``."""
        _same(modules, "p")
        if len(generators) != len(modules):
            raise ValueError(f"from_modules: {len(generators)} generators for {len(modules)} dropout layers")
        return cls(modules[0].p, generators)

    def member(self, g: int) -> nn.Dropout:
        """An ordinary ``nn.Dropout(p)`` (its masks come from torch's global generator)."""
        return nn.Dropout(self.p)

    def extra_repr(self) -> str:
        """The sizes shown by ``repr``."""
        return f"p={self.p}, groups={self.groups}"


def member_state(module: nn.Module, g: int) -> dict[str, torch.Tensor]:
    """Member g's slice (a detached copy) of every entry of a grouped module's state dict.

    Raises:
        ValueError: an entry without a leading member axis (every entry of a grouped model has one).
    """
    out = {}
    for name, value in module.state_dict().items():
        if value.dim() == 0:
            raise ValueError(f"state entry {name!r} has no member axis")
        out[name] = value[g].detach().clone()
    return out
