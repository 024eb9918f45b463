"""The classifier two-sample test (C2ST) of the fidelity report (:mod:`.fidelity`).

Can a classifier tell simulated from real windows of the ArmPi's 18 bus channels?
Non-overlapping windows of :data:`WINDOW_S` are summed up by :data:`FEATURES` per channel; scikit-learn's
``HistGradientBoostingClassifier`` is scored by ROC AUC under a run-grouped, stratified K-fold (0.5:
indistinguishable). :func:`feature_aucs` gives each feature's AUC alone, fitting nothing.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from dtsim.errors import UsageError
from generators.armpi_fpv.kinematics import SERVO_IDS

FAMILIES = ("position", "voltage", "temperature")
CHANNELS = tuple(f"{f}_{k}" for f in FAMILIES for k in SERVO_IDS)
#: The grid every series is read on, s.
DT_S = 0.1
WINDOW_S = 60.0
#: The window features of the C2ST, per channel.
FEATURES = ("mean", "sd", "range", "change", "abs_change_1s", "acf_changes_0.1s")


def steps(seconds: float) -> int:
    """Samples of ``seconds`` on the 0.1 s grid."""
    return int(round(seconds / DT_S))


def acf1(d: list[np.ndarray]) -> np.ndarray:
    """(c,) lag-1 autocorrelation of the pooled consecutive pairs of every run's series in ``d`` (0 where flat).

    NaN where no series has two values.
    """
    if not any(x.shape[0] > 1 for x in d):
        return np.full(d[0].shape[1], np.nan)
    a = np.concatenate([x[:-1] for x in d if x.shape[0] > 1])
    b = np.concatenate([x[1:] for x in d if x.shape[0] > 1])
    a, b = a - a.mean(axis=0), b - b.mean(axis=0)
    den = np.sqrt((a ** 2).sum(axis=0) * (b ** 2).sum(axis=0))
    return np.divide((a * b).sum(axis=0), den, out=np.zeros(a.shape[1]), where=den > 0)


def window_features(runs: list[np.ndarray], window_s: float = WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping windows of every run -> ((windows, c, len(FEATURES)) features, (windows,) run position)."""
    n = steps(window_s)
    lag = min(steps(1.0), n - 1)
    feats, group = [], []
    for g, x in enumerate(runs):
        for start in range(0, x.shape[0] - n + 1, n):
            w = x[start:start + n]
            d = np.diff(w, axis=0)
            feats.append(np.stack([w.mean(axis=0), w.std(axis=0), np.ptp(w, axis=0), w[-1] - w[0],
                                   np.abs(w[lag:] - w[:-lag]).mean(axis=0), acf1([d])], axis=1))
            group.append(g)
    if not feats:
        return np.zeros((0, runs[0].shape[1] if runs else len(CHANNELS), len(FEATURES))), np.zeros(0, dtype=int)
    return np.array(feats), np.array(group, dtype=int)


def c2st(sim: list[np.ndarray], real: list[np.ndarray], columns: list[int], seed: int = 0, folds: int = 5,
         window_s: float = WINDOW_S) -> dict:
    """The classifier two-sample test on the channels ``columns``: ROC AUC by run-grouped, stratified K-fold.

    Returns:
        ``auc_mean``, ``auc_sd`` (over the folds), ``auc_folds``, ``auc_pooled`` (all out-of-fold scores),
        ``windows_sim``, ``windows_real``, ``groups_sim``, ``groups_real``, ``folds``.
    """
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.metrics import roc_auc_score
    from sklearn.model_selection import StratifiedGroupKFold

    fs, gs = window_features(sim, window_s)
    fr, gr = window_features(real, window_s)
    if min(len(set(gs)), len(set(gr))) < folds:
        raise UsageError(f"the C2ST needs {folds} runs with a {window_s:g} s window on each side; found "
                         f"{len(set(gs))} simulated and {len(set(gr))} real")
    x = np.concatenate([fs[:, columns], fr[:, columns]]).reshape(len(fs) + len(fr), -1)
    y = np.r_[np.zeros(len(fs), int), np.ones(len(fr), int)]
    groups = np.r_[gs, gr + gs.max() + 1]
    score = np.zeros(len(y))
    aucs = []
    with threadpool_limits(1):
        for train, test in StratifiedGroupKFold(folds, shuffle=True, random_state=seed).split(x, y, groups):
            model = HistGradientBoostingClassifier(early_stopping=False, random_state=seed).fit(x[train], y[train])
            score[test] = model.predict_proba(x[test])[:, 1]
            if len(set(y[test])) == 2:
                aucs.append(roc_auc_score(y[test], score[test]))
    return {"auc_mean": round(float(np.mean(aucs)), 3), "auc_sd": round(float(np.std(aucs)), 3),
            "auc_folds": [round(float(a), 3) for a in aucs], "auc_pooled": round(float(roc_auc_score(y, score)), 3),
            "windows_sim": int(len(fs)), "windows_real": int(len(fr)), "groups_sim": len(set(gs)),
            "groups_real": len(set(gr)), "folds": folds}


def feature_aucs(sim: list[np.ndarray], real: list[np.ndarray], window_s: float = WINDOW_S) -> dict:
    """``"<channel> <feature>"`` -> the ROC AUC of that window feature alone as the score (> 0.5: larger if real).

    Nothing is fitted: a diagnostic of what tells the windows apart, beside the cross-validated C2ST.
    """
    from sklearn.metrics import roc_auc_score

    fs, fr = window_features(sim, window_s)[0], window_features(real, window_s)[0]
    y = np.r_[np.zeros(len(fs)), np.ones(len(fr))]
    both = np.concatenate([fs, fr])
    return {f"{ch} {feat}": round(float(roc_auc_score(y, both[:, j, i])), 3)
            for j, ch in enumerate(CHANNELS) for i, feat in enumerate(FEATURES)}
