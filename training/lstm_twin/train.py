"""Training of the twin: Adam on the MSE of the standardised target, early stopping on the validation loss.

The loop is ``training.pieces.fit`` (the mechanism every study shares): the training state is written after every
epoch and an interrupted training resumes to the same weights.

:func:`train_twin` trains one seed's twin; the experiments call it once per seed, one seed after the other, because
that measured faster than training the seeds as one seed-grouped model (``training.lstm_twin.grouped.train_group``).
At 256 units and batch 64 the fused ``nn.LSTM`` runs near the CPU's arithmetic limit, so grouping saves no per-op
overhead worth having, and the grouped LSTM's Python loop over the 30 steps costs more than it saves. One epoch at
one torch thread, ``python -m training.lstm_twin.grouped --batches 100 --mode grouped --mode sequential --mode one``
on the project's 2-core AMD EPYC VM (1-min load about 3 from other work): three seeds grouped 540 ms per batch,
three seeds in sequence 246 ms, one seed 79 ms; under heavier load (about 5) 1,068, 673 and 228 ms.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from training import pieces
from training.lstm_twin.config import Config
from training.lstm_twin.data import WindowSet
from training.lstm_twin.models import LSTMTwin, make_model


def mean_loss(model: nn.Module, windows: WindowSet, batch: int = 4096) -> float:
    """Mean MSE per predicted point over every window of a set (standardised units, eval mode)."""
    model.eval()
    total = torch.zeros((), dtype=torch.float64, device=windows.x.device)
    with torch.no_grad():
        for start in range(0, len(windows), batch):
            xb, yb = windows.batch(torch.arange(start, min(len(windows), start + batch), device=windows.x.device))
            total += nn.functional.mse_loss(model(xb), yb, reduction="sum") / yb.shape[1]
    return float(total) / max(1, len(windows))


def _train_epoch(model: nn.Module, optimiser: torch.optim.Optimizer, train: WindowSet, order: list[torch.Tensor],
                 bar: str, progress: bool) -> float:
    """One pass over ``train`` in the given batches of window indices; returns the summed batch loss x size."""
    model.train()
    total = torch.zeros((), dtype=torch.float64, device=train.x.device)
    for idx in tqdm(order, desc=bar, unit="batch", leave=False, disable=not progress, mininterval=1.0):
        xb, yb = train.batch(idx)
        loss = nn.functional.mse_loss(model(xb), yb)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        total += loss.detach() * idx.numel()
    return float(total)


def train_twin(cfg: Config, train: WindowSet, valid: WindowSet, inputs: list[dict], name: str, progress: bool = True,
               on_best: Callable[[nn.Module, dict], None] | None = None, state_path: Path | None = None,
               resume: bool = False, key: dict | None = None, init: dict | None = None,
               seed: int | None = None) -> tuple[LSTMTwin, dict]:
    """Train one twin with Adam/MSE and early stopping on the validation loss; the best weights are restored.

    Seeding: ``torch.manual_seed(seed)`` before the model is built (initial weights, dropout) and a
    ``torch.Generator`` seeded with ``seed`` for the per-epoch shuffles. The model lives on the windows' device.

    Args:
        cfg: configuration (sizes, optimiser, epochs, patience, seed).
        train: training windows.
        valid: validation windows (early stopping).
        inputs: the input channels' records (``name``, ``group`` ...: the header's ``input_channels``), in column
            order (the anchoring of ``make_model`` needs their names and groups).
        name: label of the bars and log lines.
        progress: show a tqdm bar per epoch.
        on_best: optional callable(model, training_info) called after every improving epoch (checkpointing).
        state_path: training state written after every epoch (None: none).
        resume: continue from ``state_path`` when it holds ``key``'s state.
        key: the piece key of this training.
        init: a state dict to start from instead of the seeded initial weights (fine-tuning; same sizes).
        seed: the twin's seed (None: the first of ``cfg.seeds``).

    Returns:
        (model, training info: seed, history of standardised MSE per epoch, best epoch, epochs run, seconds).
    """
    seed = cfg.seeds[0] if seed is None else seed
    torch.manual_seed(seed)
    device = train.x.device
    model = make_model(cfg, inputs).to(device)
    if init is not None:
        model.load_state_dict(init)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, fused=True)
    shuffle = torch.Generator().manual_seed(seed)
    n = len(train)

    def epoch(k: int) -> dict[str, float]:
        order = pieces.batches(n, cfg.batch_size, shuffle, device)
        return {"train_loss": _train_epoch(model, optimiser, train, order, f"{name} epoch {k}", progress) / max(1, n)}

    def info_of(result: pieces.FitResult) -> dict:
        return {"seed": seed, "history": result.history, "best_epoch": result.best_epoch,
                "epochs_run": result.epochs_run, "stopped_early": result.stopped_early,
                "train_seconds": result.train_seconds, "resumed_from": result.resumed_from, "train_windows": n,
                "valid_windows": len(valid)}

    result = pieces.fit(model, optimiser, epoch, lambda: {"valid_loss": mean_loss(model, valid)},
                        max_epochs=cfg.max_epochs, patience=cfg.patience, generators={"shuffle": shuffle},
                        state_path=state_path, resume=resume, key=key, label=name,
                        on_best=None if on_best is None else lambda r: on_best(model, info_of(r)))
    if result.best_epoch == 0:  # the validation loss was never finite
        raise ValueError(f"{name}: the validation loss is not finite ({result.history.get('valid_loss')})")
    return model, info_of(result)
