"""The twin's seeds trained as one group (``training.grouped``), and its timing against training them in sequence.

:class:`GroupedTwin` holds G twins (one per seed) on a leading member axis: three ``GroupedLSTM`` layers with
``GroupedDropout`` between them and a ``GroupedLinear`` head, each member initialised exactly as the ordinary
:class:`~training.lstm_twin.models.LSTMTwin` built under its seed, its dropout masks drawn from its own generator,
and ``member(g)`` the ordinary twin with member g's weights. :func:`train_group` trains it with
``training.grouped.fit_group`` (per-member shuffling, early stopping and best weights; resumable).

``python -m training.lstm_twin.grouped [--batches N] [--mode M]`` times one epoch of N batches of the paper-size
twin at one torch thread: one seed, three seeds in sequence and three seeds grouped.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from training import grouped, pieces
from training.lstm_twin.config import Config
from training.lstm_twin.data import RunSeries, Standardiser, WindowSet
from training.lstm_twin.models import LSTMTwin, make_model
from training.lstm_twin.train import train_twin


class GroupedTwin(nn.Module):
    """G twins of the same sizes and anchoring, stacked: input (G, B, 30, 18) -> (G, B, 10).

    Args:
        twins: the ordinary twins whose weights the members start from (member g = ``twins[g]``).
        generators: one dropout generator per member (on the twins' device).
    """

    def __init__(self, twins: list[LSTMTwin], generators: list[torch.Generator]):
        super().__init__()
        first = twins[0].lstm
        self.n_inputs, self.hidden, self.layers = first.input_size, first.hidden_size, first.num_layers
        self.pred_len, self.dropout = twins[0].head.out_features, first.dropout
        self.target_column, self.relative_columns = twins[0].target_column, twins[0].relative_columns
        self.groups = len(twins)
        self.lstm = nn.ModuleList(grouped.GroupedLSTM.from_modules([_layer(t.lstm, k) for t in twins])
                                  for k in range(self.layers))
        self.drop = grouped.GroupedDropout(self.dropout, generators)
        self.head = grouped.GroupedLinear.from_modules([t.head for t in twins])
        self.register_buffer("relative_mask", twins[0].relative_mask.clone(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, B, input_len, n_inputs) -> (G, B, pred_len), member g as ``LSTMTwin.forward`` of its weights."""
        last = x[:, :, -1:, :]
        y = x if self.target_column is None else x - self.relative_mask * last
        for k, layer in enumerate(self.lstm):
            y, _ = layer(y)
            if k < self.layers - 1:
                y = self.drop(y)
        out = self.head(y[:, :, -1])
        if self.target_column is None:
            return out
        return out + last[:, :, 0, self.target_column:self.target_column + 1]

    def member(self, g: int) -> LSTMTwin:
        """The ordinary twin holding member g's weights (a copy, on the same device)."""
        twin = LSTMTwin(self.n_inputs, self.hidden, self.layers, self.dropout, self.pred_len, self.target_column,
                        self.relative_columns).to(self.head.weight.device)
        state = {f"head.{k}": v for k, v in grouped.member_state(self.head, g).items()}
        for k, layer in enumerate(self.lstm):
            state.update({f"lstm.{name}_l{k}": v for name, v in grouped.member_state(layer, g).items()})
        twin.load_state_dict(state)
        return twin


def _layer(lstm: nn.LSTM, k: int) -> nn.LSTM:
    """Layer k of a stacked ``nn.LSTM`` as a one-layer ``nn.LSTM`` (a copy of its weights)."""
    one = nn.LSTM(lstm.input_size if k == 0 else lstm.hidden_size, lstm.hidden_size, batch_first=True,
                  device=lstm.weight_ih_l0.device)
    one.load_state_dict({f"{name}_l0": getattr(lstm, f"{name}_l{k}").detach().clone()
                         for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")})
    return one


def make_group(cfg: Config, inputs: list[dict], seeds: list[int], device: torch.device,
               init: list[dict] | None = None) -> tuple[GroupedTwin, list[torch.Generator]]:
    """The grouped twin of ``seeds``: member g is ``make_model`` under ``torch.manual_seed(seeds[g])``.

    Its dropout generator continues torch's global stream from there (the stream the ordinary twin's dropout
    draws from); ``init`` gives per-member state dicts to start from instead (fine-tuning).

    Returns:
        (the model on ``device``, the members' dropout generators).
    """
    twins, generators = [], []
    for g, seed in enumerate(seeds):
        torch.manual_seed(seed)
        twin = make_model(cfg, inputs).to(device)
        if init is not None:
            twin.load_state_dict(init[g])
        generator = torch.Generator(device=device)
        generator.set_state(torch.get_rng_state() if device.type == "cpu" else torch.cuda.get_rng_state(device))
        twins.append(twin)
        generators.append(generator)
    return GroupedTwin(twins, generators), generators


def group_loss(model: GroupedTwin, windows: WindowSet, batch: int = 4096) -> torch.Tensor:
    """(G,) mean MSE per predicted point of every member over every window of a set (eval mode)."""
    model.eval()
    total = torch.zeros(model.groups, dtype=torch.float64, device=windows.x.device)
    with torch.no_grad():
        for start in range(0, len(windows), batch):
            xb, yb = windows.batch(torch.arange(start, min(len(windows), start + batch), device=windows.x.device))
            pred = model(xb.expand(model.groups, *xb.shape))
            total += ((pred - yb) ** 2).sum(dim=(1, 2)) / yb.shape[1]
    return total / max(1, len(windows))


def group_epoch(model: GroupedTwin, optimiser: torch.optim.Optimizer, train: WindowSet,
                orders: list[list[torch.Tensor]]) -> torch.Tensor:
    """One pass over ``train``, member g in its own batches ``orders[g]``; returns (G,) summed batch loss x size."""
    model.train()
    total = torch.zeros(model.groups, dtype=torch.float64, device=train.x.device)
    for idx in zip(*orders, strict=True):
        pairs = [train.batch(i) for i in idx]
        xb, yb = torch.stack([p[0] for p in pairs]), torch.stack([p[1] for p in pairs])
        losses = ((model(xb) - yb) ** 2).mean(dim=(1, 2))
        optimiser.zero_grad(set_to_none=True)
        losses.sum().backward()  # each member's gradient is its own mean loss's
        optimiser.step()
        total += losses.detach() * idx[0].numel()
    return total


def train_group(cfg: Config, train: WindowSet, valid: WindowSet, inputs: list[dict], name: str, seeds: list[int],
                state_path: Path | None = None, resume: bool = False, key: dict | None = None,
                init: list[dict] | None = None,
                on_best: Callable[[int, LSTMTwin], None] | None = None) -> tuple[list[LSTMTwin], list[dict]]:
    """Train the twins of ``seeds`` as one group: per-member shuffles (seeded with its seed) and early stopping.

    Returns:
        (the members' ordinary twins with their best weights, their training info as ``train_twin``'s).
    """
    device = train.x.device
    model, dropout = make_group(cfg, inputs, seeds, device, init)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, fused=True)
    shuffles = [torch.Generator().manual_seed(s) for s in seeds]
    n = len(train)
    generators = {**{f"shuffle_{g}": s for g, s in enumerate(shuffles)},
                  **{f"dropout_{g}": d for g, d in enumerate(dropout)}}

    def epoch(k: int) -> dict[str, torch.Tensor]:
        orders = [pieces.batches(n, cfg.batch_size, s, device) for s in shuffles]
        return {"train_loss": group_epoch(model, optimiser, train, orders) / max(1, n)}

    results = grouped.fit_group(model, optimiser, epoch, lambda: {"valid_loss": group_loss(model, valid)},
                                groups=len(seeds), max_epochs=cfg.max_epochs, patience=cfg.patience,
                                generators=generators, state_path=state_path, resume=resume, key=key, label=name,
                                on_best=None if on_best is None else lambda g, r: on_best(g, model.member(g)))
    infos = [{"seed": s, "history": r.history, "best_epoch": r.best_epoch, "epochs_run": r.epochs_run,
              "stopped_early": r.stopped_early, "train_seconds": r.train_seconds, "resumed_from": r.resumed_from,
              "train_windows": n, "valid_windows": len(valid)} for s, r in zip(seeds, results, strict=True)]
    return [model.member(g).eval() for g in range(len(seeds))], infos


# ------------------------------------------------------------------------------------------------- timing


def _windows(n_batches: int, cfg: Config) -> tuple[WindowSet, WindowSet, list[dict]]:
    """Random standardised runs giving ``n_batches`` training batches, a small validation set, 18 input records."""
    rng = np.random.default_rng(0)
    n_steps = n_batches * cfg.batch_size + cfg.span - 1
    runs = [RunSeries(0, "train", rng.normal(size=(n_steps, 18)).astype(np.float32), np.zeros(n_steps, bool), [],
                      {})]
    scaler = Standardiser.fit(runs)
    inputs = [{"name": f"{kind}_{k}", "group": kind} for kind in ("position", "voltage", "temperature")
              for k in range(1, 7)]
    return (WindowSet(runs, scaler, 17, cfg), WindowSet(runs, scaler, 17, cfg, limit=256, rng=rng), inputs)


def time_epoch(n_batches: int, mode: str, seeds: tuple[int, ...] = (0, 1, 2)) -> float:
    """Seconds of one training epoch (``n_batches`` batches of 64, plus a 256-window validation) at one thread.

    Args:
        n_batches: batches per epoch.
        mode: ``one`` (the first seed alone), ``sequential`` (``train_twin`` per seed) or ``grouped``
            (:func:`train_group` of all seeds).
        seeds: the seeds.
    """
    torch.set_num_threads(1)
    cfg = Config(max_epochs=1, patience=1, seeds=seeds)
    train, valid, inputs = _windows(n_batches, cfg)
    started = time.perf_counter()
    if mode == "grouped":
        train_group(cfg, train, valid, inputs, "", list(seeds))
    else:
        for seed in seeds[:1] if mode == "one" else seeds:
            train_twin(cfg, train, valid, inputs, "", progress=False, seed=seed)
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    """Print the seconds of one epoch per mode."""
    parser = argparse.ArgumentParser(prog="python -m training.lstm_twin.grouped", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=200, help="batches of 64 per epoch (default %(default)s)")
    parser.add_argument("--mode", action="append", choices=("one", "sequential", "grouped"),
                        help="repeatable; default: all three")
    args = parser.parse_args(argv)
    if args.batches < 1:
        print("error: --batches must be at least 1", file=sys.stderr)
        return 2
    for mode in args.mode or ("one", "sequential", "grouped"):
        seconds = time_epoch(args.batches, mode)
        print(f"{mode}: {seconds:.1f} s for one epoch of {args.batches} batches "
              f"({1000 * seconds / args.batches:.0f} ms per batch)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
