"""The real ArmPi FPV condition-monitoring recordings as a dtsim dataset (system ``armpi_real``).

One run = one recorded folder of six ``data_motor_k.csv`` files (k = servo ID), read from the recordings vendored
in ``generators/armpi_fpv/recorded/recordings/`` (public, MIT; see its SOURCE.md) by
:func:`~generators.armpi_fpv.recorded.recordings.read_run` (documented glitches clipped to the authors' ranges and
forward-filled). The runs carry the same 18 channels, names and units as the simulator's bus readings
(``armpi_fpv``), so real and simulated runs enter training the same way. ``step_class`` is 1 where motor 6 carries a
labelled fault; every motor's labels are kept in ``extras/motor_labels`` and the real (irregular) time stamps in
``extras/time_s``. No model is stepped: ``model_xml`` says so.

Example:
    python -m generators generate armpi_real --preset paper --out data/ --seed 0
    python -m generators generate armpi_real --set source_dir=/path/to/a/copy --out data/
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dtsim.config import check_fractions, check_range
from dtsim.system import NO_MODEL, ClassInfo, Extra, Run, Slot
from generators.armpi_fpv import faults
from generators.armpi_fpv.channels import TEMPERATURE_6_CLEAN, bus_channels, sim_classes
from generators.armpi_fpv.config import FaultConfig
from generators.armpi_fpv.kinematics import SERVO_IDS
from generators.armpi_fpv.recorded.recordings import (
    DEFAULT_RUNS,
    DEFAULT_SOURCE,
    NORMAL_RUNS,
    activity,
    description,
    read_run,
)

SYSTEM = "armpi_real"
#: The six short recordings of the ``tiny`` preset: not moving (20240320_152031, 20240320_155664), not moving with
#: motor-6 fault labels on 82 rows (20240425_093699), moving one motor (20240426_141726, _141938, _141980).
TINY_RUNS = tuple(DEFAULT_RUNS[i] for i in (3, 5, 9, 15, 16, 17))
#: Six normal recordings for ``tiny_eq1``: the five short ones of ``tiny`` without a label, then 20240503_164435
#: (143 s, turning motor 6), the test run that carries the injected events.
TINY_EQ1_RUNS = tuple(DEFAULT_RUNS[i] for i in (3, 5, 15, 16, 17, 19))
MODEL_XML = (f"{NO_MODEL}: recorded data from the real Hiwonder ArmPi FPV (sonic160/digital_twin_robot "
             "condition-monitoring runs); no simulation was stepped. The robot's simulated twin is the armpi_fpv "
             "system (assets/mjcf/armpi_fpv/scene.xml). -->\n")


@dataclass(frozen=True)
class Config:
    """Which recordings to import, from where (empty ``source_dir``: the recordings vendored with the package)."""

    dataset_name: str = SYSTEM
    source_dir: str = ""
    runs: tuple[str, ...] = DEFAULT_RUNS
    runs_per_shard: int = 8
    split_fractions: tuple[float, float, float] = (0.70, 0.15, 0.15)
    faults: FaultConfig = field(default_factory=lambda: FaultConfig(kind="none"))

    def __post_init__(self) -> None:
        """Validate."""
        if not self.runs:
            raise ValueError("runs must name at least one recording folder")
        check_range("runs_per_shard", self.runs_per_shard, 1, 100_000)
        check_fractions("split_fractions", self.split_fractions)
        if self.faults.kind not in ("none", "eq1"):
            raise ValueError(f"faults.kind={self.faults.kind!r}: a recording takes none or eq1 (injected)")

    def check_source(self) -> None:
        """Raise ``ValueError`` unless the recordings are there (checked when generating, not when configuring)."""
        root = self.root
        if not root.is_dir():
            raise ValueError(f"source_dir {str(root)!r} is not a folder (set it with --set source_dir=PATH)")
        for run in self.runs:
            if not (root / run).is_dir():
                raise ValueError(f"run folder {run!r} not found under {str(root)!r}")
        for run in self.runs:  # every file is read before anything is written: a bad one stops the import here
            _read(root / run)

    @property
    def root(self) -> Path:
        """The folder holding the recordings."""
        return Path(self.source_dir) if self.source_dir else DEFAULT_SOURCE

    @property
    def n_runs(self) -> int:
        """One run per recording folder."""
        return len(self.runs)


@functools.lru_cache(maxsize=64)
def _read(folder: Path) -> dict:
    """:func:`read_run`, once per folder and process (the import checks every run before writing any)."""
    return read_run(folder)


class _Presets(Mapping):
    """The presets, all from the vendored recordings.

    ``paper`` every 2024 run, ``tiny`` six short ones; ``eq1`` the paper's protocol on the real normal runs (Eq. 1
    injected on motor 6 in the test runs, 20 events, as the simulated ``armpi_fpv`` preset), ``tiny_eq1`` six
    short normal runs with 2 events.
    """

    _runs = {"paper": DEFAULT_RUNS, "tiny": TINY_RUNS, "eq1": NORMAL_RUNS, "tiny_eq1": TINY_EQ1_RUNS}

    def __getitem__(self, name: str) -> Config:
        dataset = {"paper": SYSTEM, "eq1": f"{SYSTEM}_eq1"}.get(name, f"{SYSTEM}_{name}")
        fault = {"eq1": FaultConfig(), "tiny_eq1": FaultConfig(n_events=2, min_gap_s=5.0)}.get(
            name, FaultConfig(kind="none"))
        return Config(runs=self._runs[name], dataset_name=dataset, faults=fault)

    def __iter__(self):
        return iter(self._runs)

    def __len__(self) -> int:
        return len(self._runs)


PRESETS = _Presets()
DATASETS = ("paper", "eq1")
EXTRAS = [
    Extra("time_s", "s", "(n_steps,) float64: the recorded time stamps from the run's first sample (the robot's "
          "clock; the rows are 0.1 s apart only nominally)"),
    Extra("motor_labels", "1", "(n_steps, 6) int8: the operators' fault label of every servo (0/1; -1 where the "
          "file has no label), columns servo IDs 1..6", columns=tuple(f"servo_{k}" for k in SERVO_IDS)),
]


class Generator:
    """Imports recordings as runs (deterministic: the run's random stream is not used)."""

    split_policy = "chronological"  # the runs are in recording order

    def __init__(self, config: Config):
        """Describe channels and classes like the simulator does; the recordings must be present."""
        config.check_source()
        self.config = config
        self.n_runs = config.n_runs
        self.dt = 0.1
        self.eq1 = config.faults.kind == "eq1"
        if self.eq1:  # the simulated Eq. 1 dataset's classes: class 1 motor6_overheat
            self.classes = sim_classes("eq1")
        else:
            self.classes = [ClassInfo(0, "normal", {"kind": "none"}),
                            ClassInfo(1, "motor6_fault", {"kind": "recorded", "joint": "servo_6"})]
        self.channels = bus_channels("recorded (glitches filled)", "data_motor_{k}.csv:{quantity}")
        self.default_inputs = [c.name for c in self.channels]
        self.extras_spec = list(EXTRAS) + ([TEMPERATURE_6_CLEAN] if self.eq1 else [])

    def model_xml(self, n_runs: int = 1) -> str:
        """No model was stepped: an XML comment saying so (:data:`dtsim.system.NO_MODEL`)."""
        return MODEL_XML

    def run(self, run_index: int, rng: np.random.Generator, slot: Slot) -> Run:
        """Read recording ``run_index`` (``rng`` and ``slot`` do not change what a recording holds)."""
        folder = self.config.runs[run_index]
        data = _read(self.config.root / folder)
        n = data["time"].shape[0]
        labels = data["label"]
        step_class = (labels[:, 5] > 0).astype(np.int16)
        text = description(self.config.root / folder)
        fault: dict = {"kind": "none"}
        if step_class.any() and not self.eq1:
            onset = int(np.flatnonzero(step_class)[0])
            fault = {"kind": "recorded", "joint": "servo_6", "onset_index": onset, "onset_time": onset * self.dt,
                     "severity": 1.0, "n_samples": int(step_class.sum())}
        temperature, extras = data["temperature"], {}
        if self.eq1:  # the paper's protocol: Eq. 1 on motor 6 of the test runs, labels = the injected samples
            temperature, step_class, fault, clean = self._inject(run_index, slot, temperature, rng)
            if step_class.any():  # like the simulated runs: only runs with events carry it
                extras[TEMPERATURE_6_CLEAN.name] = clean
        channels = np.concatenate([data["position"], data["voltage"], temperature], axis=1)
        params = {"folder": folder, "description": text, "activity": activity(text),
                  "labelled": data["labelled"], "normal": data["labelled"] and not (labels > 0).any(),
                  "motor6_fault": bool(step_class.any()),
                  "faulty_motors": [k for k in SERVO_IDS if (labels[:, k - 1] > 0).any()],
                  "time_notes": data["notes"],
                  "duration_s": float(data["time"][-1] - data["time"][0]),
                  "n_glitches": data["n_glitches"].tolist()}
        if self.eq1:
            params["injected_events"] = len(fault.get("events", []))
        return Run(run_index=run_index, time=np.arange(n) * self.dt, channels=channels, step_class=step_class,
                   class_id=int(step_class.any()), fault=fault, params=params,
                   extras={"time_s": data["time"] - data["time"][0], "motor_labels": labels, **extras})

    def _inject(self, run_index: int, slot: Slot, temperature: np.ndarray,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict, np.ndarray]:
        """Eq. 1 events on a copy of the recorded temperatures, exactly as the simulated ``eq1`` preset does.

        The test runs share ``faults.n_events`` in proportion to their length (largest remainder; the runs are
        short and unequal, so the simulator's round-robin would crowd the short ones). The chronological split
        puts the test runs last, so the test run of rank r is run ``n_runs - n_in_split + r``. The profile is
        added to the recorded motor-6 temperature and the result read like the sensor (1 degC steps).

        Returns:
            temperatures (n, 6) degC, step_class (n,), the fault record, the motor-6 temperature before (n,).
        """
        cfg = self.config.faults
        temps = temperature.astype(float).copy()
        step_class = np.zeros(temps.shape[0], dtype=np.int16)
        count = 0
        if slot.split == "test" and cfg.n_events:
            first = self.n_runs - slot.n_in_split
            room = [max(_read(self.config.root / self.config.runs[i])["time"].size - faults.FIRST_ONSET, 1)
                    for i in range(first, self.n_runs)]
            count = int(_shares(cfg.n_events, np.asarray(room, dtype=float))[run_index - first])
        events = faults.draw_events(cfg, count, temps.shape[0], self.dt, np.random.default_rng(rng.integers(2**63)))
        clean = faults.inject_eq1(temps, events, step_class)
        return np.round(temps), step_class, faults.fault_record("eq1", events, self.dt), clean


def _shares(total: int, weights: np.ndarray) -> np.ndarray:
    """``total`` split in proportion to ``weights`` (largest remainder, ties to the earlier run): (len,) int."""
    exact = total * weights / weights.sum()
    out = np.floor(exact).astype(int)
    order = np.argsort(-(exact - out), kind="stable")
    out[order[:total - out.sum()]] += 1
    return out
