"""The TX60 study's classifier, as one ordinary model and as several seeds side by side.

The paper's two recurrent layers, a ReLU dense layer and a linear output; the grouped form stacks the seeds'
models in every op (``training.grouped``).
"""

from __future__ import annotations

import torch
from torch import nn

from training import grouped


class RecurrentClassifier(nn.Module):
    """Two recurrent layers, a ReLU dense layer and a linear output (softmax lives in the loss).

    Input (batch, window, n_features) -> logits (batch, n_classes).
    """

    def __init__(self, n_features: int, n_classes: int, cell: str = "gru", hidden: tuple[int, int] = (64, 32),
                 dense: int = 64):
        super().__init__()
        rnn = {"gru": nn.GRU, "lstm": nn.LSTM}[cell]
        self.rnn1 = rnn(n_features, hidden[0], batch_first=True)
        self.rnn2 = rnn(hidden[0], hidden[1], batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden[1], dense), nn.ReLU(), nn.Linear(dense, n_classes))
        self._keras_init()

    def _keras_init(self) -> None:
        """Initialise as Keras does (the paper's framework).

        Glorot-uniform kernels, orthogonal recurrent kernels, zero biases (LSTM forget-gate bias 1).
        """
        for rnn in (self.rnn1, self.rnn2):
            n_gates = 4 if isinstance(rnn, nn.LSTM) else 3
            for name, p in rnn.named_parameters():
                if name.startswith("weight_ih"):
                    for chunk in p.data.chunk(n_gates):
                        nn.init.xavier_uniform_(chunk)
                elif name.startswith("weight_hh"):
                    for chunk in p.data.chunk(n_gates):
                        nn.init.orthogonal_(chunk)
                else:
                    nn.init.zeros_(p)
                    if n_gates == 4 and name.startswith("bias_ih"):
                        p.data[rnn.hidden_size:2 * rnn.hidden_size] = 1.0
        for layer in self.head:
            if isinstance(layer, nn.Linear):
                nn.init.xavier_uniform_(layer.weight)
                nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits of the classes for a batch of windows."""
        y, _ = self.rnn1(x)
        y, _ = self.rnn2(y)
        return self.head(y[:, -1])


class GroupedRecurrentClassifier(nn.Module):
    """G :class:`RecurrentClassifier` stacked on a leading member axis (``training.grouped``), one per seed.

    Input (G, B, window, n_features) -> logits (G, B, n_classes); member g's logits are its classifier's on its own
    windows. Build it with :meth:`from_modules` from ordinary classifiers (their initialisation kept exactly);
    :meth:`member` gives one back.
    """

    def __init__(self, n_features: int, n_classes: int, cell: str = "gru", hidden: tuple[int, int] = (64, 32),
                 dense: int = 64, groups: int = 1):
        super().__init__()
        self.sizes = {"n_features": n_features, "n_classes": n_classes, "cell": cell, "hidden": tuple(hidden),
                      "dense": dense}
        self.groups = groups
        rnn = {"gru": grouped.GroupedGRU, "lstm": grouped.GroupedLSTM}[cell]
        self.rnn1 = rnn(n_features, hidden[0], groups)
        self.rnn2 = rnn(hidden[0], hidden[1], groups)
        self.head = nn.Sequential(grouped.GroupedLinear(hidden[1], dense, groups), nn.ReLU(),
                                  grouped.GroupedLinear(dense, n_classes, groups))

    @classmethod
    def from_modules(cls, models: list[RecurrentClassifier]) -> GroupedRecurrentClassifier:
        """The classifiers stacked, member g = ``models[g]`` (weights copied, on their device)."""
        first = models[0]
        cell = "lstm" if isinstance(first.rnn1, nn.LSTM) else "gru"
        out = cls(first.rnn1.input_size, first.head[2].out_features, cell,
                  (first.rnn1.hidden_size, first.rnn2.hidden_size), first.head[0].out_features, len(models))
        rnn = type(out.rnn1)
        out.rnn1 = rnn.from_modules([m.rnn1 for m in models])
        out.rnn2 = rnn.from_modules([m.rnn2 for m in models])
        out.head = nn.Sequential(grouped.GroupedLinear.from_modules([m.head[0] for m in models]), nn.ReLU(),
                                 grouped.GroupedLinear.from_modules([m.head[2] for m in models]))
        return out

    def member(self, g: int) -> RecurrentClassifier:
        """An ordinary classifier holding member g's weights (a copy, on this model's device)."""
        with torch.random.fork_rng(devices=[]):  # its throw-away initialisation leaves torch's generator as it was
            model = RecurrentClassifier(**self.sizes)
        model.rnn1, model.rnn2 = self.rnn1.member(g), self.rnn2.member(g)
        model.head[0], model.head[2] = self.head[0].member(g), self.head[2].member(g)
        return model.train(self.training)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (G, B, n_classes) of each member's batch of windows (G, B, window, n_features)."""
        y, _ = self.rnn1(x)
        y, _ = self.rnn2(y)
        return self.head(y[:, :, -1])
