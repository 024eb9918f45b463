"""Config and presets of the degradation sequences (system ``point_machine_degradation``; see the package)."""


from __future__ import annotations

from dataclasses import dataclass, field

from dtsim.config import check_fractions, check_interval, check_range
from generators.point_machine.config import Plant

SYSTEM = "point_machine_degradation"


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

