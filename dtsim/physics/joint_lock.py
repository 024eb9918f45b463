"""A joint that locks: a MuJoCo joint equality ``q = polycoef[0]`` switched on mid-run, stepped natively.

The model declares one inactive joint equality per lockable joint (``<equality><joint joint1="..."/>``). At the fault
onset the lock angle is written into the equality's ``polycoef[0]`` (``eq_data[k, 0]``) and the equality is switched
on through ``eq_active``, which ``mujoco.rollout`` takes as part of its control vector when the control spec includes
``mjSTATE_EQ_ACTIVE``. The whole run is then two native rollouts (before and after the onset); Python never runs per
physics step. ``rollout_with_events`` generalises this to several events (locks, or any change of the model) at
their own steps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from dtsim.stability import warning_counts

#: Control vector of a rollout: actuator controls followed by every equality's active flag.
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_EQ_ACTIVE
#: Full physics state: time, qpos, qvel, act, ... (what a rollout returns per step).
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def qpos_in_state(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray, joint: str) -> float:
    """The angle of ``joint`` (rad or m) in a full-physics ``state`` vector, read by name.

    Loads ``state`` into ``data`` (overwriting it) and reads ``data.joint(joint).qpos``, so no state offsets are
    hard-coded.
    """
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    return float(data.joint(joint).qpos[0])


def qpos_column(model: mujoco.MjModel, joint: str) -> int:
    """Column of ``joint``'s (first) qpos in a full-physics state vector, e.g. in the states a rollout returns.

    MuJoCo orders the full-physics state by its ``mjtState`` components (time, then qpos, ...); the offset comes from
    ``mj_stateSize`` of the component before qpos and the joint's address by name, so no offset is hard-coded.
    """
    return mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME) + int(model.joint(joint).qposadr[0])


def lock_now(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray, control: np.ndarray, joint: str,
             equality: str) -> float:
    """Engage the lock of ``joint`` at ``state``: write its angle into ``equality`` and switch it on in ``control``.

    Args:
        model: the model (its ``eq_data`` row of ``equality`` is written).
        data: scratch data of the model.
        state: (n_state,) full-physics state at the onset.
        control: (n_rest, nu + neq) controls from the onset on; the equality's flag column is set to 1 in place.
        joint: name of the joint that locks.
        equality: name of the joint equality that locks it.

    Returns:
        The lock angle (rad or m).
    """
    eq_id = model.equality(equality).id
    angle = qpos_in_state(model, data, state, joint)
    model.eq_data[eq_id, 0] = angle  # joint equality: q = polycoef[0]
    control[:, model.nu + eq_id] = 1.0
    return angle


def rollout_with_events(
    model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray, control: np.ndarray,
    events: list[tuple[int, Callable[[np.ndarray, np.ndarray], Any]]], warnings: dict[str, int] | None = None,
) -> tuple[np.ndarray, list[Any]]:
    """Step ``control`` from ``state`` natively, pausing at each event's step to change the model or the controls.

    Args:
        model: the model; events may change it (locks, friction, actuator limits): the caller restores it.
        data: scratch data of the model.
        state: (n_state,) full-physics start state.
        control: (n_steps, nu + neq) controls followed by the equality flags.
        events: (step, apply) pairs in any order; ``apply(state, control_rest)`` is called with the full-physics
            state at that step and the (writable) controls from that step on, and may return a value.
        warnings: if given, receives the sum of MuJoCo's warning counters over the rollouts, by name
            (:func:`dtsim.stability.warning_counts`; each rollout clears them and stops at the first warning).

    Returns:
        ((n_steps, n_sensordata) sensor rows, row k after step k; what each event's ``apply`` returned, in step
        order).
    """
    control = control.copy()
    pieces, results, at, current = [], [], 0, state
    for step, apply in sorted(events, key=lambda e: e[0]):
        if step > at:
            states, sensors = rollout.rollout(model, data, current, control[None, at:step], control_spec=CONTROL_SPEC)
            _add_warnings(warnings, data)
            pieces.append(sensors[0])
            current = states[0, -1]
            at = step
        results.append(apply(current, control[at:]))
    if at < control.shape[0]:
        _, sensors = rollout.rollout(model, data, current, control[None, at:], control_spec=CONTROL_SPEC)
        _add_warnings(warnings, data)
        pieces.append(sensors[0])
    return np.concatenate(pieces), results


def _add_warnings(total: dict[str, int] | None, data: mujoco.MjData) -> None:
    """Add ``data``'s MuJoCo warning counters to ``total`` (nothing when ``total`` is None)."""
    if total is not None:
        for name, n in warning_counts(data).items():
            total[name] = total.get(name, 0) + n


def rollout_with_lock(
    model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray, control: np.ndarray, joint: str | None,
    equality: str | None, onset_step: int | None,
) -> tuple[np.ndarray, float | None]:
    """Step ``control`` from ``state``; with a lock, freeze ``joint`` at its angle at ``onset_step`` from then on.

    Args:
        model: the model (its ``eq_data`` row of ``equality`` is written).
        data: scratch data of the model.
        state: (n_state,) full-physics start state.
        control: (n_steps, nu + neq) controls followed by the equality flags (all 0: every equality inactive).
        joint: name of the joint that locks, or None for a nominal run.
        equality: name of the joint equality that locks it.
        onset_step: physics step at which the lock engages.

    Returns:
        ((n_steps, n_sensordata) sensor rows, row k after step k; the lock angle or None).
    """
    if joint is None:
        _, sensors = rollout.rollout(model, data, state, control[None], control_spec=CONTROL_SPEC)
        return sensors[0], None
    sensors, (angle,) = rollout_with_events(
        model, data, state, control, [(onset_step, lambda s, c: lock_now(model, data, s, c, joint, equality))])
    return sensors, angle
