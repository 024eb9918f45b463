"""Detection metrics of the LSTM-twin study, and the model-free floor every twin must beat.

Per-sample accuracy, precision, recall and F1 (paper section 5), event-wise recall and delay, false-alarm episodes,
and a threshold on the measured temperature rise set on normal runs by the twin's own threshold rules
(``rpu.threshold_from_residuals``). Model-agnostic, like ``rpu``: alarms and labels are boolean arrays per run.
"""

from __future__ import annotations

import numpy as np

from training.lstm_twin.rpu import threshold_from_residuals

# --------------------------------------------------------------------------------------------------- metrics


def label_events(step_class: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous spans of non-zero labels.

    Args:
        step_class: (n_steps,) int labels, 0 normal.

    Returns:
        [(start, stop), ...] half-open step ranges, in time order.
    """
    positive = np.concatenate([[0], (np.asarray(step_class) != 0).astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(positive))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def detection_metrics(label: np.ndarray, alarm: np.ndarray) -> dict:
    """Per-sample accuracy, precision, recall and F1 of alarms against labels (positive = fault).

    Args:
        label: (n,) bool, true fault samples.
        alarm: (n,) bool, flagged samples.

    Returns:
        ``{"accuracy", "precision", "recall", "f1", "tp", "fp", "fn", "tn", "n"}``. A metric whose denominator is 0
        is None (never a stand-in 0.0), its reason in ``"undefined"`` (``{metric: reason}``, only when one is):
        precision with no alarm, recall with no fault sample, F1 = 2 tp / (2 tp + fp + fn) with neither, accuracy
        with no sample.
    """
    label = np.asarray(label, dtype=bool)
    alarm = np.asarray(alarm, dtype=bool)
    tp = int(np.sum(label & alarm))
    fp = int(np.sum(~label & alarm))
    fn = int(np.sum(label & ~alarm))
    tn = int(np.sum(~label & ~alarm))
    n = tp + fp + fn + tn
    out = {"accuracy": (tp + tn) / n if n else None, "precision": tp / (tp + fp) if tp + fp else None,
           "recall": tp / (tp + fn) if tp + fn else None,
           "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None, "tp": tp, "fp": fp, "fn": fn, "tn": tn,
           "n": n}
    reasons = {"accuracy": "no sample", "precision": "no alarm", "recall": "no fault sample",
               "f1": "no alarm and no fault sample"}
    undefined = {k: why for k, why in reasons.items() if out[k] is None}
    return {**out, "undefined": undefined} if undefined else out


def mean_std(values: list[float | None]) -> dict:
    """Mean and sample standard deviation (ddof = 1) of per-seed values, over those that are defined.

    Args:
        values: one value per seed, None where the metric is undefined for that seed.

    Returns:
        ``{"mean", "std", "n", "values"}``: ``n`` the defined values, ``mean`` None when there is none, ``std`` None
        with fewer than two.
    """
    defined = np.array([v for v in values if v is not None], dtype=float)
    return {"mean": float(defined.mean()) if defined.size else None,
            "std": float(defined.std(ddof=1)) if defined.size > 1 else None, "n": int(defined.size),
            "values": [None if v is None else float(v) for v in values]}


def event_metrics(events: list[tuple[int, int]], alarm: np.ndarray, scored_from: int) -> dict:
    """Event-wise recall and detection delay of one run.

    An event counts as detected when any alarm falls inside its labelled span; its delay is the number of samples
    from the event onset to the first alarm inside the span. Events entirely before the first scored step (no window
    ends inside them) are not scored and are counted apart.

    Args:
        events: [(start, stop), ...] half-open labelled spans, steps.
        alarm: (n_steps,) bool alarms of the run (False where not scored).
        scored_from: first step with a window (39).

    Returns:
        ``{"n_events", "n_detected", "n_unscorable", "delays"}``, delays in samples, one per detected event.
    """
    n_events = n_detected = n_unscorable = 0
    delays: list[int] = []
    for start, stop in events:
        if stop <= scored_from:
            n_unscorable += 1
            continue
        n_events += 1
        hits = np.flatnonzero(alarm[start:stop])
        if hits.size:
            n_detected += 1
            delays.append(int(hits[0]))
    return {"n_events": n_events, "n_detected": n_detected, "n_unscorable": n_unscorable, "delays": delays}


def summarise_events(parts: list[dict], dt: float) -> dict:
    """Pool the :func:`event_metrics` of several runs: event recall and delay statistics (samples and seconds).

    Args:
        parts: per-run event metrics.
        dt: nominal sample interval, s.

    Returns:
        ``{"n_events", "n_detected", "n_unscorable", "event_recall", "delay_mean_samples", "delay_median_samples",
        "delay_max_samples", "delay_mean_s", "delays_samples"}``; delay statistics are None when nothing was detected.
    """
    delays = [d for p in parts for d in p["delays"]]
    n_events = sum(p["n_events"] for p in parts)
    n_detected = sum(p["n_detected"] for p in parts)
    out = {"n_events": n_events, "n_detected": n_detected, "n_unscorable": sum(p["n_unscorable"] for p in parts),
           "event_recall": n_detected / n_events if n_events else None, "delays_samples": delays,
           "delay_mean_samples": None, "delay_median_samples": None, "delay_max_samples": None, "delay_mean_s": None}
    if delays:
        out.update({"delay_mean_samples": float(np.mean(delays)), "delay_median_samples": float(np.median(delays)),
                    "delay_max_samples": int(np.max(delays)), "delay_mean_s": float(np.mean(delays)) * dt})
    return out


def false_alarm_episodes(events: list[tuple[int, int]], alarm: np.ndarray) -> int:
    """Alarm episodes (maximal runs of consecutive alarms) that overlap no labelled event.

    Args:
        events: [(start, stop), ...] half-open labelled spans, steps.
        alarm: (n_steps,) bool alarms of the run.

    Returns:
        The number of false-alarm episodes of the run.
    """
    inside = np.zeros(alarm.shape[0], dtype=bool)
    for start, stop in events:
        inside[start:stop] = True
    return sum(1 for a, b in label_events(np.asarray(alarm, dtype=np.int8)) if not inside[a:b].any())


# ---------------------------------------------------------------------------------- model-free floor


def rise(temperature: np.ndarray, lag: int) -> np.ndarray:
    """Temperature rise over ``lag`` steps, T(t) - T(t-lag); NaN for t < lag.

    Args:
        temperature: (n_steps,) measured temperature of one run, degC.
        lag: steps (the twin's horizon, 10, by default in the study).

    Returns:
        (n_steps,) float64 rise, degC.
    """
    temperature = np.asarray(temperature, dtype=np.float64)
    out = np.full(temperature.shape[0], np.nan)
    out[lag:] = temperature[lag:] - temperature[:-lag]
    return out


def rise_threshold(normal_runs: list[np.ndarray], lag: int, rule: str = "max_ceil", margin: float = 0.0) -> dict:
    """The floor any twin must beat: a threshold on the measured temperature rise, set on normal runs only.

    The same threshold rules as the twin's residual (:func:`threshold_from_residuals`), applied to the rises of
    validation (normal) runs, so neither detector chooses its threshold on test data.

    Args:
        normal_runs: measured temperatures (n_steps,) of normal validation runs, degC.
        lag: rise horizon, steps.
        rule: threshold rule.
        margin: added to the rule's value, degC.

    Returns:
        The threshold record of :func:`threshold_from_residuals` plus ``lag``.
    """
    rises = [np.maximum(r[np.isfinite(r)], 0.0) for r in (rise(t, lag) for t in normal_runs)]  # cooling: no alarm
    record = threshold_from_residuals(np.concatenate(rises) if rises else np.empty(0), rule, margin)
    return {**record, "lag": int(lag)}


def rise_alarms(temperature: np.ndarray, lag: int, threshold: float) -> np.ndarray:
    """Alarms of the model-free floor: T(t) - T(t-lag) > threshold (never before step ``lag``).

    Args:
        temperature: (n_steps,) measured temperature of one run, degC.
        lag: rise horizon, steps.
        threshold: degC.

    Returns:
        (n_steps,) bool alarms.
    """
    r = rise(temperature, lag)
    return np.nan_to_num(r, nan=-np.inf) > threshold
