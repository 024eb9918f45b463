"""Report of the point machine study: ``report.md`` (the tables, ours beside the paper's) and ``metrics.json``.

Both are written under the results folder from the experiments' JSON files; ``metrics.json`` holds every number of
every experiment.

Missing experiments are listed as such; the report never fills a gap with the paper's numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from training.plots import confusion_matrix_png
from training.point_machine import paper
from training.point_machine.figures import f1_volume_png

LABELS = {"logreg": "LogReg", "svm": "SVM", "rf": "RF", "cnn": "1D-CNN", "lstm": "LSTM", "cnn_lstm": "CNN-LSTM",
          "ridge": "Ridge", "svr": "SVR"}
CLASSIFIERS = ("logreg", "svm", "rf", "cnn", "lstm", "cnn_lstm")
REGRESSORS = ("ridge", "svr", "rf", "cnn", "lstm", "cnn_lstm")
DEEP = ("cnn", "lstm", "cnn_lstm")


def _load(out: Path, name: str) -> dict[str, Any] | None:
    path = out / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _stats(entry: dict, key: str) -> tuple[float, float, int]:
    values = [s[key] for s in entry["seeds"]]
    return float(np.mean(values)), float(np.std(values)), len(values)


def fmt(entry: dict, key: str, digits: int = 3) -> str:
    """``mean ± std`` over seeds (just the value for a single run)."""
    mean, std, n = _stats(entry, key)
    return f"{mean:.{digits}f}" if n == 1 else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table5(cls: dict) -> str:
    """Table 5: accuracy, macro-F1, per-class F1; each cell ours (paper)."""
    keys = ["accuracy", "macro_f1"] + [f"f1_C{i}" for i in range(1, 6)]
    names = {"accuracy": "Accuracy", "macro_f1": "Macro F1", **{f"f1_C{i}": f"F1 (C{i})" for i in range(1, 6)}}
    rows = [[names[k]] + [f"{fmt(cls['models'][m], k)} ({paper.TABLE5[k][m]:.3f})" for m in CLASSIFIERS]
            for k in keys]
    return _table(["metric, ours (paper)"] + [LABELS[m] for m in CLASSIFIERS], rows)


def table6(deg: dict) -> str:
    """Table 6: MAE, RMSE, R^2 at H = 50; each cell ours (paper)."""
    rows = [[k.upper() if k != "r2" else "R²"] + [f"{fmt(deg['models'][m], k)} ({paper.TABLE6[k][m]:.3f})"
                                                  for m in REGRESSORS] for k in ("mae", "rmse", "r2")]
    return _table(["metric, ours (paper)"] + [LABELS[m] for m in REGRESSORS], rows)


def _seconds(value: float) -> str:
    return f"{value:.1f} s" if value < 120 else f"{value / 60:.1f} min"


def table7(eff: dict) -> str:
    """Table 7: training time, inference ms per record (batch 1, one CPU thread), size; ours / paper."""
    rows = []
    for m in CLASSIFIERS:
        e = eff["models"][m]
        train = _seconds(e["train_seconds"]["mean"])
        if "search_seconds" in e:
            train += f" (+ grid {_seconds(e['search_seconds'])})"
        elif e["train_seconds"]["n"] > 1:
            train += f" ± {_seconds(e['train_seconds']['std'])}; {e['epochs_run']['mean']:.0f} epochs"
        rows.append([LABELS[m], train, paper.TABLE7["training"][m], f"{e['inference']['median_ms']:.3f}",
                     f"{e['inference']['batched_ms']:.3f}", f"{paper.TABLE7['inference_ms'][m]}",
                     f"{e['size_mb']:.3f}", paper.TABLE7["size_mb"][m]])
    return _table(["model", "training (ours, CPU)", "training (paper, GPU)", "inference ms/record, batch 1 (ours)",
                   "ms/record at batch 256 (ours)", "inference ms (paper)", "size MB (ours)", "size MB (paper)"],
                  rows)


def table8(red: dict) -> tuple[str, dict]:
    """Table 8: macro-F1 at each training fraction and the drop from 100 % to the smallest; ours (paper)."""
    fractions = sorted((float(f) for f in red["fractions"]), reverse=True)
    rows, curves = [], {}
    for f in fractions:
        models = red["fractions"][str(f) if str(f) in red["fractions"] else repr(f)]["models"]
        rows.append([f"{f:.0%}"] + [f"{fmt(models[m], 'macro_f1')} ({paper.TABLE8.get(f, {}).get(m, float('nan')):.3f})"
                                    for m in CLASSIFIERS])
        for m in CLASSIFIERS:
            mean, std, _ = _stats(models[m], "macro_f1")
            curves.setdefault(m, ([], []))
            curves[m][0].append(mean)
            curves[m][1].append(std)
    lo = fractions[-1]
    drop = [f"Drop 100 → {lo:.0%}"]
    for m in CLASSIFIERS:
        ours = (curves[m][0][-1] - curves[m][0][0]) / curves[m][0][0] * 100 if curves[m][0][0] > 0 else float("nan")
        theirs = (paper.TABLE8[lo][m] - paper.TABLE8[1.0][m]) / paper.TABLE8[1.0][m] * 100 if lo in paper.TABLE8 \
            else float("nan")
        drop.append(f"{ours:+.1f} % ({theirs:+.1f} %)")
    rows.append(drop)
    return _table(["training data, ours (paper)"] + [LABELS[m] for m in CLASSIFIERS], rows), \
        {"fractions": fractions, "curves": curves}


def table10(cls: dict, cross: dict) -> str:
    """Table 10: macro-F1 on Generator A's test set and on Generator B, and the relative drop; ours (paper)."""
    same = [f"{fmt(cls['models'][m], 'macro_f1')} ({paper.TABLE10['same'][m]:.3f})" for m in CLASSIFIERS]
    other = [f"{fmt(cross['models'][m], 'macro_f1')} ({paper.TABLE10['cross'][m]:.3f})" for m in CLASSIFIERS]
    drop = []
    for m in CLASSIFIERS:
        pairs = [(c["macro_f1"] - s["macro_f1"]) / s["macro_f1"] * 100 if s["macro_f1"] > 0 else float("nan")
                 for s, c in zip(cls["models"][m]["seeds"], cross["models"][m]["seeds"], strict=True)]
        text = f"{np.mean(pairs):+.1f} %" + (f" ± {np.std(pairs):.1f}" if len(pairs) > 1 else "")
        drop.append(f"{text} ({paper.TABLE10['drop_pct'][m]:+.1f} %)")
    return _table(["metric, ours (paper)"] + [LABELS[m] for m in CLASSIFIERS],
                  [["F1 (same-gen)"] + same, ["F1 (cross-gen)"] + other, ["Drop"] + drop])


#: Row labels of the artefacts an ablation set names (its ``switched_off``), in the order of the rows.
ARTEFACT_NAMES = {"emi": "EMI", "sags": "Voltage sags", "vibration": "Vibration", "temperature": "Temperature",
                  "supply": "Supply fluctuation", "sensor": "Sensor noise and quantisation"}


def _variant_label(variant: str, body: dict) -> tuple[str, str]:
    """Row label of an ablation set and the key of the paper's Table 11 row beside it, from what it switched off."""
    off = body.get("switched_off") or [variant]
    if len(off) == 1:
        return ARTEFACT_NAMES.get(off[0], off[0]), off[0]
    label = " + ".join(ARTEFACT_NAMES.get(a, a) for a in off)
    return ("All artefacts (all six)" if set(off) == set(ARTEFACT_NAMES) else label), "all"


def _row_order(item: tuple[str, dict]) -> tuple[int, int]:
    """Single artefacts first in ``ARTEFACT_NAMES`` order, then the combinations by how many they switch off."""
    variant, body = item
    off = body.get("switched_off") or [variant]
    return len(off), list(ARTEFACT_NAMES).index(off[0]) if off[0] in ARTEFACT_NAMES else len(ARTEFACT_NAMES)


def table11(abl: dict) -> str:
    """Table 11: Delta macro-F1 per removed artefact for all six models; deep models with the paper's values."""
    rows = [["None (baseline)"] + [fmt(abl["baseline"][m], "macro_f1") +
                                   (f" ({paper.TABLE5['macro_f1'][m]:.3f})" if m in DEEP else "")
                                   for m in CLASSIFIERS]]
    for variant, body in sorted(abl["variants"].items(), key=_row_order):
        label, paper_row = _variant_label(variant, body)
        cells = []
        for m in CLASSIFIERS:
            d = body["models"][m]["delta_macro_f1"]
            text = f"{d['mean']:+.3f}" + (f" ± {d['std']:.3f}" if d["n"] > 1 else "")
            ref = paper.TABLE11.get(paper_row, {}).get(m) if m in DEEP else None
            cells.append(text + (f" ({ref:+.3f})" if ref is not None else ""))
        rows.append([label] + cells)
    if "all" in abl["variants"]:
        clean = abl["variants"]["all"]["models"]
        rows.append(["F1 without artefacts"] + [
            fmt(clean[m], "macro_f1") + (f" ({paper.RF_CLEAN_F1:.3f})" if m == "rf" else "") for m in CLASSIFIERS])
    return _table(["artefact removed, ΔF1 ours (paper)"] + [LABELS[m] for m in CLASSIFIERS], rows)


PARTS = ("classification", "reduced", "cross", "ablation", "efficiency", "degradation", "wall_times")


def write_report(cfg: Any) -> Path:
    """Write ``report.md``, ``metrics.json`` and the Fig. 4 / Fig. 6 figures from whatever experiments exist."""
    out = Path(cfg.out)
    parts = {n: _load(out, n) for n in PARTS}
    run_cfg = (parts["classification"] or parts["degradation"] or {}).get("config", {})
    text = _preamble(run_cfg, parts["wall_times"])
    text += _classification_section(parts["classification"], out)
    text += _degradation_section(parts["degradation"], run_cfg)
    text += _efficiency_section(parts["efficiency"])
    text += _reduced_section(parts["reduced"], out)
    text += _cross_section(parts["classification"], parts["cross"])
    text += _ablation_section(parts["ablation"])
    (out / "report.md").write_text("\n".join(text))
    merged = {k: v for k, v in parts.items() if v is not None}
    (out / "metrics.json").write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n")
    return out / "report.md"


def _preamble(run_cfg: dict, walls: dict | None) -> list[str]:
    text = ["# Point machine study: ours beside the paper's\n",
            "Paper: *Predictive maintenance of railway point machines using digital twin and deep learning*. Each "
            "cell: ours (paper). Deep models: mean ± std over the seeds listed; classical models: one run. Protocol "
            "and every choice: `docs/point_machine_study.md`.\n"]
    if run_cfg:
        text.append(f"Profile **{run_cfg.get('profile')}**: classification up to {run_cfg.get('max_epochs')} "
                    f"epochs (patience {run_cfg.get('patience')}), degradation up to {run_cfg.get('deg_max_epochs')} "
                    f"(patience {run_cfg.get('deg_patience')}), seeds {run_cfg.get('seeds')}, "
                    f"{run_cfg.get('threads')} torch thread(s); paper: 150 epochs, patience 15, 3 seeds, GPU.\n")
    if walls:
        text.append("Wall time per experiment: " + ", ".join(f"{k} {_seconds(v)}" for k, v in walls.items()) + ".\n")
    return text


def _classification_section(cls: dict | None, out: Path) -> list[str]:
    if not cls:
        return ["## Table 5\n\nnot run.\n"]
    text = ["## Table 5: classification (test set, Generator A)\n", table5(cls),
            f"\nRecords train/valid/test: {cls['n_records']['train']}/{cls['n_records']['valid']}/"
            f"{cls['n_records']['test']} (chronological); training part after SMOTE: "
            f"{cls['n_records']['train_after_smote_features']} feature vectors, "
            f"{cls['n_records']['train_after_smote_curves']} curves.\n",
            "\n### Fig. 4: confusion matrices of the deep models (summed over seeds, row-normalised)\n"]
    for m in DEEP:
        matrix = np.sum([s["confusion_matrix"] for s in cls["models"][m]["seeds"]], axis=0)
        png = out / f"fig4_confusion_{m}.png"
        confusion_matrix_png(matrix, cls["class_names"], png,
                             f"{LABELS[m]}: macro-F1 {fmt(cls['models'][m], 'macro_f1')}")
        text.append(f"![{LABELS[m]} confusion matrix]({png.name})\n")
    return text


def _degradation_section(deg: dict | None, run_cfg: dict) -> list[str]:
    text = [f"\n## Table 6: degradation forecast (test sequences, H = {run_cfg.get('horizon')} cycles)\n"]
    if not deg:
        return [*text, "not run.\n"]
    fc = deg["forecast"]
    return [*text, table6(deg),
            f"\nWindows train/valid/test: {deg['n_windows']['train']}/{deg['n_windows']['valid']}/"
            f"{deg['n_windows']['test']} (non-overlapping, {run_cfg.get('window')} cycles; sequences "
            f"{deg['n_sequences']['train']}/{deg['n_sequences']['valid']}/{deg['n_sequences']['test']}).\n",
            "\n### Fig. 5: forecast against actual on a held-out sequence\n",
            f"![degradation forecast]({Path(fc['figure']).name})\n\n"
            f"Model: {LABELS[fc['model']]} (best validation R²), seed-mean forecast; band: ± "
            f"{fc['band_half_width']:.3f}, the 95th percentile of the absolute validation error (split "
            f"conformal). Lead time to the {run_cfg.get('threshold')} threshold on the sequence shown (run "
            f"{fc['shown_run_index']}, {fc['shown_cycles']} cycles): {fc['shown_lead_cycles']} cycles (paper, "
            f"its Fig. 5: {paper.FIG5_LEAD_CYCLES}); over the {fc['n_test_sequences_crossing']} test sequences "
            f"that cross the threshold, {fc['n_alarmed']} raised an alarm, median lead "
            f"{fc['lead_median']} cycles.\n"]


def _efficiency_section(eff: dict | None) -> list[str]:
    text = ["\n## Table 7: computational efficiency (this machine's CPU)\n"]
    if not eff:
        return [*text, "not run.\n"]
    return [*text, table7(eff), f"\nCPU: {eff['cpu']}; {eff['threads']} thread(s). Inference: median over "
            f"{eff['models']['cnn']['inference']['n_records']} test records one at a time after a warm-up; "
            "training time of the deep models is per seed (mean ± std); classical: the final fit, plus the grid "
            "search in brackets. The paper's deep figures are on an RTX 5070 GPU.\n"]


def _reduced_section(red: dict | None, out: Path) -> list[str]:
    text = ["\n## Table 8: macro-F1 under reduced training data\n"]
    if not red:
        return [*text, "not run.\n"]
    body, curves = table8(red)
    png = out / "fig6_f1_vs_training_data.png"
    f1_volume_png(curves["fractions"], {LABELS[m]: v for m, v in curves["curves"].items()},
                  {LABELS[m]: [paper.TABLE8[f][m] for f in curves["fractions"] if f in paper.TABLE8]
                   for m in CLASSIFIERS}, png)
    return [*text, body, f"\n![F1 against training data]({png.name})\n"]


def _cross_section(cls: dict | None, cross: dict | None) -> list[str]:
    text = ["\n## Table 10: cross-generator validation (trained on A, tested on B)\n"]
    if not (cls and cross):
        return [*text, "not run.\n"]
    return [*text, table10(cls, cross), f"\nGenerator B: {cross['n_records']} records, no retraining. (The "
            "paper's RF column prints 0.871 for both F1 values beside a −18.0 % drop; shown as printed.)\n"]


def _ablation_section(abl: dict | None) -> list[str]:
    text = ["\n## Table 11: artefact ablation (test records regenerated with the same seeds)\n"]
    if not abl:
        return [*text, "not run.\n"]
    return [*text, table11(abl), f"\n{abl['n_records']} test records (run indices {abl['runs'][0]}–"
            f"{abl['runs'][1] - 1}), each regenerated by the generators with the artefact off and everything else of "
            "the record unchanged. ΔF1 = F1 on the regenerated records − F1 on the originals, per seed, then mean ± "
            "std. Supply fluctuation, sensor noise and the four-artefact row are ours beyond the paper's rows; the "
            "paper's \"All artefacts\" value is shown beside both combined rows, since the paper does not say "
            "which artefacts its \"all\" covers.\n"]
