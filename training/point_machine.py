"""Point machine studies (point_machine.txt, Tables 5-11): classical baselines and 1D-CNN / LSTM / CNN-LSTM.

Experiments (each a subcommand; ``all`` runs them in this order and writes the report):
    classification  Table 5 and Fig. 4: six classifiers on Generator A, chronological 70/15/15 split, SMOTE on the
                    training part only; deep models over every seed. Saves the models under ``<out>/models``.
    cross           Table 10: the classification models, unchanged, on Generator B (``data/point_machine_b``).
    ablation        Table 11: the classification models on the test records regenerated with the same seeds and
                    one artefact (then all) switched off (``python -m generators generate ... --runs``, cached
                    under ``data/point_machine_ablation/``).
    efficiency      Table 7: training time, inference ms per record (batch 1, one thread), model size.
    degradation     Table 6 and Fig. 5: indicator forecast at H = 50 cycles from windows of per-cycle inputs.
    reduced         Table 8 and Fig. 6: the classifiers again at 50 % and 25 % of the training records (stratified
                    subsets); last because it is the most expensive and the least central.
    report          ``<out>/report.md`` and ``<out>/metrics.json`` from the experiments' JSON files.

Profiles: the defaults are the paper's (150 epochs, patience 15, three seeds); ``--reduced`` caps the
classification epochs (see ``PROFILES``) so ``all`` fits about an hour of one CPU core; ``--quick`` is one seed,
a few epochs and a 150-record ablation set, for a first look in a few minutes.

Examples:
    python -m training.point_machine all --quick
    python -m training.point_machine all --reduced
    python -m training.point_machine classification --seeds 0 --max-epochs 5
    python -m training.point_machine report
"""

from __future__ import annotations

import argparse
import json
import pickle
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.metrics import (
    accuracy_score,
    confusion_matrix,
    f1_score,
    mean_absolute_error,
    mean_squared_error,
    r2_score,
)
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits

from dtsim import versions
from dtsim.shards import load_manifest
from training import point_machine_classical as classical
from training import point_machine_deep as deep
from training.point_machine_data import (
    CurveSet,
    check_chronological,
    load_curves,
    load_sequences,
    make_windows,
    manifest_sha,
    smote,
    training_subset,
)
from training.point_machine_models import MODELS as DEEP_MODELS

EXPERIMENTS = ("classification", "cross", "ablation", "efficiency", "degradation", "reduced", "report")
ARTEFACTS = ("emi", "sags", "vibration", "temperature", "supply", "sensor")
#: The artefacts of the paper's Table 11 rows; variant ``four`` switches these four off together.
TABLE11_ARTEFACTS = ("emi", "sags", "vibration", "temperature")
VARIANTS = (*ARTEFACTS, "four", "all")
#: Epoch limits of the profiles (classification; ``deg_*`` for degradation forecasting).
PROFILES = {
    "paper": {"max_epochs": 150, "patience": 15, "deg_max_epochs": 150, "deg_patience": 15, "seeds": (0, 1, 2)},
    "reduced": {"max_epochs": 25, "patience": 10, "deg_max_epochs": 150, "deg_patience": 15, "seeds": (0, 1, 2)},
    "quick": {"max_epochs": 3, "patience": 2, "deg_max_epochs": 10, "deg_patience": 3, "seeds": (0,),
              "ablation_max_runs": 150},
}


@dataclass(frozen=True)
class Config:
    """Study configuration (defaults: the paper's protocol and hyper-parameters)."""

    data: str = "data/point_machine"
    data_b: str = "data/point_machine_b"
    data_degradation: str = "data/point_machine_degradation"
    out: str = "results/point_machine"
    cache: str = ""  # "" -> <out>/cache
    ablation_root: str = "data/point_machine_ablation"
    ablation_preset: str = "paper"  # generator preset of ``data`` (its config is checked against the manifest)
    ablation_variants: tuple[str, ...] = VARIANTS
    ablation_max_runs: int = 0  # 0: every test record; n: the first n test records
    generator_workers: int = 2
    profile: str = "paper"
    n_samples: int = 4000  # resampled curve length (paper)
    seeds: tuple[int, ...] = (0, 1, 2)
    data_seed: int = 0  # SMOTE and reduced-data subsets (the same for every model)
    max_epochs: int = 150
    patience: int = 15
    deg_max_epochs: int = 150
    deg_patience: int = 15
    batch_size: int = 64
    learning_rate: float = 1e-3
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25)
    smote_deep: bool = True  # SMOTE also for the deep models' training curves (the paper's protocol)
    window: int = 50  # cycles per degradation window (v; our choice)
    horizon: int = 50  # H, cycles (paper)
    threshold: float = 0.74  # maintenance threshold of the indicator (data card)
    threads: int = 1  # torch and BLAS threads
    n_jobs: int = 1  # scikit-learn workers
    rf_trees: int = 300  # Random Forest size (paper); fewer only in smoke tests
    max_steps: int = 0  # >0: batches per epoch (smoke tests)
    latency_records: int = 200
    progress: bool = True

    def __post_init__(self) -> None:
        """Validate."""
        if self.profile not in PROFILES:
            raise ValueError(f"profile={self.profile!r} must be one of {tuple(PROFILES)}")
        for name in ("max_epochs", "patience", "deg_max_epochs", "deg_patience", "batch_size", "threads", "n_jobs",
                     "window", "horizon", "n_samples", "generator_workers", "latency_records", "rf_trees"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be at least 1")
        if not self.seeds:
            raise ValueError("seeds must name at least one seed")
        if not all(0 < f <= 1 for f in self.fractions) or 1.0 not in self.fractions:
            raise ValueError(f"fractions={self.fractions} must lie in (0, 1] and include 1.0")
        unknown = set(self.ablation_variants) - set(VARIANTS)
        if unknown:
            raise ValueError(f"ablation_variants {sorted(unknown)} unknown; choose from {VARIANTS}")
        if self.n_samples % 100:
            raise ValueError(f"n_samples={self.n_samples} must be a multiple of 100 (LSTM subsequences, segments)")

    @property
    def out_dir(self) -> Path:
        """Results folder."""
        return Path(self.out)

    @property
    def cache_dir(self) -> Path:
        """Preprocessed-array cache folder."""
        return Path(self.cache) if self.cache else self.out_dir / "cache"


# ---------------------------------------------------------------------------------------------------- helpers


def _write_json(path: Path, body: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(body, indent=1, sort_keys=True, default=_jsonable) + "\n")
    partial.replace(path)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _read_json(cfg: Config, name: str) -> dict:
    path = cfg.out_dir / f"{name}.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run `python -m training.point_machine {name}` first")
    return json.loads(path.read_text())


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def mean_std(values: list[float]) -> dict[str, float]:
    """``{"mean", "std", "n"}`` of per-seed values (population std; 0 for one seed)."""
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std()), "n": int(a.size), "values": a.tolist()}


def classification_metrics(truth: np.ndarray, predicted: np.ndarray, class_names: list[str]) -> dict[str, Any]:
    """Accuracy, macro-F1, per-class F1 (``f1_C1`` ... by class id) and the confusion matrix."""
    labels = list(range(len(class_names)))
    per_class = f1_score(truth, predicted, labels=labels, average=None, zero_division=0)
    out: dict[str, Any] = {
        "accuracy": float(accuracy_score(truth, predicted)),
        "macro_f1": float(f1_score(truth, predicted, labels=labels, average="macro", zero_division=0)),
        "confusion_matrix": confusion_matrix(truth, predicted, labels=labels).tolist(),
    }
    out.update({f"f1_C{k + 1}": float(v) for k, v in enumerate(per_class)})
    return out


def _deep_input(x: np.ndarray) -> np.ndarray:
    """(n, n_samples) curves -> (n, 1, n_samples) float32."""
    return np.ascontiguousarray(x[:, None, :], dtype=np.float32)


def _model_path(cfg: Config, name: str, fraction: float, seed: int | None) -> Path:
    tag = f"{name}-f{int(round(fraction * 100)):03d}" + ("" if seed is None else f"-s{seed}")
    return cfg.out_dir / "models" / (tag + (".pt" if seed is not None else ".pkl"))


def _dataset_info(path: str) -> dict[str, Any]:
    manifest = load_manifest(Path(path))
    return {"path": path, "manifest_sha256": manifest_sha(Path(path)), "root_seed": manifest["root_seed"],
            "n_runs": manifest["n_runs"], "runs": manifest.get("runs")}


# ------------------------------------------------------------------------------------------ classification


def prepare_classification(cfg: Config, curves: CurveSet, fraction: float) -> dict[str, Any]:
    """Training, validation and test sets of one training-data fraction, SMOTE on the training part only.

    Args:
        cfg: the study configuration.
        curves: the whole Generator A dataset.
        fraction: share of the training records kept (stratified, ``cfg.data_seed``).

    Returns:
        ``train`` / ``valid`` / ``test`` CurveSets (train before SMOTE), ``features_train`` (n, 12) and ``y_train``
        after SMOTE in standardised feature space (mapped back to feature units), ``curves_train`` (n, n_samples)
        and ``y_curves_train`` after SMOTE of the curves (or the originals when ``smote_deep`` is off).
    """
    check_chronological(curves)
    train = curves.part("train")
    train = train.subset(training_subset(train.y, fraction, cfg.data_seed))
    sets: dict[str, Any] = {"train": train, "valid": curves.part("valid"), "test": curves.part("test")}
    scaler = StandardScaler().fit(train.features)
    z, y = smote(scaler.transform(train.features), train.y, cfg.data_seed)
    sets["features_train"], sets["y_features_train"] = scaler.inverse_transform(z), y
    if cfg.smote_deep:
        sets["curves_train"], sets["y_curves_train"] = smote(train.x, train.y, cfg.data_seed)
    else:
        sets["curves_train"], sets["y_curves_train"] = train.x, train.y
    return sets


def train_classifiers(cfg: Config, curves: CurveSet, fraction: float) -> dict[str, Any]:
    """Train and test the six classifiers at one training fraction; save every model under ``<out>/models``."""
    sets = prepare_classification(cfg, curves, fraction)
    test, valid = sets["test"], sets["valid"]
    names = curves.class_names
    result: dict[str, Any] = {
        "fraction": fraction,
        "n_records": {"train": int(sets["train"].y.size), "valid": int(valid.y.size), "test": int(test.y.size),
                      "train_after_smote_features": int(sets["y_features_train"].size),
                      "train_after_smote_curves": int(sets["y_curves_train"].size)},
        "train_class_counts": np.bincount(sets["train"].y, minlength=len(names)).tolist(),
        "models": {},
    }
    for name in classical.CLASSIFIERS:
        _log(f"classification {fraction:.0%}: {classical.LABELS[name]} (grid search)")
        fitted = classical.fit(name, "classification", sets["features_train"], sets["y_features_train"],
                               valid.features, valid.y, seed=cfg.data_seed, n_jobs=cfg.n_jobs,
                               n_trees=cfg.rf_trees)
        metrics = classification_metrics(test.y, fitted["model"].predict(test.features), names)
        path = _model_path(cfg, name, fraction, None)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(fitted["model"]))
        result["models"][name] = {
            "seeds": [{"seed": None, **metrics}], "best_params": fitted["best_params"],
            "search_seconds": fitted["search_seconds"], "train_seconds": fitted["fit_seconds"],
            "size_bytes": fitted["size_bytes"], "path": str(path),
        }
        _log(f"  {classical.LABELS[name]}: macro-F1 {metrics['macro_f1']:.4f} {fitted['best_params']}")
    train_set = (_deep_input(sets["curves_train"]), sets["y_curves_train"].astype(np.int64))
    valid_set = (_deep_input(valid.x), valid.y.astype(np.int64))
    x_test = _deep_input(test.x)
    for name in DEEP_MODELS:
        runs = []
        for seed in cfg.seeds:
            _log(f"classification {fraction:.0%}: {name} seed {seed}")
            trained = deep.train(name, "classification", train_set, valid_set, n_outputs=len(names), seed=seed,
                                 max_epochs=cfg.max_epochs, patience=cfg.patience, batch_size=cfg.batch_size,
                                 learning_rate=cfg.learning_rate, max_steps=cfg.max_steps or None,
                                 progress=cfg.progress, label=f"{name} f{fraction:.2f} s{seed}")
            predicted = deep.predict(trained.model, x_test).argmax(axis=1)
            metrics = classification_metrics(test.y, predicted, names)
            path = _model_path(cfg, name, fraction, seed)
            torch.save({"model": name, "state": trained.model.state_dict(), "n_samples": cfg.n_samples,
                        "n_classes": len(names)}, path)
            runs.append({"seed": seed, **metrics, "epochs_run": len(trained.history["train_loss"]),
                         "best_epoch": trained.best_epoch, "train_seconds": trained.train_seconds,
                         "history": trained.history, "path": str(path),
                         "size_bytes": deep.model_bytes(trained.model),
                         "n_parameters": int(sum(p.numel() for p in trained.model.parameters()))})
            _log(f"  {name} seed {seed}: macro-F1 {metrics['macro_f1']:.4f} after {runs[-1]['epochs_run']} epochs "
                 f"(best {trained.best_epoch}, {trained.train_seconds:.0f} s)")
        result["models"][name] = {"seeds": runs}
    for entry in result["models"].values():
        entry["summary"] = {k: mean_std([s[k] for s in entry["seeds"]])
                            for k in ("accuracy", "macro_f1", *[f"f1_C{i + 1}" for i in range(len(names))])}
    return result


def load_model(cfg: Config, name: str, fraction: float, seed: int | None) -> Any:
    """A saved classification model: a fitted sklearn pipeline (seed None) or an eval-mode torch module."""
    path = _model_path(cfg, name, fraction, seed)
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run `python -m training.point_machine classification` first")
    if seed is None:
        return pickle.loads(path.read_bytes())
    saved = torch.load(path, weights_only=False)
    model = deep.build_model(saved["model"], "classification", 1, saved["n_samples"], saved["n_classes"])
    model.load_state_dict(saved["state"])
    return model.eval()


def evaluate_saved(cfg: Config, curves: CurveSet) -> dict[str, Any]:
    """Macro-F1 (and the rest of ``classification_metrics``) of every saved 100 % model on ``curves``."""
    out: dict[str, Any] = {}
    for name in classical.CLASSIFIERS:
        metrics = classification_metrics(curves.y, load_model(cfg, name, 1.0, None).predict(curves.features),
                                         curves.class_names)
        out[name] = {"seeds": [{"seed": None, **metrics}]}
    for name in DEEP_MODELS:
        runs = []
        for seed in cfg.seeds:
            predicted = deep.predict(load_model(cfg, name, 1.0, seed), _deep_input(curves.x)).argmax(axis=1)
            runs.append({"seed": seed, **classification_metrics(curves.y, predicted, curves.class_names)})
        out[name] = {"seeds": runs}
    for entry in out.values():
        entry["summary"] = {k: mean_std([s[k] for s in entry["seeds"]]) for k in ("accuracy", "macro_f1")}
    return out


def run_classification(cfg: Config) -> dict[str, Any]:
    """Table 5: every classifier at 100 % of the training data."""
    curves = load_curves(Path(cfg.data), cfg.cache_dir, cfg.n_samples)
    result = {"config": asdict(cfg), "dataset": _dataset_info(cfg.data), "class_names": curves.class_names,
              "feature_names": curves.feature_names, "versions": {"torch": torch.__version__, **versions.git_state()},
              **train_classifiers(cfg, curves, 1.0)}
    _write_json(cfg.out_dir / "classification.json", result)
    return result


def run_reduced(cfg: Config) -> dict[str, Any]:
    """Table 8: every classifier at each reduced training fraction (100 % taken from ``classification``)."""
    curves = load_curves(Path(cfg.data), cfg.cache_dir, cfg.n_samples)
    full = _read_json(cfg, "classification")
    result: dict[str, Any] = {"config": asdict(cfg), "fractions": {"1.0": full}}
    for fraction in sorted((f for f in cfg.fractions if f < 1.0), reverse=True):
        result["fractions"][str(fraction)] = train_classifiers(cfg, curves, fraction)
        _write_json(cfg.out_dir / "reduced.json", result)
    _write_json(cfg.out_dir / "reduced.json", result)
    return result


def run_cross(cfg: Config) -> dict[str, Any]:
    """Table 10: the 100 % models (trained on Generator A) on every Generator B record."""
    curves_b = load_curves(Path(cfg.data_b), cfg.cache_dir, cfg.n_samples)
    result = {"config": asdict(cfg), "dataset": _dataset_info(cfg.data_b), "n_records": int(curves_b.y.size),
              "models": evaluate_saved(cfg, curves_b)}
    _write_json(cfg.out_dir / "cross.json", result)
    return result


# ------------------------------------------------------------------------------------------------- ablation


def ablation_overrides(variant: str) -> list[str]:
    """``--set`` assignments that switch off one artefact (``four``: the paper's four rows; ``all``: all six)."""
    names = {"all": ARTEFACTS, "four": TABLE11_ARTEFACTS}.get(variant, (variant,))
    return [f"artefacts.{a}=false" for a in names]


def ensure_ablation_set(cfg: Config, variant: str, runs: tuple[int, int]) -> Path:
    """The test records ``runs`` of ``cfg.data`` regenerated with the same seeds and ``variant`` switched off.

    Runs the generator CLI in a subprocess (training never imports ``generators``) with the dataset's root seed,
    ``--runs START:STOP`` and ``--resume``, so a finished set is reused; the result's config must equal the
    original's up to the switched-off artefacts and the dataset name.

    Returns:
        The ablation dataset folder, ``<ablation_root>/<variant>_off-<start>-<stop>``.
    """
    original = load_manifest(Path(cfg.data))
    name = f"{variant}_off-{runs[0]}-{runs[1]}"
    folder = Path(cfg.ablation_root) / name
    expected = json.loads(json.dumps(original["config"]))
    for assignment in ablation_overrides(variant):
        expected["artefacts"][assignment.split(".")[1].split("=")[0]] = False
    expected["dataset_name"] = name
    done = folder / "manifest.json"
    if not (done.exists() and json.loads(done.read_text()).get("complete")
            and json.loads(done.read_text()).get("runs") == list(runs)):
        command = [sys.executable, "-m", "generators", "generate", original["system"], "--preset",
                   cfg.ablation_preset, "--seed", str(original["root_seed"]), "--runs", f"{runs[0]}:{runs[1]}",
                   "--out", cfg.ablation_root, "--workers", str(cfg.generator_workers), "--resume", "--no-progress",
                   "--set", f"dataset_name={name}", *[a for s in ablation_overrides(variant) for a in ("--set", s)]]
        _log(f"ablation: generating {name} ({' '.join(command[1:])})")
        done_run = subprocess.run(command, capture_output=True, text=True)
        if done_run.returncode != 0:
            raise RuntimeError(f"generating {name} failed: {done_run.stderr.strip().splitlines()[-1:]}")
    made = load_manifest(folder)
    if made["config"] != expected or made["root_seed"] != original["root_seed"]:
        raise RuntimeError(f"{folder}: config or seed differ from {cfg.data} beyond the switched-off artefacts "
                           f"(is ablation_preset={cfg.ablation_preset!r} the preset of {cfg.data}?)")
    return folder


def test_run_range(curves: CurveSet, max_runs: int) -> tuple[int, int]:
    """(start, stop) run indices covering the test records (the first ``max_runs`` of them when > 0)."""
    test = np.sort(curves.run_index[curves.split == "test"])
    if max_runs > 0:
        test = test[:max_runs]
    return int(test[0]), int(test[-1]) + 1


def run_ablation(cfg: Config) -> dict[str, Any]:
    """Table 11: macro-F1 change of every 100 % model when one artefact (or all) is removed from the test set."""
    curves = load_curves(Path(cfg.data), cfg.cache_dir, cfg.n_samples)
    runs = test_run_range(curves, cfg.ablation_max_runs)
    in_range = (curves.run_index >= runs[0]) & (curves.run_index < runs[1]) & (curves.split == "test")
    baseline_set = curves.subset(in_range)
    result: dict[str, Any] = {"config": asdict(cfg), "runs": list(runs), "n_records": int(baseline_set.y.size),
                              "baseline": evaluate_saved(cfg, baseline_set), "variants": {}}
    for variant in cfg.ablation_variants:
        folder = ensure_ablation_set(cfg, variant, runs)
        clean = load_curves(folder, cfg.cache_dir, cfg.n_samples)
        clean = clean.subset(clean.split == "test")
        if not (np.array_equal(clean.run_index, baseline_set.run_index) and np.array_equal(clean.y, baseline_set.y)):
            raise RuntimeError(f"{folder}: records differ from the test records of {cfg.data}")
        scores = evaluate_saved(cfg, clean)
        for name, entry in scores.items():
            base = result["baseline"][name]["seeds"]
            entry["delta_macro_f1"] = mean_std([s["macro_f1"] - b["macro_f1"]
                                                for s, b in zip(entry["seeds"], base, strict=True)])
        result["variants"][variant] = {"dataset": _dataset_info(str(folder)), "models": scores}
        _log(f"ablation {variant}: " + ", ".join(f"{n} {e['delta_macro_f1']['mean']:+.4f}" for n, e in scores.items()))
    _write_json(cfg.out_dir / "ablation.json", result)
    return result


# ----------------------------------------------------------------------------------------------- efficiency


def run_efficiency(cfg: Config) -> dict[str, Any]:
    """Table 7: training time (from ``classification``), inference ms per record at batch 1, model size."""
    curves = load_curves(Path(cfg.data), cfg.cache_dir, cfg.n_samples)
    test = curves.part("test")
    trained = _read_json(cfg, "classification")["models"]
    result: dict[str, Any] = {"config": asdict(cfg), "threads": torch.get_num_threads(), "cpu": versions.cpu_model(),
                              "models": {}}
    for name in classical.CLASSIFIERS:
        timing = classical.latency_ms(load_model(cfg, name, 1.0, None), test.features, cfg.latency_records)
        entry = trained[name]
        result["models"][name] = {"inference": timing, "train_seconds": mean_std([entry["train_seconds"]]),
                                  "search_seconds": entry["search_seconds"], "size_mb": entry["size_bytes"] / 1e6}
    for name in DEEP_MODELS:
        model = load_model(cfg, name, 1.0, cfg.seeds[0])
        timing = deep.latency_ms(model, _deep_input(test.x), cfg.latency_records)
        seeds = trained[name]["seeds"]
        result["models"][name] = {
            "inference": timing, "train_seconds": mean_std([s["train_seconds"] for s in seeds]),
            "epochs_run": mean_std([s["epochs_run"] for s in seeds]),
            "seconds_per_epoch": mean_std([float(np.mean(s["history"]["seconds"])) for s in seeds]),
            "size_mb": deep.model_bytes(model) / 1e6, "n_parameters": seeds[0]["n_parameters"]}
        _log(f"efficiency {name}: {timing['median_ms']:.2f} ms per record (batch 1)")
    _write_json(cfg.out_dir / "efficiency.json", result)
    return result


# ---------------------------------------------------------------------------------------------- degradation


def _window_summary(x: np.ndarray) -> np.ndarray:
    """Classical regressors' inputs: per input channel the window's mean, last value and linear slope.

    Args:
        x: (n, n_inputs, window) windows.

    Returns:
        (n, 3 * n_inputs) float64.
    """
    t = np.arange(x.shape[2], dtype=np.float64)
    t = (t - t.mean()) / max(1e-12, float(((t - t.mean()) ** 2).sum()))
    return np.concatenate([x.mean(axis=2), x[:, :, -1], (x * t).sum(axis=2)], axis=1)


def degradation_sets(cfg: Config, stride: int | None = None) -> dict[str, Any]:
    """Windows of every split (non-overlapping: stride = window) and the per-input scaler of the training part."""
    sequences = load_sequences(Path(cfg.data_degradation))
    stride = stride or cfg.window
    sets: dict[str, Any] = {"sequences": sequences}
    for split in ("train", "valid", "test"):
        xs, ys, owner = [], [], []
        for k in np.flatnonzero(sequences.split == split):
            x, y, _ = make_windows(sequences.values[k], sequences.indicator[k], cfg.window, cfg.horizon, stride)
            xs.append(x)
            ys.append(y)
            owner.append(np.full(y.size, k))
        if not xs or not sum(y.size for y in ys):
            raise ValueError(f"{cfg.data_degradation}: no {split} windows of {cfg.window} + {cfg.horizon} cycles")
        sets[split] = (np.concatenate(xs), np.concatenate(ys), np.concatenate(owner))
    n_inputs = sets["train"][0].shape[1]
    mean = sets["train"][0].transpose(0, 2, 1).reshape(-1, n_inputs).mean(axis=0)
    std = sets["train"][0].transpose(0, 2, 1).reshape(-1, n_inputs).std(axis=0) + 1e-12
    sets["scale"] = (mean[None, :, None].astype(np.float32), std[None, :, None].astype(np.float32))
    return sets


def regression_metrics(truth: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """MAE, RMSE (indicator units) and R^2."""
    return {"mae": float(mean_absolute_error(truth, predicted)),
            "rmse": float(np.sqrt(mean_squared_error(truth, predicted))), "r2": float(r2_score(truth, predicted))}


def run_degradation(cfg: Config) -> dict[str, Any]:
    """Table 6 and Fig. 5: forecast the indicator H cycles ahead; a trajectory with a 95 % band and lead time."""
    sets = degradation_sets(cfg)
    mean, std = sets["scale"]
    scaled = {s: ((sets[s][0] - mean) / std).astype(np.float32) for s in ("train", "valid", "test")}
    truth = {s: sets[s][1] for s in ("train", "valid", "test")}
    sequences = sets["sequences"]
    result: dict[str, Any] = {
        "config": asdict(cfg), "dataset": _dataset_info(cfg.data_degradation), "inputs": sequences.input_names,
        "n_windows": {s: int(truth[s].size) for s in truth},
        "n_sequences": {s: int((sequences.split == s).sum()) for s in ("train", "valid", "test")}, "models": {},
    }
    for name in classical.REGRESSORS:
        _log(f"degradation: {classical.LABELS.get(name, name)} (grid search)")
        fitted = classical.fit(name, "regression", _window_summary(scaled["train"]), truth["train"],
                               _window_summary(scaled["valid"]), truth["valid"], seed=cfg.data_seed,
                               n_jobs=cfg.n_jobs, n_trees=cfg.rf_trees)
        metrics = regression_metrics(truth["test"], fitted["model"].predict(_window_summary(scaled["test"])))
        result["models"][name] = {"seeds": [{"seed": None, **metrics}], "best_params": fitted["best_params"],
                                  "train_seconds": fitted["fit_seconds"], "search_seconds": fitted["search_seconds"]}
        _log(f"  {name}: R2 {metrics['r2']:.4f}")
    dense = degradation_sets(cfg, stride=1)  # every cycle, for the trajectory figure only
    trajectories: dict[str, dict[int, list[np.ndarray]]] = {}
    valid_predictions: dict[str, list[np.ndarray]] = {}
    for name in DEEP_MODELS:
        runs = []
        trajectories[name], valid_predictions[name] = {}, []
        for seed in cfg.seeds:
            _log(f"degradation: {name} seed {seed}")
            trained = deep.train(name, "regression", (scaled["train"], truth["train"]),
                                 (scaled["valid"], truth["valid"]), n_outputs=1, seed=seed,
                                 max_epochs=cfg.deg_max_epochs, patience=cfg.deg_patience,
                                 batch_size=cfg.batch_size, learning_rate=cfg.learning_rate,
                                 max_steps=cfg.max_steps or None, progress=cfg.progress,
                                 label=f"deg {name} s{seed}")
            predicted = deep.predict(trained.model, scaled["test"])[:, 0]
            valid_predictions[name].append(deep.predict(trained.model, scaled["valid"])[:, 0])
            for k in np.unique(dense["test"][2]):
                x = ((dense["test"][0][dense["test"][2] == k] - mean) / std).astype(np.float32)
                trajectories[name].setdefault(int(k), []).append(deep.predict(trained.model, x)[:, 0])
            runs.append({"seed": seed, **regression_metrics(truth["test"], predicted),
                         "epochs_run": len(trained.history["train_loss"]), "best_epoch": trained.best_epoch,
                         "train_seconds": trained.train_seconds, "history": trained.history})
            _log(f"  {name} seed {seed}: R2 {runs[-1]['r2']:.4f} ({runs[-1]['epochs_run']} epochs)")
        result["models"][name] = {"seeds": runs}
    for entry in result["models"].values():
        entry["summary"] = {k: mean_std([s[k] for s in entry["seeds"]]) for k in ("mae", "rmse", "r2")}
    result["forecast"] = _forecast_figure(cfg, sequences, dense, trajectories, valid_predictions, truth["valid"])
    _write_json(cfg.out_dir / "degradation.json", result)
    return result


def _forecast_figure(cfg: Config, sequences: Any, dense: dict, trajectories: dict, valid_predictions: dict,
                     valid_truth: np.ndarray) -> dict[str, Any]:
    """Fig. 5 for the best deep forecaster: seed-mean forecast on a held-out sequence with a 95 % band.

    The band is split-conformal: the seed-mean forecast +- the 95th percentile of its absolute error on the
    validation windows (other sequences than the test ones). Lead time on a sequence = the first cycle whose actual
    indicator is at or above the threshold minus the first cycle j at which the forecast issued at j (for j + H)
    reaches the threshold.
    """
    from training.point_machine_figures import forecast_png

    r2 = {n: float(np.mean([r2_score(valid_truth, p) for p in valid_predictions[n]])) for n in trajectories}
    best = max(r2, key=r2.get)
    half_width = float(np.quantile(np.abs(np.mean(valid_predictions[best], axis=0) - valid_truth), 0.95))
    test_ids = sorted(trajectories[best])
    leads = {}
    for k in test_ids:
        onset = int(sequences.onset[k])
        forecast = np.mean(trajectories[best][k], axis=0)
        issued = np.arange(cfg.window - 1, cfg.window - 1 + forecast.size)
        alarm = np.flatnonzero(forecast >= cfg.threshold)
        if onset >= 0 and alarm.size:
            leads[k] = int(onset - issued[alarm[0]])
    lengths = {k: sequences.values[k].shape[0] for k in test_ids}
    shown = min(test_ids, key=lambda k: (sequences.onset[k] < 0, abs(lengths[k] - 800)))
    forecast = np.mean(trajectories[best][shown], axis=0)
    issued = np.arange(cfg.window - 1, cfg.window - 1 + forecast.size)
    path = cfg.out_dir / "fig5_degradation_forecast.png"
    forecast_png(sequences.indicator[shown], issued + cfg.horizon, forecast, half_width, cfg.threshold,
                 int(sequences.onset[shown]), leads.get(shown), path,
                 f"{best} forecast, H = {cfg.horizon} cycles, test sequence run {int(sequences.run_index[shown])}")
    lead_values = list(leads.values())
    return {"model": best, "valid_r2": r2, "band_half_width": half_width, "band": "split-conformal 95 % (validation)",
            "shown_run_index": int(sequences.run_index[shown]), "shown_cycles": lengths[shown],
            "shown_lead_cycles": leads.get(shown), "lead_cycles": {str(int(sequences.run_index[k])): v
                                                                    for k, v in leads.items()},
            "lead_median": float(np.median(lead_values)) if lead_values else None,
            "n_test_sequences_crossing": int(sum(sequences.onset[k] >= 0 for k in test_ids)),
            "n_alarmed": len(lead_values), "figure": str(path)}


# ----------------------------------------------------------------------------------------------------- main


def run(cfg: Config, experiments: list[str]) -> None:
    """Run the named experiments in order."""
    from training.point_machine_report import write_report

    torch.set_num_threads(cfg.threads)
    started = time.perf_counter()
    with threadpool_limits(cfg.threads):
        for name in experiments:
            t0 = time.perf_counter()
            if name == "report":
                write_report(cfg)
            else:
                globals()[f"run_{name}"](cfg)
            _log(f"{name} done in {time.perf_counter() - t0:.0f} s")
            timings = _wall_times(cfg)
            timings[name] = time.perf_counter() - t0
            _write_json(cfg.out_dir / "wall_times.json", timings)
    if len(experiments) > 1:
        timings = _wall_times(cfg)
        timings["total_last_invocation"] = time.perf_counter() - started
        _write_json(cfg.out_dir / "wall_times.json", timings)
        if "report" in experiments:
            write_report(cfg)


def _wall_times(cfg: Config) -> dict[str, float]:
    path = cfg.out_dir / "wall_times.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m training.point_machine", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("experiment", choices=("all", *EXPERIMENTS))
    profile = parser.add_mutually_exclusive_group()
    profile.add_argument("--quick", action="store_true", help="one seed, a few epochs, small ablation set")
    profile.add_argument("--reduced", action="store_true", help="classification epochs capped (PROFILES)")
    defaults = Config()
    for name in ("data", "data_b", "data_degradation", "out", "cache", "ablation_root", "ablation_preset"):
        parser.add_argument(f"--{name.replace('_', '-')}", default=None,
                            help=f"(default: {getattr(defaults, name) or 'see Config'})")
    for name in ("max_epochs", "patience", "deg_max_epochs", "deg_patience", "threads", "n_jobs", "window",
                 "horizon", "max_steps", "ablation_max_runs", "generator_workers", "latency_records", "batch_size",
                 "rf_trees"):
        parser.add_argument(f"--{name.replace('_', '-')}", type=int, default=None)
    parser.add_argument("--seeds", default=None, help="comma-separated, e.g. 0,1,2")
    parser.add_argument("--fractions", default=None, help="comma-separated, e.g. 1,0.5,0.25")
    parser.add_argument("--ablation-variants", default=None, help=f"comma-separated from {','.join(VARIANTS)}")
    parser.add_argument("--no-smote-deep", action="store_true", help="deep models train on the original curves")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def config_from_args(args: argparse.Namespace) -> Config:
    """The Config of parsed arguments: profile values first, then every explicit option."""
    profile = "quick" if args.quick else "reduced" if args.reduced else "paper"
    values: dict[str, Any] = {"profile": profile, **PROFILES[profile]}
    for name in ("data", "data_b", "data_degradation", "out", "cache", "ablation_root", "ablation_preset",
                 "max_epochs", "patience", "deg_max_epochs", "deg_patience", "threads", "n_jobs", "window",
                 "horizon", "max_steps", "ablation_max_runs", "generator_workers", "latency_records", "batch_size",
                 "rf_trees"):
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    if profile == "quick" and args.out is None:
        values["out"] = "results/point_machine_quick"
    try:
        if args.seeds is not None:
            values["seeds"] = tuple(int(s) for s in args.seeds.split(","))
        if args.fractions is not None:
            values["fractions"] = tuple(float(s) for s in args.fractions.split(","))
    except ValueError:
        raise ValueError(f"--seeds / --fractions must be comma-separated numbers ({args.seeds}, {args.fractions})") \
            from None
    if args.ablation_variants is not None:
        values["ablation_variants"] = tuple(args.ablation_variants.split(","))
    values["smote_deep"] = not args.no_smote_deep
    values["progress"] = not args.no_progress
    return replace(Config(), **values)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (2 for bad input, with a one-line error)."""
    args = _parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        experiments = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
        needed = {"data": cfg.data}
        if {"cross"} & set(experiments):
            needed["data_b"] = cfg.data_b
        if {"degradation"} & set(experiments):
            needed["data_degradation"] = cfg.data_degradation
        for key, path in needed.items():
            if not (Path(path) / "manifest.json").exists():
                raise ValueError(f"no dataset at {path} (--{key.replace('_', '-')}; run `make datasets` first)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _log(f"point machine study: {', '.join(experiments)} ({cfg.profile} profile: {cfg.max_epochs} epochs, "
         f"patience {cfg.patience}, seeds {cfg.seeds}) -> {cfg.out}")
    try:
        run(cfg, experiments)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
