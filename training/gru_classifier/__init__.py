"""GRU (and LSTM baseline) fault classifier of the Stäubli TX60 study (Hnaïen et al.; P-TX60 in docs/references.md).

Run it with ``python -m training.gru_classifier`` (``__main__``). Modules: ``classifier`` (Config, windows, splits,
the model and its seed-grouped form, training, one piece, the command line), ``metrics`` (scores and
``summary.md``), ``paper`` (the paper's numbers) and ``study`` (its entry in ``training.studies.STUDIES``).
"""

from training.gru_classifier.classifier import (
    EXTRA_GROUPS,
    Config,
    GroupedRecurrentClassifier,
    RecurrentClassifier,
    Windows,
    checkpoint_name,
    load_windows,
    main,
    make_windows,
    piece_key,
    piece_name,
    plan,
    run_study,
    split_windows,
    train_model,
)
from training.gru_classifier.paper import PAPER

__all__ = ["EXTRA_GROUPS", "PAPER", "Config", "GroupedRecurrentClassifier", "RecurrentClassifier", "Windows",
           "checkpoint_name", "load_windows", "main", "make_windows", "piece_key", "piece_name", "plan", "run_study",
           "split_windows", "train_model"]
