"""Replay the recorded servo step tests through the MJCF servo (the servo model's position check).

Each step file of the vendored recordings (``motor_position_test_data``) commands one servo with a step and back;
the commands are ramped like the firmware and run through the MJCF position servo of that joint.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from dtsim.physics.joint_lock import STATE_SPEC, qpos_column
from generators.armpi_fpv.kinematics import ACTUATOR_IDS, JOINTS, REST_UNITS, SIGN, UNIT_RAD, units_to_q
from generators.armpi_fpv.recorded.recordings import STEP_DIR
from generators.armpi_fpv.simulator import SCENE

#: Step files of servos on the arm (``collected_data.csv`` is unusable: the servo it reads never moves).
STEP_FILES = ("20240506_160538_motor_6.csv", "20240506_160658_motor_6.csv", "collected_data_motor_2_550.csv",
              "collected_data_motor_3_550.csv", "collected_data_motor_4_550.csv", "collected_data_motor_5_550.csv",
              "collected_data_motor_6_1000.csv", "collected_data_motor_6_550.csv")


def step_check(root: Path, files: tuple[str, ...] = STEP_FILES) -> list[dict]:
    """Replay each recorded step command through the MJCF servo and compare positions (RMSE in degrees)."""
    return [_step_replay(root / STEP_DIR / name) for name in files]


def _step_replay(path: Path) -> dict:
    """One step test: the recorded commands ramped like the firmware, through the MJCF servo of that joint."""
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    rest = units_to_q(np.array(REST_UNITS))
    dt = model.opt.timestep
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    servo = int(path.name.split("motor_")[1].split("_")[0].split(".")[0])
    column = ACTUATOR_IDS.index(servo)
    commands = rows[rows[:, 2] > 0]
    measured = rows[rows[:, 2] == 0]
    n = int(measured[-1, 3] / dt) + 1
    sign = SIGN[servo]
    start_units = measured[0, 1]
    target = np.full(n, start_units)
    for t_cmd, units, duration_ms in zip(commands[:, 3], commands[:, 1], commands[:, 2], strict=True):
        k0 = int(t_cmd / dt)
        prev = target[k0]
        ramp = np.clip((np.arange(n - k0) * dt - 0.008) / max(duration_ms / 1000.0, dt), 0.0, 1.0)
        target[k0:] = prev + ramp * (units - prev)
    mujoco.mj_resetData(model, data)
    q0 = np.concatenate([rest[:5], [0.0]])
    q0[column] = sign * (start_units - 500.0) * UNIT_RAD
    for joint, angle in zip(JOINTS, q0, strict=True):
        data.joint(joint).qpos[0] = angle
    data.ctrl[:] = q0
    mujoco.mj_step(model, data, nstep=500)
    state = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    control = np.tile(data.ctrl, (n, 1))
    control[:, column] = sign * (target - 500.0) * UNIT_RAD
    # all n steps in one native rollout; the warmstart carried over keeps it bit-identical to a bare mj_step loop
    states, _ = rollout.rollout(model, data, state, control[None], initial_warmstart=data.qacc_warmstart)
    qpos = states[0, :, qpos_column(model, JOINTS[column])]
    sim = 500.0 + sign * qpos / UNIT_RAD
    sim_at = np.interp(measured[:, 3], np.arange(n) * dt, sim)
    err_deg = (sim_at - measured[:, 1]) * 0.24
    return {"file": path.name, "servo": servo, "rmse_deg": float(np.sqrt(np.mean(err_deg**2))),
            "max_abs_deg": float(np.abs(err_deg).max()), "time_s": measured[:, 3], "real": measured[:, 1],
            "sim": sim_at}
