"""LSTM digital twin of the ArmPi base motor and its fault detector with Recursive Prediction Update (RPU).

Study: H. Li, W. Hu and Z. Zeng, "Robot Fault Detection using Digital Twin and Deep Learning" (key P-ARMPI in
docs/references.md; Hiwonder ArmPi FPV; Eq. 2-4, 11-12, Table 1, section 4.3, section 5). Windows of step 1 per
run: the 18 inputs (position, voltage, temperature of the six servos: the dataset header's ``default_inputs``) at
t-39 ... t-10 predict the motor-6 temperature at t-9 ... t. LSTM(18 -> 256, 3 layers, dropout 0.2) ->
Linear(256 -> 10); Adam, lr 1e-4, MSE, up to 100 epochs with early stopping on the validation loss (best weights
restored). Inputs are standardised with the mean and standard deviation of the training runs only; the target is
the standardised temperature_6 column, converted back to degC for every residual. The threshold epsilon_max comes
from the validation residuals of the last predicted point (default: their maximum rounded up to the next whole
degree, as in the paper); a step is a fault when its residual exceeds it. Detection runs without and with RPU.

Every experiment trains and scores one twin per seed of ``Config.seeds`` (0, 1, 2 by default), one after the other,
and reports each seed and the mean and sample std over seeds.

Modules: ``config`` (Config, the paper's values), ``data`` (runs, standardiser, windows), ``models`` (LSTMTwin,
checkpoints), ``train`` (one seed's twin), ``grouped`` (the seeds' twins as one group, and the timing that keeps
them in sequence), ``rpu`` (model-agnostic windows, threshold, RPU detection), ``detection`` (metrics, the
model-free floor), ``evaluate``
(residuals, detection, scores), ``sim`` and ``real`` (the experiments), ``report`` (figures, summary.md),
``cli`` (``main``, ``run``; ``python -m training.lstm_twin``) and ``study`` (its entry in ``training.studies.STUDIES``).
"""

from training.lstm_twin.config import LINEAR_RPU_REFERENCE, PAPER_RPU, Config
from training.lstm_twin.data import RunSeries, Standardiser, WindowSet, fault_events, load_runs
from training.lstm_twin.evaluate import detect, regression_metrics, residuals, score
from training.lstm_twin.models import LSTMTwin, load_checkpoint, make_model, predictor
from training.lstm_twin.real import run_real
from training.lstm_twin.sim import run_sim
from training.lstm_twin.train import train_twin

__all__ = [
    "LINEAR_RPU_REFERENCE", "PAPER_RPU", "Config", "LSTMTwin", "RunSeries", "Standardiser", "WindowSet", "detect",
    "fault_events", "load_checkpoint", "load_runs", "make_model", "predictor", "regression_metrics",
    "residuals", "run_real", "run_sim", "score", "train_twin",
]
