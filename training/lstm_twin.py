"""LSTM digital twin of the ArmPi base motor and its fault detector with Recursive Prediction Update.

Study: armpi_lstm_rpu.txt (Eq. 2-4, 11-12, Table 1, section 4.3, section 5). Windows of step 1 per run: the 18 inputs
(position, voltage, temperature of the six servos: the dataset header's ``default_inputs``) at t-39 ... t-10 predict
the motor-6 temperature at t-9 ... t. LSTM(18 -> 256, 3 layers, dropout 0.2) -> Linear(256 -> 10); Adam, lr 1e-4,
MSE, up to 100 epochs with early stopping on the validation loss (best weights restored). Inputs are standardised
with the mean and standard deviation of the training runs only; the target is the standardised temperature_6
column, converted back to degC for every residual. The threshold epsilon_max comes from the validation residuals
of the last predicted point (default: their maximum rounded up to the next whole degree, as in the paper); a step
is a fault when its residual exceeds it. Detection runs without and with RPU (``training/rpu.py``).

Experiments (``--experiment``):
    sim     ``data/armpi_fpv``: the runs' chronological train/valid/test split attributes (7 : 1.5 : 1.5 by session);
            faults only in the test sessions.
    real    ``data/armpi_real``: score the runs whose motor-6 temperature carries labelled faults, (i) with twins
            trained on the real normal runs, K-fold cross-validated by run (epsilon_max from the held-out normal
            fold), (ii) with the sim model and its standardisation (epsilon_max from the sim validation set, and
            from the real normal runs' residuals). Needs ``<out>/sim/checkpoint.pt`` for (ii).
    all     sim, then real.

Outputs under ``--out`` (default results/lstm_twin): ``sim/`` and ``real/`` with metrics.json, PNG figures and
checkpoints, and ``summary.md`` (ours beside the paper's values and the linear-regression RPU reference).

Examples:
    python -m training.lstm_twin --experiment sim --max-epochs 20 --patience 5
    python -m training.lstm_twin --experiment real --folds 3
    python -m training.lstm_twin --quick                            # minutes: 2 epochs, subsampled windows
    python -m training.lstm_twin --experiment sim --from-checkpoint  # evaluate a saved (or interrupted) run
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from sklearn.preprocessing import StandardScaler
from torch import nn
from tqdm import tqdm

from dtsim import versions
from dtsim.shards import iter_dataset, load_manifest, read_header, shard_paths
from training import lstm_twin_report as report
from training import rpu

#: The paper's test-set detection metrics with RPU (section 5); reported beside ours, never used in computation.
PAPER_RPU = {"accuracy": 0.9911, "precision": 0.9638, "recall": 0.8257, "f1": 0.8894}
#: Public linear-regression RPU baseline on the real robot: per-run F1, mean and std, cross-validated by run.
LINEAR_RPU_REFERENCE = {"f1_mean": 0.68, "f1_std": 0.25}


@dataclass(frozen=True)
class Config:
    """Study configuration; model and optimiser defaults are the paper's Table 1."""

    data: str = "data/armpi_fpv"
    real: str = "data/armpi_real"
    out: str = "results/lstm_twin"
    experiment: str = "all"
    target: str = "temperature_6"  # the paper's predicted signal (motor 6, base yaw), degC; must be an input
    input_len: int = rpu.INPUT_LEN  # t-39 ... t-10 (Eq. 2)
    pred_len: int = rpu.PRED_LEN  # t-9 ... t (Eq. 3)
    rpu_first_lag: int = rpu.RPU_FIRST_LAG  # RPU replaces t-14 ... t-10 (section 4.3)
    rpu_last_lag: int = rpu.RPU_LAST_LAG
    hidden: int = 256
    layers: int = 3
    dropout: float = 0.2
    learning_rate: float = 1e-4
    batch_size: int = 64  # not given by the paper
    max_epochs: int = 100
    patience: int = 5  # epochs without validation-loss improvement before stopping (not in the paper)
    threshold_rule: str = "max_ceil"  # max | max_ceil | quantile:q (paper: the maximum, rounded up to 3 degC)
    threshold_margin: float = 0.0  # degC added after the rule
    folds: int = 3  # real experiment (i): folds over the real normal runs
    seed: int = 0
    threads: int = 1
    quick: bool = False
    quick_windows: int = 2000  # quick mode: training and validation-loss windows drawn per set
    from_checkpoint: bool = False  # evaluate the saved checkpoints (sim, real folds) instead of training

    def __post_init__(self) -> None:
        """Validate the fields."""
        if self.experiment not in ("sim", "real", "all"):
            raise ValueError(f"experiment={self.experiment!r} must be sim, real or all")
        for name, low in (("input_len", 1), ("pred_len", 1), ("hidden", 1), ("layers", 1), ("batch_size", 1),
                          ("max_epochs", 1), ("patience", 1), ("folds", 2), ("threads", 1), ("quick_windows", 1)):
            if getattr(self, name) < low:
                raise ValueError(f"{name}={getattr(self, name)!r} must be at least {low}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout={self.dropout!r} is out of range [0, 1)")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate={self.learning_rate!r} must be positive")
        if not self.pred_len <= self.rpu_last_lag <= self.rpu_first_lag < self.input_len + self.pred_len:
            raise ValueError(f"rpu lags {self.rpu_first_lag}..{self.rpu_last_lag} must lie in the input window "
                             f"(pred_len <= last <= first < input_len + pred_len)")
        if self.threshold_margin < 0:
            raise ValueError(f"threshold_margin={self.threshold_margin!r} must be non-negative")
        rpu.parse_threshold_rule(self.threshold_rule)

    @property
    def span(self) -> int:
        """Steps a window covers (40): the first last-point index is span - 1."""
        return self.input_len + self.pred_len


# ------------------------------------------------------------------------------------------------------- data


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
        return rpu.label_events(step_class)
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
    """Read a dataset through ``dtsim.shards``.

    Args:
        path: dataset folder (manifest.json and shards).
        inputs: channel names to use, in order; None: the header's ``default_inputs``.

    Returns:
        (runs in run-index order, header with ``inputs`` added).
    """
    header = read_header(shard_paths(path)[0])
    names = header["channel_names"]
    inputs = list(header["default_inputs"] if inputs is None else inputs)
    missing = [n for n in inputs if n not in names]
    if missing:
        raise ValueError(f"{path}: channels {missing} are missing (has {names})")
    columns = [names.index(n) for n in inputs]
    runs = [RunSeries(r.run_index, r.split, np.ascontiguousarray(r.channels[:, columns]), r.step_class != 0,
                      fault_events(r.fault, r.step_class), r.params) for r in iter_dataset(path)]
    header["inputs"] = inputs
    return runs, header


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
        scaler = StandardScaler().fit(np.concatenate([r.x for r in runs]))
        return cls(scaler.mean_.astype(np.float64), scaler.scale_.astype(np.float64), [r.run_index for r in runs])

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
            last.append(offset + rpu.window_last_points(r.x.shape[0], cfg.input_len, cfg.pred_len))
            offset += r.x.shape[0]
        self.x = torch.from_numpy(np.concatenate(parts)) if parts else torch.empty(0, 0)
        self.y = self.x[:, column] if parts else torch.empty(0)
        self.last = np.concatenate(last) if last else np.empty(0, np.int64)
        if limit is not None and self.last.size > limit:
            self.last = np.sort((rng or np.random.default_rng(0)).choice(self.last, limit, replace=False))
        rows_in, rows_out = rpu.window_rows(self.last, cfg.input_len, cfg.pred_len)
        self.rows_in, self.rows_out = torch.from_numpy(rows_in), torch.from_numpy(rows_out)

    def __len__(self) -> int:
        return int(self.last.size)

    def batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Windows ``index``: inputs (b, input_len, n_inputs) and targets (b, pred_len), standardised."""
        return self.x[self.rows_in[index]], self.y[self.rows_out[index]]


# ------------------------------------------------------------------------------------------------------ model


class LSTMTwin(nn.Module):
    """Stacked LSTM regressor: (batch, 30, 18) inputs -> (batch, 10) predicted motor-6 temperatures.

    Args:
        n_inputs: features per step (18).
        hidden: LSTM hidden units (256).
        layers: stacked LSTM layers (3).
        dropout: dropout between LSTM layers (0.2).
        pred_len: predicted steps (10).
    """

    def __init__(self, n_inputs: int = 18, hidden: int = 256, layers: int = 3, dropout: float = 0.2,
                 pred_len: int = rpu.PRED_LEN):
        super().__init__()
        self.lstm = nn.LSTM(n_inputs, hidden, num_layers=layers, dropout=dropout if layers > 1 else 0.0,
                            batch_first=True)
        self.head = nn.Linear(hidden, pred_len)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predictions (batch, pred_len) from the last hidden state of the top layer."""
        y, _ = self.lstm(x)
        return self.head(y[:, -1])


def make_model(cfg: Config, n_inputs: int) -> LSTMTwin:
    """The twin with the configured sizes."""
    return LSTMTwin(n_inputs, cfg.hidden, cfg.layers, cfg.dropout, cfg.pred_len)


def predictor(model: nn.Module) -> rpu.Predictor:
    """Wrap a model as a numpy predictor for ``training.rpu`` (eval mode, no gradients)."""
    model.eval()

    def predict(windows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return model(torch.from_numpy(np.ascontiguousarray(windows, dtype=np.float32))).double().numpy()

    return predict


def _mean_loss(model: nn.Module, windows: WindowSet, batch: int = 2048) -> float:
    model.eval()
    total = 0.0
    with torch.no_grad():
        for start in range(0, len(windows), batch):
            xb, yb = windows.batch(torch.arange(start, min(len(windows), start + batch)))
            total += nn.functional.mse_loss(model(xb), yb, reduction="sum").item() / yb.shape[1]
    return total / max(1, len(windows))


def train_twin(cfg: Config, train: WindowSet, valid: WindowSet, n_inputs: int, name: str, progress: bool = True,
               on_best=None) -> tuple[LSTMTwin, dict]:
    """Train with Adam/MSE and early stopping on the validation loss; the best weights are restored.

    Args:
        cfg: configuration (sizes, optimiser, epochs, patience, seed).
        train: training windows.
        valid: validation windows (early stopping).
        n_inputs: features per step.
        name: label of the bars and log lines.
        progress: show a tqdm bar per epoch.
        on_best: optional callable(model, training_info) called after every improving epoch (checkpointing).

    Returns:
        (model, training info: history of standardised MSE per epoch, best epoch, epochs run, seconds).
    """
    torch.manual_seed(cfg.seed)
    model = make_model(cfg, n_inputs)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    shuffle = torch.Generator().manual_seed(cfg.seed)
    history: dict[str, list[float]] = {"train_loss": [], "valid_loss": [], "seconds": []}
    best_loss, best_epoch, best_state = float("inf"), 0, None
    info: dict = {}
    n = len(train)
    started = time.perf_counter()
    for epoch in range(1, cfg.max_epochs + 1):
        t0 = time.perf_counter()
        model.train()
        order = torch.randperm(n, generator=shuffle)
        total = 0.0
        bar = tqdm(range(0, n, cfg.batch_size), desc=f"{name} epoch {epoch}", unit="batch", leave=False,
                   disable=not progress, mininterval=1.0)
        for start in bar:
            idx = order[start:start + cfg.batch_size]
            xb, yb = train.batch(idx)
            loss = nn.functional.mse_loss(model(xb), yb)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * idx.numel()
        valid_loss = _mean_loss(model, valid)
        history["train_loss"].append(total / max(1, n))
        history["valid_loss"].append(valid_loss)
        history["seconds"].append(time.perf_counter() - t0)
        print(f"{name} epoch {epoch}: train MSE {total / max(1, n):.5f}, valid MSE {valid_loss:.5f} (standardised) "
              f"({history['seconds'][-1]:.0f} s)", file=sys.stderr)
        improved = valid_loss < best_loss
        if improved:
            best_loss, best_epoch = valid_loss, epoch
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        info = {"history": history, "best_epoch": best_epoch, "epochs_run": epoch,
                "stopped_early": False, "train_seconds": time.perf_counter() - started,
                "train_windows": n, "valid_windows": len(valid)}
        if improved and on_best is not None:
            on_best(model, info)
        if epoch - best_epoch >= cfg.patience:
            info["stopped_early"] = epoch < cfg.max_epochs
            break
    if best_state is None:  # the validation loss was never finite
        raise ValueError(f"{name}: the validation loss is not finite ({history['valid_loss']})")
    model.load_state_dict(best_state)
    model.eval()
    return model, info


# ------------------------------------------------------------------------------------------------- evaluation


def residuals(model: nn.Module, runs: list[RunSeries], scaler: Standardiser, column: int, cfg: Config) -> dict:
    """Plain (no RPU) predictions of some runs and their last-point residuals, degC.

    Returns:
        ``{"residual": (n,) |T6_hat(t) - T6(t)|, "signed": (n,) T6_hat(t) - T6(t), "pred_all": (n, pred_len),
        "truth_all": (n, pred_len)}`` over every window of ``runs``.
    """
    predict = predictor(model)
    signed, pred_all, truth_all = [], [], []
    for r in runs:
        last = rpu.window_last_points(r.x.shape[0], cfg.input_len, cfg.pred_len)
        if last.size == 0:
            continue
        p = scaler.to_unit(rpu.predict_last_points(scaler.transform(r.x), last, predict, cfg.input_len,
                                                   cfg.pred_len), column)
        truth = r.x[rpu.window_rows(last, cfg.input_len, cfg.pred_len)[1], column].astype(np.float64)
        pred_all.append(p)
        truth_all.append(truth)
        signed.append(p[:, -1] - truth[:, -1])
    if not signed:
        raise ValueError("no run is long enough for one window")
    s = np.concatenate(signed)
    return {"residual": np.abs(s), "signed": s, "pred_all": np.concatenate(pred_all),
            "truth_all": np.concatenate(truth_all)}


def regression_metrics(pred_all: np.ndarray, truth_all: np.ndarray) -> dict:
    """MSE (degC^2), RMSE (degC) and R^2 of the last point and of all predicted points."""
    out = {}
    for key, p, y in (("last_point", pred_all[:, -1], truth_all[:, -1]), ("all_points", pred_all, truth_all)):
        mse = float(np.mean((p - y) ** 2))
        var = float(np.var(y))
        out[key] = {"mse_c2": mse, "rmse_c": mse ** 0.5, "r2": 1.0 - mse / var if var > 0 else None}
    return out


def detect(model: nn.Module, runs: list[RunSeries], scaler: Standardiser, column: int, threshold: float,
           cfg: Config) -> list[dict]:
    """Run the detector without and with RPU over whole runs.

    Returns:
        Per run: run_index, last (n_w,), truth (n_w,) degC, label (n_w,) bool, events, and for ``plain`` and
        ``rpu``: predicted last points (n_w,) degC and alarms (n_w,) bool.
    """
    predict = predictor(model)
    out = []
    for r in runs:
        last = rpu.window_last_points(r.x.shape[0], cfg.input_len, cfg.pred_len)
        if last.size == 0:
            continue
        xs = scaler.transform(r.x)
        plain = rpu.predict_last_points(xs, last, predict, cfg.input_len, cfg.pred_len)[:, -1]
        truth = r.x[:, column].astype(np.float64)
        item = {"run_index": r.run_index, "last": last, "truth": truth[last], "label": r.label[last],
                "events": r.events, "n_steps": r.x.shape[0]}
        for mode, on in (("plain", False), ("rpu", True)):
            pred, alarm = rpu.detect_run(xs, truth, column, threshold, predict, lambda v: scaler.to_unit(v, column),
                                         rpu=on, input_len=cfg.input_len, pred_len=cfg.pred_len,
                                         first_lag=cfg.rpu_first_lag, last_lag=cfg.rpu_last_lag, plain=plain)
            item[mode] = {"pred": pred[last], "alarm": alarm[last], "alarm_full": alarm}
        out.append(item)
    return out


def score(results: list[dict], dt: float, first: int) -> dict:
    """Per-sample, event-wise and per-run metrics of :func:`detect` results, for both modes."""
    out = {}
    for mode in ("plain", "rpu"):
        label = np.concatenate([r["label"] for r in results])
        alarm = np.concatenate([r[mode]["alarm"] for r in results])
        samples = rpu.detection_metrics(label, alarm)
        events = rpu.summarise_events(
            [rpu.event_metrics(r["events"], r[mode]["alarm_full"], first) for r in results], dt)
        per_run = []
        for r in results:
            m = rpu.detection_metrics(r["label"], r[mode]["alarm"])
            per_run.append({"run_index": r["run_index"], "f1": m["f1"], "precision": m["precision"],
                            "recall": m["recall"], "n_fault_samples": m["tp"] + m["fn"], "n_alarms": m["tp"] + m["fp"]})
        out[mode] = {"samples": samples, "events": events, "per_run": per_run,
                     "confusion_matrix": [[samples["tn"], samples["fp"]], [samples["fn"], samples["tp"]]]}
    return out


def _checkpoint(path: Path, model: nn.Module, cfg: Config, header: dict, scaler: Standardiser, column: int,
                info: dict, threshold: dict | None, data: str) -> None:
    manifest = load_manifest(Path(data))
    torch.save({
        "model_state": model.state_dict(),
        "model": {"n_inputs": len(header["inputs"]), "hidden": cfg.hidden, "layers": cfg.layers,
                  "dropout": cfg.dropout, "pred_len": cfg.pred_len},
        "config": asdict(cfg), "inputs": header["inputs"], "target": cfg.target, "target_column": column,
        "scaler_mean": scaler.mean, "scaler_scale": scaler.scale, "scaler_fitted_on": scaler.fitted_on,
        "training": info, "threshold": threshold, "quick": cfg.quick,
        "dataset": {"path": data, "system": header["system"], "root_seed": manifest["root_seed"],
                    "sha256": {s["file"]: s["sha256"] for s in manifest["shards"]}},
        "versions": {"torch": torch.__version__, **versions.git_state()},
    }, path)


def load_checkpoint(path: Path) -> tuple[LSTMTwin, Standardiser, dict]:
    """Model, standardiser and the raw checkpoint dict saved by this module."""
    ck = torch.load(path, weights_only=False)
    model = LSTMTwin(**ck["model"])
    model.load_state_dict(ck["model_state"])
    model.eval()
    return model, Standardiser(np.asarray(ck["scaler_mean"]), np.asarray(ck["scaler_scale"]),
                               list(ck["scaler_fitted_on"])), ck


def _target_column(cfg: Config, header: dict) -> int:
    if cfg.target not in header["inputs"]:
        raise ValueError(f"target {cfg.target!r} is not among the inputs {header['inputs']} (RPU replaces it there)")
    return header["inputs"].index(cfg.target)


def _subsample_limit(cfg: Config) -> int | None:
    return cfg.quick_windows if cfg.quick else None


def _run_meta(cfg: Config) -> dict:
    return {"quick": cfg.quick, "config": asdict(cfg), "versions": {"torch": torch.__version__,
                                                                    **versions.git_state()}}


# ---------------------------------------------------------------------------------------------------- studies


def run_sim(cfg: Config, progress: bool = True) -> dict:
    """Simulated experiment: train (or load), set epsilon_max on validation, detect on test; write results."""
    out = Path(cfg.out) / "sim"
    out.mkdir(parents=True, exist_ok=True)
    runs, header = load_runs(Path(cfg.data))
    column = _target_column(cfg, header)
    sets = {s: [r for r in runs if r.split == s] for s in ("train", "valid", "test")}
    for s, members in sets.items():
        if not members:
            raise ValueError(f"{cfg.data}: no {s} runs")
    ck_path = out / "checkpoint.pt"
    if cfg.from_checkpoint:
        model, scaler, ck = load_checkpoint(ck_path)
        if ck["inputs"] != header["inputs"]:
            raise ValueError(f"{ck_path} was trained on inputs {ck['inputs']}, the dataset has {header['inputs']}")
        info = ck["training"]
    else:
        scaler = Standardiser.fit(sets["train"])
        rng = np.random.default_rng(cfg.seed)
        train = WindowSet(sets["train"], scaler, column, cfg, _subsample_limit(cfg), rng)
        valid = WindowSet(sets["valid"], scaler, column, cfg, _subsample_limit(cfg), rng)
        model, info = train_twin(cfg, train, valid, len(header["inputs"]), "sim", progress,
                                 on_best=lambda m, i: _checkpoint(ck_path, m, cfg, header, scaler, column, i, None,
                                                                  cfg.data))
    val = residuals(model, sets["valid"], scaler, column, cfg)
    threshold = rpu.threshold_from_residuals(val["residual"], cfg.threshold_rule, cfg.threshold_margin)
    _checkpoint(ck_path, model, cfg, header, scaler, column, info, threshold, cfg.data)
    results = detect(model, sets["test"], scaler, column, threshold["used"], cfg)
    normal = np.concatenate([~r["label"] for r in results])
    test_pred = np.concatenate([r["plain"]["pred"] for r in results])[normal, None]
    test_truth = np.concatenate([r["truth"] for r in results])[normal, None]
    scores = score(results, header["dt"], cfg.span - 1)
    manifest = load_manifest(Path(cfg.data))
    metrics = {
        **_run_meta(cfg), "experiment": "sim", "inputs": header["inputs"], "target": cfg.target,
        "standardisation": {"fitted_on": "train runs only", "runs": scaler.fitted_on, "mean": scaler.mean.tolist(),
                            "scale": scaler.scale.tolist()},
        "training": info, "threshold": threshold,
        "threshold_quantiles": {q: float(np.quantile(val["residual"], float(q))) for q in ("0.5", "0.99", "0.999")},
        "regression": {"valid": regression_metrics(val["pred_all"], val["truth_all"]),
                       "test_normal_samples": regression_metrics(test_pred, test_truth)["last_point"]},
        "detection": scores, "paper_rpu": PAPER_RPU,
        "windows": {s: int(sum(max(0, r.x.shape[0] - cfg.span + 1) for r in m)) for s, m in sets.items()},
        "runs": {s: [r.run_index for r in m] for s, m in sets.items()},
        "dataset": {"path": cfg.data, "system": header["system"], "root_seed": manifest["root_seed"],
                    "n_runs": manifest["n_runs"], "dt": header["dt"]},
    }
    _strip_delays(metrics["detection"])
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True) + "\n")
    report.sim_figures(out, metrics, val["signed"], results, threshold["used"], header["dt"], cfg.quick)
    s = scores["rpu"]["samples"]
    print(f"sim{' [quick]' if cfg.quick else ''}: epsilon_max {threshold['used']:.3f} degC (raw max "
          f"{threshold['raw_max']:.3f}); with RPU accuracy {s['accuracy']:.4f} precision {s['precision']:.4f} "
          f"recall {s['recall']:.4f} F1 {s['f1']:.4f}; without RPU F1 {scores['plain']['samples']['f1']:.4f} -> {out}")
    return metrics


def _strip_delays(detection: dict) -> None:
    """Keep the delay list (useful) but make sure everything is JSON-serialisable plain Python."""
    for mode in detection.values():
        mode["events"]["delays_samples"] = [int(d) for d in mode["events"]["delays_samples"]]


def _per_run_stats(per_run: list[dict]) -> dict:
    f1 = np.array([p["f1"] for p in per_run if p["n_fault_samples"] > 0], dtype=float)
    return {"f1_mean": float(f1.mean()) if f1.size else None, "f1_std": float(f1.std()) if f1.size else None,
            "n": int(f1.size)}


def _setting(name: str, threshold_source: str, results: list[dict], thresholds: list[dict], dt: float,
             first: int, extra: dict) -> dict:
    sc = score(results, dt, first)
    _strip_delays(sc)
    return {"name": name, "threshold_source": threshold_source, "thresholds": thresholds, **extra,
            "pooled": {m: {"samples": sc[m]["samples"], "events": sc[m]["events"],
                           "confusion_matrix": sc[m]["confusion_matrix"]} for m in sc},
            "per_run": {m: sc[m]["per_run"] for m in sc},
            "per_run_f1": {m: _per_run_stats(sc[m]["per_run"]) for m in sc}}


def run_real(cfg: Config, progress: bool = True) -> dict:
    """Real-robot experiment: (i) twins trained on real normal runs, K-fold by run; (ii) the sim model."""
    out = Path(cfg.out) / "real"
    out.mkdir(parents=True, exist_ok=True)
    runs, header = load_runs(Path(cfg.real))
    column = _target_column(cfg, header)
    short = [r.run_index for r in runs if r.x.shape[0] < cfg.span]
    runs = [r for r in runs if r.x.shape[0] >= cfg.span]
    normal = [r for r in runs if r.params.get("normal")]
    faulty = [r for r in runs if r.params.get("motor6_fault")]
    if len(normal) < 2:
        raise ValueError(f"{cfg.real}: {len(normal)} usable normal runs (params['normal']), need at least 2")
    if not faulty:
        raise ValueError(f"{cfg.real}: no usable run with params['motor6_fault']")
    n_folds = min(cfg.folds, len(normal))
    order = np.random.default_rng(cfg.seed).permutation(len(normal))
    folds = [sorted(normal[i].run_index for i in part) for part in np.array_split(order, n_folds)]
    dt, first = header["dt"], cfg.span - 1
    rng = np.random.default_rng(cfg.seed)
    fold_results, thresholds, infos = [], [], []
    for k, held_out in enumerate(folds):
        train_runs = [r for r in normal if r.run_index not in held_out]
        held = [r for r in normal if r.run_index in held_out]
        fold_cfg = replace(cfg, seed=cfg.seed + k)
        fold_dir = out / f"fold_{k}"
        fold_dir.mkdir(exist_ok=True)
        if cfg.from_checkpoint and (fold_dir / "checkpoint.pt").exists():  # evaluate the fold's saved twin
            model, scaler, ck = load_checkpoint(fold_dir / "checkpoint.pt")
            info = ck["training"]
        else:
            scaler = Standardiser.fit(train_runs)
            train = WindowSet(train_runs, scaler, column, cfg, _subsample_limit(cfg), rng)
            valid = WindowSet(held, scaler, column, cfg, _subsample_limit(cfg), rng)
            model, info = train_twin(fold_cfg, train, valid, len(header["inputs"]), f"real fold {k}", progress)
        threshold = rpu.threshold_from_residuals(residuals(model, held, scaler, column, cfg)["residual"],
                                                 cfg.threshold_rule, cfg.threshold_margin)
        _checkpoint(fold_dir / "checkpoint.pt", model, fold_cfg, header, scaler, column, info, threshold, cfg.real)
        info = {**info, "fold": k, "train_runs": [r.run_index for r in train_runs], "held_out_runs": held_out}
        report.loss_curves_png(info["history"], info["best_epoch"], fold_dir / "loss_curves.png",
                               report.title(f"real twin, fold {k}", cfg.quick))
        fold_results += detect(model, faulty, scaler, column, threshold["used"], cfg)
        thresholds.append(threshold)
        infos.append(info)
    settings = [_setting("(i) trained on real normal runs", f"held-out normal fold ({n_folds}-fold CV by run)",
                         fold_results, thresholds, dt, first, {"folds": folds, "training": infos})]
    sim_ck = Path(cfg.out) / "sim" / "checkpoint.pt"
    sim_results = None
    if sim_ck.exists():
        model, scaler, ck = load_checkpoint(sim_ck)
        if ck["threshold"] is None:
            raise ValueError(f"{sim_ck} has no threshold yet (run --experiment sim --from-checkpoint)")
        sim_inputs = ck["inputs"]
        if sim_inputs != header["inputs"]:
            raise ValueError(f"the sim model's inputs {sim_inputs} differ from the real dataset's {header['inputs']}")
        sim_results = detect(model, faulty, scaler, column, ck["threshold"]["used"], cfg)
        sim_extra = {"sim_checkpoint": str(sim_ck), "sim_quick": ck["quick"]}
        settings.append(_setting("(ii) trained on simulated data", "sim validation set", sim_results,
                                 [ck["threshold"]], dt, first, sim_extra))
        th_real = rpu.threshold_from_residuals(residuals(model, normal, scaler, column, cfg)["residual"],
                                               cfg.threshold_rule, cfg.threshold_margin)
        settings.append(_setting("(ii) trained on simulated data", "real normal runs (all)",
                                 detect(model, faulty, scaler, column, th_real["used"], cfg), [th_real], dt, first,
                                 sim_extra))
        skipped = None
    else:
        skipped = f"{sim_ck} not found: run --experiment sim first"
        print(f"note: setting (ii) skipped, {skipped}", file=sys.stderr)
    metrics = {
        **_run_meta(cfg), "experiment": "real", "inputs": header["inputs"], "target": cfg.target,
        "standardisation": "(i) per fold, training folds' normal runs only; (ii) the sim training set's",
        "runs": {"normal": [r.run_index for r in normal], "motor6_fault": [r.run_index for r in faulty],
                 "too_short": short},
        "n_folds": n_folds, "settings": settings, "sim_model_skipped": skipped,
        "linear_rpu_reference": LINEAR_RPU_REFERENCE,
        "dataset": {"path": cfg.real, "system": header["system"], "n_runs": len(runs) + len(short), "dt": dt},
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True) + "\n")
    report.real_figures(out, metrics, fold_results[: len(faulty)], sim_results, thresholds[0]["used"], dt, cfg.quick)
    for s in settings:
        f = s["per_run_f1"]["rpu"]
        print(f"real{' [quick]' if cfg.quick else ''} {s['name']} (epsilon from {s['threshold_source']}): per-run F1 "
              f"with RPU {f['f1_mean']:.3f} +- {f['f1_std']:.3f}, pooled F1 {s['pooled']['rpu']['samples']['f1']:.3f}")
    return metrics


# --------------------------------------------------------------------------------------------------------- CLI


def _parse_set(items: list[str]) -> dict:
    """``field=value`` overrides of Config fields, converted to the field's type."""
    fields = {f.name: f for f in dataclasses.fields(Config)}
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of {sorted(fields)}")
        kind = type(getattr(Config(), key))
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {item!r}: {key} takes true or false")
            out[key] = value.lower() in ("true", "1")
        else:
            try:
                out[key] = kind(value)
            except ValueError:
                raise ValueError(f"--set {item!r}: {key} takes a {kind.__name__}") from None
    return out


def run(cfg: Config, progress: bool = True) -> dict:
    """Run the configured experiments and write ``summary.md``; returns {experiment: metrics}."""
    torch.set_num_threads(cfg.threads)
    done = {}
    if cfg.experiment in ("sim", "all"):
        done["sim"] = run_sim(cfg, progress)
    if cfg.experiment in ("real", "all"):
        done["real"] = run_real(cfg, progress)
    print(f"summary: {report.write_summary(Path(cfg.out), PAPER_RPU, LINEAR_RPU_REFERENCE)}")
    return done


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m training.lstm_twin", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    d = Config()
    parser.add_argument("--data", default=d.data, help="simulated dataset (default: %(default)s)")
    parser.add_argument("--real", default=d.real, help="real-robot dataset (default: %(default)s)")
    parser.add_argument("--out", default=d.out, help="results folder (default: %(default)s)")
    parser.add_argument("--experiment", default=d.experiment, choices=("sim", "real", "all"))
    parser.add_argument("--max-epochs", type=int, default=None, help=f"default {d.max_epochs} (quick: 2)")
    parser.add_argument("--patience", type=int, default=d.patience)
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--threshold-rule", default=d.threshold_rule, help="max | max_ceil | quantile:q")
    parser.add_argument("--threshold-margin", type=float, default=d.threshold_margin, help="degC added to the rule")
    parser.add_argument("--folds", type=int, default=d.folds, help="real experiment (i): folds over normal runs")
    parser.add_argument("--quick", action="store_true", help="2 epochs, subsampled windows (labelled quick)")
    parser.add_argument("--from-checkpoint", action="store_true", help="sim: evaluate <out>/sim/checkpoint.pt")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override any Config field, e.g. --set hidden=8 (repeatable)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        max_epochs = args.max_epochs if args.max_epochs is not None else (2 if args.quick else d.max_epochs)
        cfg = Config(data=args.data, real=args.real, out=args.out, experiment=args.experiment, max_epochs=max_epochs,
                     patience=args.patience, batch_size=args.batch_size, threshold_rule=args.threshold_rule,
                     threshold_margin=args.threshold_margin, folds=args.folds, quick=args.quick,
                     from_checkpoint=args.from_checkpoint, seed=args.seed, threads=args.threads)
        cfg = replace(cfg, **_parse_set(args.set))
        needed = ([cfg.data] if cfg.experiment in ("sim", "all") else []) + (
            [cfg.real] if cfg.experiment in ("real", "all") else [])
        for path in needed:
            if not (Path(path) / "manifest.json").exists():
                raise ValueError(f"no dataset at {path} (run `make datasets` first)")
        if cfg.from_checkpoint and not (Path(cfg.out) / "sim" / "checkpoint.pt").exists():
            raise ValueError(f"--from-checkpoint: no {Path(cfg.out) / 'sim' / 'checkpoint.pt'}")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        run(cfg, progress=not args.no_progress)
    except ValueError as exc:  # data that cannot serve the study (no test runs, no normal real runs, ...)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
