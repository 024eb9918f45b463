"""Scores and the summary table of the TX60 classifier (``training.gru_classifier``).

Per-class and averaged scikit-learn scores, accuracies grouped by the faulty joint or by the onset instant, and
``summary.md`` (ours, mean ± std over the seeds, beside the paper's Table 2 and section 5.4).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from sklearn.metrics import accuracy_score, classification_report, confusion_matrix, precision_recall_fscore_support


def _grouped_accuracy(matrix: np.ndarray, classes: list[dict], field: str) -> dict[str, float]:
    """Accuracy when only one field of the fault counts, overall and per group.

    ``field="joint"``: right when the locked joint (or nominal) is right, whatever the onset instant;
    ``field="onset_time"``: right when the onset instant (or nominal) is right, whatever the joint.

    Returns:
        ``{"all": accuracy over every window, "<group>": recall of that group's windows, ...}``.
    """
    group = [str(c["fault"].get(field, "nominal")) for c in classes]
    names = sorted(set(group))
    index = np.array([names.index(g) for g in group])
    collapsed = np.zeros((len(names), len(names)))
    np.add.at(collapsed, (index[:, None].repeat(len(group), 1), index[None, :].repeat(len(group), 0)), matrix)
    rows = collapsed.sum(axis=1)
    out = {"all": float(np.trace(collapsed) / max(1.0, collapsed.sum()))}
    out.update({n: float(collapsed[i, i] / rows[i]) if rows[i] else float("nan") for i, n in enumerate(names)})
    return out


def _location_accuracy(matrix: np.ndarray, classes: list[dict]) -> float:
    """Accuracy when only the faulty joint counts (nominal, or which joint locked), whatever the onset instant."""
    return _grouped_accuracy(matrix, classes, "joint")["all"]


def score_predictions(truth: np.ndarray, predicted: np.ndarray, names: list[str]) -> dict:
    """Scikit-learn scores of (n,) true and predicted class indices; ``names`` in index order (every class a row).

    Returns:
        ``{"metrics": accuracy and macro / weighted precision, recall, F1, "per_class": {name: {...}},
        "confusion_matrix": (n_classes, n_classes) ndarray}``.
    """
    labels = list(range(len(names)))
    metrics: dict = {"accuracy": float(accuracy_score(truth, predicted))}
    for average in ("macro", "weighted"):
        p, r, f, _ = precision_recall_fscore_support(truth, predicted, labels=labels, average=average,
                                                     zero_division=0)
        metrics.update({f"{average}_precision": float(p), f"{average}_recall": float(r), f"{average}_f1": float(f)})
    report = classification_report(truth, predicted, labels=labels, target_names=names, output_dict=True,
                                   zero_division=0)
    return {"metrics": metrics, "per_class": {k: v for k, v in report.items() if k in names},
            "confusion_matrix": confusion_matrix(truth, predicted, labels=labels)}


def _breakdown(found: list[tuple[str, dict]]) -> str:
    """Per-joint and per-onset recall tables (windows of that group classified into the right group)."""
    text = ""
    for field, title in (("per_joint_accuracy", "locked joint"), ("per_onset_accuracy", "onset instant, s")):
        groups = sorted({g for _, m in found for g in m.get(field, {}) if g != "all"})
        if not groups:
            continue
        text += (f"\nRecall per {title} (the window's group predicted right, whatever the other field):\n\n"
                 f"| model | split | {' | '.join(groups)} |\n|---|---|{'---|' * len(groups)}\n")
        for model, m in found:
            cells = [format(m.get(field, {}).get(g, float("nan")), ".3f") for g in groups]
            text += f"| {model} | {m['split']} | {' | '.join(cells)} |\n"
    return text


def _cell(m: dict, metric: str) -> str:
    """``mean ± std`` of one metric over a piece's seeds (the mean alone for one seed)."""
    std = m.get("metrics_std", {}).get(metric)
    return f"{m['metrics'][metric]:.4f}" + ("" if std is None else f" ± {std:.4f}")


def write_summary(out: Path) -> Path:
    """Collect every ``*/metrics.json`` under ``out`` into ``summary.md`` (ours beside the paper's) and return it."""
    rows, found = [], []
    for path in sorted(out.glob("*/metrics.json")):
        m = json.loads(path.read_text())
        paper = m["paper"]
        model = m["model"].upper() + (" (all inputs)" if m["config"].get("inputs") == "all" else "")
        found.append((model, m))
        seeds = m["seeds"]
        epochs = "/".join(str(s["epochs_run"]) for s in seeds) + " (" + "/".join(str(s["best_epoch"]) for s in seeds)
        rows.append(
            f"| {model} | {m['split']} | {','.join(str(s['seed']) for s in seeds)} | {_cell(m, 'accuracy')} "
            f"| {_cell(m, 'macro_f1')} | {_cell(m, 'weighted_f1')} | {paper['accuracy']:.4f} | "
            f"{'–' if paper['macro_f1'] is None else format(paper['macro_f1'], '.4f')} "
            f"| {m.get('fault_location_accuracy', float('nan')):.4f} "
            f"| {m['windows']['train']}/{m['windows']['valid']}/{m['windows']['test']} | {epochs}) "
            f"| {m['train_seconds'] / 60:.1f} |"
        )
    text = (
        "# TX60 fault classifier: ours beside the paper's\n\n"
        "The paper (Hnaïen et al., Table 2 and section 5.4) split windows with a stratified 80/20 split, i.e. like our "
        "`window` protocol; `run` keeps every window of a run on one side. Each piece trains one model per seed "
        "(initialisation and shuffling; the split is the same for every seed): ours is the mean ± the sample standard "
        "deviation over the seeds, the breakdowns below are means over the seeds.\n\n"
        "| model | split | seeds | accuracy | macro-F1 | weighted-F1 | paper accuracy | paper macro-F1 "
        "| faulty-joint accuracy | windows train/valid/test | epochs per seed (best) | training min (all seeds) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
        "Faulty-joint accuracy counts a window as right when the locked joint (or nominal) is right, whatever the "
        "onset instant (mean over the seeds).\n" + _breakdown(found)
    )
    (out / "summary.md").write_text(text)
    return out / "summary.md"
