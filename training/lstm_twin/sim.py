"""The paper's protocol: train the twin on the train runs, set epsilon_max on valid, detect on test.

Two experiments follow it: ``sim`` on the simulated Eq. 1 dataset (``armpi_fpv``: chronological by session,
7 : 1.5 : 1.5; faults only in the test sessions) and ``real_eq1`` on the real normal recordings with Eq. 1 injected
into their test runs (``armpi_real_eq1``). The runs' split attributes come from the dataset; standardisation
statistics from the training runs only. ``sim_stall`` scores the ``sim`` twin, unchanged, on the simulated
base-stall dataset (:func:`run_sim_stall`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from dtsim.data import SPLITS
from dtsim.storage.shards import load_manifest
from training import pieces
from training.lstm_twin import evaluate, report, rpu
from training.lstm_twin.config import PAPER_RPU, Config
from training.lstm_twin.data import RunSeries, Standardiser, WindowSet, load_runs, n_windows, target_column
from training.lstm_twin.evaluate import detect, floor_threshold, regression_metrics, residuals, score
from training.lstm_twin.models import LSTMTwin, load_checkpoint, load_sim_twin, run_meta, save_checkpoint
from training.lstm_twin.train import train_twin


def _split_sets(cfg: Config, path: str) -> tuple[dict[str, list[RunSeries]], dict, int]:
    """The dataset's runs by split attribute, its header and the target column; every split must have runs."""
    runs, header = load_runs(Path(path))
    column = target_column(cfg, header)
    sets = {s: [r for r in runs if r.split == s] for s in SPLITS}
    for s, members in sets.items():
        if not members:
            raise ValueError(f"{path}: no {s} runs")
    return sets, header, column


def dataset_of(cfg: Config, experiment: str) -> str:
    """The dataset folder an experiment of this protocol reads."""
    return {"sim": cfg.data, "sim_stall": cfg.stall, "real_eq1": cfg.real_eq1}[experiment]


def _train_or_load(cfg: Config, experiment: str, sets: dict[str, list[RunSeries]], header: dict, column: int,
                   ck_path: Path, progress: bool, device: torch.device) -> tuple[LSTMTwin, Standardiser, dict]:
    """The twin (on ``device``), its standardiser and training info, trained or loaded.

    Training checkpoints at every best epoch and writes its training state after every epoch (resumed with
    ``cfg.resume``).
    """
    if cfg.from_checkpoint:
        model, scaler, ck = load_checkpoint(ck_path)
        if ck["inputs"] != header["inputs"]:
            raise ValueError(f"{ck_path} was trained on inputs {ck['inputs']}, the dataset has {header['inputs']}")
        return model.to(device), scaler, ck["training"]
    scaler = Standardiser.fit(sets["train"])
    rng = np.random.default_rng(cfg.seed)  # one generator for both subsamples, train first (quick mode)
    train = WindowSet(sets["train"], scaler, column, cfg, cfg.subsample_limit, rng).to(device)
    valid = WindowSet(sets["valid"], scaler, column, cfg, cfg.subsample_limit, rng).to(device)

    def on_best(model: LSTMTwin, info: dict) -> None:
        save_checkpoint(ck_path, model, cfg, header, scaler, column, info, None, dataset_of(cfg, experiment))

    model, info = train_twin(cfg, train, valid, header["input_channels"], experiment, progress, on_best=on_best,
                             state_path=ck_path.with_name(pieces.STATE_FILE), resume=cfg.resume,
                             key=cfg.piece_key(experiment))
    return model, scaler, info


def _test_normal_regression(results: list[dict]) -> dict:
    """Last-point regression metrics over the test samples that carry no fault label."""
    normal = np.concatenate([~r["label"] for r in results])
    test_pred = np.concatenate([r["no_rpu"]["pred"] for r in results])[normal, None]
    test_truth = np.concatenate([r["truth"] for r in results])[normal, None]
    return regression_metrics(test_pred, test_truth)["last_point"]


def _metrics(cfg: Config, experiment: str, sets: dict, header: dict, scaler: Standardiser, info: dict,
             threshold: dict, val: dict, results: list[dict], scores: dict) -> dict:
    """The contents of ``<experiment>/metrics.json``."""
    path = dataset_of(cfg, experiment)
    manifest = load_manifest(Path(path))
    return {
        **run_meta(cfg), "experiment": experiment, "inputs": header["inputs"], "target": cfg.target,
        "standardisation": {"fitted_on": "train runs only", "runs": scaler.fitted_on, "mean": scaler.mean.tolist(),
                            "scale": scaler.scale.tolist()},
        "training": info, "threshold": threshold,
        "threshold_quantiles": {q: float(np.quantile(val["residual"], float(q))) for q in ("0.5", "0.99", "0.999")},
        "regression": {"valid": regression_metrics(val["pred_all"], val["truth_all"]),
                       "test_normal_samples": _test_normal_regression(results)},
        "detection": scores, "paper_rpu": PAPER_RPU,
        "windows": {s: n_windows(m, cfg) for s, m in sets.items()},
        "runs": {s: [r.run_index for r in m] for s, m in sets.items()},
        "dataset": {"path": path, "system": header["system"], "root_seed": manifest["root_seed"],
                    "n_runs": manifest["n_runs"], "dt": header["dt"]},
    }


def run_sim(cfg: Config, progress: bool = True, experiment: str = "sim") -> dict:
    """Train (or load), set epsilon_max on validation, detect on test; write results.

    Args:
        cfg: configuration (``cfg.data`` is the simulated dataset, ``cfg.real_eq1`` the real one with Eq. 1).
        progress: show tqdm bars.
        experiment: ``sim`` or ``real_eq1`` (its dataset, and the folder under ``cfg.out``).

    Returns:
        The metrics also written to ``<out>/<experiment>/metrics.json`` (figures and ``checkpoint.pt`` beside it).
    """
    out = Path(cfg.out) / experiment
    out.mkdir(parents=True, exist_ok=True)
    device = pieces.resolve_device(cfg.device)
    sets, header, column = _split_sets(cfg, dataset_of(cfg, experiment))
    ck_path = out / "checkpoint.pt"
    model, scaler, info = _train_or_load(cfg, experiment, sets, header, column, ck_path, progress, device)
    evaluated = time.perf_counter()
    val = residuals(model, sets["valid"], scaler, column, cfg)
    threshold = rpu.threshold_from_residuals(val["residual"], cfg.threshold_rule, cfg.threshold_margin)
    save_checkpoint(ck_path, model, cfg, header, scaler, column, info, threshold, dataset_of(cfg, experiment))
    floor = floor_threshold(sets["valid"], column, cfg)  # model-free floor, set on validation like epsilon_max
    results = detect(model, sets["test"], scaler, column, threshold["used"], cfg, floor["used"])
    scores = score(results, header["dt"], cfg.span - 1)
    metrics = _metrics(cfg, experiment, sets, header, scaler, info, threshold, val, results, scores)
    sensitivity = evaluate.threshold_sensitivity(model, sets["test"], scaler, column, threshold["used"], cfg,
                                                 header["dt"], at_rule=scores)
    metrics.update(floor_threshold=floor, piece=cfg.piece_key(experiment), device=pieces.device_record(device),
                   threshold_sensitivity=sensitivity, wall_s=info["train_seconds"] + time.perf_counter() - evaluated)
    report.sim_figures(out, metrics, val["signed"], results, threshold["used"], header["dt"], cfg.quick,
                       experiment)
    pieces.write_json(out / "metrics.json", metrics)  # last: its presence marks the piece finished
    _print_scores(experiment, cfg, threshold, scores, out)
    return metrics


def _print_scores(experiment: str, cfg: Config, threshold: dict, scores: dict, out: Path) -> None:
    s = scores["rpu_paper"]["samples"]
    print(f"{experiment}{' [quick]' if cfg.quick else ''}: epsilon_max {threshold['used']:.3f} degC (raw max "
          f"{threshold['raw_max']:.3f}); with RPU accuracy {s['accuracy']:.4f} precision {s['precision']:.4f} "
          f"recall {s['recall']:.4f} F1 {s['f1']:.4f}; without RPU F1 {scores['no_rpu']['samples']['f1']:.4f}, "
          f"cumulative RPU F1 {scores['rpu_cumulative']['samples']['f1']:.4f} -> {out}")


def run_sim_stall(cfg: Config, progress: bool = True) -> dict:
    """The ``sim`` twin, unchanged, on the test runs of the simulated base-stall dataset.

    Its weights, standardisation and epsilon_max come from ``<out>/sim/checkpoint.pt`` (set on the Eq. 1 dataset's
    validation runs), so nothing here is fitted on stall data except the model-free floor, set on the stall
    dataset's validation runs (which hold no fault) by the same rule.

    Args:
        cfg: configuration (``cfg.stall`` is the stall dataset).
        progress: unused (no training); kept for the experiments' common signature.

    Returns:
        The metrics also written to ``<out>/sim_stall/metrics.json``.
    """
    del progress
    started = time.perf_counter()
    if not (Path(cfg.out) / "sim" / "checkpoint.pt").exists():
        raise ValueError(f"sim_stall scores the sim twin: no {Path(cfg.out) / 'sim' / 'checkpoint.pt'} "
                         "(run --experiment sim first)")
    sets, header, column = _split_sets(cfg, cfg.stall)
    model, scaler, ck, sim_ck = load_sim_twin(Path(cfg.out), header["inputs"], cfg.stall)
    device = pieces.resolve_device(cfg.device)
    model = model.to(device)
    out = Path(cfg.out) / "sim_stall"
    out.mkdir(parents=True, exist_ok=True)
    threshold = ck["threshold"]
    floor = floor_threshold(sets["valid"], column, cfg)
    results = detect(model, sets["test"], scaler, column, threshold["used"], cfg, floor["used"])
    scores = score(results, header["dt"], cfg.span - 1)
    manifest = load_manifest(Path(cfg.stall))
    metrics = {
        **run_meta(cfg), "experiment": "sim_stall", "inputs": header["inputs"], "target": cfg.target,
        "twin": {"checkpoint": str(sim_ck), "training": ck["training"], "quick": ck["quick"]},
        "threshold": {**threshold, "source": "sim validation set (the Eq. 1 dataset's)"},
        "floor_threshold": floor, "detection": scores,
        "windows": {"test": n_windows(sets["test"], cfg)},
        "runs": {s: [r.run_index for r in m] for s, m in sets.items()},
        "dataset": {"path": cfg.stall, "system": header["system"], "root_seed": manifest["root_seed"],
                    "n_runs": manifest["n_runs"], "dt": header["dt"]},
        "piece": cfg.piece_key("sim_stall"), "device": pieces.device_record(device),
        "wall_s": time.perf_counter() - started,
    }
    metrics["quick"] = cfg.quick or bool(ck["quick"])  # a quick twin makes a quick result
    report.stall_figures(out, metrics, results, threshold["used"], header["dt"], cfg.quick)
    pieces.write_json(out / "metrics.json", metrics)
    _print_scores("sim_stall", cfg, threshold, scores, out)
    return metrics
