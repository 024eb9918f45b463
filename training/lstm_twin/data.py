"""Data of the LSTM twin study: runs read through ``dtsim.data.ShardDataset``, the standardiser and the window sets.

The inputs are the dataset header's ``default_inputs`` (for the ArmPi: position, voltage and temperature of the six
bus servos, 18 channels); the label of a step is ``step_class != 0`` (a motor-6 fault). Windows follow the paper's
Eq. 2-3: the window whose last point is t reads the inputs at t-39 ... t-10 and predicts the target at t-9 ... t.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dtsim.data import ShardDataset, Standardisation
from dtsim.errors import UsageError
from training.lstm_twin import detection, rpu
from training.lstm_twin.config import Config


@dataclass
class RunSeries:
    """One run as the study uses it.

    Attributes:
        run_index: the run's index in its dataset.
        split: the run's split attribute.
        x: (n_steps, n_inputs) float32 raw inputs, in the header's units (servo units, mV, degC).
        label: (n_steps,) bool, motor-6 fault at that step (step_class != 0).
        events: [(start, stop), ...] labelled fault spans, steps.
        params: the run's params.
    """

    run_index: int
    split: str
    x: np.ndarray
    label: np.ndarray
    events: list[tuple[int, int]]
    params: dict


def fault_events(fault: dict, step_class: np.ndarray) -> list[tuple[int, int]]:
    """Fault spans of a run, half-open step ranges.

    With ``fault["events"]`` (simulated runs): one span per event, from its ``onset_index`` to the end of the labelled
    stretch that starts there, cut at the next onset; ``n_samples`` only when the onset step is not labelled.
    Without (real runs): the contiguous labelled stretches of ``step_class``.

    Args:
        fault: the run's fault attribute.
        step_class: (n_steps,) labels, non-zero = fault.

    Returns:
        [(start, stop), ...] in time order.
    """
    onsets = sorted((int(e["onset_index"]), int(e.get("n_samples", 0))) for e in fault.get("events") or [])
    if not onsets:
        return detection.label_events(step_class)
    normal = np.asarray(step_class) == 0
    spans = []
    for k, (start, n_samples) in enumerate(onsets):
        limit = onsets[k + 1][0] if k + 1 < len(onsets) else normal.size
        if start >= normal.size or normal[start]:
            spans.append((start, min(limit, start + n_samples)))
            continue
        ends = np.flatnonzero(normal[start:limit])
        spans.append((start, start + int(ends[0]) if ends.size else limit))
    return spans


def load_runs(path: Path, inputs: list[str] | None = None) -> tuple[list[RunSeries], dict]:
    """Read a dataset through ``dtsim.data.ShardDataset`` (whole runs, every split).

    Args:
        path: dataset folder (manifest.json and shards).
        inputs: channel names to use, in order; None: the header's ``default_inputs``.

    Returns:
        (runs in run-index order, header with ``inputs`` (names) and ``input_channels`` (their channel records,
        with unit and group) added).

    Raises:
        ValueError: a channel of ``inputs`` is not in the dataset.
    """
    try:
        dataset = ShardDataset(path, channels=inputs)
    except UsageError as exc:
        raise ValueError(str(exc)) from None
    runs = []
    for k in range(len(dataset.runs)):
        r = dataset.read_run(k)
        runs.append(RunSeries(r.run_index, r.split, r.channels, r.step_class != 0,
                              fault_events(r.fault, r.step_class), r.params))
    records = {c["name"]: c for c in dataset.header["channels"]}
    header = dict(dataset.header, inputs=dataset.channels, input_channels=[records[n] for n in dataset.channels])
    return runs, header


def target_column(cfg: Config, header: dict) -> int:
    """Column of ``cfg.target`` among the header's inputs (RPU overwrites it there, so it must be one)."""
    if cfg.target not in header["inputs"]:
        raise ValueError(f"target {cfg.target!r} is not among the inputs {header['inputs']} (RPU replaces it there)")
    return header["inputs"].index(cfg.target)


@dataclass
class Standardiser:
    """Per-input mean and standard deviation, fitted on training runs only.

    Attributes:
        mean: (n_inputs,) in the input units.
        scale: (n_inputs,) standard deviations (1 where an input is constant).
        fitted_on: run indices the statistics come from.
    """

    mean: np.ndarray
    scale: np.ndarray
    fitted_on: list[int]

    @classmethod
    def fit(cls, runs: list[RunSeries]) -> Standardiser:
        """Fit on every step of ``runs`` (pass the training runs only)."""
        if not runs:
            raise ValueError("no training runs to fit the standardiser on")
        fitted = Standardisation.fit([r.x for r in runs], fitted_on=[r.run_index for r in runs])
        return cls(fitted.mean, fitted.std, list(fitted.fitted_on))

    def transform(self, x: np.ndarray) -> np.ndarray:
        """(n, n_inputs) raw -> standardised float32."""
        return ((x - self.mean) / self.scale).astype(np.float32)

    def to_unit(self, values: np.ndarray, column: int) -> np.ndarray:
        """Standardised values of input ``column`` back to its unit (degC for the target)."""
        return np.asarray(values, dtype=np.float64) * self.scale[column] + self.mean[column]


class WindowSet:
    """The windows of a list of runs, gathered lazily from one concatenated standardised array.

    Args:
        runs: the runs (windows never cross their boundaries).
        scaler: the standardiser.
        column: target column.
        cfg: window geometry.
        limit: keep at most this many windows, drawn with ``rng`` (quick mode); None keeps all.
        rng: generator for the subsample.
    """

    def __init__(self, runs: list[RunSeries], scaler: Standardiser, column: int, cfg: Config,
                 limit: int | None = None, rng: np.random.Generator | None = None):
        parts, last, offset = [], [], 0
        for r in runs:
            parts.append(scaler.transform(r.x))
            last.append(offset + rpu.window_last_points(r.x.shape[0], cfg.input_len, cfg.pred_len))  # Eq. 2-3
            offset += r.x.shape[0]
        self._column = column
        self.x = torch.from_numpy(np.concatenate(parts)) if parts else torch.empty(0, 0)
        self.y = self.x[:, column] if parts else torch.empty(0)
        self.last = np.concatenate(last) if last else np.empty(0, np.int64)
        if limit is not None and self.last.size > limit:
            self.last = np.sort((rng or np.random.default_rng(0)).choice(self.last, limit, replace=False))
        rows_in, rows_out = rpu.window_rows(self.last, cfg.input_len, cfg.pred_len)
        self.rows_in, self.rows_out = torch.from_numpy(rows_in), torch.from_numpy(rows_out)

    def __len__(self) -> int:
        return int(self.last.size)

    def to(self, device: torch.device) -> WindowSet:
        """Move the set's arrays to ``device`` once (batches are then gathered there); returns self."""
        self.x, self.rows_in, self.rows_out = self.x.to(device), self.rows_in.to(device), self.rows_out.to(device)
        self.y = self.x[:, self._column] if self.x.numel() else self.y.to(device)
        return self

    def batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Windows ``index``: inputs (b, input_len, n_inputs) and targets (b, pred_len), standardised."""
        return self.x[self.rows_in[index]], self.y[self.rows_out[index]]


def n_windows(runs: list[RunSeries], cfg: Config) -> int:
    """Windows the runs give (n_steps - span + 1 per run long enough)."""
    return int(sum(max(0, r.x.shape[0] - cfg.span + 1) for r in runs))
