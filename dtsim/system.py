"""The system contract: what a system module provides, what its generator returns for one run, and the checks.

A *system* is a module (or package) registered in ``generators/__init__.py`` that defines:

- ``SYSTEM``: its registry name (equal to its registry key);
- ``Config``: a frozen dataclass with ``dataset_name``, ``n_runs``, ``runs_per_shard`` and ``split_fractions``;
- ``PRESETS``: preset name -> ``Config`` (at least ``tiny``, for tests) and ``DATASETS``: the presets that
  ``make datasets`` builds;
- ``Generator``: constructed from a ``Config``, building nothing heavy, and satisfying :class:`Generator`.

The engine (:mod:`dtsim.generation.dataset`) plans the runs: it decides every run's split (by the generator's
``split_policy``) and hands each run a :class:`Slot`, so no generator recomputes a split. The generator owns the
physics and returns :class:`Run` objects; the engine owns seeding, writing, parallelism and progress.
:func:`check_system` checks a module against this contract; the tests run it over the whole registry.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

import numpy as np

SPLITS = ("train", "valid", "test")

#: How the planner assigns runs to splits: ``stratified`` by the class each run is planned to have (needs
#: ``Generator.class_of``), ``chronological`` (runs are in time order by run index: train < valid < test in time),
#: ``random`` (a seeded permutation, for systems whose run class is known only after simulating).
SPLIT_POLICIES = ("stratified", "chronological", "random")

#: How ``model_xml`` of a system that steps no model begins (e.g. recordings of a real robot imported as a dataset):
#: an XML comment saying so, never a model that was not stepped.
NO_MODEL = "<!-- no model"


@dataclass(frozen=True)
class Channel:
    """One recorded signal: a column of ``Run.channels``.

    Attributes:
        name: unique channel name, e.g. ``q_1``.
        unit: SI unit string, e.g. ``rad``.
        description: what the signal is.
        source: where it comes from in the model (MJCF element or model quantity).
        group: channel family (``q``, ``ee_pos`` ...), so training can pick inputs by family.
    """

    name: str
    unit: str
    description: str
    source: str
    group: str


@dataclass(frozen=True)
class ClassInfo:
    """One label class: its id, a short name and the fault it stands for (JSON-compatible)."""

    class_id: int
    name: str
    fault: dict[str, Any]


@dataclass(frozen=True)
class Extra:
    """One further array a run carries besides its channels, written under ``extras/<name>`` with these attributes.

    Attributes:
        name: array name (unique within a system).
        unit: unit of every element, or ``"mixed"`` when ``columns`` carry their own units.
        description: what the array holds, including its shape (e.g. ``(12,) Table 4 features``).
        columns: names of the entries along the last axis (empty when the entries are not named).
        column_units: unit of each entry of ``columns`` (empty when ``unit`` covers them all).
    """

    name: str
    unit: str
    description: str
    columns: tuple[str, ...] = ()
    column_units: tuple[str, ...] = ()

    def attrs(self) -> dict[str, str]:
        """HDF5 attributes of the array (lists as JSON)."""
        return {"unit": self.unit, "description": self.description, "columns": json.dumps(list(self.columns)),
                "column_units": json.dumps(list(self.column_units))}


@dataclass(frozen=True)
class Slot:
    """Where the planner put a run: its split and its position among the dataset's runs of that split.

    Attributes:
        split: ``train``, ``valid`` or ``test``.
        rank: 0-based position of the run among the runs of ``split``, in run-index order.
        n_in_split: number of runs in ``split`` in the whole dataset.
    """

    split: str
    rank: int
    n_in_split: int


@dataclass
class Run:
    """One simulated run as plain arrays plus metadata.

    Attributes:
        run_index: position of the run in the dataset (also its seed key).
        time: (n_steps,) float64, s, recording instants.
        channels: (n_steps, n_channels) float32, in the units of the generator's channel list.
        step_class: (n_steps,) int16, class id of every step (nominal before a fault onset, the fault class after).
        class_id: class of the run as a whole (the fault it carries, 0 when nominal).
        fault: JSON-compatible fault description: kind, joint, onset_time, onset_index, severity.
        termination: ``{"status": "completed"}`` or ``{"status": "truncated", "reason": ...}``.
        params: JSON-compatible randomised parameters of this run (what makes two runs of a class differ).
        extras: further arrays of the run (per step or per run, e.g. features), written under ``extras/<name>``.
        replay: channel name -> name of the MJCF joint whose position (rad, or m for a slide joint) the channel
            records, in the model of the run's shard (``/meta/mjcf_xml``); what ``python -m dtsim render`` replays.
            Empty when the run has nothing to replay (e.g. recordings of a system without a model).
    """

    run_index: int
    time: np.ndarray
    channels: np.ndarray
    step_class: np.ndarray
    class_id: int
    fault: dict[str, Any]
    termination: dict[str, Any] = field(default_factory=lambda: {"status": "completed"})
    params: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    replay: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Normalise dtypes and check shapes, so every generator hands the writer the same layout."""
        self.time = np.asarray(self.time, dtype=np.float64)
        self.channels = np.asarray(self.channels, dtype=np.float32)
        self.step_class = np.asarray(self.step_class, dtype=np.int16)
        n_steps = self.time.shape[0]
        if self.channels.ndim != 2 or self.channels.shape[0] != n_steps or self.step_class.shape != (n_steps,):
            raise ValueError(
                f"run {self.run_index}: time {self.time.shape}, channels {self.channels.shape} and "
                f"step_class {self.step_class.shape} disagree"
            )


def channel_dicts(channels: list[Channel]) -> list[dict[str, str]]:
    """Channels as plain dicts (for JSON metadata)."""
    return [dataclasses.asdict(c) for c in channels]


# --------------------------------------------------------------------------------------------------- contract


@runtime_checkable
class Generator(Protocol):
    """What the engine needs of a system's generator (constructed as ``Generator(config)``, nothing heavy built).

    Attributes:
        config: the validated config it was made from.
        n_runs: runs in the dataset (equals ``config.n_runs``).
        dt: s, recording interval (the time between two rows of ``Run.channels``).
        channels: the recorded signals, in column order.
        classes: the label classes, ids 0 .. n-1 (0 nominal).
        default_inputs: channel names a model uses by default.
        extras_spec: every array a run may carry under ``Run.extras``, with its unit and column names.
        split_policy: one of :data:`SPLIT_POLICIES`; ``stratified`` systems also define ``class_of(run_index)``,
            the class run ``run_index`` is planned to have (it must equal the class of the run it makes).

    Optional methods: ``run_batch`` (:class:`BatchGenerator`) and ``nominal_twin(run_index, rng, slot) -> Run``:
    run ``run_index`` made from the same stream with its fault removed (same draws, so the same trajectory and
    noise, and arrays equal to the run's own before its onset); ``python -m generators render --compare-nominal`` shows
    it beside the run, and refuses for a system without it.
    """

    config: Any
    n_runs: int
    dt: float
    channels: Sequence[Channel]
    classes: Sequence[ClassInfo]
    default_inputs: Sequence[str]
    extras_spec: Sequence[Extra]
    split_policy: str

    def model_xml(self, n_runs: int = 1) -> str:
        """The compiled, self-contained MJCF that steps ``n_runs`` runs at once (a shard's runs).

        Stored as the shard's ``/meta/mjcf_xml``; a system without a model returns a text that says so.
        """
        ...

    def run(self, run_index: int, rng: np.random.Generator, slot: Slot) -> Run:
        """Simulate run ``run_index`` with its own random stream, placed by the planner at ``slot``."""
        ...


@runtime_checkable
class BatchGenerator(Generator, Protocol):
    """A generator that simulates several runs in one model; each run's arrays equal those of ``run`` alone."""

    def run_batch(self, run_indices: list[int], rngs: list[np.random.Generator], slots: list[Slot]) -> list[Run]:
        """The runs ``run_indices`` (same order), with their streams and slots."""
        ...


_CONFIG_FIELDS = ("dataset_name", "n_runs", "runs_per_shard", "split_fractions")
_GENERATOR_ATTRS = ("config", "n_runs", "dt", "channels", "classes", "default_inputs", "extras_spec",
                    "split_policy")


def check_system(key: str, module: ModuleType) -> list[str]:
    """Check a registered system module against the contract; return the problems found (empty when it holds).

    Args:
        key: the module's registry key.
        module: the imported system module.
    """
    missing = [f"{key}: no {a}" for a in ("Config", "PRESETS", "DATASETS", "Generator") if not hasattr(module, a)]
    if missing:
        return missing
    name = getattr(module, "SYSTEM", None)
    problems = [] if name == key else [f"{key}: SYSTEM is {name!r}, not its registry key"]
    config_type = module.Config
    if not (dataclasses.is_dataclass(config_type) and config_type.__dataclass_params__.frozen):
        problems.append(f"{key}: Config is not a frozen dataclass")
    presets = module.PRESETS
    if not isinstance(presets, Mapping) or "tiny" not in presets:
        return problems + [f"{key}: PRESETS is not a mapping with a 'tiny' preset"]
    problems += [f"{key}: DATASETS names {p!r}, not a preset" for p in module.DATASETS if p not in presets]
    for preset_name in presets:
        config = presets[preset_name]
        if not isinstance(config, config_type):
            problems.append(f"{key}: preset {preset_name!r} is not a {config_type.__name__}")
            continue
        problems += [f"{key}: Config has no {f!r}" for f in _CONFIG_FIELDS if not hasattr(config, f)]
    if problems:
        return problems
    problems += [f"{key}: {p}" for p in _check_generator(module.Generator(presets["tiny"]))]
    return problems


def _check_generator(gen: Any) -> list[str]:
    problems = [f"generator has no {a!r}" for a in _GENERATOR_ATTRS if not hasattr(gen, a)]
    if problems:
        return problems
    if not isinstance(gen, Generator):
        problems.append("generator lacks model_xml or run")
    if gen.n_runs != gen.config.n_runs:
        problems.append(f"n_runs {gen.n_runs} != config.n_runs {gen.config.n_runs}")
    if not gen.dt > 0:
        problems.append(f"dt={gen.dt!r} is not positive")
    if gen.split_policy not in SPLIT_POLICIES:
        problems.append(f"split_policy {gen.split_policy!r} is not one of {SPLIT_POLICIES}")
    elif gen.split_policy == "stratified" and not callable(getattr(gen, "class_of", None)):
        problems.append("a stratified system needs class_of(run_index)")
    ids = [c.class_id for c in gen.classes]
    if ids != list(range(len(ids))):
        problems.append(f"class ids {ids} are not 0 .. {len(ids) - 1} in order")
    names = [c.name for c in gen.channels]
    if len(set(names)) != len(names) or not all(c.unit for c in gen.channels):
        problems.append("channel names are not unique or a channel has no unit")
    if not set(gen.default_inputs) <= set(names):
        problems.append(f"default inputs {sorted(set(gen.default_inputs) - set(names))} are not channels")
    extra_names = [e.name for e in gen.extras_spec]
    if len(set(extra_names)) != len(extra_names) or not all(e.unit for e in gen.extras_spec):
        problems.append("extras names are not unique or an extra has no unit")
    for e in gen.extras_spec:
        if e.column_units and len(e.column_units) != len(e.columns):
            problems.append(f"extra {e.name!r}: {len(e.column_units)} column units for {len(e.columns)} columns")
    return problems
