"""What a system's generator returns for one run, and how it describes its channels and classes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SPLITS = ("train", "valid", "test")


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
