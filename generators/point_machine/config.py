"""Configuration of the point-machine systems: the machines, their loads, the fault classes, the artefacts.

Every number of the paper (*Predictive maintenance of railway point machines using digital twin and deep
learning*, "the paper" below) enters here, with the equation or table it comes from; every value the paper does
not give is marked "chosen" and explained in ``assets/mjcf/point_machine/README.md``.

:class:`Plant` holds what the curve dataset (:class:`Config`, this module) and the degradation sequences
(:mod:`generators.point_machine.degradation`) share: motor, machine types, load profile, artefacts, robustness
measures and the simulation settings. Both dataset configs extend it, so an override such as
``--set artefacts.emi=false`` has the same path in both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from dtsim.config import STORED_UNLESS_DEFAULT, check_fractions, check_interval, check_range, check_record_rate

SYSTEM = "point_machine"
CLASS_NAMES = ("C1_normal", "C2_friction", "C3_obstruction", "C4_electrical", "C5_misadjustment")
FAULT_KINDS = ("none", "increased_friction", "obstruction", "electrical_degradation", "misadjustment")
#: Integrators of the numba cycle kernel: the paper's RK4 and the exponential ETD2RK / ETDRK4 of ``stiff.py``.
INTEGRATORS = ("rk4", "etd2", "etd4")
#: lambda * dt where classical RK4 leaves its stability region on the negative real axis (2.785), with a margin.
RK4_STABLE_STEP = 2.6


def _check_intervals(prefix: str, config: object) -> None:
    """Validate every ``(low, high)`` tuple field of a config dataclass as an interval in [0, 1e4]."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, tuple):
            check_interval(f"{prefix}.{f.name}", value, 0.0, 1e4)


@dataclass(frozen=True)
class MotorConfig:
    """DC series motor: the paper's Eq. 5-6 values and the magnetisation curve of its field (README, "Series field")."""

    supply_v: float = 160.0
    ra_ohm: float = 2.8  # armature at 20 degC, +0.00393/degC
    rf_ohm: float = 1.4
    la_h: float = 0.015
    ke: float = 0.42  # V*s/rad at the rated current
    kt: float = 0.42  # N*m/A at the rated current
    rotor_inertia_kgm2: float = 5e-4  # chosen: a 0.3 kW DC motor rotor (README, "Inertia")
    rated_current_a: float = 1.9  # current at which Ke and Kt hold (README "Series field")
    saturation_ratio: float = 2.0  # tanh curve only (knee_ratio 0): flux saturates at this multiple of the rated flux
    knee_ratio: float = 1.0  # Froehlich's knee I_k / I_n: the rated point at the knee (README "Series field")
    line_ohm: float = 11.7  # supply cable, post to machine and back (README "Supply line"; stated estimate)
    line_h: float = 3e-4  # its loop inductance, H (stated estimate)

    def __post_init__(self) -> None:
        """Validate."""
        for name in ("supply_v", "ra_ohm", "rf_ohm", "la_h", "ke", "kt", "rotor_inertia_kgm2", "rated_current_a"):
            check_range(f"motor.{name}", getattr(self, name), 1e-9, 1e4)
        check_range("motor.saturation_ratio", self.saturation_ratio, 1.0, 100.0)
        if self.knee_ratio != 0.0:
            check_range("motor.knee_ratio", self.knee_ratio, 0.05, 100.0)
        check_range("motor.line_ohm", self.line_ohm, 0.0, 1e3)
        check_range("motor.line_h", self.line_h, 0.0, 1.0)


@dataclass(frozen=True)
class MachineConfig:
    """One machine type: gear, throw mechanism, stroke, moving mass and the C1 load anchors (Table 2)."""

    name: str = "SP-6M"
    gear_ratio: float = 35.0
    gear_efficiency: float = 0.45
    throw_m_per_rad: float = 4.02e-3  # rod travel per output-shaft radian (chosen: a C1 SP-6M throw lasts 5.0 s)
    stroke_m: float = 0.154
    moving_mass_kg: float = 150.0
    output_inertia_kgm2: float = 0.008  # the paper's J, on the worm-gear output shaft (README, "Inertia")
    load_scale: float = 1.0  # all load anchors x this
    share: float = 0.5  # fraction of the records of this type

    def __post_init__(self) -> None:
        """Validate."""
        check_range("machine.gear_ratio", self.gear_ratio, 1.0, 1000.0)
        check_range("machine.gear_efficiency", self.gear_efficiency, 0.05, 1.0)
        check_range("machine.throw_m_per_rad", self.throw_m_per_rad, 1e-4, 0.1)
        check_range("machine.stroke_m", self.stroke_m, 0.05, 0.5)
        check_range("machine.moving_mass_kg", self.moving_mass_kg, 1.0, 1e4)
        check_range("machine.output_inertia_kgm2", self.output_inertia_kgm2, 0.0, 100.0)
        check_range("machine.load_scale", self.load_scale, 0.1, 10.0)
        check_range("machine.share", self.share, 0.0, 1.0)


SP_6M = MachineConfig()
#: VG-32: no public parameters; a slower, slightly heavier machine (README, "Machine types").
VG_32 = MachineConfig(name="VG-32", throw_m_per_rad=3.80e-3, stroke_m=0.152, moving_mass_kg=180.0, load_scale=1.08)


@dataclass(frozen=True)
class LoadConfig:
    """The C1 load profile (Table 2, output-shaft N*m) and the rail-chair friction (Eq. 7)."""

    unlock_nm: tuple[float, float] = (18.0, 22.0)
    peak_nm: tuple[float, float] = (25.0, 32.0)
    steady_nm: tuple[float, float] = (12.0, 16.0)
    lock_nm: tuple[float, float] = (15.0, 20.0)
    phase_ends: tuple[float, float, float] = (0.15, 0.30, 0.85)  # stroke fractions where phases I, II, III end
    peak_at: float = 0.20  # stroke fraction of the Phase II maximum
    coulomb_nm: float = 0.15
    static_nm: float = 0.28
    stribeck_speed: float = 0.5  # rad/s of the output shaft
    viscous_nms: float = 0.005
    reverse_scale: float = 0.93  # loads of the reverse throw (chosen)
    anchor_shift: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # per phase; Generator B: +-15 %

    def __post_init__(self) -> None:
        """Validate."""
        for name in ("unlock_nm", "peak_nm", "steady_nm", "lock_nm"):
            check_interval(f"load.{name}", getattr(self, name), 0.0, 500.0)
        if not 0 < self.phase_ends[0] < self.peak_at < self.phase_ends[1] < self.phase_ends[2] < 1:
            raise ValueError(f"load.phase_ends={self.phase_ends!r} and peak_at={self.peak_at!r} must increase "
                             "in (0, 1)")
        for name in ("coulomb_nm", "static_nm", "stribeck_speed", "viscous_nms", "reverse_scale"):
            check_range(f"load.{name}", getattr(self, name), 0.0, 100.0)


@dataclass(frozen=True)
class ClassConfig:
    """Table 2 of the paper: how each fault class modifies the nominal model (uniform ranges)."""

    friction_scale: tuple[float, float] = (1.3, 1.6)  # C2: all load anchors
    viscous_scale: tuple[float, float] = (1.5, 2.5)  # C2: beta
    obstruction_nm: tuple[float, float] = (40.0, 65.0)  # C3: spike peak
    obstruction_s: tuple[float, float] = (0.1, 0.4)  # C3: spike duration at the nominal throw speed
    stall_nm: float = 70.0  # C3: the clutch slips above this output torque: the machine stalls
    ra_increase: tuple[float, float] = (0.15, 0.40)  # C4
    contact_ohm: tuple[float, float] = (0.3, 0.8)  # C4: R_c0
    contact_noise_ohm: tuple[float, float] = (0.1, 0.3)  # C4: R_c1
    contact_band_hz: tuple[float, float] = (50.0, 200.0)  # C4: band of n(t)
    supply_drop: tuple[float, float] = (0.06, 0.12)  # C4: "the supply voltage reduced" (range chosen)
    stroke_error: tuple[float, float] = (0.05, 0.12)  # C5: +- from nominal
    lock_increase: tuple[float, float] = (0.3, 0.6)  # C5: Phase IV torque
    steady_rise: tuple[float, float] = (0.2, 0.4)  # C5: Phase III torque rises by this across the phase (chosen)
    brush_arc_v: float = 15.0  # C4, not in Table 2: arc voltage of a brush off the commutator, V (0: no arcing)
    brush_lift: tuple[float, float] = (0.05, 0.30)  # C4: fraction of each brush passage off the commutator

    def __post_init__(self) -> None:
        """Validate."""
        _check_intervals("classes", self)
        check_range("classes.stall_nm", self.stall_nm, 1.0, 1e4)
        check_range("classes.brush_arc_v", self.brush_arc_v, 0.0, 1e3)
        if self.brush_lift[1] >= 1.0:
            raise ValueError(f"classes.brush_lift={self.brush_lift!r} must stay below 1 (a fraction of the time)")


@dataclass(frozen=True)
class ArtefactConfig:
    """Table 3 of the paper; every artefact can be switched off without changing anything else of a record."""

    emi: bool = True
    emi_amplitude: tuple[float, float] = (0.02, 0.08)  # per harmonic (50/100/150 Hz), of the running current
    sags: bool = True
    sag_depth: tuple[float, float] = (0.05, 0.12)
    sag_s: tuple[float, float] = (0.3, 1.5)
    temperature: bool = True
    lubricant_shift: tuple[float, float] = (0.03, 0.07)  # load shift below -10 degC / above +35 degC
    vibration: bool = True
    vibration_share: float = 0.15
    vibration_band_hz: tuple[float, float] = (20.0, 80.0)
    vibration_nm: tuple[float, float] = (1.0, 4.0)  # rms output torque at full train speed
    supply: bool = True
    remote_share: float = 0.3  # records from remote stations (drift and spikes)
    supply_drift: tuple[float, float] = (0.03, 0.05)
    supply_spike: tuple[float, float] = (0.05, 0.15)
    supply_spike_s: tuple[float, float] = (0.002, 0.005)
    sensor: bool = True
    adc_bits: int = 12
    snr_db: tuple[float, float] = (35.0, 45.0)
    outlier_probability: float = 0.005

    def __post_init__(self) -> None:
        """Validate."""
        _check_intervals("artefacts", self)
        for name in ("vibration_share", "remote_share", "outlier_probability"):
            check_range(f"artefacts.{name}", getattr(self, name), 0.0, 1.0)
        check_range("artefacts.adc_bits", self.adc_bits, 4, 24)

    def all_off(self) -> ArtefactConfig:
        """The same config with every artefact switched off."""
        return dataclasses.replace(self, emi=False, sags=False, temperature=False, vibration=False, supply=False,
                                   sensor=False)


#: The artefact switches of :class:`ArtefactConfig` (its boolean fields), in the order of its fields.
ARTEFACT_SWITCHES = tuple(f.name for f in dataclasses.fields(ArtefactConfig) if isinstance(f.default, bool))


@dataclass(frozen=True)
class AblationConfig:
    """What an artefact-ablation set is, for whoever reads it (empty in a dataset that is not one).

    An ablation set (``generators.point_machine.ablation``) is the test records of a source dataset regenerated with
    the same root seed and some artefacts switched off; its manifest's ``runs`` is the run range it covers.

    Attributes:
        variant: the set's variant name ("" for a dataset that is not an ablation set).
        off: the artefact switches (``artefacts.<name>``) the set turned off.
        source: the dataset name of the source dataset.
        max_runs: > 0: the set covers the first ``max_runs`` test records of the source; 0: all of them.
    """

    variant: str = ""
    off: tuple[str, ...] = ()
    source: str = ""
    max_runs: int = 0

    def __post_init__(self) -> None:
        """Validate."""
        if bool(self.variant) != bool(self.off) or bool(self.variant) != bool(self.source):
            raise ValueError(f"ablation={self!r}: variant, off and source are all given (an ablation set) or none")
        unknown = sorted(set(self.off) - set(ARTEFACT_SWITCHES))
        if unknown:
            raise ValueError(f"ablation.off names {unknown[0]!r}, not an artefact switch "
                             f"({', '.join(ARTEFACT_SWITCHES)})")
        check_range("ablation.max_runs", self.max_runs, 0, 10**9)


@dataclass(frozen=True)
class RobustnessConfig:
    """The paper's three anti-overfitting measures."""

    ra_spread: float = 0.12
    efficiency_spread: float = 0.08
    friction_spread: float = 0.15  # T_c and T_s
    anchor_spread: float = 0.10
    blur_share: float = 0.08  # records drawn from the overlap zones between classes
    phase_jitter: tuple[float, float] = (0.08, 0.15)  # phase boundaries move by +- this fraction

    def __post_init__(self) -> None:
        """Validate."""
        for name in ("ra_spread", "efficiency_spread", "friction_spread", "anchor_spread", "blur_share"):
            check_range(f"robustness.{name}", getattr(self, name), 0.0, 0.5)
        check_interval("robustness.phase_jitter", self.phase_jitter, 0.0, 0.5)


@dataclass(frozen=True)
class Plant:
    """What every point-machine dataset shares: the machines, their loads and artefacts, and how they are simulated.

    Attributes:
        physics_dt_s: s, integration step (the paper's RK4 at 0.1 ms).
        integrator: ``rk4`` (the paper's classical Runge-Kutta; explicit, unstable above ~0.7 ms), ``etd2`` or
            ``etd4`` (the exponential Runge-Kutta methods of ``generators.point_machine.stiff``, stable at 1 ms;
            numba cycle kernel only, so the degradation sequences, not the MuJoCo curves).
        record_rate_hz: Hz, recording rate (the paper's 1 kHz).
        max_duration_s: s, longest record (tables of artefacts are drawn at this length).
        tail_s: s, recording goes on this long after the detection contact opens.
        stall_timeout_s: s, the control circuit cuts a machine that has not moved for this long.
        period_days: days, operating period over which the records are spread.
        ambient_c: degC, (mean, seasonal amplitude, daily amplitude, noise std) of the ambient temperature.
        latch_contact: once the detection contact has opened it keeps the motor circuit open (a real contact does;
            False: an unlatched contact, whose end-stop rebound re-energises the motor for a few ms).
    """

    physics_dt_s: float = 1e-4
    integrator: str = "rk4"
    record_rate_hz: float = 1000.0
    max_duration_s: float = 9.0
    tail_s: float = 0.1
    stall_timeout_s: float = 0.3
    period_days: float = 730.0
    ambient_c: tuple[float, float, float, float] = (8.0, 14.0, 5.0, 2.0)
    latch_contact: bool = True
    motor: MotorConfig = field(default_factory=MotorConfig)
    machines: tuple[MachineConfig, ...] = (SP_6M, VG_32)
    load: LoadConfig = field(default_factory=LoadConfig)
    artefacts: ArtefactConfig = field(default_factory=ArtefactConfig)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)

    def __post_init__(self) -> None:
        """Validate."""
        check_range("physics_dt_s", self.physics_dt_s, 1e-5, 2e-3)
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator={self.integrator!r} must be one of {INTEGRATORS}")
        check_record_rate("record_rate_hz", self.record_rate_hz, self.physics_dt_s)
        check_range("max_duration_s", self.max_duration_s, 1.0, 60.0)
        check_range("tail_s", self.tail_s, 0.0, 1.0)
        check_range("stall_timeout_s", self.stall_timeout_s, 0.01, 10.0)
        check_range("period_days", self.period_days, 1.0, 1e5)
        if not self.machines or abs(sum(m.share for m in self.machines) - 1.0) > 1e-9:
            raise ValueError("machines: shares must sum to 1")
        if self.integrator == "rk4" and self.physics_dt_s * self.current_rate_bound_per_s() > RK4_STABLE_STEP:
            raise ValueError(
                f"physics_dt_s={self.physics_dt_s!r} with motor.la_h={self.motor.la_h!r}, motor.line_h="
                f"{self.motor.line_h!r}: RK4 is unstable above {RK4_STABLE_STEP / self.current_rate_bound_per_s():.3g}"
                f" s here (the current decays at up to {self.current_rate_bound_per_s():.0f} 1/s)")

    def current_rate_bound_per_s(self) -> float:
        """1/s, a bound on the current's decay rate |d(dI/dt)/dI| = (R + K_e omega phi'(I)) / L (the stiff term).

        R at its largest (+40 degC, +12 % spread, +40 % C4 increase, the line included) and the motional term
        K_e omega phi'(I) = E phi'(I) / phi(I) <= E / I (both field curves: I phi' / phi <= 1) at the rated current and
        the highest supply (+15 %). Measured on 150 paper curves with the circuit closed: at most half of it.
        """
        mo = self.motor
        r_max = mo.ra_ohm * 1.08 * 1.12 * 1.4 + mo.rf_ohm + mo.line_ohm
        return (r_max + 1.15 * mo.supply_v / mo.rated_current_a) / (mo.la_h + mo.line_h)

    @property
    def n_table(self) -> int:
        """Samples of a record-length time table (artefacts, noise): one per recording interval, both ends."""
        return int(round(self.max_duration_s * self.record_rate_hz)) + 1

    @property
    def stride(self) -> int:
        """Physics steps per recording interval."""
        return int(round(1.0 / (self.record_rate_hz * self.physics_dt_s)))


@dataclass(frozen=True)
class Config(Plant):
    """The curve dataset: one switching cycle per run, five condition classes (defaults: Generator A, the paper's).

    Attributes:
        dataset_name: folder name of the dataset.
        class_counts: records of C1 .. C5 (the paper: 2000/900/500/800/800).
        runs_per_shard: records per shard (simulated together in one model).
        split_fractions: (train, valid, test).
        split_policy: ``chronological`` (the paper: every test record after every training record) or
            ``stratified`` (by class).
        classes: how the fault classes modify the nominal machine (Table 2).
        ablation: what this dataset is as an artefact-ablation set (empty, and then not stored, when it is not one).
    """

    dataset_name: str = SYSTEM
    class_counts: tuple[int, int, int, int, int] = (2000, 900, 500, 800, 800)
    runs_per_shard: int = 100
    split_fractions: tuple[float, float, float] = (0.70, 0.15, 0.15)
    split_policy: str = "chronological"
    classes: ClassConfig = field(default_factory=ClassConfig)
    ablation: AblationConfig = field(default_factory=AblationConfig, metadata=STORED_UNLESS_DEFAULT)

    def __post_init__(self) -> None:
        """Validate."""
        super().__post_init__()
        if self.integrator != "rk4":
            raise ValueError(f"integrator={self.integrator!r}: the curves are stepped by MuJoCo's RK4; only the "
                             "degradation sequences' numba kernel has another integrator")
        if self.split_policy not in ("chronological", "stratified"):
            raise ValueError(f"split_policy={self.split_policy!r} must be chronological or stratified")
        if len(self.class_counts) != 5 or min(self.class_counts) < 0 or sum(self.class_counts) < 1:
            raise ValueError(f"class_counts={self.class_counts!r} must be 5 non-negative counts, not all zero")
        check_range("runs_per_shard", self.runs_per_shard, 1, 100_000)
        check_fractions("split_fractions", self.split_fractions)
        still_on = [name for name in self.ablation.off if getattr(self.artefacts, name)]
        if still_on:
            raise ValueError(f"ablation.off names artefacts.{still_on[0]}, which is on")

    @property
    def n_runs(self) -> int:
        """Curves in the dataset."""
        return sum(self.class_counts)


PAPER = Config()
TINY = Config(class_counts=(4, 2, 2, 2, 2), runs_per_shard=6)
#: Generator B, for cross-generator validation (the paper's "Cross-generator validation": R_a 3.2 ohm, K_e 0.38,
#: n 40, eta 0.42, load anchors shifted by +-15 %); K_t = K_e and the sign of each phase's shift are chosen.
GENERATOR_B_MOTOR = dataclasses.replace(MotorConfig(), ra_ohm=3.2, ke=0.38, kt=0.38)
PAPER_B = Config(
    dataset_name="point_machine_b", class_counts=(300, 135, 75, 120, 120),
    motor=GENERATOR_B_MOTOR,
    machines=tuple(dataclasses.replace(m, gear_ratio=40.0, gear_efficiency=0.42) for m in (SP_6M, VG_32)),
    load=dataclasses.replace(LoadConfig(), anchor_shift=(1.15, 0.85, 1.15, 0.85)),
)
TINY_B = dataclasses.replace(PAPER_B, class_counts=(2, 1, 1, 1, 1), runs_per_shard=6)
PRESETS = {"tiny": TINY, "paper": PAPER, "tiny_b": TINY_B, "paper_b": PAPER_B}
#: The presets ``make datasets`` builds (each its own dataset under data/).
DATASETS = ("paper", "paper_b")
