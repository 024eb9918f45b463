"""The TX60 paper's reported numbers, for the "paper" columns of our report.

Hnaïen et al. (P-TX60 in docs/references.md): Table 2 (GRU) and section 5.4 (the LSTM baseline: accuracy only).
The paper split windows with a stratified 80/20 split (our ``window`` protocol). Nothing computed uses these.
"""

from __future__ import annotations

#: Table 2 (GRU) and section 5.4 (LSTM).
TABLE2 = {
    "gru": {"accuracy": 0.8735, "macro_precision": 0.9164, "macro_recall": 0.8735, "macro_f1": 0.8685,
            "weighted_precision": 0.9164, "weighted_recall": 0.8735, "weighted_f1": 0.8685},
    "lstm": {"accuracy": 0.9051},
}
#: The paper's figures each metrics file and ``summary.md`` carry (None: not reported).
PAPER = {model: {"accuracy": TABLE2[model]["accuracy"], "macro_f1": TABLE2[model].get("macro_f1")}
         for model in TABLE2}
#: The paper's training settings (Table 1 and section 4): a run with these is reported as ``paper``.
SETTINGS = {"max_epochs": 100, "patience": 10, "batch_size": 32, "learning_rate": 1e-3, "window": 10, "purity": 0.8}
