"""Degradation forecasting of the point machine study: Table 6 and Fig. 5.

Each window holds ``cfg.window`` consecutive cycles of per-cycle inputs (the 12 Table 4 features and the degradation
indicator, standardised with training statistics); the target is the indicator ``cfg.horizon`` cycles after the
window's last cycle. Windows do not overlap (stride = window) and a sequence lies in one split only. Writes
``<out>/degradation.json`` and ``<out>/fig5_degradation_forecast.png``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.metrics import r2_score

from training.pieces import write_json
from training.point_machine import classical
from training.point_machine import train as deep
from training.point_machine.config import Config
from training.point_machine.data import SPLITS, Sequences, load_sequences, make_windows
from training.point_machine.evaluate import mean_std, regression_metrics
from training.point_machine.models import MODELS as DEEP_MODELS
from training.point_machine.store import dataset_info, group_state_path, log, stamp


def window_summary(x: np.ndarray) -> np.ndarray:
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
    """Windows of every split and the per-input scaler of the training part.

    Args:
        cfg: the study configuration (``data_degradation``, ``window``, ``horizon``).
        stride: cycles between window starts (None: ``cfg.window``, non-overlapping).

    Returns:
        ``sequences``; per split ``(x (n, n_inputs, window) float32, y (n,) float32, owner (n,) sequence number)``;
        ``scale``: (mean, std), each (1, n_inputs, 1) float32, of the training windows.
    """
    sequences = load_sequences(Path(cfg.data_degradation))
    stride = stride or cfg.window
    sets: dict[str, Any] = {"sequences": sequences}
    for split in SPLITS:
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


def run_degradation(cfg: Config) -> dict[str, Any]:
    """Table 6 and Fig. 5: forecast the indicator H cycles ahead; a trajectory with a 95 % band and lead time."""
    sets = degradation_sets(cfg)
    mean, std = sets["scale"]
    scaled = {s: ((sets[s][0] - mean) / std).astype(np.float32) for s in SPLITS}
    truth = {s: sets[s][1] for s in SPLITS}
    sequences = sets["sequences"]
    result: dict[str, Any] = {
        "config": asdict(cfg), **stamp(cfg, "degradation"), "dataset": dataset_info(cfg.data_degradation),
        "inputs": sequences.input_names,
        "input_units": sequences.input_units, "n_windows": {s: int(truth[s].size) for s in truth},
        "n_sequences": {s: int((sequences.split == s).sum()) for s in SPLITS},
        "models": _fit_regressors(cfg, scaled, truth),
    }
    dense = degradation_sets(cfg, stride=1)  # every cycle, for the trajectory figure only
    test_windows = {int(k): ((dense["test"][0][dense["test"][2] == k] - mean) / std).astype(np.float32)
                    for k in np.unique(dense["test"][2])}
    forecasters, trajectories, valid_predictions = _fit_forecasters(cfg, scaled, truth, test_windows)
    result["models"].update(forecasters)
    for entry in result["models"].values():
        entry["summary"] = {k: mean_std([s[k] for s in entry["seeds"]]) for k in ("mae", "rmse", "r2")}
    result["forecast"] = forecast_figure(cfg, sequences, trajectories, valid_predictions, truth["valid"])
    write_json(cfg.out_dir / "degradation.json", result)
    return result


def _fit_regressors(cfg: Config, scaled: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> dict[str, Any]:
    """Ridge, SVR and RF on the window summaries, grid-searched on validation, tested."""
    models: dict[str, Any] = {}
    for name in classical.REGRESSORS:
        log(f"degradation: {classical.LABELS.get(name, name)} (grid search)")
        fitted = classical.fit(name, "regression", window_summary(scaled["train"]), truth["train"],
                               window_summary(scaled["valid"]), truth["valid"], seed=cfg.data_seed,
                               n_jobs=cfg.n_jobs, n_trees=cfg.rf_trees)
        metrics = regression_metrics(truth["test"], fitted["model"].predict(window_summary(scaled["test"])))
        models[name] = {"seeds": [{"seed": None, **metrics}], "best_params": fitted["best_params"],
                        "train_seconds": fitted["fit_seconds"], "search_seconds": fitted["search_seconds"]}
        log(f"  {name}: R2 {metrics['r2']:.4f}")
    return models


def _fit_forecasters(cfg: Config, scaled: dict[str, np.ndarray], truth: dict[str, np.ndarray],
                     test_windows: dict[int, np.ndarray]) -> tuple[dict[str, Any], dict, dict]:
    """The three deep forecasters, every seed of a model trained together (``train.train_group``).

    Args:
        cfg: the study configuration.
        scaled: per split the standardised non-overlapping windows (n, n_inputs, window).
        truth: per split the (n,) targets.
        test_windows: test sequence number -> its standardised windows at every issue cycle (stride 1).

    Returns:
        (models: per model its per-seed test metrics and histories; trajectories: model -> sequence -> per-seed
        (m,) forecasts at every issue cycle; valid_predictions: model -> per-seed (n_valid,) forecasts).
    """
    models: dict[str, Any] = {}
    trajectories: dict[str, dict[int, list[np.ndarray]]] = {}
    valid_predictions: dict[str, list[np.ndarray]] = {}
    for name in DEEP_MODELS:
        runs = []
        trajectories[name], valid_predictions[name] = {}, []
        log(f"degradation: {name} seeds {', '.join(map(str, cfg.seeds))} (trained together)")
        trained = deep.train_group(name, "regression", (scaled["train"], truth["train"]),
                                   (scaled["valid"], truth["valid"]), n_outputs=1, seeds=cfg.seeds,
                                   max_epochs=cfg.deg_max_epochs, patience=cfg.deg_patience,
                                   batch_size=cfg.batch_size, learning_rate=cfg.learning_rate,
                                   max_steps=cfg.max_steps or None, progress=cfg.progress, label=f"deg {name}",
                                   device=cfg.device, resume=cfg.resume,
                                   state_path=group_state_path(cfg, f"deg-{name}", cfg.seeds),
                                   key={**cfg.piece_key("degradation"), "model": name, "seeds": list(cfg.seeds)})
        for seed, member in zip(cfg.seeds, trained, strict=True):
            predicted = deep.predict(member.model, scaled["test"])[:, 0]
            valid_predictions[name].append(deep.predict(member.model, scaled["valid"])[:, 0])
            for k, x in test_windows.items():
                trajectories[name].setdefault(k, []).append(deep.predict(member.model, x)[:, 0])
            runs.append({"seed": seed, **regression_metrics(truth["test"], predicted),
                         "epochs_run": len(member.history["train_loss"]), "best_epoch": member.best_epoch,
                         "train_seconds": member.train_seconds, "trained_with_seeds": list(cfg.seeds),
                         "history": member.history})
            log(f"  {name} seed {seed}: R2 {runs[-1]['r2']:.4f} ({runs[-1]['epochs_run']} epochs)")
        models[name] = {"seeds": runs}
    return models, trajectories, valid_predictions


def _lead_times(cfg: Config, sequences: Sequences, trajectory: dict[int, list[np.ndarray]]) -> dict[int, int]:
    """Per test sequence that crosses the threshold and raises an alarm: onset cycle - first alarm's issue cycle."""
    leads = {}
    for k in sorted(trajectory):
        onset = int(sequences.onset[k])
        forecast = np.mean(trajectory[k], axis=0)
        issued = np.arange(cfg.window - 1, cfg.window - 1 + forecast.size)
        alarm = np.flatnonzero(forecast >= cfg.threshold)
        if onset >= 0 and alarm.size:
            leads[k] = int(onset - issued[alarm[0]])
    return leads


def forecast_figure(cfg: Config, sequences: Sequences, trajectories: dict, valid_predictions: dict,
                    valid_truth: np.ndarray) -> dict[str, Any]:
    """Fig. 5 for the best deep forecaster: seed-mean forecast on a held-out sequence with a 95 % band.

    The band is split-conformal: the seed-mean forecast +- the 95th percentile of its absolute error on the
    validation windows (other sequences than the test ones). Lead time on a sequence = the first cycle whose actual
    indicator is at or above the threshold minus the first cycle j at which the forecast issued at j (for j + H)
    reaches the threshold.
    """
    from training.point_machine.figures import forecast_png

    r2 = {n: float(np.mean([r2_score(valid_truth, p) for p in valid_predictions[n]])) for n in trajectories}
    best = max(r2, key=r2.get)
    half_width = float(np.quantile(np.abs(np.mean(valid_predictions[best], axis=0) - valid_truth), 0.95))
    test_ids = sorted(trajectories[best])
    leads = _lead_times(cfg, sequences, trajectories[best])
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
