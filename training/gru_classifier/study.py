"""The TX60 classifier as a study (``training.studies``): its pieces, summary rows and report section.

Six pieces, one per (model, split, inputs): the paper's GRU and LSTM under the window split (the paper's) and the
run split, and the GRU with every input family (``--inputs all``) under both; each piece trains seeds 0, 1 and 2
together. Rows: every metric of Table 2 for each piece, ``ours`` the mean over the seeds and ``ours_std`` their
sample standard deviation, the paper's figure beside it (none for ``--inputs all``, which the paper did not run).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from training import summary
from training.gru_classifier.classifier import Config, piece_name
from training.gru_classifier.metrics import write_summary
from training.gru_classifier.paper import SETTINGS, TABLE2
from training.studies import Piece, Study, read_json

NAME = "gru_classifier"
#: The metrics of Table 2, one row each per piece.
METRICS = ("accuracy", "macro_precision", "macro_recall", "macro_f1", "weighted_precision", "weighted_recall",
           "weighted_f1")
#: (model, split, inputs) of each piece, in the order they run.
SPECS = (("gru", "window", "default"), ("gru", "run", "default"), ("lstm", "window", "default"),
         ("lstm", "run", "default"), ("gru", "window", "all"), ("gru", "run", "all"))
QUICK = ("--max-epochs", "1", "--patience", "1")


def _piece(model: str, split: str, inputs: str) -> Piece:
    every = inputs == "all"
    return Piece(f"{NAME}_{model}_{split}" + ("_all" if every else ""), NAME,
                 f"Stäubli TX60: {model.upper()}, {split} split" + (", all inputs" if every else ""),
                 ("--model", model, "--split", split, *(("--inputs", "all") if every else ())), QUICK,
                 "training.gru_classifier.classifier:plan")


def _experiment(split: str, inputs: str) -> str:
    return f"{split}_split" + ("_all_inputs" if inputs == "all" else "")


def rows(folder: Path) -> list[dict[str, Any]]:
    """Rows from each piece's ``<folder>/<piece folder>/metrics.json`` (folder: the classifier's ``--out``)."""
    out = []
    for model, split, inputs in SPECS:
        m = read_json(folder / piece_name(Config(model=model, split=split, inputs=inputs)) / "metrics.json")
        experiment = _experiment(split, inputs)
        for metric in METRICS:
            paper = None if inputs == "all" else TABLE2[model].get(metric)
            if m is None:
                out.append(summary.row(NAME, experiment, model, metric, paper=paper))
                continue
            out.append(summary.row(NAME, experiment, model, metric, m["metrics"][metric],
                                   m.get("metrics_std", {}).get(metric), paper,
                                   summary.settings_of(m["config"], SETTINGS), summary.device_text(m.get("device")),
                                   m.get("wall_s", m.get("train_seconds"))))
    return out


def piece_of(r: dict[str, Any]) -> str:
    """The piece of a row: its model, its split and whether it used every input."""
    split = r["experiment"].split("_")[0]
    return f"{NAME}_{r['model']}_{split}" + ("_all" if r["experiment"].endswith("_all_inputs") else "")


def report(folder: Path) -> Path:
    """``<folder>/summary.md``, rewritten from the pieces' metrics files when there are any."""
    if any(folder.glob("*/metrics.json")):
        write_summary(folder)
    return folder / "summary.md"


def headline(r: dict[str, Any]) -> bool:
    """Accuracy and macro-F1 of every piece."""
    return r["metric"] in ("accuracy", "macro_f1")


STUDY = Study(
    name=NAME,
    title="Stäubli TX60 fault classifier: GRU and LSTM (Hnaïen et al., Table 2 and section 5.4)",
    datasets={"staubli_tx60": "staubli_tx60"},
    pieces=tuple(_piece(*spec) for spec in SPECS),
    rows=rows,
    piece_of=piece_of,
    report=report,
    headline=headline,
    note="TX60: the paper split windows at random (our `window_split`); `run_split` keeps every window of a run on "
         "one side (unseen trajectories), its paper column repeats the paper's figure for reference.",
)
