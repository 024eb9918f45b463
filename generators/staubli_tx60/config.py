"""TX60 configuration: the squares, the per-run randomisation, the fault kinds and the presets.

Constants of the arm that are not in the MJCF (MuJoCo has no joint speed limit) live here with their sources (keys of
``docs/references.md``; ``assets/mjcf/staubli_tx60/README.md`` explains each number).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from dtsim.config import check_fractions, check_interval, check_range, check_record_rate
from dtsim.system import ClassInfo

SYSTEM = "staubli_tx60"
N_JOINTS = 6
JOINTS = tuple(f"joint_{i}" for i in range(1, N_JOINTS + 1))

#: Tool orientation: tool z tilted 35 deg from vertical, along (0.423, 0.383, -0.821), so that all six joints move
#: (with a vertical tool, q4 stays at 0 and a J4 lock would have no effect). Checked with MuJoCo on the URDF model
#: (T1): reachable with joint margins of at least 11 deg over the square workspace of the config.
TILTED_TOOL = np.array([[-0.9063, 0.0, 0.4226], [0.1786, 0.9063, 0.3830], [-0.3830, 0.4226, -0.8214]])

#: Rated joint speeds, rad/s: 435, 410, 540, 995, 1065, 1445 deg/s (Staubli TX60 instruction manual D28082802D via the
#: URDF's joint velocity limits, T1). The trajectory never asks more of a joint (``draw_trajectory`` redraws).
RATED_SPEED_RAD_S = tuple(math.radians(v) for v in (435.0, 410.0, 540.0, 995.0, 1065.0, 1445.0))
#: The manual's torque table (T1's joint effort), N*m: the allowed load torques (a payload check), not the drives.
LOAD_RATING_NM = (126.0, 71.0, 38.0, 7.0, 8.0, 2.0)
#: Distance from the J5 axis to the payload's centre (70 mm wrist-to-flange, T1, + 50 mm to the payload), m.
PAYLOAD_ARM_M = 0.12

#: Fault kinds of the presets (``FaultConfig.kind``).
FAULT_KINDS = ("lock_grid", "lock_continuous", "partial", "compound")


@dataclass(frozen=True)
class TrajectoryConfig:
    """The two squares of a run and how they are randomised (all ranges are (min, max), drawn uniformly).

    Square geometry: side ``side_m``; square 1's centre ``centre_*_m``; its plane turned by ``plane_yaw_deg`` about
    the vertical, then tilted by ``plane_tilt_deg`` about the horizontal axis at azimuth ``plane_tilt_axis_deg``; the
    tool yawed by U[-``tool_yaw_deg``, ``tool_yaw_deg``]. A degenerate range (min = max), or ``tool_yaw_deg = 0``,
    fixes that quantity for every run. Speed profile: each side's share of its square's window is
    Dirichlet(``side_time_concentration``) per square, or, with ``fixed_speed_profile``, a quarter for every side.

    ``max_drive_fraction``: the planner redraws a square whose planned torque exceeds this fraction of a drive's
    torque (the rest is the margin for the unknown payload, the friction spread and the servo's corrections).
    """

    square_windows_s: tuple[tuple[float, float], ...] = ((0.0, 0.4), (0.5, 0.9))
    side_m: tuple[float, float] = (0.02, 0.045)
    centre_x_m: tuple[float, float] = (0.30, 0.40)
    centre_y_m: tuple[float, float] = (-0.10, 0.12)
    centre_z_m: tuple[float, float] = (0.42, 0.50)
    plane_tilt_deg: tuple[float, float] = (0.0, 15.0)
    plane_tilt_axis_deg: tuple[float, float] = (0.0, 360.0)
    plane_yaw_deg: tuple[float, float] = (0.0, 90.0)
    tool_yaw_deg: float = 15.0
    side_time_concentration: float = 40.0
    fixed_speed_profile: bool = False
    max_drive_fraction: float = 0.75

    def __post_init__(self) -> None:
        """Validate ranges."""
        for i, window in enumerate(self.square_windows_s):
            check_interval(f"trajectory.square_windows_s[{i}]", window, 0.0, 100.0)
        check_interval("trajectory.side_m", self.side_m, 0.005, 0.2)
        check_interval("trajectory.centre_x_m", self.centre_x_m, 0.2, 0.5)
        check_interval("trajectory.centre_y_m", self.centre_y_m, -0.3, 0.3)
        check_interval("trajectory.centre_z_m", self.centre_z_m, 0.35, 0.75)
        check_interval("trajectory.plane_tilt_deg", self.plane_tilt_deg, 0.0, 45.0)
        check_interval("trajectory.plane_tilt_axis_deg", self.plane_tilt_axis_deg, 0.0, 360.0)
        check_interval("trajectory.plane_yaw_deg", self.plane_yaw_deg, 0.0, 90.0)
        check_range("trajectory.tool_yaw_deg", self.tool_yaw_deg, 0.0, 45.0)
        check_range("trajectory.side_time_concentration", self.side_time_concentration, 1.0, 1e6)
        check_range("trajectory.max_drive_fraction", self.max_drive_fraction, 0.01, 10.0)


@dataclass(frozen=True)
class RandomisationConfig:
    """Per-run physical and sensor randomisation (uniform ranges)."""

    payload_kg: tuple[float, float] = (0.0, 1.0)
    friction_scale: tuple[float, float] = (0.8, 1.25)
    noise_q_rad: tuple[float, float] = (1e-4, 5e-4)
    noise_ee_m: tuple[float, float] = (1e-4, 5e-4)

    def __post_init__(self) -> None:
        """Validate ranges; the heaviest payload must stay within the J5 load rating."""
        check_interval("randomisation.payload_kg", self.payload_kg, 0.0, 10.0)
        check_interval("randomisation.friction_scale", self.friction_scale, 0.0, 5.0)
        check_interval("randomisation.noise_q_rad", self.noise_q_rad, 0.0, 0.1)
        check_interval("randomisation.noise_ee_m", self.noise_ee_m, 0.0, 0.1)
        moment = self.payload_kg[1] * 9.81 * PAYLOAD_ARM_M
        if moment > LOAD_RATING_NM[4]:
            raise ValueError(f"randomisation.payload_kg={self.payload_kg!r}: {moment:.1f} N*m at J5 exceeds its load "
                             f"rating {LOAD_RATING_NM[4]:g} N*m")


@dataclass(frozen=True)
class FaultConfig:
    """Which faults the runs carry (see ``faults.py``).

    ``lock_grid``: the paper's lock of one joint at one of ``Config.onset_times_s``. ``lock_continuous``: a lock at an
    instant drawn from ``onset_s``. ``partial``: from an instant drawn from ``onset_s``, one joint's damping and
    Coulomb friction grow by a factor of ``stiffening_factors`` (stiffening), or its drive delivers only a fraction
    ``drive_fractions`` of its torque (weakened drive). ``compound``: two joints lock, the second ``gap_s`` after the
    first, the first at an instant from ``onset_s``.
    """

    kind: str = "lock_grid"
    onset_s: tuple[float, float] = (0.05, 0.9)
    stiffening_factors: tuple[float, ...] = (2.0, 4.0, 8.0)
    drive_fractions: tuple[float, ...] = (0.5, 0.2, 0.05)
    gap_s: tuple[float, float] = (0.1, 0.4)

    def __post_init__(self) -> None:
        """Validate the kind and the ranges."""
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault.kind={self.kind!r} must be one of {', '.join(FAULT_KINDS)}")
        check_interval("fault.onset_s", self.onset_s, 0.0, 60.0)
        check_interval("fault.gap_s", self.gap_s, 0.001, 60.0)
        if not self.stiffening_factors or not self.drive_fractions:
            raise ValueError("fault.stiffening_factors and fault.drive_fractions must not be empty")
        for i, f in enumerate(self.stiffening_factors):
            check_range(f"fault.stiffening_factors[{i}]", f, 1.0, 1000.0)
        for i, f in enumerate(self.drive_fractions):
            check_range(f"fault.drive_fractions[{i}]", f, 0.0, 1.0)


@dataclass(frozen=True)
class Config:
    """TX60 dataset configuration.

    ``record_rate_hz`` defaults to 100 Hz: a 10-step classifier window then spans 0.1 s, the spacing of the fault
    onset grid, so a window sees one onset at most, and a 1 s run gives 100 samples (91 windows).
    """

    dataset_name: str = SYSTEM
    runs_per_class: int = 100
    runs_per_shard: int = 98
    split_fractions: tuple[float, float, float] = (0.64, 0.16, 0.20)
    duration_s: float = 1.0
    physics_dt_s: float = 0.001
    record_rate_hz: float = 100.0
    settle_s: float = 0.3
    onset_times_s: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    randomisation: RandomisationConfig = field(default_factory=RandomisationConfig)
    fault: FaultConfig = field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        """Validate every field."""
        check_range("runs_per_class", self.runs_per_class, 1, 100_000)
        check_range("runs_per_shard", self.runs_per_shard, 1, 100_000)
        check_fractions("split_fractions", self.split_fractions)
        check_range("duration_s", self.duration_s, 0.1, 60.0)
        check_range("physics_dt_s", self.physics_dt_s, 1e-4, 0.002)
        check_record_rate("record_rate_hz", self.record_rate_hz, self.physics_dt_s)
        check_range("settle_s", self.settle_s, 0.0, 10.0)
        if not self.onset_times_s:
            raise ValueError("onset_times_s must not be empty")
        sample = 1.0 / self.record_rate_hz
        for i, t in enumerate(self.onset_times_s):
            check_range(f"onset_times_s[{i}]", t, sample, self.duration_s - sample)
            if abs(t * self.record_rate_hz - round(t * self.record_rate_hz)) > 1e-6:
                raise ValueError(f"onset_times_s[{i}]={t!r} must fall on a recording instant")
        if self.trajectory.square_windows_s[-1][1] > self.duration_s:
            raise ValueError(f"trajectory.square_windows_s ends after duration_s={self.duration_s!r}")
        latest = self.fault.onset_s[1] + (self.fault.gap_s[1] if self.fault.kind == "compound" else 0.0)
        if self.fault.kind != "lock_grid" and (self.fault.onset_s[0] < sample or latest > self.duration_s - sample):
            raise ValueError(f"fault.onset_s (+ gap_s) must lie within [{sample:g}, duration_s - {sample:g}] s")

    @property
    def n_runs(self) -> int:
        """Runs: ``runs_per_class`` of each class of the fault kind's class map (:func:`class_map`)."""
        return len(class_map(self)) * self.runs_per_class


def _lock(j: int) -> dict:
    return {"kind": "joint_lock", "joint": JOINTS[j]}


def class_map(config: Config) -> list[ClassInfo]:
    """The label classes of ``config``'s fault kind, ids 0 .. n-1 (0 nominal)."""
    fc = config.fault
    faults: list[tuple[str, dict]] = []
    if fc.kind == "lock_grid":
        faults = [(f"J{j + 1}@{t:g}s", {**_lock(j), "onset_time": t})
                  for j in range(N_JOINTS) for t in config.onset_times_s]
    elif fc.kind == "lock_continuous":
        faults = [(f"J{j + 1} lock", _lock(j)) for j in range(N_JOINTS)]
    elif fc.kind == "partial":
        for j in range(N_JOINTS):
            faults += [(f"J{j + 1} friction x{f:g}", {"kind": "stiffening", "joint": JOINTS[j], "factor": f})
                       for f in fc.stiffening_factors]
            faults += [(f"J{j + 1} drive {100 * f:g}%", {"kind": "weak_drive", "joint": JOINTS[j], "drive_fraction": f})
                       for f in fc.drive_fractions]
    else:  # compound
        faults = [(f"J{j + 1} lock", _lock(j)) for j in range(N_JOINTS)]
        faults += [(f"J{a + 1}+J{b + 1} lock", {"kind": "compound_lock", "joints": [JOINTS[a], JOINTS[b]]})
                   for a, b in itertools.combinations(range(N_JOINTS), 2)]
    return [ClassInfo(0, "nominal", {"kind": "none"})] + [
        ClassInfo(i, name, fault) for i, (name, fault) in enumerate(faults, start=1)]


#: Our randomised arm (every factor below drawn per run: the defaults of ``Config``), the harder benchmark.
RANDOMISED = Config(dataset_name=f"{SYSTEM}_randomised")
#: The paper's set-up (its sections 3.1-3.2): every run traces the same two predefined squares at the same pace, with
#: the same payload and friction; runs differ only by their fault and their sensor noise. The fixed values are ours,
#: each inside the randomised range (``docs/staubli_tx60.md``, "The paper preset"): a 3 cm square centred at
#: (0.35, 0, 0.46) m, its plane turned 45 deg and tilted 10 deg about the x axis (so that every joint's reference moves
#: in the 0.1 s after every onset but the 0.4 s rest), the tool untwisted, every side a quarter of its square's 0.4 s;
#: 0.5 kg payload, nominal friction, sigma_q 3e-4 rad and sigma_ee 0.3 mm.
PAPER = Config(
    trajectory=TrajectoryConfig(side_m=(0.03, 0.03), centre_x_m=(0.35, 0.35), centre_y_m=(0.0, 0.0),
                                centre_z_m=(0.46, 0.46), plane_tilt_deg=(10.0, 10.0), plane_tilt_axis_deg=(0.0, 0.0),
                                plane_yaw_deg=(45.0, 45.0), tool_yaw_deg=0.0, fixed_speed_profile=True),
    randomisation=RandomisationConfig(payload_kg=(0.5, 0.5), friction_scale=(1.0, 1.0), noise_q_rad=(3e-4, 3e-4),
                                      noise_ee_m=(3e-4, 3e-4)))
#: The randomisation factors of the gap ablation: factor -> (config section, the fields ``RANDOMISED`` draws it by).
FACTORS = {
    "paths": ("trajectory", ("side_m", "centre_x_m", "centre_y_m", "centre_z_m", "plane_tilt_deg",
                             "plane_tilt_axis_deg", "plane_yaw_deg", "tool_yaw_deg")),
    "speed": ("trajectory", ("side_time_concentration", "fixed_speed_profile")),
    "payload": ("randomisation", ("payload_kg",)),
    "friction": ("randomisation", ("friction_scale",)),
    "noise": ("randomisation", ("noise_q_rad", "noise_ee_m")),
}


def switch_on(config: Config, factor: str, **changes: object) -> Config:
    """``config`` with one factor of :data:`FACTORS` drawn per run as in ``RANDOMISED``, the rest as they are.

    Args:
        config: the starting config (the paper's, for the ablation).
        factor: a key of :data:`FACTORS`.
        **changes: further top-level fields to replace (``dataset_name``, ``runs_per_class``, ...).
    """
    section, names = FACTORS[factor]
    drawn = getattr(RANDOMISED, section)
    part = dataclasses.replace(getattr(config, section), **{n: getattr(drawn, n) for n in names})
    return dataclasses.replace(config, **{section: part}, **changes)


TINY = Config(runs_per_class=1, runs_per_shard=13)
#: Beyond the paper (its section 6), each in its own dataset folder and randomised like ``RANDOMISED``: the lock
#: instant anywhere in 0.05-0.9 s, for onset regression;
ONSET = Config(dataset_name=f"{SYSTEM}_onset", runs_per_class=400, fault=FaultConfig(kind="lock_continuous"))
#: partial faults: stiffening joints and weakened drives at graded severities, from a continuous onset;
PARTIAL = Config(dataset_name=f"{SYSTEM}_partial", runs_per_class=100, fault=FaultConfig(kind="partial"))
#: compound faults: two joints locking at different instants.
COMPOUND = Config(dataset_name=f"{SYSTEM}_compound", runs_per_class=100,
                  fault=FaultConfig(kind="compound", onset_s=(0.05, 0.5)))
PRESETS = {"tiny": TINY, "paper": PAPER, "randomised": RANDOMISED, "onset": ONSET, "partial": PARTIAL,
           "compound": COMPOUND}
#: The gap ablation at full size (the runs of ``paper``): ``paper_plus_<factor>``, into
#: ``staubli_tx60_paper_plus_<factor>``.
PRESETS.update({f"paper_plus_{f}": switch_on(PAPER, f, dataset_name=f"{SYSTEM}_paper_plus_{f}") for f in FACTORS})
#: Tiny versions for tests: ``tiny`` is the randomised arm's; ``tiny_paper``, ``tiny_paper_plus_<factor>``.
PRESETS.update({f"tiny_{name}": dataclasses.replace(PRESETS[name], runs_per_class=1, runs_per_shard=13)
                for name in ("paper", *(f"paper_plus_{f}" for f in FACTORS))})
PRESETS.update({f"tiny_{name}": Config(dataset_name=PRESETS[name].dataset_name, runs_per_class=runs,
                                       runs_per_shard=per_shard, fault=PRESETS[name].fault)
                for name, runs, per_shard in (("onset", 2, 7), ("partial", 1, 13), ("compound", 1, 11))})
#: ``make datasets``: the paper preset, ours, and the gap ablation (about 1-2 min each on 2 workers).
DATASETS = ("paper", "randomised", *(f"paper_plus_{f}" for f in FACTORS))
