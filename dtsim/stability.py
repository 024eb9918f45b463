"""Unstable physics never passes as data: the marker of an unstable run and the checks that set it.

A generator whose run is not physically trustworthy (MuJoCo warned: NaN, Inf or huge accelerations; or a quantity
left its physically possible range: a rod beyond its stroke, a joint faster than its drive can turn it) returns the
run as it is, arrays untouched, with ``termination = unstable_termination([...messages...])``. The engine
(:mod:`dtsim.generation.dataset`) also marks every run with non-finite channels, counts unstable runs per shard in
the manifest (``n_unstable``) and fails the generation unless ``--allow-unstable``; ``validate`` counts them.

``mujoco`` is imported only inside the functions that need it (the studies import ``dtsim`` without MuJoCo).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: ``termination["reason"]`` of a run whose physics broke down (takes precedence over ``stall`` or ``timeout``).
UNSTABLE = "unstable"

#: mjData.warning slots (mjtWarning order) and what each means.
WARNING_NAMES = ("INERTIA", "CONTACTFULL", "CNSTRFULL", "BADQPOS", "BADQVEL", "BADQACC", "BADCTRL")
_MEANING = {
    "INERTIA": "mass matrix not positive definite",
    "CONTACTFULL": "contact buffer full",
    "CNSTRFULL": "constraint buffer full",
    "BADQPOS": "nan, inf or huge value in qpos",
    "BADQVEL": "nan, inf or huge value in qvel",
    "BADQACC": "nan, inf or huge value in qacc",
    "BADCTRL": "nan, inf or huge value in ctrl",
}


def unstable_termination(checks: list[str]) -> dict[str, Any]:
    """The ``Run.termination`` of an unstable run.

    Args:
        checks: one short line per violated check (non-empty).

    Returns:
        ``{"status": "truncated", "reason": "unstable", "checks": checks}``.
    """
    if not checks:
        raise ValueError("an unstable run needs at least one check message")
    return {"status": "truncated", "reason": UNSTABLE, "checks": [str(c) for c in checks]}


def is_unstable(termination: dict[str, Any]) -> bool:
    """Whether a run's termination marks it unstable."""
    return isinstance(termination, dict) and termination.get("reason") == UNSTABLE


def warning_counts(data: Any) -> dict[str, int]:
    """The non-zero ``mjData.warning`` counters of ``data``, by short name (``{}`` when clean).

    ``mujoco.rollout`` clears them at the start of each call and stops stepping at the first warning (filling the
    rest of that rollout with the last state), so read them after every rollout or batch of ``mj_step``.
    """
    return {name: int(data.warning[i].number) for i, name in enumerate(WARNING_NAMES)
            if i < len(data.warning) and int(data.warning[i].number) > 0}


def warning_checks(data: Any) -> list[str]:
    """:func:`warning_counts` as messages, e.g. ``"MuJoCo warning BADQACC x3 (nan, inf or huge value in qacc)"``."""
    return [f"MuJoCo warning {name} x{n} ({_MEANING[name]})" for name, n in warning_counts(data).items()]


def bound_check(name: str, values: np.ndarray, low: float, high: float, unit: str) -> list[str]:
    """One message if any of ``values`` is non-finite or outside ``[low, high]``, else ``[]``.

    Args:
        name: the quantity, e.g. ``"qd_3"`` or ``"position_m"``.
        values: any shape, in ``unit``.
        low: smallest physically possible value.
        high: largest physically possible value.
        unit: unit of ``values`` and of the bounds.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return []
    if not np.isfinite(values).all():
        return [f"{name} has {int((~np.isfinite(values)).sum())} non-finite values"]
    lo, hi = float(values.min()), float(values.max())
    if lo < low:
        return [f"{name} min {lo:.4g} {unit} outside [{low:.4g}, {high:.4g}] {unit}"]
    if hi > high:
        return [f"{name} max {hi:.4g} {unit} outside [{low:.4g}, {high:.4g}] {unit}"]
    return []


def nonfinite_checks(channels: np.ndarray) -> list[str]:
    """A message if a run's channels hold NaN or Inf (what the engine checks of every run), else ``[]``.

    Extras are not checked: some carry NaN on purpose (a feature of a phase a stalled cycle never reached).
    """
    bad = int((~np.isfinite(np.asarray(channels, dtype=float))).sum())
    return [f"non-finite values in channels ({bad} of {np.asarray(channels).size})"] if bad else []


def quiet_mujoco_log() -> None:
    """Keep MuJoCo's own log out of the working directory (``MUJOCO_LOG.TXT``) and off the console.

    The engine reports instability itself (one line); this is called in every worker before a generator runs.
    Does nothing when MuJoCo is not installed or has no log configuration.
    """
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a dependency of the generators
        return
    if not hasattr(mujoco, "MjLogConfig"):  # pragma: no cover - older MuJoCo
        return
    config = mujoco.MjLogConfig.get()
    config.logto_file = False
    config.logto_console = False
    config.set()
