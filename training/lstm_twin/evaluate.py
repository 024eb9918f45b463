"""Evaluation of a trained twin: residuals, regression metrics, detection without and with RPU, and scores.

Residuals are those of the last predicted point, |T6_hat(t) - T6(t)| in degC (the paper's Eq. 4 and 11); a step
is an alarm when its residual exceeds epsilon_max (Eq. 12).
"""

from __future__ import annotations

import numpy as np
from torch import nn

from training.lstm_twin import detection, rpu
from training.lstm_twin.config import Config
from training.lstm_twin.data import RunSeries, Standardiser
from training.lstm_twin.models import predictor

#: Detection modes: (name, RPU on, RPU rule of ``rpu.detect_run``).
MODES = (("no_rpu", False, "paper"), ("rpu_paper", True, "paper"), ("rpu_cumulative", True, "cumulative"))
#: The model-free floor any twin must beat: a threshold on the measured temperature rise (``detection.rise_alarms``).
FLOOR = "rise_threshold"
#: degC: the servos report whole degrees, so a residual of one step is a reading flip the twin cannot foresee.
SENSOR_STEP_C = 1.0
#: Sensor steps added to epsilon_max in the sensitivity rows (:func:`threshold_sensitivity`): the rule's value and one
#: step above it. Reported beside the headline, never used to pick a threshold.
SENSITIVITY_STEPS = (0, 1)
#: The headline metrics of a detection mode, summarised over seeds (:func:`over_seeds`).
HEADLINE_METRICS = ("accuracy", "precision", "recall", "f1", "event_recall")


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


def threshold_of(model: nn.Module, runs: list[RunSeries], scaler: Standardiser, column: int, cfg: Config) -> dict:
    """epsilon_max from the plain residuals of ``runs`` with the configured rule and margin."""
    return rpu.threshold_from_residuals(residuals(model, runs, scaler, column, cfg)["residual"], cfg.threshold_rule,
                                        cfg.threshold_margin)


def regression_metrics(pred_all: np.ndarray, truth_all: np.ndarray) -> dict:
    """MSE (degC^2), RMSE (degC) and R^2 of the last point and of all predicted points."""
    out = {}
    for key, p, y in (("last_point", pred_all[:, -1], truth_all[:, -1]), ("all_points", pred_all, truth_all)):
        mse = float(np.mean((p - y) ** 2))
        var = float(np.var(y))
        out[key] = {"mse_c2": mse, "rmse_c": mse ** 0.5, "r2": 1.0 - mse / var if var > 0 else None}
    return out


def floor_threshold(runs: list[RunSeries], column: int, cfg: Config) -> dict:
    """The floor's threshold on the rise over ``pred_len`` steps of the target, from normal runs (the twin's rule)."""
    return detection.rise_threshold([r.x[:, column] for r in runs], cfg.pred_len, cfg.threshold_rule,
                                    cfg.threshold_margin)


def detect(model: nn.Module, runs: list[RunSeries], scaler: Standardiser, column: int, threshold: float,
           cfg: Config, floor: float | None = None) -> list[dict]:
    """Run the detector without and with RPU over whole runs (and the model-free floor when ``floor`` is given).

    Returns:
        Per run: run_index, last (n_w,), truth (n_w,) degC, label (n_w,) bool, events, and for every mode of
        ``MODES`` (and ``FLOOR``, whose ``pred`` is the measured value): predicted last points (n_w,) degC and
        alarms (n_w,) bool.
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
        for mode, on, rule in MODES:
            pred, alarm = rpu.detect_run(xs, truth, column, threshold, predict, lambda v: scaler.to_unit(v, column),
                                         rpu=on, rule=rule, input_len=cfg.input_len, pred_len=cfg.pred_len,
                                         first_lag=cfg.rpu_first_lag, last_lag=cfg.rpu_last_lag, plain=plain)
            item[mode] = {"pred": pred[last], "alarm": alarm[last], "alarm_full": alarm}
        if floor is not None:
            alarm = detection.rise_alarms(truth, cfg.pred_len, floor)
            item[FLOOR] = {"pred": truth[last], "alarm": alarm[last], "alarm_full": alarm}
        out.append(item)
    return out


def score(results: list[dict], dt: float, first: int) -> dict:
    """Per-sample, event-wise and per-run metrics of :func:`detect` results, for every mode (and the floor).

    Args:
        results: per-run results of :func:`detect`.
        dt: nominal sample interval, s.
        first: first scored step (span - 1 = 39).

    Returns:
        {mode: {"samples", "events", "per_run", "confusion_matrix" [[tn, fp], [fn, tp]]}}; the event delays are
        plain ints (JSON-ready).
    """
    out = {}
    for mode in [m for m, _, _ in MODES] + ([FLOOR] if results and FLOOR in results[0] else []):
        label = np.concatenate([r["label"] for r in results])
        alarm = np.concatenate([r[mode]["alarm"] for r in results])
        samples = detection.detection_metrics(label, alarm)
        events = detection.summarise_events(
            [detection.event_metrics(r["events"], r[mode]["alarm_full"], first) for r in results], dt)
        events["delays_samples"] = [int(d) for d in events["delays_samples"]]
        per_run = []
        for r in results:
            m = detection.detection_metrics(r["label"], r[mode]["alarm"])
            per_run.append({"run_index": r["run_index"], "f1": m["f1"], "precision": m["precision"],
                            "recall": m["recall"], "n_fault_samples": m["tp"] + m["fn"], "n_alarms": m["tp"] + m["fp"],
                            **({"undefined": m["undefined"]} if "undefined" in m else {})})
        out[mode] = {"samples": samples, "events": events, "per_run": per_run,
                     "confusion_matrix": [[samples["tn"], samples["fp"]], [samples["fn"], samples["tp"]]]}
    return out


def headline_value(scores: dict, metric: str) -> tuple[float | None, str | None]:
    """One metric of one mode's :func:`score` entry: (value, why it is undefined, or None)."""
    if metric == "event_recall":
        value = scores["events"]["event_recall"]
        return value, None if value is not None else "no scored event"
    return scores["samples"][metric], scores["samples"].get("undefined", {}).get(metric)


def over_seeds(scores: list[dict]) -> dict:
    """Mean and sample std over seeds of every mode's :data:`HEADLINE_METRICS`.

    Args:
        scores: per seed, the :func:`score` of that seed's twin (the same modes in each).

    Returns:
        ``{mode: {metric: detection.mean_std of the per-seed values}}``; a metric undefined for some seed (None in
        its ``values``) carries ``"undefined"``, the reasons (e.g. ``"no alarm"``).
    """
    out = {}
    for mode in scores[0]:
        out[mode] = {}
        for metric in HEADLINE_METRICS:
            values, reasons = zip(*(headline_value(s[mode], metric) for s in scores), strict=True)
            stats = detection.mean_std(list(values))
            if any(reasons):
                stats["undefined"] = ", ".join(sorted({r for r in reasons if r}))
            out[mode][metric] = stats
    return out


def per_run_stats(per_run: list[dict]) -> dict:
    """Mean and population std of the per-run F1 over the runs that hold fault samples."""
    f1 = np.array([p["f1"] for p in per_run if p["n_fault_samples"] > 0], dtype=float)
    return {"f1_mean": float(f1.mean()) if f1.size else None, "f1_std": float(f1.std()) if f1.size else None,
            "n": int(f1.size)}


def threshold_sensitivity(model: nn.Module, runs: list[RunSeries], scaler: Standardiser, column: int,
                          threshold: float, cfg: Config, dt: float, steps: tuple[int, ...] = SENSITIVITY_STEPS,
                          at_rule: dict | None = None) -> list[dict]:
    """Per-sample detection metrics of every mode at epsilon_max + k sensor steps, for k in ``steps``.

    Where epsilon_max lands on the sensor step itself (the rule rounds a maximum validation residual just below
    1 degC up to 1 degC), every reading flip the twin could not foresee is a residual of one step and a false
    alarm, and RPU, which then anchors the window to the twin's own earlier prediction, holds such an alarm until
    the reading flips back. These rows show how the modes compare once the threshold clears that step. They are
    computed on the test runs for a threshold fixed beforehand from validation (``threshold``), not to choose one.

    Args:
        model: the twin.
        runs: the test runs.
        scaler: the twin's standardiser.
        column: target column.
        threshold: epsilon_max from the validation runs, degC.
        cfg: configuration (window geometry, RPU lags).
        dt: sample interval, s.
        steps: sensor steps added to ``threshold``.
        at_rule: the :func:`score` of the runs at ``threshold`` itself, when already computed (reused for k = 0).

    Returns:
        One entry per k: ``{"added_steps", "epsilon", <mode>: {"f1", "precision", "recall", "fp"}}`` for every mode of
        :data:`MODES` (with ``"undefined"`` where a metric is None, as ``detection.detection_metrics``).
    """
    out = []
    for k in steps:
        eps = threshold + k * SENSOR_STEP_C
        scores = at_rule if (k == 0 and at_rule is not None) else score(
            detect(model, runs, scaler, column, eps, cfg), dt, cfg.span - 1)
        entry = {"added_steps": int(k), "epsilon": eps}
        for mode, _, _ in MODES:
            s = scores[mode]["samples"]
            entry[mode] = {"f1": s["f1"], "precision": s["precision"], "recall": s["recall"], "fp": s["fp"],
                           **({"undefined": s["undefined"]} if "undefined" in s else {})}
        out.append(entry)
    return out
