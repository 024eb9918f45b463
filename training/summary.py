"""``summary.json``: one row per headline number of every study, ours beside the paper's.

A row is ``{"study", "experiment", "model", "metric", "ours", "ours_std", "paper", "settings", "device",
"wall_s"}``; ``settings`` is ``paper`` (the paper's epochs, patience, batch and learning rate), ``reduced`` (fewer)
or ``not run`` (no finished piece yet: ``ours`` is None). Rows exist for every number of the TX60 paper's Table 2
and section 5.4, the point machine paper's Tables 5-8, 10 and 11 (Table 9 is a qualitative ranking, no numbers), and
the ArmPi paper's detection result with RPU (section 5), whether or not they were trained yet. The papers' figures
come from the study modules (``PAPER`` in ``training.gru_classifier``, ``training.point_machine.paper``,
``training.lstm_twin.config``), which cite their tables; they are only ever printed beside ours.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: TX60 Table 2 (GRU) and section 5.4 (LSTM: accuracy only) of Hnaïen et al.
TX60_PAPER = {
    "gru": {"accuracy": 0.8735, "macro_precision": 0.9164, "macro_recall": 0.8735, "macro_f1": 0.8685,
            "weighted_precision": 0.9164, "weighted_recall": 0.8735, "weighted_f1": 0.8685},
    "lstm": {"accuracy": 0.9051},
}
TX60_METRICS = ("accuracy", "macro_precision", "macro_recall", "macro_f1", "weighted_precision", "weighted_recall",
                "weighted_f1")
#: TX60 pieces: (model, split, inputs) -> the folder ``training.gru_classifier`` writes under its ``--out``.
TX60_PIECES = (("gru", "window", "default"), ("gru", "run", "default"), ("lstm", "window", "default"),
               ("lstm", "run", "default"), ("gru", "window", "all"), ("gru", "run", "all"))
TX60_PAPER_SETTINGS = {"max_epochs": 100, "patience": 10, "batch_size": 32, "learning_rate": 1e-3, "window": 10,
                       "purity": 0.8}
ARMPI_EXPERIMENTS = ("sim_eq1", "sim_stall", "real_eq1", "real_motor6")
ARMPI_MODES = ("no_rpu", "rpu_paper", "rpu_cumulative", "rise_threshold")  # the last: the model-free floor
ARMPI_PAPER_SETTINGS = {"hidden": 256, "layers": 3, "dropout": 0.2, "learning_rate": 1e-4, "max_epochs": 100}


def _json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def row(study: str, experiment: str, model: str, metric: str, ours: float | None = None,
        ours_std: float | None = None, paper: Any = None, settings: str = "not run", device: str | None = None,
        wall_s: float | None = None) -> dict[str, Any]:
    """One summary row (the keys in the documented order).

    ``settings="reference"`` marks a published figure that no piece of ours trains (it stays so without ``ours``).
    """
    kept = ours is not None or settings == "reference"
    return {"study": study, "experiment": experiment, "model": model, "metric": metric, "ours": ours,
            "ours_std": ours_std, "paper": paper, "settings": settings if kept else "not run",
            "device": device if ours is not None else None, "wall_s": wall_s if ours is not None else None}


def device_text(record: dict | None) -> str | None:
    """``cpu: <model>`` / ``cuda: <GPU>`` from a metrics file's ``device`` record."""
    if not record:
        return None
    return f"{record.get('type')}: {record.get('name')}"


def _settings(config: dict, paper: dict) -> str:
    return "paper" if all(config.get(k) == v for k, v in paper.items()) else "reduced"


# ------------------------------------------------------------------------------------------------- TX60


def tx60_piece_dir(model: str, split: str, inputs: str) -> str:
    """The piece folder name (as ``training.gru_classifier.piece_name``)."""
    return f"{model}-{split}-split" + ("-all-inputs" if inputs == "all" else "")


def tx60_rows(folder: Path) -> list[dict[str, Any]]:
    """Rows of the TX60 study from ``<folder>/<piece>/metrics.json`` (folder: the classifier's ``--out``)."""
    rows = []
    for model, split, inputs in TX60_PIECES:
        m = _json(folder / tx60_piece_dir(model, split, inputs) / "metrics.json")
        experiment = f"{split}_split" + ("_all_inputs" if inputs == "all" else "")
        for metric in TX60_METRICS:
            paper = None if inputs == "all" else TX60_PAPER[model].get(metric)
            if m is None:
                rows.append(row("tx60", experiment, model, metric, paper=paper))
                continue
            rows.append(row("tx60", experiment, model, metric, m["metrics"][metric], None, paper,
                            _settings(m["config"], TX60_PAPER_SETTINGS), device_text(m.get("device")),
                            m.get("wall_s", m.get("train_seconds"))))
    return rows


# ------------------------------------------------------------------------------------------------ ArmPi


def _armpi_mode(detection: dict, mode: str) -> dict | None:
    legacy = {"no_rpu": "plain", "rpu_cumulative": "rpu"}  # metrics written before the paper's rule existed
    return detection.get(mode) or detection.get(legacy.get(mode, ""))


#: Twin experiments scored the paper's way (Eq. 1 faults injected into a test set; the paper's own data were the real
#: robot's): its published RPU figures are printed beside both.
PAPER_PROTOCOL = ("sim_eq1", "real_eq1")
#: Twin experiment -> its folder under the twin's ``--out`` (the others: a folder of their own name).
ARMPI_FOLDERS = {"sim_eq1": "sim", "real_motor6": "real"}
#: Real-experiment settings (threshold source) -> the training-source suffix of the model name.
ARMPI_REAL_SOURCES = {"held-out normal fold": "real_trained", "sim validation set": "sim_trained",
                      "real normal runs (all)": "sim_trained_real_threshold", "fine-tuned": "finetuned"}


def _armpi_settings(m: dict) -> str:
    return "reduced" if m.get("quick") else _settings(m.get("config", {}), ARMPI_PAPER_SETTINGS)


def _armpi_sim(m: dict | None, experiment: str) -> list[dict[str, Any]]:
    from training.lstm_twin.config import PAPER_RPU

    rows = []
    for mode in ARMPI_MODES:
        for metric in ("f1", "event_recall", *(("accuracy", "precision", "recall") if mode == "rpu_paper" else ())):
            paper = PAPER_RPU.get(metric) if (experiment in PAPER_PROTOCOL and mode == "rpu_paper") else None
            det = None if m is None else _armpi_mode(m.get("detection", {}), mode)
            if det is None:
                rows.append(row("armpi_twin", experiment, mode, metric, paper=paper))
                continue
            value = det["events"]["event_recall"] if metric == "event_recall" else det["samples"][metric]
            rows.append(row("armpi_twin", experiment, mode, metric, value, None, paper, _armpi_settings(m),
                            device_text(m.get("device")), m.get("wall_s")))
    return rows


def _armpi_real(m: dict | None) -> list[dict[str, Any]]:
    """Per-run F1 (mean, std over the faulty runs) and pooled event recall of each real setting and mode."""
    rows, settings = [], {}
    for s in (m or {}).get("settings", []):
        source = next((v for k, v in ARMPI_REAL_SOURCES.items() if s["threshold_source"].startswith(k)), None)
        if source is not None:
            settings[source] = s
    for source in ARMPI_REAL_SOURCES.values():
        for mode in ARMPI_MODES if source == "real_trained" else ARMPI_MODES[:-1]:
            s = settings.get(source)
            f1 = None if s is None else s["per_run_f1"].get(mode, s["per_run_f1"].get(
                {"no_rpu": "plain", "rpu_cumulative": "rpu"}.get(mode, "")))
            pooled = None if s is None else _armpi_mode(s["pooled"], mode)
            common = {"settings": _armpi_settings(m), "device": device_text(m.get("device")),
                      "wall_s": m.get("wall_s")} if m else {}
            rows.append(row("armpi_twin", "real_motor6", f"{mode}_{source}", "f1", None if f1 is None else
                            f1["f1_mean"], None if f1 is None else f1["f1_std"], None, **common))
            rows.append(row("armpi_twin", "real_motor6", f"{mode}_{source}", "event_recall",
                            None if pooled is None else pooled["events"]["event_recall"], None, None, **common))
    return rows


def armpi_rows(folder: Path) -> list[dict[str, Any]]:
    """Rows of the ArmPi twin study from its experiments' metrics.json (folder: the twin's ``--out``)."""
    from training.lstm_twin.config import LINEAR_RPU_REFERENCE

    rows = []
    for experiment in ARMPI_EXPERIMENTS:
        m = _json(folder / ARMPI_FOLDERS.get(experiment, experiment) / "metrics.json")
        rows += _armpi_real(m) if experiment == "real_motor6" else _armpi_sim(m, experiment)
    rows.append(row("armpi_twin", "real_motor6", "lr_rpu_baseline", "f1", paper=LINEAR_RPU_REFERENCE["f1_mean"],
                    settings="reference"))
    return rows


# --------------------------------------------------------------------------------------- point machine


def _pm_entry(entry: dict | None, key: str) -> tuple[float | None, float | None]:
    if entry is None:
        return None, None
    summary = entry.get("summary", {}).get(key)
    if summary is None:
        return None, None
    return summary["mean"], summary["std"] if summary.get("n", 1) > 1 else None


def _number(value: Any) -> Any:
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


def point_machine_rows(folder: Path) -> list[dict[str, Any]]:
    """Rows of Tables 5-8, 10 and 11 from the point machine study's experiment JSON files under ``folder``."""
    from training.point_machine import paper

    parts = {n: _json(folder / f"{n}.json") for n in ("classification", "degradation", "efficiency", "reduced",
                                                       "cross", "ablation")}
    walls = _json(folder / "wall_times.json") or {}
    rows: list[dict[str, Any]] = []

    def add(part: str, experiment: str, model: str, metric: str, ours: tuple, ref: Any) -> None:
        body = parts[part] or {}
        profile = body.get("config", {}).get("profile", "paper")
        rows.append(row("point_machine", experiment, model, metric, ours[0], ours[1], _number(ref),
                        "paper" if profile == "paper" else "reduced", device_text(body.get("device")),
                        walls.get(part)))

    models = (parts["classification"] or {}).get("models", {})
    for metric, values in paper.TABLE5.items():
        for m, ref in values.items():
            add("classification", "table5_classification", m, metric, _pm_entry(models.get(m), metric), ref)
    for metric, values in paper.TABLE6.items():
        for m, ref in values.items():
            add("degradation", "table6_degradation", m, metric,
                _pm_entry((parts["degradation"] or {}).get("models", {}).get(m), metric), ref)
    eff = (parts["efficiency"] or {}).get("models", {})
    for m in paper.MODELS:
        e = eff.get(m)
        add("efficiency", "table7_efficiency", m, "inference_ms",
            (e["inference"]["median_ms"], None) if e else (None, None), paper.TABLE7["inference_ms"][m])
        add("efficiency", "table7_efficiency", m, "size_mb", (e["size_mb"], None) if e else (None, None),
            paper.TABLE7["size_mb"][m])
        add("efficiency", "table7_efficiency", m, "train_s",
            (e["train_seconds"]["mean"], None) if e else (None, None), paper.TABLE7["training"][m])
    fractions = (parts["reduced"] or {}).get("fractions", {})
    for fraction, values in paper.TABLE8.items():
        models_f = fractions.get(str(fraction), {}).get("models", {})
        for m, ref in values.items():
            add("reduced", f"table8_reduced_{int(fraction * 100)}pct", m, "macro_f1",
                _pm_entry(models_f.get(m), "macro_f1"), ref)
    cross = (parts["cross"] or {}).get("models", {})
    for m, ref in paper.TABLE10["cross"].items():
        add("cross", "table10_cross_generator", m, "macro_f1", _pm_entry(cross.get(m), "macro_f1"), ref)
    variants = (parts["ablation"] or {}).get("variants", {})
    for variant, values in paper.TABLE11.items():
        for m, ref in values.items():
            d = variants.get(variant, {}).get("models", {}).get(m, {}).get("delta_macro_f1")
            add("ablation", f"table11_ablation_{variant}", m, "delta_macro_f1",
                (d["mean"], d["std"] if d["n"] > 1 else None) if d else (None, None), ref)
    return rows


def write_summary_json(path: Path, tx60: Path, armpi: Path, point_machine: Path,
                       stale: Callable[[dict[str, Any]], bool] | None = None) -> list[dict[str, Any]]:
    """Write every study's rows to ``path`` (sorted JSON list); returns them.

    ``stale`` marks the rows of finished pieces whose data or configuration changed since: their ``settings``
    become ``stale`` (the numbers stay, for comparison, until the piece is run again).
    """
    rows = tx60_rows(tx60) + armpi_rows(armpi) + point_machine_rows(point_machine)
    for r in rows:
        if stale is not None and r["ours"] is not None and stale(r):
            r["settings"] = "stale"
    path.write_text(json.dumps(rows, indent=1) + "\n")
    return rows
