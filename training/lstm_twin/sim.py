"""The paper's protocol: train the twin on the train runs, set epsilon_max on valid, detect on test.

Two experiments follow it: ``sim`` on the simulated Eq. 1 dataset (``armpi_fpv``: chronological by session,
7 : 1.5 : 1.5; faults only in the test sessions) and ``real_eq1`` on the real normal recordings with Eq. 1 injected
into their test runs (``armpi_real_eq1``). The runs' split attributes come from the dataset; standardisation
statistics from the training runs only. Every experiment runs once per seed of ``Config.seeds`` (one twin each,
the same windows) and reports each seed and the mean and sample std over seeds. ``sim_stall`` scores each seed's
``sim`` twin, unchanged, on the simulated base-stall dataset (:func:`run_sim_stall`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from dtsim.data import SPLITS
from dtsim.storage.shards import load_manifest
from training import pieces
from training.lstm_twin import evaluate, models, report, rpu
from training.lstm_twin.config import DATA_SEED, PAPER_RPU, Config
from training.lstm_twin.data import RunSeries, Standardiser, WindowSet, load_runs, n_windows, target_column
from training.lstm_twin.evaluate import detect, floor_threshold, regression_metrics, residuals, score
from training.lstm_twin.models import LSTMTwin, load_checkpoint, load_sim_twin, run_meta, save_checkpoint, seed_dir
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


def _windows(cfg: Config, sets: dict[str, list[RunSeries]], scaler: Standardiser, column: int,
             device: torch.device) -> tuple[WindowSet, WindowSet]:
    """The training and validation windows every seed trains on (quick mode: one subsample, ``DATA_SEED``)."""
    rng = np.random.default_rng(DATA_SEED)  # one generator for both subsamples, train first (quick mode)
    return (WindowSet(sets["train"], scaler, column, cfg, cfg.subsample_limit, rng).to(device),
            WindowSet(sets["valid"], scaler, column, cfg, cfg.subsample_limit, rng).to(device))


def _train_or_load(cfg: Config, experiment: str, seed: int, header: dict, column: int, scaler: Standardiser,
                   windows: tuple[WindowSet, WindowSet] | None, progress: bool,
                   device: torch.device) -> tuple[LSTMTwin, Standardiser, dict, float]:
    """One seed's twin (on ``device``), its standardiser, training info and the training seconds of earlier sittings.

    Training checkpoints at every best epoch into ``<out>/<experiment>/seed_<seed>/`` and writes its training state
    there after every epoch (resumed with ``cfg.resume``). With ``cfg.from_checkpoint`` the saved twin is loaded
    and all its training time is earlier.
    """
    ck_path = seed_dir(Path(cfg.out) / experiment, seed) / "checkpoint.pt"
    ck_path.parent.mkdir(parents=True, exist_ok=True)
    if cfg.from_checkpoint:
        model, scaler, ck = load_checkpoint(ck_path)
        if ck["inputs"] != header["inputs"]:
            raise ValueError(f"{ck_path} was trained on inputs {ck['inputs']}, the dataset has {header['inputs']}")
        return model.to(device), scaler, ck["training"], ck["training"]["train_seconds"]

    def on_best(model: LSTMTwin, info: dict) -> None:
        save_checkpoint(ck_path, model, cfg, header, scaler, column, info, None, dataset_of(cfg, experiment), seed)

    model, info = train_twin(cfg, *windows, header["input_channels"], f"{experiment} seed {seed}", progress,
                             on_best=on_best, state_path=ck_path.with_name(pieces.STATE_FILE), resume=cfg.resume,
                             key=cfg.piece_key(experiment, seed), seed=seed)
    return model, scaler, info, sum(info["history"]["seconds"][:info["resumed_from"]])


def _test_normal_regression(results: list[dict]) -> dict:
    """Last-point regression metrics over the test samples that carry no fault label."""
    normal = np.concatenate([~r["label"] for r in results])
    test_pred = np.concatenate([r["no_rpu"]["pred"] for r in results])[normal, None]
    test_truth = np.concatenate([r["truth"] for r in results])[normal, None]
    return regression_metrics(test_pred, test_truth)["last_point"]


def _evaluate_seed(cfg: Config, experiment: str, seed: int, model: LSTMTwin, scaler: Standardiser, info: dict,
                   sets: dict, header: dict, column: int, floor: float) -> tuple[dict, list[dict]]:
    """epsilon_max on validation, detection on test and the threshold sensitivity of one seed's twin.

    Saves the checkpoint again with its threshold and draws the seed's training figures.

    Returns:
        (the seed's entry of ``per_seed`` in metrics.json, its detection results).
    """
    folder = seed_dir(Path(cfg.out) / experiment, seed)
    val = residuals(model, sets["valid"], scaler, column, cfg)
    threshold = rpu.threshold_from_residuals(val["residual"], cfg.threshold_rule, cfg.threshold_margin)
    save_checkpoint(folder / "checkpoint.pt", model, cfg, header, scaler, column, info, threshold,
                    dataset_of(cfg, experiment), seed)
    results = detect(model, sets["test"], scaler, column, threshold["used"], cfg, floor)
    scores = score(results, header["dt"], cfg.span - 1)
    entry = {
        "seed": seed, "checkpoint": str(folder / "checkpoint.pt"), "training": info, "threshold": threshold,
        "threshold_quantiles": {q: float(np.quantile(val["residual"], float(q))) for q in ("0.5", "0.99", "0.999")},
        "regression": {"valid": regression_metrics(val["pred_all"], val["truth_all"]),
                       "test_normal_samples": _test_normal_regression(results)},
        "detection": scores,
        "threshold_sensitivity": evaluate.threshold_sensitivity(model, sets["test"], scaler, column,
                                                                threshold["used"], cfg, header["dt"], at_rule=scores),
    }
    report.seed_figures(folder, entry, val["signed"], cfg.quick, f"{report.DATA_WORDS[experiment]}, seed {seed}")
    return entry, results


def run_sim(cfg: Config, progress: bool = True, experiment: str = "sim") -> dict:
    """Train (or load) one twin per seed, set its epsilon_max on validation, detect on test; write results.

    The seeds' twins train one after the other on the same windows (``training.lstm_twin.train`` says why not as
    one group).

    Args:
        cfg: configuration (``cfg.data`` is the simulated dataset, ``cfg.real_eq1`` the real one with Eq. 1).
        progress: show tqdm bars.
        experiment: ``sim`` or ``real_eq1`` (its dataset, and the folder under ``cfg.out``).

    Returns:
        The metrics also written to ``<out>/<experiment>/metrics.json``: per seed (``per_seed``) and mean +- std
        over seeds (``over_seeds``); figures beside it, each seed's checkpoint in ``seed_<seed>/``.
    """
    started = time.perf_counter()
    out = Path(cfg.out) / experiment
    out.mkdir(parents=True, exist_ok=True)
    device = pieces.resolve_device(cfg.device)
    sets, header, column = _split_sets(cfg, dataset_of(cfg, experiment))
    scaler = Standardiser.fit(sets["train"])
    windows = None if cfg.from_checkpoint else _windows(cfg, sets, scaler, column, device)
    floor = floor_threshold(sets["valid"], column, cfg)  # model-free floor, set on validation like epsilon_max
    per_seed, first, earlier = [], None, 0.0
    for seed in cfg.seeds:
        model, seed_scaler, info, before = _train_or_load(cfg, experiment, seed, header, column, scaler, windows,
                                                          progress, device)
        entry, results = _evaluate_seed(cfg, experiment, seed, model, seed_scaler, info, sets, header, column,
                                             floor["used"])
        per_seed.append(entry)
        earlier += before
        first = first or (results, entry["threshold"]["used"], seed_scaler)
        _print_scores(f"{experiment} seed {seed}", cfg, entry["threshold"], entry["detection"], out)
    manifest = load_manifest(Path(dataset_of(cfg, experiment)))
    metrics = {
        **run_meta(cfg), "experiment": experiment, "inputs": header["inputs"], "target": cfg.target,
        "seeds": list(cfg.seeds),
        "standardisation": {"fitted_on": "train runs only", "runs": first[2].fitted_on,
                            "mean": first[2].mean.tolist(), "scale": first[2].scale.tolist()},
        "floor_threshold": floor, "per_seed": per_seed,
        "over_seeds": evaluate.over_seeds([e["detection"] for e in per_seed]), "paper_rpu": PAPER_RPU,
        "windows": {s: n_windows(m, cfg) for s, m in sets.items()},
        "runs": {s: [r.run_index for r in m] for s, m in sets.items()},
        "dataset": {"path": dataset_of(cfg, experiment), "system": header["system"],
                    "root_seed": manifest["root_seed"], "n_runs": manifest["n_runs"], "dt": header["dt"]},
        "piece": cfg.piece_key(experiment), "device": pieces.device_record(device),
    }
    report.detection_figures(out, metrics, *first[:2], header["dt"], cfg.quick, report.DATA_WORDS[experiment],
                             PAPER_RPU if experiment == "sim" else None)
    metrics["wall_s"] = earlier + time.perf_counter() - started  # every sitting's training, this one's evaluation
    pieces.write_json(out / "metrics.json", metrics)  # last: its presence marks the piece finished
    _print_over_seeds(experiment, cfg, metrics["over_seeds"], out)
    return metrics


def _num(value: float | None, fmt: str = ".4f") -> str:
    return "undefined" if value is None else format(value, fmt)


def _print_scores(label: str, cfg: Config, threshold: dict, scores: dict, out: Path) -> None:
    s = scores["rpu_paper"]["samples"]
    print(f"{label}{' [quick]' if cfg.quick else ''}: epsilon_max {threshold['used']:.3f} degC (raw max "
          f"{threshold['raw_max']:.3f}); with RPU accuracy {_num(s['accuracy'])} precision {_num(s['precision'])} "
          f"recall {_num(s['recall'])} F1 {_num(s['f1'])}; without RPU F1 {_num(scores['no_rpu']['samples']['f1'])}, "
          f"cumulative RPU F1 {_num(scores['rpu_cumulative']['samples']['f1'])} -> {out}")


def _print_over_seeds(experiment: str, cfg: Config, summary: dict, out: Path) -> None:
    cells = [f"{mode} {_num(summary[mode]['f1']['mean'], '.3f')} +- {_num(summary[mode]['f1']['std'], '.3f')}"
             for mode in summary]
    print(f"{experiment}{' [quick]' if cfg.quick else ''}: F1 over seeds {list(cfg.seeds)}: {', '.join(cells)} "
          f"-> {out / 'metrics.json'}")


def run_sim_stall(cfg: Config, progress: bool = True) -> dict:
    """Each seed's ``sim`` twin, unchanged, on the test runs of the simulated base-stall dataset.

    Its weights, standardisation and epsilon_max come from ``<out>/sim/seed_<seed>/checkpoint.pt`` (set on the Eq. 1
    dataset's validation runs), so nothing here is fitted on stall data except the model-free floor, set on the
    stall dataset's validation runs (which hold no fault) by the same rule.

    Args:
        cfg: configuration (``cfg.stall`` is the stall dataset).
        progress: unused (no training); kept for the experiments' common signature.

    Returns:
        The metrics also written to ``<out>/sim_stall/metrics.json`` (per seed and mean +- std over seeds).
    """
    del progress
    started = time.perf_counter()
    missing = models.missing_sim_twins(Path(cfg.out), cfg.seeds)
    if missing:
        raise ValueError(f"sim_stall scores the sim twins: no {', '.join(map(str, missing))} "
                         "(run --experiment sim with these seeds first)")
    sets, header, column = _split_sets(cfg, cfg.stall)
    device = pieces.resolve_device(cfg.device)
    out = Path(cfg.out) / "sim_stall"
    out.mkdir(parents=True, exist_ok=True)
    floor = floor_threshold(sets["valid"], column, cfg)
    per_seed, first, twins_quick = [], None, False
    for seed in cfg.seeds:
        model, scaler, ck, sim_ck = load_sim_twin(Path(cfg.out), header["inputs"], cfg.stall, seed)
        threshold = ck["threshold"]
        results = detect(model.to(device), sets["test"], scaler, column, threshold["used"], cfg, floor["used"])
        scores = score(results, header["dt"], cfg.span - 1)
        per_seed.append({"seed": seed, "twin": {"checkpoint": str(sim_ck), "training": ck["training"],
                                                "quick": ck["quick"]},
                         "threshold": {**threshold, "source": "sim validation set (the Eq. 1 dataset's)"},
                         "detection": scores})
        twins_quick = twins_quick or bool(ck["quick"])
        first = first or (results, threshold["used"])
        _print_scores(f"sim_stall seed {seed}", cfg, threshold, scores, out)
    manifest = load_manifest(Path(cfg.stall))
    metrics = {
        **run_meta(cfg), "experiment": "sim_stall", "inputs": header["inputs"], "target": cfg.target,
        "seeds": list(cfg.seeds), "floor_threshold": floor, "per_seed": per_seed,
        "over_seeds": evaluate.over_seeds([e["detection"] for e in per_seed]),
        "windows": {"test": n_windows(sets["test"], cfg)},
        "runs": {s: [r.run_index for r in m] for s, m in sets.items()},
        "dataset": {"path": cfg.stall, "system": header["system"], "root_seed": manifest["root_seed"],
                    "n_runs": manifest["n_runs"], "dt": header["dt"]},
        "piece": cfg.piece_key("sim_stall"), "device": pieces.device_record(device),
    }
    metrics["quick"] = cfg.quick or twins_quick  # a quick twin makes a quick result
    report.detection_figures(out, metrics, *first, header["dt"], cfg.quick, "sim stall", None)
    metrics["wall_s"] = time.perf_counter() - started
    pieces.write_json(out / "metrics.json", metrics)
    _print_over_seeds("sim_stall", cfg, metrics["over_seeds"], out)
    return metrics
