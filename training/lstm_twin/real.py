"""The real-robot experiment: score the recordings whose motor-6 temperature carries labelled faults.

(i) Twins trained on the real normal runs, K-fold cross-validated by run (never by sample): each fold's twin trains
on the other folds, and early stopping and epsilon_max both come from the held-out normal fold. (ii) The sim twin
(``<out>/sim/checkpoint.pt``, its weights and sim standardisation), with epsilon_max from the sim validation set and,
in a second row, from the residuals of all real normal runs. (iii) The sim twin fine-tuned on each fold's real
normal runs (its weights as the start, its standardisation kept), with the folds and held-out runs of (i).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from training import pieces
from training.lstm_twin import report
from training.lstm_twin.config import LINEAR_RPU_REFERENCE, Config
from training.lstm_twin.data import RunSeries, Standardiser, WindowSet, load_runs, target_column
from training.lstm_twin.evaluate import detect, floor_threshold, per_run_stats, score, threshold_of
from training.lstm_twin.models import load_checkpoint, load_sim_twin, run_meta, save_checkpoint
from training.lstm_twin.train import train_twin


@dataclass
class RealData:
    """The real dataset as the experiment uses it.

    Attributes:
        header: dataset header (with ``inputs``).
        column: target column among the inputs.
        normal: usable runs with ``params["normal"]`` (no label on any motor).
        faulty: usable runs with ``params["motor6_fault"]``.
        n_usable: runs long enough for one window.
        too_short: run indices shorter than one window (dropped).
    """

    header: dict
    column: int
    normal: list[RunSeries]
    faulty: list[RunSeries]
    n_usable: int
    too_short: list[int]


def load_real(cfg: Config) -> RealData:
    """Read ``cfg.real`` and sort its runs; needs two usable normal runs and one usable motor-6 fault run."""
    runs, header = load_runs(Path(cfg.real))
    column = target_column(cfg, header)
    short = [r.run_index for r in runs if r.x.shape[0] < cfg.span]
    runs = [r for r in runs if r.x.shape[0] >= cfg.span]
    normal = [r for r in runs if r.params.get("normal")]
    faulty = [r for r in runs if r.params.get("motor6_fault")]
    if len(normal) < 2:
        raise ValueError(f"{cfg.real}: {len(normal)} usable normal runs (params['normal']), need at least 2")
    if not faulty:
        raise ValueError(f"{cfg.real}: no usable run with params['motor6_fault']")
    return RealData(header, column, normal, faulty, len(runs), short)


def make_folds(normal: list[RunSeries], cfg: Config) -> list[list[int]]:
    """min(cfg.folds, n) folds of the normal runs' indices, from a permutation seeded with ``cfg.seed``."""
    order = np.random.default_rng(cfg.seed).permutation(len(normal))
    return [sorted(normal[i].run_index for i in part) for part in np.array_split(order, min(cfg.folds, len(normal)))]


def _setting(name: str, threshold_source: str, results: list[dict], thresholds: list[dict], dt: float,
             first: int, extra: dict) -> dict:
    """One row of the real experiment: pooled and per-run metrics of some :func:`detect` results."""
    sc = score(results, dt, first)
    return {"name": name, "threshold_source": threshold_source, "thresholds": thresholds, **extra,
            "pooled": {m: {"samples": sc[m]["samples"], "events": sc[m]["events"],
                           "confusion_matrix": sc[m]["confusion_matrix"]} for m in sc},
            "per_run": {m: sc[m]["per_run"] for m in sc},
            "per_run_f1": {m: per_run_stats(sc[m]["per_run"]) for m in sc}}


def fold_key(cfg: Config, k: int, finetune: bool) -> dict:
    """The training-state key of fold ``k``: setting (i) keys on the real runs only, (iii) also on the simulated set.

    A real-trained fold sees no simulated data, so a new simulated dataset leaves its training (and its saved
    state) valid; a fine-tune starts from the sim twin and is keyed on the simulated manifest too.
    """
    key = cfg.piece_key("real")
    if not finetune:
        key = {**key, "manifest_sha256": {"real": key["manifest_sha256"]["real"]}}
    return {**key, "fold": k, **({"finetune": True} if finetune else {})}


def _fold(cfg: Config, data: RealData, k: int, held_out: list[int], rng: np.random.Generator, out: Path,
          progress: bool, start: tuple[dict, Standardiser] | None = None) -> tuple[list[dict], dict, dict]:
    """Fold k: train (or load) its twin, set epsilon_max on the held-out normal runs, detect on the faulty runs.

    Args:
        cfg: configuration (the fold's seed is ``cfg.seed + k``).
        data: the real dataset.
        k: fold number.
        held_out: run indices of the fold's held-out normal runs.
        rng: the subsampling generator (quick mode), shared by the folds in order.
        out: the experiment's folder (the fold's goes under it).
        progress: show tqdm bars.
        start: None to train from the seeded initial weights with the fold's own standardisation (setting (i)),
            or (the sim twin's weights, its standardisation) to fine-tune from (setting (iii)).

    Returns:
        (detection results on the faulty runs, threshold record, training info with the fold's runs).
    """
    train_runs = [r for r in data.normal if r.run_index not in held_out]
    held = [r for r in data.normal if r.run_index in held_out]
    fold_cfg = replace(cfg, seed=cfg.seed + k)
    name = f"fold_{k}" if start is None else f"finetune_fold_{k}"
    fold_dir = out / name
    fold_dir.mkdir(exist_ok=True)
    device = pieces.resolve_device(cfg.device)
    if cfg.from_checkpoint and (fold_dir / "checkpoint.pt").exists():  # evaluate the fold's saved twin
        model, scaler, ck = load_checkpoint(fold_dir / "checkpoint.pt")
        model, info = model.to(device), ck["training"]
    else:
        scaler = Standardiser.fit(train_runs) if start is None else start[1]
        train = WindowSet(train_runs, scaler, data.column, cfg, cfg.subsample_limit, rng).to(device)
        valid = WindowSet(held, scaler, data.column, cfg, cfg.subsample_limit, rng).to(device)
        key = fold_key(cfg, k, finetune=start is not None)
        model, info = train_twin(fold_cfg, train, valid, data.header["input_channels"], f"real {name}", progress,
                                 state_path=fold_dir / pieces.STATE_FILE, resume=cfg.resume, key=key,
                                 init=None if start is None else start[0])
    threshold = threshold_of(model, held, scaler, data.column, cfg)
    save_checkpoint(fold_dir / "checkpoint.pt", model, fold_cfg, data.header, scaler, data.column, info, threshold,
                    cfg.real)
    info = {**info, "fold": k, "train_runs": [r.run_index for r in train_runs], "held_out_runs": held_out}
    report.loss_curves_png(info["history"], info["best_epoch"], fold_dir / "loss_curves.png",
                           report.title(f"real twin, {name.replace('_', ' ')}", cfg.quick))
    threshold["floor"] = floor_threshold(held, data.column, cfg)  # the model-free floor, same held-out runs
    return detect(model, data.faulty, scaler, data.column, threshold["used"], cfg,
                  threshold["floor"]["used"]), threshold, info


def real_trained(cfg: Config, data: RealData, out: Path, progress: bool,
                 start: tuple[dict, Standardiser] | None = None) -> tuple[dict, list[dict], float]:
    """Setting (i): one twin per fold of the real normal runs; with ``start``, setting (iii).

    Setting (iii) is the sim twin fine-tuned per fold (the same folds and held-out runs for early stopping and
    epsilon_max).

    Returns:
        (the setting, fold 0's detection results, fold 0's epsilon_max in degC) for the figures.
    """
    folds = make_folds(data.normal, cfg)
    rng = np.random.default_rng(cfg.seed)  # one generator for every fold's subsamples, in fold order (quick mode)
    results, thresholds, infos = [], [], []
    for k, held_out in enumerate(folds):
        fold_results, threshold, info = _fold(cfg, data, k, held_out, rng, out, progress, start)
        results += fold_results
        thresholds.append(threshold)
        infos.append(info)
    cv = f"held-out normal fold ({len(folds)}-fold CV by run)"
    name, source = (("(i) trained on real normal runs", cv) if start is None else
                    ("(iii) simulated, then fine-tuned on real normal runs", f"fine-tuned: {cv}"))
    setting = _setting(name, source, results, thresholds, data.header["dt"], cfg.span - 1,
                       {"folds": folds, "training": infos})
    return setting, results[: len(data.faulty)], thresholds[0]["used"]


def sim_trained(cfg: Config, data: RealData) -> tuple[list[dict], list[dict] | None, str | None]:
    """Setting (ii): the sim twin on the real faulty runs, epsilon_max from sim validation, then from real normal.

    Returns:
        (settings (none when the sim checkpoint is missing), detection results with the sim threshold or None,
        why (ii) was skipped or None).
    """
    sim_ck = Path(cfg.out) / "sim" / "checkpoint.pt"
    if not sim_ck.exists():
        skipped = f"{sim_ck} not found: run --experiment sim first"
        print(f"note: setting (ii) skipped, {skipped}", file=sys.stderr)
        return [], None, skipped
    model, scaler, ck, _ = load_sim_twin(Path(cfg.out), data.header["inputs"], cfg.real)
    model = model.to(pieces.resolve_device(cfg.device))
    dt, first, name = data.header["dt"], cfg.span - 1, "(ii) trained on simulated data"
    extra = {"sim_checkpoint": str(sim_ck), "sim_quick": ck["quick"]}
    sim_results = detect(model, data.faulty, scaler, data.column, ck["threshold"]["used"], cfg)
    settings = [_setting(name, "sim validation set", sim_results, [ck["threshold"]], dt, first, extra)]
    th_real = threshold_of(model, data.normal, scaler, data.column, cfg)
    settings.append(_setting(name, "real normal runs (all)",
                             detect(model, data.faulty, scaler, data.column, th_real["used"], cfg), [th_real], dt,
                             first, extra))
    return settings, sim_results, None


def run_real(cfg: Config, progress: bool = True) -> dict:
    """Real-robot experiment: (i) real-trained twins, K-fold by run; (ii) the sim twin; (iii) it fine-tuned.

    (iii) runs with ``cfg.finetune`` when the sim checkpoint exists.

    Args:
        cfg: configuration (``cfg.real`` is the real dataset; (ii) reads ``<out>/sim/checkpoint.pt``).
        progress: show tqdm bars.

    Returns:
        The metrics also written to ``<out>/real/metrics.json`` (figures and fold checkpoints beside it).
    """
    out = Path(cfg.out) / "real"
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    data = load_real(cfg)
    first_setting, fold0, threshold0 = real_trained(cfg, data, out, progress)
    sim_settings, sim_results, skipped = sim_trained(cfg, data)
    settings = [first_setting, *sim_settings]
    if cfg.finetune and not skipped:
        sim_model, sim_scaler, _, _ = load_sim_twin(Path(cfg.out), data.header["inputs"], cfg.real)
        settings.append(real_trained(cfg, data, out, progress, (sim_model.state_dict(), sim_scaler))[0])
    metrics = {
        **run_meta(cfg), "experiment": "real", "inputs": data.header["inputs"], "target": cfg.target,
        "standardisation": "(i) per fold, training folds' normal runs only; (ii) the sim training set's",
        "runs": {"normal": [r.run_index for r in data.normal], "motor6_fault": [r.run_index for r in data.faulty],
                 "too_short": data.too_short},
        "n_folds": len(first_setting["folds"]), "settings": settings, "sim_model_skipped": skipped,
        "linear_rpu_reference": LINEAR_RPU_REFERENCE,
        "dataset": {"path": cfg.real, "system": data.header["system"], "n_runs": data.n_usable + len(data.too_short),
                    "dt": data.header["dt"]},
    }
    report.real_figures(out, metrics, fold0, sim_results, threshold0, data.header["dt"], cfg.quick)
    folds = [i for s in settings if "training" in s for i in s["training"]]  # earlier sittings' epochs count
    earlier = sum(sum(i["history"]["seconds"][:i.get("resumed_from", 0)]) for i in folds)
    metrics.update(piece=cfg.piece_key("real"), device=pieces.device_record(pieces.resolve_device(cfg.device)),
                   wall_s=earlier + time.perf_counter() - started)
    pieces.write_json(out / "metrics.json", metrics)  # last: its presence marks the piece finished
    for s in settings:
        f = s["per_run_f1"]["rpu_paper"]
        print(f"real{' [quick]' if cfg.quick else ''} {s['name']} (epsilon from {s['threshold_source']}): per-run F1 "
              f"with RPU {f['f1_mean']:.3f} +- {f['f1_std']:.3f}, "
              f"pooled F1 {s['pooled']['rpu_paper']['samples']['f1']:.3f}")
    return metrics
