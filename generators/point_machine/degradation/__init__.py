"""Degradation sequences of railway point machines: one machine wearing out over 500-1,000 switching cycles.

The second task of the paper (*Predictive maintenance of railway point machines using digital twin and deep
learning*): 200 sequences whose wear follows a slow regime and then accelerates (its Fig. 5). One run is one
sequence; one step is one switching cycle, recorded as the 12 features of Table 4 of its power curve, the
degradation indicator, the true wear and the ambient temperature. Steps are labelled ``maintenance_due`` from the
first cycle whose indicator reaches the maintenance threshold (0.74, the paper's Fig. 5).

Each cycle is integrated by a numba kernel of the curve model's equations, not by MuJoCo: by default the paper's RK4
at 1/3 ms (``integrator`` ``rk4``, ``physics.integrate_cycle``); the exponential ETDRK4 of ``stiff.py`` at 1 ms
(``etd4``, preset ``paper_etd4``) is 1.4x faster per cycle end to end (3.0-3.4 against 4.0-4.9 ms) but misses
the < 0.1 % bound on the stored features at the p99 (``docs/point_machine_speed.md``), so it is an option, not the
default. The cycles of a sequence run one after another, so there is no many-machine model to share (``model_xml``
says so in the stored model). The split is random: a sequence's class is known only after it is simulated.

Files: ``config`` (this system's Config and presets; imports no MuJoCo or numba) and ``generator`` (wear, cycles,
labels); the package loads ``Generator`` on first use, so listing the registry imports neither.

Example:
    python -m generators generate point_machine_degradation --preset paper --out data/ --workers 2 --seed 0
"""

from dtsim.registry import lazy_attributes
from generators.point_machine.degradation.config import (
    DATASETS,
    PAPER,
    PAPER_ETD4,
    PRESETS,
    RK4_MAX_DT_S,
    SYSTEM,
    TINY,
    Config,
    WearConfig,
)

__all__ = ["DATASETS", "PAPER", "PAPER_ETD4", "PRESETS", "RK4_MAX_DT_S", "SYSTEM", "TINY", "Config", "Generator",
           "WearConfig"]

#: ``Generator`` needs numba: imported on first access.
__getattr__ = lazy_attributes(__name__, {"Generator": "generators.point_machine.degradation.generator"})
