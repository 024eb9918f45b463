"""GRU (and LSTM baseline) fault classifier of the Staubli TX60 study (Hnaïen et al.; P-TX60 in docs/references.md).

Pipeline, as in the paper (Table 1 and section 4): windows of 10 consecutive steps of the joint angles and
end-effector position, kept only when at least 80 % of their steps share one class (that class is the label);
StandardScaler fitted on the training windows only; GRU(64, sequences) -> GRU(32) -> Dense(64, ReLU) -> Dense(49,
softmax); Adam, cross-entropy, batch 32, up to 100 epochs, early stopping after 10 epochs without validation-loss
improvement, best weights restored. ``--model lstm`` is the paper's LSTM baseline (same sizes, LSTM cells).

Split protocols (``--split``):
    run     every window of a run on one side, from the runs' train/valid/test masks in the shards (default: the
            honest protocol, test runs are unseen trajectories).
    window  windows drawn independently: stratified 80/20, then 20 % of training held out for validation (what
            the paper describes). Overlapping windows of one run then sit on both sides.
    both    run both and write a comparison; the gap measures how much overlapping windows inflate the score.

``--inputs all`` adds the channels of the shards' joint-torque and joint-velocity groups (``tau``, ``qd``) to the
paper's inputs.
``--device auto|cpu|cuda`` trains on a GPU where there is one; ``--resume`` continues an interrupted training after
its last finished epoch and skips a piece whose metrics.json is current (``training.pieces``, docs/training.md).

Examples:
    python -m training.gru_classifier                       # GRU, run split, data/staubli_tx60
    python -m training.gru_classifier --model lstm --split both
    python -m training.gru_classifier --data /tmp/d/staubli_tx60 --max-epochs 2 --out /tmp/results
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from sklearn.model_selection import train_test_split
from sklearn.preprocessing import StandardScaler
from torch import nn
from tqdm import tqdm

from dtsim.data import ShardDataset, window_labels
from dtsim.storage import versions
from dtsim.storage.manifest import check_study_dataset, check_study_output
from dtsim.storage.shards import load_manifest, read_header, shard_paths
from training import pieces
from training.gru_classifier.metrics import _grouped_accuracy, _location_accuracy, score_predictions, write_summary
from training.gru_classifier.paper import PAPER
from training.plots import confusion_matrix_png, training_curves_png

#: Channel groups (``dtsim.system.Channel.group``) ``--inputs all`` adds to the paper's inputs: joint torques and joint
#: velocities (the paper's section 5 names them as the signals that could separate adjacent onsets).
EXTRA_GROUPS = ("tau", "qd")


@dataclass(frozen=True)
class Config:
    """Training configuration (defaults: the paper's hyper-parameters)."""

    data: str = "data/staubli_tx60"
    out: str = "results/gru_classifier"
    model: str = "gru"
    split: str = "run"
    window: int = 10
    purity: float = 0.8
    batch_size: int = 32
    max_epochs: int = 100
    patience: int = 10
    learning_rate: float = 1e-3  # Keras Adam default (the paper gives none)
    seed: int = 0
    threads: int = 1  # torch threads, 0: every core (one is faster than two for these small layers, measured)
    inputs: str = "default"
    device: str = "auto"

    def __post_init__(self) -> None:
        """Validate the fields."""
        if self.model not in ("gru", "lstm"):
            raise ValueError(f"model={self.model!r} must be gru or lstm")
        if self.split not in ("run", "window", "both"):
            raise ValueError(f"split={self.split!r} must be run, window or both")
        if self.device not in pieces.DEVICES:
            raise ValueError(f"device={self.device!r} must be one of {pieces.DEVICES}")
        if self.inputs not in ("default", "all"):
            raise ValueError(f"inputs={self.inputs!r} must be default or all")
        for name, low in (("window", 2), ("batch_size", 1), ("max_epochs", 1), ("patience", 1), ("threads", 0)):
            if getattr(self, name) < low:
                raise ValueError(f"{name}={getattr(self, name)!r} must be at least {low}")
        if not 0.5 <= self.purity <= 1.0:
            raise ValueError(f"purity={self.purity!r} is out of range [0.5, 1]")


# ------------------------------------------------------------------------------------------------ data


@dataclass
class Windows:
    """Labelled windows: x (n, window, n_features) float32, y (n,) int64, run (n,) run index, split (n,) str."""

    x: np.ndarray
    y: np.ndarray
    run: np.ndarray
    split: np.ndarray


def make_windows(channels: np.ndarray, step_class: np.ndarray, window: int, purity: float) -> tuple:
    """Sliding windows (stride 1) whose majority class covers at least ``purity`` of the steps.

    The rule of ``dtsim.data.window_labels`` (``majority``), which the study's dataset applies to every run.

    Args:
        channels: (n_steps, n_features) one run's inputs.
        step_class: (n_steps,) class per step.
        window: steps per window.
        purity: least fraction of steps sharing the label.

    Returns:
        (x (n, window, n_features), y (n,)) of the windows kept.
    """
    starts, label = window_labels(step_class, window, 1, "majority", purity)
    if starts.size == 0:
        return np.empty((0, window, channels.shape[1]), np.float32), label
    xs = np.lib.stride_tricks.sliding_window_view(channels, window, axis=0)[starts].transpose(0, 2, 1)
    return np.ascontiguousarray(xs, dtype=np.float32), label


def load_windows(cfg: Config) -> tuple[Windows, dict]:
    """Read the dataset through ``dtsim.data.ShardDataset`` as labelled windows; returns them and the header."""
    data = Path(cfg.data)
    header = read_header(shard_paths(data)[0])
    inputs = list(header["default_inputs"])
    if cfg.inputs == "all":  # the paper's inputs, then the drive torques and joint velocities the shards also hold
        inputs += [c["name"] for c in header["channels"] if c["group"] in EXTRA_GROUPS and c["name"] not in inputs]
    dataset = ShardDataset(data, channels=inputs, window=cfg.window, stride=1, label="majority", purity=cfg.purity)
    x, y = dataset.arrays()
    runs = dataset.runs[dataset.index["run"]]
    header["inputs"] = list(inputs)
    return Windows(x, y, dataset.index["run_index"].copy(), runs["split"].astype(str)), header


def split_windows(w: Windows, protocol: str, seed: int) -> dict[str, np.ndarray]:
    """Indices of the train / valid / test windows under the ``run`` or ``window`` protocol."""
    if protocol == "run":
        return {s: np.flatnonzero(w.split == s) for s in ("train", "valid", "test")}
    every = np.arange(w.y.size)
    train, test = train_test_split(every, test_size=0.2, stratify=w.y, random_state=seed)
    train, valid = train_test_split(train, test_size=0.2, stratify=w.y[train], random_state=seed + 1)
    return {"train": np.sort(train), "valid": np.sort(valid), "test": np.sort(test)}


# ----------------------------------------------------------------------------------------------- model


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


def _evaluate(model: nn.Module, x: torch.Tensor, y: torch.Tensor, batch: int = 4096) -> tuple[float, np.ndarray]:
    """Mean cross-entropy and predicted classes (a numpy array) over a whole set, on the set's device."""
    model.eval()
    loss, predictions = torch.zeros((), device=x.device), []
    with torch.no_grad():
        for start in range(0, x.shape[0], batch):
            logits = model(x[start:start + batch])
            loss += nn.functional.cross_entropy(logits, y[start:start + batch], reduction="sum")
            predictions.append(logits.argmax(dim=1))
    predicted = torch.cat(predictions).cpu().numpy() if predictions else np.empty(0, int)
    return float(loss) / max(1, x.shape[0]), predicted


def train_model(cfg: Config, sets: dict[str, tuple[torch.Tensor, torch.Tensor]], n_classes: int,
                progress: bool = True, verbose: bool = True, state_path: Path | None = None, resume: bool = False,
                key: dict | None = None) -> tuple[nn.Module, dict[str, list[float]], int]:
    """Train with early stopping on the validation loss; returns (best model, history, best epoch).

    The sets' tensors may live on any device; the model is built on theirs. The training state goes to
    ``state_path`` after every epoch (``training.pieces.fit``) and ``resume`` continues it. ``progress`` shows a
    tqdm bar per epoch; ``verbose`` prints one summary line per epoch to stderr.
    """
    torch.manual_seed(cfg.seed)
    x_train, y_train = sets["train"]
    device = x_train.device
    model = RecurrentClassifier(x_train.shape[2], n_classes, cfg.model).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    shuffle = torch.Generator().manual_seed(cfg.seed)
    n = x_train.shape[0]

    def train_epoch(epoch: int) -> dict[str, float]:
        total = torch.zeros((), dtype=torch.float64, device=device)
        correct = torch.zeros((), dtype=torch.int64, device=device)
        for idx in tqdm(pieces.batches(n, cfg.batch_size, shuffle, device), desc=f"{cfg.model} epoch {epoch}",
                        unit="batch", leave=False, disable=not progress, mininterval=1.0):
            xb, yb = x_train[idx], y_train[idx]
            logits = model(xb)
            loss = nn.functional.cross_entropy(logits, yb)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            with torch.no_grad():  # summed on the device: no host sync per batch
                total += loss.detach() * idx.numel()
                correct += (logits.argmax(dim=1) == yb).sum()
        return {"train_loss": float(total) / n, "train_accuracy": int(correct) / n}

    def validate() -> dict[str, float]:
        valid_loss, valid_pred = _evaluate(model, *sets["valid"])
        return {"valid_loss": valid_loss,
                "valid_accuracy": float((valid_pred == sets["valid"][1].cpu().numpy()).mean())}

    fitted = pieces.fit(model, optimiser, train_epoch, validate, max_epochs=cfg.max_epochs, patience=cfg.patience,
                        generators={"shuffle": shuffle}, state_path=state_path, resume=resume, key=key,
                        label=cfg.model if verbose else "")
    return model, fitted.history, fitted.best_epoch


# ------------------------------------------------------------------------------------------------ study


def piece_name(cfg: Config) -> str:
    """The folder of one piece under ``--out``: ``<model>-<split>-split`` (``-all-inputs`` with ``--inputs all``)."""
    return f"{cfg.model}-{cfg.split}-split" + ("-all-inputs" if cfg.inputs == "all" else "")


def piece_key(cfg: Config) -> dict:
    """The piece key of one (model, split, inputs) training: config hash and the dataset's manifest sha256."""
    return pieces.piece_key(asdict(cfg), {"staubli_tx60": cfg.data})


def run_study(cfg: Config, windows: Windows, header: dict, progress: bool = True, resume: bool = False) -> dict:
    """Train and evaluate one model under one split protocol (one piece); write metrics, figures and checkpoint.

    The training state goes to ``<piece>/train_state.pt`` after every epoch; ``resume`` continues it.
    """
    out = Path(cfg.out) / piece_name(cfg)
    out.mkdir(parents=True, exist_ok=True)
    device = pieces.resolve_device(cfg.device)
    key = piece_key(cfg)
    index = split_windows(windows, cfg.split, cfg.seed)
    n_features = windows.x.shape[2]
    scaler = StandardScaler().fit(windows.x[index["train"]].reshape(-1, n_features))

    def tensors(ids: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        x = scaler.transform(windows.x[ids].reshape(-1, n_features)).reshape(-1, cfg.window, n_features)
        return tuple(pieces.to_device((torch.from_numpy(x.astype(np.float32)), torch.from_numpy(windows.y[ids])),
                                      device))

    sets = {name: tensors(ids) for name, ids in index.items()}
    classes = header["classes"]
    names = [c["name"] for c in classes]
    started = time.perf_counter()
    model, history, best_epoch = train_model(cfg, sets, len(classes), progress, state_path=out / pieces.STATE_FILE,
                                             resume=resume, key=key)
    evaluated = time.perf_counter()
    _, predicted = _evaluate(model, *sets["test"])
    scored = score_predictions(sets["test"][1].cpu().numpy(), predicted, names)
    metrics, matrix = scored["metrics"], scored["confusion_matrix"]
    manifest = load_manifest(Path(cfg.data))
    result = {
        "model": cfg.model, "split": cfg.split, "metrics": metrics, "paper": PAPER[cfg.model],
        "per_class": scored["per_class"], "confusion_matrix": matrix.tolist(),
        "fault_location_accuracy": _location_accuracy(matrix, classes),
        "per_joint_accuracy": _grouped_accuracy(matrix, classes, "joint"),
        "per_onset_accuracy": _grouped_accuracy(matrix, classes, "onset_time"),
        "windows": {k: int(v.size) for k, v in index.items()},
        "runs": {k: int(np.unique(windows.run[v]).size) for k, v in index.items()},
        "epochs_run": len(history["train_loss"]), "best_epoch": best_epoch,
        "train_seconds": float(sum(history["seconds"])), "wall_s_this_sitting": time.perf_counter() - started,
        "wall_s": float(sum(history["seconds"])) + time.perf_counter() - evaluated,
        "history": history, "config": asdict(cfg), "inputs": header["inputs"], "piece": key,
        "device": pieces.device_record(device),
        "dataset": {"path": cfg.data, "root_seed": manifest["root_seed"], "n_runs": manifest["n_runs"],
                    "config": manifest["config"]},
        "versions": {"torch": torch.__version__, **versions.git_state()},
    }
    title = (f"{cfg.model.upper()}, {cfg.split} split{', all inputs' if cfg.inputs == 'all' else ''}: accuracy "
             f"{metrics['accuracy']:.3f}, macro-F1 {metrics['macro_f1']:.3f}")
    confusion_matrix_png(matrix, names, out / "confusion_matrix.png", title)
    training_curves_png(history, out / "training_curves.png", title, metrics["accuracy"])
    torch.save({
        "model_state": {k: v.cpu() for k, v in model.state_dict().items()},
        "model": {"n_features": n_features, "n_classes": len(classes), "cell": cfg.model},
        "config": asdict(cfg), "inputs": header["inputs"], "classes": classes,
        "scaler_mean": scaler.mean_, "scaler_scale": scaler.scale_,
        "dataset_sha256": {s["file"]: s["sha256"] for s in manifest["shards"]},
        "dataset_config": manifest["config"], "versions": result["versions"],
    }, out / "checkpoint.pt")
    pieces.write_json(out / "metrics.json", result)  # last: its presence marks the piece finished
    print(f"{cfg.model} ({cfg.split} split): accuracy {metrics['accuracy']:.4f}, macro-F1 {metrics['macro_f1']:.4f} "
          f"(paper {cfg.model.upper()}: accuracy {PAPER[cfg.model]['accuracy']:.4f}) -> {out}")
    return result


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.gru_classifier", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    defaults = Config()
    parser.add_argument("--data", default=defaults.data, help="dataset folder (default: %(default)s)")
    parser.add_argument("--out", default=defaults.out, help="results folder (default: %(default)s)")
    parser.add_argument("--model", default=defaults.model, choices=("gru", "lstm"))
    parser.add_argument("--split", default=defaults.split, choices=("run", "window", "both"))
    parser.add_argument("--max-epochs", type=int, default=defaults.max_epochs)
    parser.add_argument("--patience", type=int, default=defaults.patience)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--threads", type=int, default=defaults.threads, help="torch CPU threads (0: every core)")
    parser.add_argument("--inputs", default=defaults.inputs, choices=("default", "all"),
                        help="default: the paper's inputs (joint angles, end-effector position); all: those plus the "
                             "joint torques and joint velocities stored in the shards")
    parser.add_argument("--device", default=defaults.device, help="auto (CUDA when available), cpu or cuda")
    parser.add_argument("--resume", action="store_true",
                        help="skip pieces whose metrics.json is current; continue interrupted ones from their state")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def _configs(args: argparse.Namespace, check_inputs: bool = True) -> list[Config]:
    """One Config per split protocol asked for (ValueError for bad values or, when checked, a missing dataset)."""
    cfg = Config(data=args.data, out=args.out, model=args.model, split=args.split, max_epochs=args.max_epochs,
                 patience=args.patience, batch_size=args.batch_size, seed=args.seed, threads=args.threads,
                 inputs=args.inputs, device=args.device)
    if check_inputs:
        check_study_dataset(Path(cfg.data), ("staubli_tx60",))  # the TX60's dataset, complete (else one line, exit 2)
        check_study_output(Path(cfg.out))  # before any training starts
    return [replace(cfg, split=p) for p in (("run", "window") if cfg.split == "both" else (cfg.split,))]


def plan(argv: list[str]) -> list[tuple[Path, dict]]:
    """The metrics file and piece key of every piece a command line would train (for ``make reproduce``).

    Needs no dataset: a missing one gets None in the key (``training.pieces.piece_key``).
    """
    configs = _configs(_parser().parse_args(argv), check_inputs=False)
    return [(Path(c.out) / piece_name(c) / "metrics.json", piece_key(c)) for c in configs]


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        todo = _configs(args)
        pieces.resolve_device(args.device)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cfg = todo[0]
    pieces.set_threads(cfg.threads)
    if args.resume:
        for c in [c for c in todo if pieces.is_current(Path(c.out) / piece_name(c) / "metrics.json", piece_key(c))]:
            print(f"{piece_name(c)}: up to date ({Path(c.out) / piece_name(c) / 'metrics.json'})")
            todo.remove(c)
    if todo:
        windows, header = load_windows(cfg)
        for c in todo:
            run_study(c, windows, header, progress=not args.no_progress, resume=args.resume)
    print(f"summary: {write_summary(Path(cfg.out))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
