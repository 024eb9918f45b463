"""The three deep models of the point machine study (the paper's "Materials and Methods" and its Fig. 3).

Every model takes a batch shaped ``(batch, n_channels, length)`` float32: one channel of 4,000 min-max normalised
samples for a curve (classification), or the per-cycle feature vectors of a sliding window as channels
(``n_features`` channels, ``window`` cycles) for degradation forecasting. The output is ``(batch, n_outputs)``:
logits of the five classes (softmax lives in the cross-entropy loss) or the linear regression output.

The paper gives the filters, the LSTM widths, the dense widths of the 1D-CNN and the dropout; kernel sizes, pooling
factors, the LSTM's dense width and the CNN-LSTM's segment length are not given: the defaults here are our choice
(docs/point_machine_study.md) and all of them are constructor arguments. Initialisation as in the paper: He (Kaiming
normal, ReLU gain) for convolutions, Xavier (uniform) for dense layers; LSTM cells keep PyTorch's default.

``GroupedCNN1D``, ``GroupedLSTMNet`` and ``GroupedCNNLSTM`` are G such models (one per seed) trained together
(``training.grouped``): input ``(G, batch, n_channels, length)``, output ``(G, batch, n_outputs)``, member g
computing what its ordinary model computes. ``from_models`` stacks G ordinary models built under their seeds (so a
member's initialisation is the ordinary model's) and ``member(g)`` gives member g back as an ordinary model.
Their convolution blocks run channels-last (``GroupedConvFeatures``): about twice the training throughput of the
ordinary convolutional models on a CPU, for the same results.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (torch's own alias)

from training.grouped import (
    GroupedBatchNorm1d,
    GroupedConv1d,
    GroupedDropout,
    GroupedLinear,
    GroupedLSTM,
    member_state,
)


def init_weights(module: nn.Module) -> None:
    """He init for every Conv1d, Xavier for every Linear, zero biases (applied with ``Module.apply``)."""
    if isinstance(module, nn.Conv1d):
        nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Linear):
        nn.init.xavier_uniform_(module.weight)
        nn.init.zeros_(module.bias)


def conv_block(n_in: int, n_out: int, kernel: int, pool: int, stride: int = 1) -> nn.Sequential:
    """Conv1D + BatchNorm + ReLU + MaxPool: ``(B, n_in, L)`` -> ``(B, n_out, ~L // (stride * pool))``.

    Padding keeps ``L // stride`` samples after the convolution ('same' for stride 1).
    """
    layers: list[nn.Module] = [nn.Conv1d(n_in, n_out, kernel, stride=stride, padding=(kernel - stride + 1) // 2,
                                         bias=False),
                               nn.BatchNorm1d(n_out), nn.ReLU()]
    if pool > 1:
        layers.append(nn.MaxPool1d(pool, ceil_mode=True))  # ceil: short windows never pool to nothing
    return nn.Sequential(*layers)


class CNN1D(nn.Module):
    """1D-CNN: three conv blocks (32 -> 64 -> 128 filters), global average pooling, FC 128 and 64, dropout 0.3.

    Args:
        n_channels: input channels (1 for a curve, the number of per-cycle features for a window).
        n_outputs: 5 logits (classification) or 1 (regression).
        filters: filters of the three blocks (paper: 32, 64, 128).
        kernels: kernel size of each block, samples (our choice).
        strides: convolution stride of each block (our choice: 4 in the first block of a curve model, which
            keeps training affordable on a CPU; 1 elsewhere).
        pools: max-pooling factor after each block (our choice).
        dense: widths of the two fully connected layers (paper: 128, 64).
        dropout: dropout after each dense layer (paper: 0.3).
    """

    def __init__(self, n_channels: int = 1, n_outputs: int = 5, filters: tuple[int, ...] = (32, 64, 128),
                 kernels: tuple[int, ...] = (8, 5, 3), strides: tuple[int, ...] = (4, 1, 1),
                 pools: tuple[int, ...] = (2, 4, 4), dense: tuple[int, int] = (128, 64), dropout: float = 0.3):
        super().__init__()
        blocks, n_in = [], n_channels
        for n_out, kernel, stride, pool in zip(filters, kernels, strides, pools, strict=True):
            blocks.append(conv_block(n_in, n_out, kernel, pool, stride))
            n_in = n_out
        self.features = nn.Sequential(*blocks)
        self.head = nn.Sequential(nn.Linear(n_in, dense[0]), nn.ReLU(), nn.Dropout(dropout),
                                  nn.Linear(dense[0], dense[1]), nn.ReLU(), nn.Dropout(dropout),
                                  nn.Linear(dense[1], n_outputs))
        self.apply(init_weights)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, n_channels, L)`` -> ``(B, n_outputs)``."""
        return self.head(self.features(x).mean(dim=2))


class LSTMNet(nn.Module):
    """LSTM: two stacked layers (64 and 32 units), dropout 0.3, two fully connected layers.

    A curve ``(B, 1, 4000)`` is read as ``n_steps`` = 100 subsequences of 40 samples (the paper's); a feature window
    ``(B, n_features, window)`` as ``window`` steps of ``n_features`` values.

    Args:
        n_inputs: values per LSTM step (40 for a curve, the number of features for a window).
        n_outputs: 5 logits or 1 regression output.
        hidden: the two LSTM widths (paper: 64, 32).
        dense: width of the first dense layer (our choice; the second is the output layer).
        dropout: between the LSTM layers and before the output (paper: 0.3).
        n_steps: subsequences of a single-channel curve (paper: 100); ignored for multi-channel input.
    """

    def __init__(self, n_inputs: int = 40, n_outputs: int = 5, hidden: tuple[int, int] = (64, 32), dense: int = 32,
                 dropout: float = 0.3, n_steps: int = 100):
        super().__init__()
        self.n_steps = n_steps
        self.lstm1 = nn.LSTM(n_inputs, hidden[0], batch_first=True)
        self.lstm2 = nn.LSTM(hidden[0], hidden[1], batch_first=True)
        self.dropout = nn.Dropout(dropout)
        self.head = nn.Sequential(nn.Linear(hidden[1], dense), nn.ReLU(), nn.Dropout(dropout),
                                  nn.Linear(dense, n_outputs))
        self.head.apply(init_weights)

    def sequence(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, L)`` -> ``(B, steps, values)``: a curve cut into ``n_steps`` pieces, or a window transposed."""
        if x.shape[1] == 1:
            return x.reshape(x.shape[0], self.n_steps, x.shape[2] // self.n_steps)
        return x.transpose(1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, L)`` -> ``(B, n_outputs)``."""
        y, _ = self.lstm1(self.sequence(x))
        y, _ = self.lstm2(self.dropout(y))
        return self.head(self.dropout(y[:, -1]))


class CNNLSTM(nn.Module):
    """CNN-LSTM: a shared two-block CNN (32, 64 filters) over non-overlapping segments, then one LSTM of 64.

    The input ``(B, C, L)`` is cut into ``L // segment`` segments of ``segment`` samples; the same CNN maps each
    segment to 64 values (global average pooling after the two blocks); the LSTM reads the segment sequence and a
    dense layer maps its last state to the outputs.

    Args:
        n_channels: input channels.
        n_outputs: 5 logits or 1 regression output.
        segment: samples per segment (our choice: 100 for a curve -> 40 segments; 10 cycles for a window).
        filters: the two blocks' filters (paper: 32, 64).
        kernels: kernel size of each block (our choice).
        strides: convolution stride of each block (our choice).
        pools: max-pooling factor after each block (our choice).
        hidden: LSTM width (paper: 64).
        dropout: before the output layer (0.3, as the other models).
    """

    def __init__(self, n_channels: int = 1, n_outputs: int = 5, segment: int = 100,
                 filters: tuple[int, int] = (32, 64), kernels: tuple[int, int] = (8, 3),
                 strides: tuple[int, int] = (4, 1), pools: tuple[int, int] = (2, 2), hidden: int = 64,
                 dropout: float = 0.3):
        super().__init__()
        self.segment = segment
        self.cnn = nn.Sequential(conv_block(n_channels, filters[0], kernels[0], pools[0], strides[0]),
                                 conv_block(filters[0], filters[1], kernels[1], pools[1], strides[1]))
        self.lstm = nn.LSTM(filters[1], hidden, batch_first=True)
        self.head = nn.Sequential(nn.Dropout(dropout), nn.Linear(hidden, n_outputs))
        self.apply(init_weights)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, L)`` -> ``(B, n_outputs)``."""
        n_batch, n_channels, length = x.shape
        n_segments = length // self.segment
        segments = x[:, :, :n_segments * self.segment].reshape(n_batch, n_channels, n_segments, self.segment)
        segments = segments.permute(0, 2, 1, 3).reshape(n_batch * n_segments, n_channels, self.segment)
        features = self.cnn(segments).mean(dim=2).reshape(n_batch, n_segments, -1)
        y, _ = self.lstm(features)
        return self.head(y[:, -1])


MODELS = ("cnn", "lstm", "cnn_lstm")
LABELS = {"cnn": "1D-CNN", "lstm": "LSTM", "cnn_lstm": "CNN-LSTM"}


def build_model(name: str, task: str, n_channels: int, length: int, n_outputs: int) -> nn.Module:
    """The model ``name`` (cnn, lstm, cnn_lstm) sized for ``task`` (classification or regression).

    Args:
        name: one of ``MODELS``.
        task: ``classification`` (a curve, ``n_channels`` = 1, ``length`` = 4,000) or ``regression`` (a window of
            ``length`` cycles with ``n_channels`` features).
        n_channels: input channels.
        length: input length, samples or cycles.
        n_outputs: output width.

    Returns:
        The untrained module.
    """
    if name not in MODELS:
        raise ValueError(f"model={name!r} must be one of {MODELS}")
    curve = task == "classification"
    if name == "cnn":
        if curve:
            return CNN1D(n_channels, n_outputs)
        return CNN1D(n_channels, n_outputs, kernels=(3, 3, 3), strides=(1, 1, 1), pools=(2, 2, 2))
    if name == "lstm":
        if curve:
            return LSTMNet(length // 100, n_outputs, n_steps=100)
        return LSTMNet(n_channels, n_outputs)
    if curve:
        return CNNLSTM(n_channels, n_outputs, segment=100)
    return CNNLSTM(n_channels, n_outputs, segment=min(10, length), kernels=(3, 3), strides=(1, 1), pools=(2, 2))


# ------------------------------------------------------------------------------------------------- grouped


class GroupedConvFeatures(nn.ModuleList):
    """G ``conv_block`` stacks and their global average pooling: ``(G, B, C, L)`` -> ``(G, B, C')``.

    Item i holds block i's ``GroupedConv1d`` (``[i][0]``) and ``GroupedBatchNorm1d`` (``[i][1]``), so the state dict
    names are an ordinary stack's (``nn.Sequential`` of ``conv_block``) with a member axis first. The members run
    one after another on their slices of the parameters, each in a channels-last tensor ``(B, C, 1, L)``: a
    ``conv2d`` of height 1, ``batch_norm``, the max pooling before the ReLU (the two commute) and a sum over the
    length. Measured on a CPU at this study's sizes: channels-last batch norm and pooling are about twice as fast
    as channels-first, and one convolution with ``groups=G`` is slower than G convolutions, whose activations are
    large enough that G calls cost nothing more.
    """

    def __init__(self, convs: Sequence[GroupedConv1d], norms: Sequence[GroupedBatchNorm1d], pools: Sequence[int]):
        super().__init__(nn.ModuleList([conv, norm]) for conv, norm in zip(convs, norms, strict=True))
        self.pools = tuple(pools)
        self.groups = convs[0].groups

    @classmethod
    def from_stacks(cls, stacks: Sequence[nn.Sequential]) -> GroupedConvFeatures:
        """G ordinary ``nn.Sequential`` of ``conv_block`` (conv, BatchNorm, ReLU[, MaxPool]) stacked."""
        convs, norms, pools = [], [], []
        for blocks in zip(*stacks, strict=True):
            convs.append(GroupedConv1d.from_modules([b[0] for b in blocks]))
            norms.append(GroupedBatchNorm1d.from_modules([b[1] for b in blocks]))
            pools.append(blocks[0][3].kernel_size if len(blocks[0]) > 3 else 1)
        return cls(convs, norms, pools)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(G, B, C, L)`` -> ``(G, B, C')``: the blocks, then the mean over the length."""
        momenta = [_momentum(norm) for _, norm in self]
        outputs = []
        for g in range(x.shape[0]):
            y = x[g].unsqueeze(2).contiguous(memory_format=torch.channels_last)
            for (conv, norm), pool, momentum in zip(self, self.pools, momenta, strict=True):
                padding = conv.padding if isinstance(conv.padding, str) else (0, conv.padding)
                y = F.conv2d(y, conv.weight[g].unsqueeze(2), None if conv.bias is None else conv.bias[g],
                             (1, conv.stride), padding)
                y = y.contiguous(memory_format=torch.channels_last)  # a one-channel input gives channels-first
                y = F.batch_norm(y, *(None if t is None else t[g] for t in (norm.running_mean, norm.running_var,
                                                                           norm.weight, norm.bias)),
                                 norm.training or not norm.track_running_stats, momentum, norm.eps)
                if pool > 1:
                    y = F.max_pool2d(y, (1, pool), ceil_mode=True)
                y = F.relu(y)
            # a sum (then / L), not a mean: its gradient is a broadcast view, cheap for the ReLU backward
            outputs.append(y.sum(dim=(2, 3)) / y.shape[-1])
        return torch.stack(outputs)

    def member(self, g: int) -> nn.Sequential:
        """Member g as an ordinary ``nn.Sequential`` of ``conv_block`` (its weights and running statistics)."""
        blocks = []
        for (conv, norm), pool in zip(self, self.pools, strict=True):
            layers: list[nn.Module] = [conv.member(g), norm.member(g), nn.ReLU()]
            if pool > 1:
                layers.append(nn.MaxPool1d(pool, ceil_mode=True))
            blocks.append(nn.Sequential(*layers))
        return nn.Sequential(*blocks)


def _momentum(norm: GroupedBatchNorm1d) -> float:
    """The momentum of ``norm``'s running statistics for this batch (counting the batch when training).

    As ``GroupedBatchNorm1d`` (and ``nn.BatchNorm1d``): ``momentum``, or the cumulative average when it is None.
    """
    momentum = 0.0 if norm.momentum is None else norm.momentum
    if norm.training and norm.track_running_stats:
        norm.num_batches_tracked.add_(1)
        if norm.momentum is None:
            momentum = 1.0 / float(norm.num_batches_tracked[0])
    return momentum


class MemberLSTM(GroupedLSTM):
    """``GroupedLSTM`` whose output keeps in each member's slice the memory layout of ``nn.LSTM``'s output.

    The same parameters, kernel (``torch.lstm`` per member) and results; only the stacking differs: ``nn.LSTM``'s
    batch-first output on a CPU is time-major in memory and a dropout mask is drawn in memory order, so a dropout on
    this output draws, member by member, the masks a dropout draws on the ordinary model's.
    """

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, None]:
        """(G, B, T, in) -> (outputs of every step (G, B, T, h), None); zero initial states."""
        h0 = x.new_zeros(1, x.shape[1], self.hidden_size)
        weights = zip(self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh, strict=True)
        outputs = [torch.lstm(x[g], (h0, h0), params, True, 1, 0.0, self.training, False, True)[0]
                   for g, params in enumerate(weights)]
        return _stack_like(outputs), None


def _stack_like(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """``torch.stack`` on a new first axis that keeps each tensor's memory layout in its slice."""
    first = tensors[0]
    order = sorted(range(first.dim()), key=lambda d: -first.stride(d))  # outermost dimension in memory first
    stacked = torch.stack([t.permute(order) for t in tensors])
    return stacked.permute(0, *(1 + order.index(d) for d in range(first.dim())))


def _grouped_sequential(sequences: Sequence[nn.Sequential], generators: Sequence[torch.Generator]) -> nn.Sequential:
    """G ordinary ``Sequential`` of Linear / ReLU / Dropout stacked layer by layer (same indices, so same names)."""
    layers: list[nn.Module] = []
    for modules in zip(*sequences, strict=True):
        first = modules[0]
        if isinstance(first, nn.Linear):
            layers.append(GroupedLinear.from_modules(modules))
        elif isinstance(first, nn.Dropout):
            layers.append(GroupedDropout(first.p, generators))
        elif isinstance(first, nn.ReLU):
            layers.append(nn.ReLU())
        else:
            raise TypeError(f"no grouped version of {type(first).__name__}")
    return nn.Sequential(*layers)


class _GroupedModel(nn.Module):
    """What the three grouped models share: the ordinary architecture (``member``) and the member count."""

    def __init__(self, models: Sequence[nn.Module]):
        super().__init__()
        if not models:
            raise ValueError("a grouped model needs at least one member")
        self.groups = len(models)
        self._architecture = [copy.deepcopy(models[0])]  # a list: not a submodule, no member axis, not saved

    def member(self, g: int) -> nn.Module:
        """Member g as its ordinary model (a copy of its weights and running statistics), on this model's device.

        The names of the grouped state dict are the ordinary model's (LSTM parameters without the ``_l0``).
        """
        ordinary = copy.deepcopy(self._architecture[0])
        lstm = {name for name, m in self.named_modules() if isinstance(m, GroupedLSTM)}
        state = {(f"{k}_l0" if k.rsplit(".", 1)[0] in lstm else k): v for k, v in member_state(self, g).items()}
        ordinary.load_state_dict(state)
        return ordinary.to(next(self.parameters()).device).train(self.training)


class GroupedCNN1D(_GroupedModel):
    """G ``CNN1D`` (one per seed): ``(G, B, n_channels, L)`` -> ``(G, B, n_outputs)``."""

    def __init__(self, models: Sequence[CNN1D], generators: Sequence[torch.Generator]):
        super().__init__(models)
        self.features = GroupedConvFeatures.from_stacks([m.features for m in models])
        self.head = _grouped_sequential([m.head for m in models], generators)

    @classmethod
    def from_models(cls, models: Sequence[CNN1D], generators: Sequence[torch.Generator]) -> GroupedCNN1D:
        """G ordinary models stacked; ``generators[g]`` draws member g's dropout masks."""
        return cls(models, generators)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(G, B, n_channels, L)`` -> ``(G, B, n_outputs)``."""
        return self.head(self.features(x))


class GroupedLSTMNet(_GroupedModel):
    """G ``LSTMNet`` (one per seed): ``(G, B, C, L)`` -> ``(G, B, n_outputs)``."""

    def __init__(self, models: Sequence[LSTMNet], generators: Sequence[torch.Generator]):
        super().__init__(models)
        self.n_steps = models[0].n_steps
        self.lstm1 = MemberLSTM.from_modules([m.lstm1 for m in models])
        self.lstm2 = MemberLSTM.from_modules([m.lstm2 for m in models])
        self.dropout = GroupedDropout(models[0].dropout.p, generators)
        self.head = _grouped_sequential([m.head for m in models], generators)

    @classmethod
    def from_models(cls, models: Sequence[LSTMNet], generators: Sequence[torch.Generator]) -> GroupedLSTMNet:
        """G ordinary models stacked; ``generators[g]`` draws member g's dropout masks."""
        return cls(models, generators)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(G, B, C, L)`` -> ``(G, B, n_outputs)``."""
        g, b, c, length = x.shape
        steps = x.reshape(g, b, self.n_steps, length // self.n_steps) if c == 1 else x.transpose(2, 3)
        y, _ = self.lstm1(steps)
        y, _ = self.lstm2(self.dropout(y))
        return self.head(self.dropout(y[:, :, -1]))


class GroupedCNNLSTM(_GroupedModel):
    """G ``CNNLSTM`` (one per seed): ``(G, B, C, L)`` -> ``(G, B, n_outputs)``."""

    def __init__(self, models: Sequence[CNNLSTM], generators: Sequence[torch.Generator]):
        super().__init__(models)
        self.segment = models[0].segment
        self.cnn = GroupedConvFeatures.from_stacks([m.cnn for m in models])
        self.lstm = MemberLSTM.from_modules([m.lstm for m in models])
        self.head = _grouped_sequential([m.head for m in models], generators)

    @classmethod
    def from_models(cls, models: Sequence[CNNLSTM], generators: Sequence[torch.Generator]) -> GroupedCNNLSTM:
        """G ordinary models stacked; ``generators[g]`` draws member g's dropout masks."""
        return cls(models, generators)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(G, B, C, L)`` -> ``(G, B, n_outputs)``: every member's segments through one grouped CNN."""
        g, b, c, length = x.shape
        n_segments = length // self.segment
        segments = x[..., :n_segments * self.segment].reshape(g, b, c, n_segments, self.segment)
        segments = segments.transpose(2, 3).reshape(g, b * n_segments, c, self.segment)
        features = self.cnn(segments).reshape(g, b, n_segments, -1)
        y, _ = self.lstm(features)
        return self.head(y[:, :, -1])


GROUPED = {CNN1D: GroupedCNN1D, LSTMNet: GroupedLSTMNet, CNNLSTM: GroupedCNNLSTM}


def group_models(models: Sequence[nn.Module], generators: Sequence[torch.Generator]) -> _GroupedModel:
    """The grouped model of G ordinary models of one class (``GROUPED``); ``generators[g]``: member g's dropout."""
    kinds = {type(m) for m in models}
    if len(kinds) != 1 or next(iter(kinds)) not in GROUPED:
        raise ValueError(f"group_models needs models of one of {[k.__name__ for k in GROUPED]}, got {kinds}")
    if len(generators) != len(models):
        raise ValueError(f"{len(generators)} dropout generators for {len(models)} models")
    return GROUPED[next(iter(kinds))].from_models(models, generators)
