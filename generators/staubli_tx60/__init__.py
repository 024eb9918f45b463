"""Staubli TX60 joint-fault datasets (Hnaien et al., P-TX60 in docs/references.md): square-trajectory runs.

Each run traces two square Cartesian tool paths (0-0.4 s and 0.5-0.9 s, paper section 3.1 and Fig. 2) with the arm
of ``assets/mjcf/staubli_tx60``. Joint references come from the closed-form OPW inverse kinematics of the TX60
(exact, vectorised over the whole 1 kHz reference) and drive PD servos with a model-based feed-forward torque,
saturated at each joint's drive torque (:mod:`.simulator`). Squares stay within the rated joint speeds
(:mod:`.trajectory`).

Set-ups (:mod:`.config`): ``paper`` traces the paper's predefined paths, the same two squares at the same pace for
every run, with one payload and one friction, so that runs differ only by their fault and their sensor noise;
``randomised`` (our harder benchmark) draws the squares, the speed profile, the payload, the friction and the noise
level per run; ``paper_plus_<factor>`` (paths, speed, payload, friction, noise) starts from ``paper`` and draws one
of those factors per run, for the ablation of the gap between the two.

Fault kinds, each with its own class map (:mod:`.faults`):

- ``paper``, ``randomised``, ``paper_plus_*``: one joint locks mechanically at one of eight instants 0.1 ... 0.8 s
  (a joint equality switched on at the onset, ``dtsim.physics.joint_lock``): 6 joints x 8 instants + nominal = 49
  classes, labelled per step;
- ``onset``: the lock instant uniform in 0.05-0.9 s (7 classes; the onset is in every run's fault record);
- ``partial``: a joint stiffens (friction x 2, 4, 8) or its drive weakens (50, 20, 5 % of its torque) (37 classes);
- ``compound``: two joints lock at different instants (22 classes); these three are randomised like ``randomised``.

Physics runs natively: ``mujoco.rollout`` steps the whole 1 kHz reference in C, in one segment per fault event.

The data path, in the order a run is made: ``config`` (Config, presets, rated speeds), ``trajectory`` (squares,
IK), ``simulator`` (model, servo, fault events), ``faults`` (class maps, draws, labels), ``generator``
(Generator). The figure of the paper's Fig. 2-4 and the tracking figures of the data card are in ``lab/``
(``python -m generators.staubli_tx60``, ``python -m generators.staubli_tx60.lab.tracking``). Importing
this package imports no MuJoCo: ``Generator``, ``Simulator``, ``SCENE`` and the arm's
OPW geometry ``TX60_OPW`` (:mod:`.trajectory`) load on first use.

Example:
    python -m generators generate staubli_tx60 --preset paper --out data/ --workers 2 --seed 0
    python -m generators.staubli_tx60 --out docs/figures
"""

from dtsim.registry import lazy_attributes
from generators.staubli_tx60.config import (
    DATASETS,
    FACTORS,
    JOINTS,
    LOAD_RATING_NM,
    N_JOINTS,
    PAPER,
    PRESETS,
    RANDOMISED,
    RATED_SPEED_RAD_S,
    SYSTEM,
    TILTED_TOOL,
    TINY,
    Config,
    FaultConfig,
    RandomisationConfig,
    TrajectoryConfig,
)

__all__ = ["DATASETS", "FACTORS", "JOINTS", "LOAD_RATING_NM", "N_JOINTS", "PAPER", "PRESETS", "RANDOMISED",
           "RATED_SPEED_RAD_S", "SCENE", "SYSTEM", "TILTED_TOOL", "TINY", "TX60_OPW", "Config", "FaultConfig",
           "Generator", "RandomisationConfig", "Simulator", "TrajectoryConfig"]

#: The names that need MuJoCo, imported on first access.
__getattr__ = lazy_attributes(__name__, {"Generator": "generators.staubli_tx60.generator",
                                         "Simulator": "generators.staubli_tx60.simulator",
                                         "SCENE": "generators.staubli_tx60.simulator",
                                         "TX60_OPW": "generators.staubli_tx60.trajectory"})
