"""Residual fault detection with Recursive Prediction Update (RPU).

Source: Li, Hu and Zeng, "Robot Fault Detection using Digital Twin and Deep Learning" (P-ARMPI in docs/references.md;
Eq. 2-4, 11-12, section 4.3).
Model-agnostic pieces of the LSTM digital-twin study (``training.lstm_twin``): window geometry, the threshold
rule, detection without and with RPU, and the detection metrics. Nothing here knows about torch: a predictor is any
callable mapping a batch of input windows (n, input_len, n_features) to predictions (n, pred_len) in the units of
the target column of those windows (the standardised motor-6 temperature in the study).

Window geometry (paper Eq. 2-3, step 1): the window whose *last point* is step t of a run takes the inputs
X(t-39 ... t-10) (``input_len`` = 30 steps) and predicts T6(t-9 ... t) (``pred_len`` = 10 steps); a run of n steps
gives n - 39 windows, t = 39 ... n-1, and no window crosses a run boundary because windows are cut per run.

RPU (section 4.3, Eq. 12) walks a run forward in time; the alarm at t is residual |T6_hat(t) - T6(t)| > epsilon_max
of the window at t. Two replacement rules (``RULES``):

- ``paper`` (the default): while the detector is alarming, the input window of the next step t is the paper's
  corrected window: measured values over t-39 ... t-15, and motor 6's temperature over t-14 ... t-10 replaced by the
  twin's earlier predictions of those steps (each the last point of its own window, as actually computed during this
  walk, so itself possibly made from a corrected window: that is the recursion). Every other position is measured,
  so the twin stays anchored to 25 measured steps of its own target. The paper's sentence ("once eps_t > eps_max ...
  the input window at the point t becomes ...") leaves open whether the alarm at t re-predicts t itself; we apply it
  from the step after the alarm, because the alarm at t is only known once t has been predicted, and re-predicting t
  from its own corrected window could only ever withdraw alarms, while the paper's motivation (and its Fig. 7-8) is
  fewer missed alarms through a fault whose rise has reached the input window.
- ``cumulative``: the alarm at t overwrites t-14 ... t-10 in a working copy of the inputs, and every later window
  sees every value replaced so far. After about 25 consecutive alarms the whole motor-6 history of a window is the
  twin's own output, so a run of alarms can sustain itself after the fault ends ("runaway"). Kept for comparison.

Steps s < 39 have no prediction of their own and keep their measured value under both rules.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

Predictor = Callable[[np.ndarray], np.ndarray]

#: Paper window geometry: 30 input steps t-39..t-10, 10 predicted steps t-9..t, RPU replaces t-14..t-10.
INPUT_LEN, PRED_LEN, RPU_FIRST_LAG, RPU_LAST_LAG = 30, 10, 14, 10
#: RPU replacement rules (module docstring): the paper's corrected window, and the cumulative working copy.
RULES = ("paper", "cumulative")


def first_last_point(input_len: int = INPUT_LEN, pred_len: int = PRED_LEN) -> int:
    """Smallest last-point index t of a window (39 with the paper's geometry)."""
    return input_len + pred_len - 1


def window_last_points(n_steps: int, input_len: int = INPUT_LEN, pred_len: int = PRED_LEN) -> np.ndarray:
    """Last-point indices t of every window of a run, in time order.

    Args:
        n_steps: steps in the run.
        input_len: input steps per window.
        pred_len: predicted steps per window.

    Returns:
        (n_windows,) int64, t = input_len + pred_len - 1 ... n_steps - 1 (empty for short runs).
    """
    return np.arange(first_last_point(input_len, pred_len), n_steps, dtype=np.int64)


def window_rows(last: np.ndarray, input_len: int = INPUT_LEN,
                pred_len: int = PRED_LEN) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of the inputs and of the targets of the windows whose last points are ``last``.

    Args:
        last: (n,) int, last-point indices t.
        input_len: input steps per window.
        pred_len: predicted steps per window.

    Returns:
        (input rows (n, input_len): t-39 ... t-10, target rows (n, pred_len): t-9 ... t) with the paper's geometry.
    """
    last = np.asarray(last, dtype=np.int64)
    span = input_len + pred_len
    inputs = last[:, None] - (span - 1) + np.arange(input_len)
    targets = last[:, None] - (pred_len - 1) + np.arange(pred_len)
    return inputs, targets


def make_windows(x: np.ndarray, target: np.ndarray, input_len: int = INPUT_LEN,
                 pred_len: int = PRED_LEN) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut one run into windows (step 1).

    Args:
        x: (n_steps, n_features) inputs of one run.
        target: (n_steps,) the predicted signal of the same run.
        input_len: input steps per window.
        pred_len: predicted steps per window.

    Returns:
        (inputs (n_windows, input_len, n_features), targets (n_windows, pred_len), last points (n_windows,)).
    """
    last = window_last_points(x.shape[0], input_len, pred_len)
    rows_in, rows_out = window_rows(last, input_len, pred_len)
    return x[rows_in], target[rows_out], last


# ---------------------------------------------------------------------------------------------------- threshold


def threshold_from_residuals(residuals: np.ndarray, rule: str = "max_ceil", margin: float = 0.0) -> dict:
    """Detection threshold epsilon_max from validation residuals (paper Eq. 11 and section 5).

    Rules: ``max`` the largest residual (Eq. 11); ``max_ceil`` that maximum rounded up to the next whole degree (the
    paper's "for safety margin" step, which gave 3 degC); ``quantile:q`` the q-quantile (0 < q <= 1). ``margin`` (same
    unit, degC) is added after the rule.

    Args:
        residuals: (n,) absolute residuals |T6_hat(t) - T6(t)|, degC.
        rule: ``max`` | ``max_ceil`` | ``quantile:q``.
        margin: added to the rule's value, degC.

    Returns:
        ``{"rule", "margin", "raw_max", "rule_value", "used", "n_residuals"}``; ``used`` = rule_value + margin.
    """
    rule_kind, q = parse_threshold_rule(rule)
    residuals = np.abs(np.asarray(residuals, dtype=np.float64))
    if residuals.size == 0:
        raise ValueError("no validation residuals to set the threshold from")
    raw_max = float(residuals.max())
    if rule_kind == "max":
        value = raw_max
    elif rule_kind == "max_ceil":
        value = float(math.ceil(raw_max))
    else:
        value = float(np.quantile(residuals, q))
    return {"rule": rule, "margin": float(margin), "raw_max": raw_max, "rule_value": value,
            "used": value + float(margin), "n_residuals": int(residuals.size)}


def parse_threshold_rule(rule: str) -> tuple[str, float]:
    """Check a threshold rule string; returns (kind, quantile) with quantile NaN unless kind is ``quantile``."""
    if rule in ("max", "max_ceil"):
        return rule, math.nan
    if rule.startswith("quantile:"):
        try:
            q = float(rule.split(":", 1)[1])
        except ValueError:
            q = math.nan
        if 0.0 < q <= 1.0:
            return "quantile", q
    raise ValueError(f"threshold_rule={rule!r} must be max, max_ceil or quantile:q with 0 < q <= 1")


# ------------------------------------------------------------------------------------------------------- RPU


def rpu_replace(x: np.ndarray, predicted_last: np.ndarray, t: int, column: int, first_lag: int = RPU_FIRST_LAG,
                last_lag: int = RPU_LAST_LAG, inplace: bool = False) -> np.ndarray:
    """The ``cumulative`` rule's input replacement after an alarm at step t (paper section 4.3).

    Sets ``x[s, column] = predicted_last[s]`` for s = t-first_lag ... t-last_lag (t-14 ... t-10), for those s that
    exist (s >= 0) and have a prediction (finite ``predicted_last[s]``); every other entry is left alone.

    Args:
        x: (n_steps, n_features) the working inputs of one run (the standardised features in the study).
        predicted_last: (n_steps,) prediction of every step as the last point of its own window, in the units of
            ``x[:, column]``; NaN where none was made (s < 39 or not yet reached).
        t: step whose residual exceeded the threshold.
        column: column of the target (motor-6 temperature) in ``x``.
        first_lag: earliest replaced step, as a lag behind t.
        last_lag: latest replaced step, as a lag behind t.
        inplace: modify ``x`` itself instead of a copy.

    Returns:
        The modified array (``x`` itself when ``inplace``).
    """
    out = x if inplace else x.copy()
    rows = np.arange(max(0, t - first_lag), max(0, t - last_lag + 1))
    rows = rows[np.isfinite(predicted_last[rows])]
    out[rows, column] = predicted_last[rows]
    return out


def predict_last_points(x: np.ndarray, last: np.ndarray, predict: Predictor, input_len: int = INPUT_LEN,
                        pred_len: int = PRED_LEN, batch: int = 2048) -> np.ndarray:
    """All-horizon predictions of the windows ending at ``last`` (no RPU, batched).

    Args:
        x: (n_steps, n_features) inputs of one run.
        last: (n,) last-point indices.
        predict: the predictor.
        input_len: input steps per window.
        pred_len: predicted steps per window.
        batch: windows per predictor call.

    Returns:
        (n, pred_len) float64 predictions of steps t-9 ... t.
    """
    out = np.empty((last.size, pred_len))
    rows_in, _ = window_rows(last, input_len, pred_len)
    for start in range(0, last.size, batch):
        out[start:start + batch] = predict(x[rows_in[start:start + batch]])
    return out


def detect_run(x: np.ndarray, truth: np.ndarray, column: int, threshold: float, predict: Predictor,
               to_target_unit: Callable[[np.ndarray], np.ndarray], *, rpu: bool, rule: str = "paper",
               input_len: int = INPUT_LEN, pred_len: int = PRED_LEN, first_lag: int = RPU_FIRST_LAG,
               last_lag: int = RPU_LAST_LAG, plain: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Predict and flag every window of one run, without or with RPU.

    Without RPU all windows are predicted in batches from the measured inputs. With RPU the run is walked in time
    order under ``rule`` (module docstring); windows whose inputs are unchanged take the batched plain predictions,
    the others are predicted in small batches (see :func:`_paper_walk`, :func:`_cumulative_walk`). Both walks equal
    predicting every window one by one from the inputs their rule defines (tested).

    Args:
        x: (n_steps, n_features) inputs of the run (standardised), never modified.
        truth: (n_steps,) measured target, in the unit of the threshold (degC).
        column: column of the target in ``x``.
        threshold: epsilon_max, degC; an alarm is residual > threshold (Eq. 12).
        predict: the predictor (windows -> (n, pred_len) in the units of ``x[:, column]``).
        to_target_unit: converts predictions to the unit of ``truth`` (de-standardisation).
        rpu: apply Recursive Prediction Update.
        rule: ``paper`` | ``cumulative`` (``RULES``), used when ``rpu``.
        input_len: input steps per window.
        pred_len: predicted steps per window.
        first_lag: earliest replaced step behind t (14).
        last_lag: latest replaced step behind t (10).
        plain: optional (n_windows,) precomputed plain last-point predictions (standardised), to avoid recomputing.

    Returns:
        (predicted last points (n_steps,) in the unit of ``truth``, NaN for t < 39; alarms (n_steps,) bool).
    """
    if rule not in RULES:
        raise ValueError(f"rpu rule {rule!r} must be one of {', '.join(RULES)}")
    n = x.shape[0]
    last = window_last_points(n, input_len, pred_len)
    if last.size == 0:
        return np.full(n, np.nan), np.zeros(n, dtype=bool)
    if plain is None:
        plain = predict_last_points(x, last, predict, input_len, pred_len)[:, -1]
    if not rpu:
        pred_std = np.full(n, np.nan)
        pred_std[last] = plain
        pred = to_target_unit(pred_std)
        alarm = np.zeros(n, dtype=bool)
        alarm[last] = np.abs(pred[last] - truth[last]) > threshold
        return pred, alarm
    walk = _paper_walk if rule == "paper" else _cumulative_walk
    pred_std, alarm = walk(x, truth, column, threshold, predict, to_target_unit, plain, int(last[0]),
                           input_len, pred_len, first_lag, last_lag)
    return to_target_unit(pred_std), alarm


def corrected_windows(x: np.ndarray, pred_std: np.ndarray, ts: np.ndarray, column: int, input_len: int = INPUT_LEN,
                      pred_len: int = PRED_LEN, first_lag: int = RPU_FIRST_LAG,
                      last_lag: int = RPU_LAST_LAG) -> np.ndarray:
    """The paper's corrected input windows of the steps ``ts`` (section 4.3).

    Window t holds the measured ``x`` over t-39 ... t-10, except column ``column`` over t-first_lag ... t-last_lag
    (t-14 ... t-10), which holds ``pred_std`` there (where finite; steps without a prediction stay measured).

    Args:
        x: (n_steps, n_features) measured inputs of one run, never modified.
        pred_std: (n_steps,) earlier last-point predictions, units of ``x[:, column]``; NaN where none.
        ts: (k,) last-point indices of the windows.
        column: column of the target in ``x``.
        input_len: input steps per window.
        pred_len: predicted steps per window.
        first_lag: earliest replaced step behind t.
        last_lag: latest replaced step behind t.

    Returns:
        (k, input_len, n_features) float64 windows.
    """
    rows_in, _ = window_rows(ts, input_len, pred_len)
    windows = x[rows_in].astype(np.float64)
    start = input_len + pred_len - 1 - first_lag  # position of t-first_lag inside the window (25)
    stop = input_len + pred_len - last_lag  # one past the position of t-last_lag (30)
    rows = rows_in[:, start:stop]
    values = pred_std[rows]
    known = np.isfinite(values)
    windows[:, start:stop, column] = np.where(known, values, windows[:, start:stop, column])
    return windows


def _plain_decisions(plain: np.ndarray, truth: np.ndarray, first: int, threshold: float,
                     to_target_unit: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The plain predictions on the run's step grid (NaN before ``first``) and their alarms, in one vectorised pass."""
    n = truth.shape[0]
    plain_full = np.full(n, np.nan)
    plain_full[first:] = plain
    plain_alarm = np.zeros(n, dtype=bool)
    plain_alarm[first:] = np.abs(to_target_unit(plain_full[first:]) - truth[first:]) > threshold
    return plain_full, plain_alarm


def _paper_walk(x: np.ndarray, truth: np.ndarray, column: int, threshold: float, predict: Predictor,
                to_target_unit: Callable[[np.ndarray], np.ndarray], plain: np.ndarray, first: int, input_len: int,
                pred_len: int, first_lag: int, last_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """The time-ordered walk of the ``paper`` rule over one run (arguments of :func:`detect_run`).

    The window of step t is corrected when step t-1 raised an alarm. Its replaced values are predictions of steps
    t-14 ... t-10, all made at least ``last_lag`` steps earlier, so the corrected windows of a block of ``last_lag``
    consecutive steps are known before the block is walked: they are predicted in one batch (only for blocks that
    can need them), and the walk then picks, step by step, the plain or the corrected prediction.

    Returns:
        (predicted last points (n_steps,) in the units of ``x[:, column]`` (standardised), NaN for t < first;
        alarms (n_steps,) bool).
    """
    n = x.shape[0]
    pred_std = np.full(n, np.nan)
    alarm = np.zeros(n, dtype=bool)
    plain_full, plain_alarm = _plain_decisions(plain, truth, first, threshold, to_target_unit)
    block = max(1, last_lag)
    for b0 in range(first, n, block):
        ts = np.arange(b0, min(n, b0 + block))
        if not (alarm[b0 - 1] or plain_alarm[ts[:-1]].any()):  # no window of the block follows an alarm
            pred_std[ts], alarm[ts] = plain_full[ts], plain_alarm[ts]
            continue
        windows = corrected_windows(x, pred_std, ts, column, input_len, pred_len, first_lag, last_lag)
        corrected = np.asarray(predict(windows), dtype=np.float64)[:, -1]
        corrected_alarm = np.abs(to_target_unit(corrected) - truth[ts]) > threshold
        for i, t in enumerate(ts):
            after_alarm = alarm[t - 1]
            pred_std[t] = corrected[i] if after_alarm else plain_full[t]
            alarm[t] = corrected_alarm[i] if after_alarm else plain_alarm[t]
    return pred_std, alarm


def _cumulative_walk(x: np.ndarray, truth: np.ndarray, column: int, threshold: float, predict: Predictor,
                     to_target_unit: Callable[[np.ndarray], np.ndarray], plain: np.ndarray, first: int,
                     input_len: int, pred_len: int, first_lag: int, last_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """The time-ordered walk of the ``cumulative`` rule over one run (arguments of :func:`detect_run`).

    Predictions and their alarm decisions come in batches: the plain ones for the whole run, the re-predictions of
    the windows an alarm has made dirty for as far as they can be known (see :func:`detect_run`).

    Returns:
        (predicted last points (n_steps,) in the units of ``x[:, column]`` (standardised), NaN for t < first;
        alarms (n_steps,) bool).
    """
    n = x.shape[0]
    pred_std = np.full(n, np.nan)
    alarm = np.zeros(n, dtype=bool)
    plain_full, plain_alarm = _plain_decisions(plain, truth, first, threshold, to_target_unit)
    work = x.astype(np.float64, copy=True)
    dirty_until = -1  # windows up to this last point contain replaced inputs
    cache: dict[int, tuple[float, bool]] = {}  # re-predictions (and their alarms) valid for the current working copy
    for t in range(first, n):
        if t <= dirty_until:
            if t not in cache:
                end = t if alarm[t - 1] else min(dirty_until, n - 1)  # an alarm near the end dirties past it
                ts = np.arange(t, end + 1)
                values = predict_last_points(work, ts, predict, input_len, pred_len)[:, -1]
                flags = np.abs(to_target_unit(values) - truth[ts]) > threshold
                cache = dict(zip(ts.tolist(), zip(values.tolist(), flags.tolist(), strict=True), strict=True))
            pred_std[t], alarm[t] = cache[t]
        else:
            pred_std[t], alarm[t] = plain_full[t], plain_alarm[t]
        if alarm[t]:
            rpu_replace(work, pred_std, t, column, first_lag, last_lag, inplace=True)
            dirty_until = t - last_lag + input_len + pred_len - 1
            cache = {}
    return pred_std, alarm
