"""Training, prediction and timing of the deep models of the point machine study (PyTorch, CPU or CUDA).

As in the paper: Adam (beta 0.9 / 0.999, learning rate 1e-3), batch 64, up to ``max_epochs`` epochs, early stopping
on the validation loss with ``patience`` epochs, the best weights restored. Cross-entropy for classification, mean
squared error for regression. Seeding: ``torch.manual_seed(seed)`` before the model is built (weights, dropout) and a
``torch.Generator`` seeded with ``seed`` for the shuffling, so a run is repeatable on the same machine; the loop is
``training.pieces.fit`` (training state after every epoch, bit-equal resume).

``train_group`` trains the seeds of one model together (``training.grouped``): each member is built under its seed
as ``train`` builds it, draws its dropout masks from its own generator (torch's global generator as ``train`` left
it after the build) and its batches from its own shuffling generator, and stops on its own validation loss
(``training.grouped.fit_group``); so member g ends, up to floating-point order, where ``train`` with seed g ends.
"""

from __future__ import annotations

import ctypes
import io
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from training import pieces
from training.grouped import GroupedBatchNorm1d, fit_group
from training.point_machine.models import build_model, group_models


@dataclass
class TrainResult:
    """A trained model and how it got there.

    Attributes:
        model: the module with the best validation-loss weights, in eval mode.
        history: per epoch: ``train_loss``, ``valid_loss``, ``seconds``.
        best_epoch: epoch of the restored weights (1-based).
        train_seconds: wall time of the whole training, s.
    """

    model: nn.Module
    history: dict[str, list[float]] = field(default_factory=dict)
    best_epoch: int = 0
    train_seconds: float = 0.0


def _loss(task: str, output: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    if task == "classification":
        return nn.functional.cross_entropy(output, target)
    return nn.functional.mse_loss(output[:, 0], target)


def predict(model: nn.Module, x: np.ndarray, batch: int = 1024) -> np.ndarray:
    """Model outputs for a whole set, in eval mode without gradients, on the model's device.

    Args:
        model: a trained module.
        x: (n, n_channels, length) float32 inputs.
        batch: records per forward pass.

    Returns:
        (n, n_outputs) float32 logits or regression outputs.
    """
    model.eval()
    device = next(model.parameters()).device
    out = []
    with torch.no_grad():
        for start in range(0, x.shape[0], batch):
            xb = torch.from_numpy(np.ascontiguousarray(x[start:start + batch])).to(device)
            out.append(model(xb).cpu().numpy())
    return np.concatenate(out) if out else np.empty((0, 1), np.float32)


def _valid_loss(model: nn.Module, task: str, x: torch.Tensor, y: torch.Tensor, batch: int = 1024) -> float:
    model.eval()
    total = torch.zeros((), dtype=torch.float64, device=x.device)
    with torch.no_grad():
        for start in range(0, x.shape[0], batch):
            out = model(x[start:start + batch])
            total += _loss(task, out, y[start:start + batch]) * out.shape[0]
    return float(total) / max(1, x.shape[0])


def train(name: str, task: str, train_set: tuple[np.ndarray, np.ndarray], valid_set: tuple[np.ndarray, np.ndarray],
          *, n_outputs: int, seed: int, max_epochs: int, patience: int, batch_size: int = 64,
          learning_rate: float = 1e-3, max_steps: int | None = None, progress: bool = True,
          label: str = "", device: str = "cpu", state_path: Path | None = None, resume: bool = False,
          key: dict | None = None) -> TrainResult:
    """Train one deep model with early stopping on the validation loss (``training.pieces.fit``).

    Args:
        name: ``cnn``, ``lstm`` or ``cnn_lstm``.
        task: ``classification`` (y int64 class ids) or ``regression`` (y float targets, cast to x's dtype).
        train_set: (x (n, n_channels, length) float32, y (n,)).
        valid_set: the same for validation.
        n_outputs: 5 classes or 1.
        seed: model and shuffling seed.
        max_epochs: epoch limit (paper: 150).
        patience: epochs without a better validation loss before stopping (paper: 15).
        batch_size: paper: 64.
        learning_rate: paper: 1e-3.
        max_steps: stop every epoch after this many batches (smoke tests); None: whole epochs.
        progress: a tqdm bar per epoch.
        label: prefix of the progress bar and of a log line per epoch on stderr ("": no log lines).
        device: ``auto``, ``cpu`` or ``cuda`` (``training.pieces.resolve_device``).
        state_path: the training state written after every epoch (None: none).
        resume: continue from ``state_path`` when it holds ``key``'s state.
        key: the piece key of this training.

    Returns:
        The best model (on ``device``) and its history.
    """
    torch.manual_seed(seed)
    where = pieces.resolve_device(device)
    x_train, y_train = train_set
    model = build_model(name, task, x_train.shape[1], x_train.shape[2], n_outputs).to(where)
    optimiser = torch.optim.Adam(model.parameters(), lr=learning_rate, betas=(0.9, 0.999), fused=True)
    target_dtype = torch.int64 if task == "classification" else torch.from_numpy(x_train).dtype  # the inputs'
    x_all, y_all, x_valid, y_valid = pieces.to_device(
        (torch.from_numpy(x_train), torch.from_numpy(y_train).to(target_dtype), torch.from_numpy(valid_set[0]),
         torch.from_numpy(valid_set[1]).to(target_dtype)), where)
    shuffle = torch.Generator().manual_seed(seed)  # the order a shuffling DataLoader with this generator draws

    def epoch(k: int) -> dict[str, float]:
        order = pieces.batches(x_all.shape[0], batch_size, shuffle, where)
        bar = tqdm(order, desc=f"{label} epoch {k}", unit="batch", leave=False, disable=not progress,
                   mininterval=2.0)
        return {"train_loss": _train_epoch(model, task, ((x_all[i], y_all[i]) for i in bar), optimiser, max_steps)}

    fitted = pieces.fit(model, optimiser, epoch, lambda: {"valid_loss": _valid_loss(model, task, x_valid, y_valid)},
                        max_epochs=max_epochs, patience=patience, generators={"shuffle": shuffle},
                        state_path=state_path, resume=resume, key=key, label=label)
    return TrainResult(model, fitted.history, fitted.best_epoch, fitted.train_seconds)


def train_group(name: str, task: str, train_set: tuple[np.ndarray, np.ndarray],
                valid_set: tuple[np.ndarray, np.ndarray], *, n_outputs: int, seeds: tuple[int, ...], max_epochs: int,
                patience: int, batch_size: int = 64, learning_rate: float = 1e-3, max_steps: int | None = None,
                progress: bool = True, label: str = "", device: str = "cpu", state_path: Path | None = None,
                resume: bool = False, key: dict | None = None) -> list[TrainResult]:
    """Train one deep model once per seed, the seeds together, each early-stopped on its own validation loss.

    Args:
        name: ``cnn``, ``lstm`` or ``cnn_lstm``.
        task: ``classification`` (y int64 class ids) or ``regression`` (y float targets, cast to x's dtype).
        train_set: (x (n, n_channels, length) float32, y (n,)).
        valid_set: the same for validation.
        n_outputs: 5 classes or 1.
        seeds: one member per seed (its weights, dropout and shuffling).
        max_epochs: epoch limit (paper: 150).
        patience: epochs without a better validation loss before a member stops (paper: 15).
        batch_size: records per member per batch (paper: 64).
        learning_rate: paper: 1e-3.
        max_steps: stop every epoch after this many batches (smoke tests); None: whole epochs.
        progress: a tqdm bar per epoch.
        label: prefix of the progress bar and of a log line per epoch on stderr ("": no log lines).
        device: ``auto``, ``cpu`` or ``cuda`` (``training.pieces.resolve_device``).
        state_path: the group's training state, written after every epoch (None: none).
        resume: continue from ``state_path`` when it holds ``key``'s state.
        key: the piece key of this training (its seeds included).

    Returns:
        Per seed, in order: its best model as an ordinary module (on ``device``, eval mode) and its history;
        ``train_seconds`` is the group's wall time over the epochs that member trained (every sitting).
    """
    where = pieces.resolve_device(device)
    if where.type == "cpu":
        keep_freed_memory()
    x_train, y_train = train_set
    models, dropout = [], []
    for seed in seeds:
        torch.manual_seed(seed)
        models.append(build_model(name, task, x_train.shape[1], x_train.shape[2], n_outputs))
        dropout.append(_dropout_generator(seed, where))
    group = group_models(models, dropout).to(where)
    optimiser = torch.optim.Adam(group.parameters(), lr=learning_rate, betas=(0.9, 0.999), fused=True)
    target_dtype = torch.int64 if task == "classification" else torch.from_numpy(x_train).dtype  # the inputs'
    x_all, y_all, x_valid, y_valid = pieces.to_device(
        (torch.from_numpy(x_train), torch.from_numpy(y_train).to(target_dtype), torch.from_numpy(valid_set[0]),
         torch.from_numpy(valid_set[1]).to(target_dtype)), where)
    shuffles = [torch.Generator().manual_seed(seed) for seed in seeds]  # each seed's loader order, as in ``train``

    def epoch(k: int) -> dict[str, torch.Tensor]:
        orders = [pieces.batches(x_all.shape[0], batch_size, shuffle, where) for shuffle in shuffles]
        bar = tqdm(range(len(orders[0])), desc=f"{label} epoch {k}", unit="batch", leave=False,
                   disable=not progress, mininterval=2.0)
        batches = ((x_all[i], y_all[i]) for i in (torch.stack([o[j] for o in orders]) for j in bar))
        return {"train_loss": _train_group_epoch(group, task, batches, optimiser, max_steps)}

    generators = {f"{kind}_{g}": gen for g, (s, d) in enumerate(zip(shuffles, dropout, strict=True))
                  for kind, gen in (("shuffle", s), ("dropout", d))}
    fitted = fit_group(group, optimiser, epoch, lambda: {"valid_loss": _group_valid_loss(group, task, x_valid,
                                                                                        y_valid)},
                       groups=len(seeds), max_epochs=max_epochs, patience=patience, generators=generators,
                       state_path=state_path, resume=resume, key=key, label=label)
    return [TrainResult(group.member(g).eval(), f.history, f.best_epoch, f.train_seconds)
            for g, f in enumerate(fitted)]


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed memory for the next allocation of the same size (this process, from now on).

    A grouped step allocates activations of tens of MB; by default glibc returns such freed blocks to the system
    (mmap, heap trimming) and the next step faults every page in again (about a fifth of a grouped CNN step on this
    CPU). Allocations up to 32 MiB then come from the heap (``M_MMAP_THRESHOLD``) and the heap is not trimmed below
    2 GiB of free memory (``M_TRIM_THRESHOLD``). Returns whether the C library took both settings (False where it is
    not glibc).
    """
    try:
        libc = ctypes.CDLL(None)  # the C library this process runs on
        return bool(libc.mallopt(-3, 32 << 20)) and bool(libc.mallopt(-1, (1 << 31) - 1))  # M_MMAP/TRIM_THRESHOLD
    except (OSError, AttributeError, TypeError):
        return False


def _dropout_generator(seed: int, device: torch.device) -> torch.Generator:
    """The generator a member's dropout draws from: torch's global one of ``device`` as ``train`` leaves it.

    On the CPU the model build drew from the global generator (its initialisation), so the member's generator
    starts where that left it; on CUDA the build drew nothing from the device's generator (seeded with ``seed``).
    """
    if device.type == "cpu":
        generator = torch.Generator()
        generator.set_state(torch.get_rng_state())
        return generator
    return torch.Generator(device=device).manual_seed(seed)


def _member_losses(task: str, output: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Each member's mean loss over its batch: output (G, B, n_outputs), target (G, B) -> (G,)."""
    if task == "classification":
        per_record = nn.functional.cross_entropy(output.flatten(0, 1), target.flatten(), reduction="none")
        return per_record.view(target.shape).mean(dim=1)
    return nn.functional.mse_loss(output[..., 0], target, reduction="none").mean(dim=1)


def _group_valid_loss(group: nn.Module, task: str, x: torch.Tensor, y: torch.Tensor, batch: int = 512
                      ) -> torch.Tensor:
    """Each member's mean validation loss over the whole set (every member sees every record): (G,) float64.

    ``batch`` records per forward pass, the same for every member, whatever the number of members.
    """
    group.eval()
    n_groups = group.groups
    total = torch.zeros(n_groups, dtype=torch.float64, device=x.device)
    with torch.no_grad():
        for start in range(0, x.shape[0], batch):
            xb, yb = x[start:start + batch], y[start:start + batch]
            out = group(xb.expand(n_groups, *xb.shape))
            total += _member_losses(task, out, yb.expand(n_groups, *yb.shape)).double() * xb.shape[0]
    return total / max(1, x.shape[0])


def _train_group_epoch(group: nn.Module, task: str, batches: Iterable, optimiser: torch.optim.Optimizer,
                       max_steps: int | None) -> torch.Tensor:
    """One pass over the members' batches ((G, B, ...) inputs, (G, B) targets; at most ``max_steps``).

    The loss backpropagated is the sum of the members' mean losses (each member's gradient is its own loss's).

    Returns:
        Each member's mean training loss per record, (G,) float64.
    """
    group.train()
    total, seen = torch.zeros(group.groups, dtype=torch.float64, device=next(group.parameters()).device), 0
    batch_norm = any(isinstance(m, GroupedBatchNorm1d) for m in group.modules())
    for step, (xb, yb) in enumerate(batches):
        if max_steps is not None and step >= max_steps:
            break
        if xb.shape[1] < 2 and batch_norm:
            continue  # BatchNorm cannot train on a batch of one (a last, odd batch)
        losses = _member_losses(task, group(xb), yb)
        optimiser.zero_grad(set_to_none=True)
        losses.sum().backward()
        optimiser.step()
        total += losses.detach().double() * xb.shape[1]
        seen += xb.shape[1]
    return total / max(1, seen)


def _train_epoch(model: nn.Module, task: str, batches: Iterable, optimiser: torch.optim.Optimizer,
                 max_steps: int | None) -> float:
    """One pass over the training batches (at most ``max_steps``); the mean training loss per record."""
    model.train()
    total, seen = None, 0
    batch_norm = any(isinstance(m, nn.BatchNorm1d) for m in model.modules())
    for step, (xb, yb) in enumerate(batches):
        if max_steps is not None and step >= max_steps:
            break
        if xb.shape[0] < 2 and batch_norm:
            continue  # BatchNorm cannot train on a batch of one (a last, odd batch)
        loss = _loss(task, model(xb), yb)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        part = loss.detach().double() * xb.shape[0]
        total = part if total is None else total + part
        seen += xb.shape[0]
    return float(total) / max(1, seen) if total is not None else 0.0


def model_bytes(model: nn.Module) -> int:
    """Size of the model's saved state (``torch.save`` of its state_dict), bytes."""
    buffer = io.BytesIO()
    torch.save(model.state_dict(), buffer)
    return buffer.getbuffer().nbytes


def latency_ms(model: nn.Module, x: np.ndarray, n_records: int = 200, warmup: int = 20) -> dict[str, float]:
    """Inference time per record at batch size 1 on this CPU (current torch thread count), and batched throughput.

    Args:
        model: a trained module.
        x: (n, n_channels, length) float32 records; the first ``n_records`` are timed one by one after ``warmup``.
        n_records: records timed.
        warmup: untimed forward passes first.

    Returns:
        ``median_ms`` and ``p90_ms`` per record (batch 1), ``batched_ms`` per record at batch 256.
    """
    model.eval()
    records = [torch.from_numpy(np.ascontiguousarray(x[i:i + 1])) for i in range(min(n_records, x.shape[0]))]
    times = []
    with torch.inference_mode():
        for r in records[:warmup]:
            model(r)
        for r in records:
            started = time.perf_counter()
            model(r)
            times.append(time.perf_counter() - started)
        batch = torch.from_numpy(np.ascontiguousarray(x[:256]))
        model(batch)
        started = time.perf_counter()
        model(batch)
        batched = (time.perf_counter() - started) / batch.shape[0]
    return {"median_ms": float(np.median(times) * 1e3), "p90_ms": float(np.percentile(times, 90) * 1e3),
            "batched_ms": float(batched * 1e3), "n_records": len(times)}
