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

Example:
    python -m generators generate point_machine_degradation --preset paper --out data/ --workers 2 --seed 0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dtsim.config import check_fractions, check_interval, check_range
from dtsim.stability import is_unstable, unstable_termination
from dtsim.system import Channel, ClassInfo, Run, Slot
from generators.point_machine import batch, simulator
from generators.point_machine.config import Plant
from generators.point_machine.features import FEATURE_NAMES, FEATURE_UNITS
from generators.point_machine.machine import Machine, build_machine, reference_power
from generators.point_machine.scenario import (
    ambient_temperature,
    draw_artefacts,
    draw_machine,
    draw_measurement,
    uniform,
)

SYSTEM = "point_machine_degradation"
#: The condition of every cycle: the machine is nominal apart from its wear.
NOMINAL = {"kind": "none", "blurred": False, "severity": 0.0}
#: e-foldings of the accelerated wear regime (chosen: a sharp knee, as the paper's Fig. 5).
WEAR_GROWTH = 4.0
#: Relative std of the per-cycle jitter of the load anchors (chosen).
ANCHOR_JITTER = 0.02
#: Cycles simulated per call of the native kernel (memory only; the arrays do not depend on it).
_BATCH = 200


@dataclass(frozen=True)
class WearConfig:
    """Wear along a sequence: linear to ``slow_wear`` at ``transition``, then exponential to ``final_wear``."""

    transition: tuple[float, float] = (0.45, 0.70)  # fraction of the sequence where accelerated wear starts
    slow_wear: tuple[float, float] = (0.10, 0.20)  # wear reached at the transition
    final_wear: tuple[float, float] = (0.75, 1.10)  # wear at the last cycle

    def __post_init__(self) -> None:
        """Validate."""
        check_interval("wear.transition", self.transition, 0.0, 1.0)
        check_interval("wear.slow_wear", self.slow_wear, 0.0, 5.0)
        check_interval("wear.final_wear", self.final_wear, 0.0, 5.0)


@dataclass(frozen=True)
class Config(Plant):
    """The degradation dataset (defaults: the paper's 200 sequences).

    Attributes:
        dataset_name: folder name of the dataset.
        n_runs: sequences.
        runs_per_shard: sequences per shard.
        split_fractions: (train, valid, test), over sequences.
        integrator: of the cycles' numba kernel: ``rk4`` (default, the paper's method, at 1/3 ms) or ``etd4`` /
            ``etd2`` (the exponential integrators of ``stiff.py``; preset ``paper_etd4``: ETDRK4 at 1 ms; the
            convergence study in ``docs/point_machine_speed.md``).
        physics_dt_s: s, step of the cycles' kernel (1/3 ms for ``rk4``, which is unstable above 0.5 ms; 1 ms for
            ``etd4``).
        cycles: (fewest, most) cycles of a sequence.
        cycles_per_day: switchings a day (the paper's 10-30, mid-range): the time between two steps.
        stall_nm: N*m, the clutch's stall torque: the indicator is the Phase II peak power over the power at it.
        threshold: maintenance threshold of the degradation indicator (the paper's 0.74).
        wear: the wear model.
    """

    dataset_name: str = SYSTEM
    n_runs: int = 200
    runs_per_shard: int = 10
    split_fractions: tuple[float, float, float] = (0.70, 0.15, 0.15)
    integrator: str = "rk4"
    physics_dt_s: float = 1.0 / 3000.0
    cycles: tuple[int, int] = (500, 1000)
    cycles_per_day: float = 20.0
    stall_nm: float = 70.0
    threshold: float = 0.74
    wear: WearConfig = field(default_factory=WearConfig)

    def __post_init__(self) -> None:
        """Validate."""
        super().__post_init__()
        check_range("n_runs", self.n_runs, 1, 100_000)
        check_range("runs_per_shard", self.runs_per_shard, 1, 100_000)
        check_fractions("split_fractions", self.split_fractions)
        check_interval("cycles", self.cycles, 2, 100_000)
        check_range("cycles_per_day", self.cycles_per_day, 0.1, 1000.0)
        check_range("stall_nm", self.stall_nm, 1.0, 1e4)
        check_range("threshold", self.threshold, 0.0, 1.0)
        if self.integrator == "rk4" and self.physics_dt_s > RK4_MAX_DT_S:
            raise ValueError(f"integrator=rk4 with physics_dt_s={self.physics_dt_s!r}: explicit RK4 is unstable "
                             f"there (stiff motor current); set physics_dt_s <= {RK4_MAX_DT_S} (the default: 1/3 ms)")


#: s, the largest RK4 step of the cycles (the plant's own bound, ``Plant.current_rate_bound_per_s``, is tighter: the
#: current's rate reaches ~-5,100 1/s at speed with the supply line, RK4 is stable below 2.8 / 5,100 s).
RK4_MAX_DT_S = 5e-4
PAPER = Config()
#: The sequences by ETDRK4 at 1 ms: 1.4x faster per cycle, within 0.1 % of RK4 at 0.1 ms before the ADC on the cycles,
#: not in the stored features at the p99 (Slope_rise 0.17 %; ``docs/point_machine_speed.md``).
PAPER_ETD4 = Config(dataset_name=f"{SYSTEM}_etd4", integrator="etd4", physics_dt_s=1e-3)
#: 7 sequences: every split gets one (70/15/15), and the registry tests find runs 0-4.
TINY = Config(n_runs=7, runs_per_shard=2, cycles=(20, 30))
PRESETS = {"tiny": TINY, "paper": PAPER, "paper_etd4": PAPER_ETD4}
DATASETS = ("paper",)

CHANNELS = (
    *(Channel(n, u, f"Table 4 feature {n} of the cycle's measured power curve", "generators.point_machine.features",
              "feature") for n, u in zip(FEATURE_NAMES, FEATURE_UNITS, strict=True)),
    Channel("degradation_indicator", "1", "Phase II peak power / power at the stall torque",
            "P_peak / reference_power(stall_nm)", "indicator"),
    Channel("wear", "1", "true wear state of the machine", "wear model", "wear"),
    Channel("ambient_c", "degC", "ambient temperature", "seasonal model", "ambient"),
)


def wear_curve(wear: WearConfig, n_cycles: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Wear per cycle: linear slow regime, then exponential acceleration to the final wear.

    Returns:
        ((n_cycles,) wear, parameters: transition_cycle, slow_wear, final_wear).
    """
    k_t = int(uniform(rng, wear.transition) * n_cycles)
    w_t, w_end = uniform(rng, wear.slow_wear), uniform(rng, wear.final_wear)
    k = np.arange(n_cycles)
    span = max(1, n_cycles - 1 - k_t)
    fast = w_t + (w_end - w_t) * np.expm1(WEAR_GROWTH * (k - k_t) / span) / math.expm1(WEAR_GROWTH)
    out = np.where(k < k_t, w_t * k / max(1, k_t), fast)
    return out, {"transition_cycle": k_t, "slow_wear": w_t, "final_wear": w_end}


def draw_cycle(rng: np.random.Generator, cfg: Plant, machine: dict, timestamp_s: float,
               wear: float) -> tuple[Machine, dict, float]:
    """What one cycle of a sequence draws, and its machine: (machine, sensor draws, ambient degC).

    The cycle's ambient temperature at ``timestamp_s``, a jitter of the machine's load anchors, its artefacts
    (no contact noise: the cycles are nominal) and measurement noise; ``wear`` is the machine's wear at the cycle.
    """
    ambient = ambient_temperature(cfg, timestamp_s, rng)
    jitter = 1 + ANCHOR_JITTER * rng.standard_normal(4)
    cycle_machine = dict(machine, anchor_factors=(np.asarray(machine["anchor_factors"]) * jitter).tolist())
    scalars, tables = draw_artefacts(rng, cfg, cfg.n_table, 1.0 / cfg.record_rate_hz, None)
    sensors = {**draw_measurement(rng, cfg), **scalars}
    return build_machine(cfg, cycle_machine, NOMINAL, scalars, tables, ambient, cfg.stall_nm, wear), sensors, ambient


class Generator:
    """Point-machine degradation sequences; see the module docstring."""

    def __init__(self, config: Config):
        """Store the config; nothing heavy happens here."""
        self.config = config
        self.n_runs = config.n_runs
        self.dt = 86400.0 / config.cycles_per_day  # s between switching cycles
        self.classes = [ClassInfo(0, "healthy", {"kind": "none"}), ClassInfo(1, "maintenance_due", {"kind": "wear"})]
        self.channels = list(CHANNELS)
        self.default_inputs = list(FEATURE_NAMES)
        self.extras_spec = []
        self.split_policy = "random"

    def model_xml(self, n_runs: int = 1) -> str:
        """The single-machine model whose equations the numba kernel integrates (no MuJoCo model is stepped)."""
        cfg = self.config
        return simulator.model_xml(1, cfg.n_table, cfg.physics_dt_s, stepped_by="numba", integrator=cfg.integrator)

    def run(self, run_index: int, rng: np.random.Generator, slot: Slot) -> Run:
        """One sequence (the slot is not needed: sequences are independent of their split)."""
        cfg = self.config
        n_cycles = int(rng.integers(cfg.cycles[0], cfg.cycles[1] + 1))
        start = float(rng.uniform(0, cfg.period_days)) * 86400.0
        machine = draw_machine(rng, cfg)
        wear, wear_params = wear_curve(cfg.wear, n_cycles, rng)
        mtype = cfg.machines[machine["machine"]]
        p_ref = reference_power(cfg, mtype, cfg.stall_nm)
        table, checks = self._cycles(rng, machine, start, wear, p_ref)
        step_class, fault, class_id = self._labels(table[:, len(FEATURE_NAMES)], wear)
        params = {"n_cycles": n_cycles, "start_s": start, "machine": machine, "machine_type": mtype.name,
                  "direction": machine["direction"], "reference_power_w": p_ref, **wear_params}
        extra = {"termination": unstable_termination(checks)} if checks else {}
        return Run(run_index=run_index, time=np.arange(n_cycles) * self.dt, channels=table, step_class=step_class,
                   class_id=class_id, fault=fault, params=params, **extra)

    def _cycles(self, rng: np.random.Generator, machine: dict, start: float, wear: np.ndarray,
                p_ref: float) -> tuple[np.ndarray, list[str]]:
        """(n_cycles, 12 + 3) rows: the features, the indicator, the wear and the ambient temperature of each cycle.

        Also the plausibility messages of the cycles marked unstable (the first three, and how many there were).
        """
        cfg = self.config
        rows, unstable = [], []
        for first in range(0, wear.size, _BATCH):
            drawn = [draw_cycle(rng, cfg, machine, start + k * self.dt, wear[k])
                     for k in range(first, min(wear.size, first + _BATCH))]
            cycles = simulator.simulate_native(cfg, [m for m, _, _ in drawn])
            unstable += [f"cycle {first + k}: {'; '.join(c.termination['checks'])}" for k, c in enumerate(cycles)
                         if is_unstable(c.termination)]
            feats = batch.measure_and_extract(cfg, cycles, [sensors for _, sensors, _ in drawn])[3]
            ambient = np.array([a for _, _, a in drawn])
            rows.append(np.column_stack([feats, feats[:, 0] / p_ref, np.full(len(drawn), np.nan), ambient]))
        table = np.concatenate(rows)
        table[:, len(FEATURE_NAMES) + 1] = wear
        checks = unstable[:3] + ([f"{len(unstable)} of {wear.size} cycles unstable"] if unstable else [])
        return table, checks

    def _labels(self, indicator: np.ndarray, wear: np.ndarray) -> tuple[np.ndarray, dict, int]:
        """Step labels, fault and run class: ``maintenance_due`` from the first cycle at or above the threshold."""
        threshold = self.config.threshold
        crossing = np.flatnonzero(indicator >= threshold)
        step_class = np.zeros(indicator.size, dtype=np.int16)
        if not crossing.size:
            return step_class, {"kind": "none"}, 0
        onset = int(crossing[0])
        step_class[onset:] = 1
        fault = {"kind": "wear", "onset_index": onset, "onset_time": onset * self.dt, "severity": float(wear[-1]),
                 "threshold": threshold}
        return step_class, fault, 1
