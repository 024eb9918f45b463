"""The TX60's MuJoCo model, its servo loop (PD + model-based feed-forward) and the faults' physics events.

Servo: ``tau = kp (q_ref - q) + kv (qd_ref - qd) + tau_ff + g(q)``, clamped at each joint's drive torque
(``actuatorfrcrange``; the gravity term ``g`` is MuJoCo's actuator gravity compensation, so it counts against the
clamp). ``tau_ff`` is the controller's inverse-dynamics model along the reference: inertia (armature included),
Coriolis/centrifugal and viscous terms from ``mj_inverse`` on the nominal model, plus the nominal Coulomb friction
with a smooth sign. The same model gives the planned torque that ``trajectory.draw_trajectory`` keeps within the
drives. The controller knows neither the run's payload nor its friction
scale, so those are what the PD loop corrects.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dtsim.physics.joint_lock import STATE_SPEC, lock_now, rollout_with_events
from dtsim.physics.mjcf import model_path
from dtsim.stability import warning_counts
from generators.staubli_tx60.config import JOINTS, Config

SCENE = model_path("staubli_tx60", "scene.xml")
#: Velocity scale of the controller's smooth Coulomb sign, tanh(qd / scale), rad/s.
COULOMB_SCALE_RAD_S = 0.02
#: Physics steps between two evaluations of the controller's dynamic model (4 ms, a trajectory-interpolation period;
#: linear in between: on 30 runs the tool error is the same to 2 um as with the model at every 1 ms step).
MODEL_PERIOD_STEPS = 4
#: Sensor rows of a rollout: q (6), tool0 position (3), actuator torque (6), joint velocity (6).
Q, EE, TAU, QD = slice(0, 6), slice(6, 9), slice(9, 15), slice(15, 21)


class Simulator:
    """The MuJoCo model and data of one process; every run sets its own friction, payload and drive limits first."""

    def __init__(self, config: Config):
        self.model = mujoco.MjModel.from_xml_path(str(SCENE))
        self.model.opt.timestep = config.physics_dt_s
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.config = config
        self.joint_ids = np.array([m.joint(j).id for j in JOINTS])
        self.dof = m.jnt_dofadr[self.joint_ids]
        self.qadr = m.jnt_qposadr[self.joint_ids]
        self.joint_range = m.jnt_range[self.joint_ids].copy()
        self.servos = np.array([m.actuator(f"servo_{i}").id for i in range(1, 7)])
        # PD gains are read back from the model (bias = -kp q - kv qd), so the MJCF is their only home.
        self.kp = -m.actuator_biasprm[self.servos, 1].copy()
        self.kv = -m.actuator_biasprm[self.servos, 2].copy()
        self.payload = m.body("payload").id
        self.base_damping = m.dof_damping[self.dof].copy()
        self.base_friction = m.dof_frictionloss[self.dof].copy()
        self.drive_torque = m.jnt_actfrcrange[self.joint_ids, 1].copy()
        # The controller's model: nominal arm, no payload, no Coulomb term (added smoothly in feed_forward).
        self.ff_model = mujoco.MjModel.from_xml_path(str(SCENE))
        self.ff_model.dof_frictionloss[:] = 0.0
        self.ff_data = mujoco.MjData(self.ff_model)
        self._plan: tuple | None = None
        #: MuJoCo's warning counters of the last ``simulate`` (settling and rollouts), by name; {} when clean.
        self.last_warnings: dict[str, int] = {}

    def feed_forward(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The controller's model along the reference, evaluated every ``MODEL_PERIOD_STEPS`` and interpolated.

        Returns:
            ((n_steps, 6) feed-forward torque without gravity (which the actuators add), (n_steps, 6) planned total
            torque with gravity), N*m.
        """
        fm, fd = self.ff_model, self.ff_data
        n = q_ref.shape[0]
        grid = np.unique(np.r_[np.arange(0, n, MODEL_PERIOD_STEPS), n - 1])
        total, gravity = np.empty((grid.size, fm.nv)), np.empty((grid.size, fm.nv))
        qpos, qvel, qacc = np.zeros((grid.size, fm.nq)), np.zeros((grid.size, fm.nv)), np.zeros((grid.size, fm.nv))
        qpos[:, self.qadr], qvel[:, self.dof], qacc[:, self.dof] = q_ref[grid], qd_ref[grid], qdd_ref[grid]
        # Views bound once: the loop only copies rows (mj_inverse itself is a few microseconds).
        pos, vel, acc, inverse, grav = fd.qpos, fd.qvel, fd.qacc, fd.qfrc_inverse, fd.qfrc_gravcomp
        for k in range(grid.size):
            pos[:], vel[:], acc[:] = qpos[k], qvel[k], qacc[k]
            mujoco.mj_inverse(fm, fd)
            total[k], gravity[k] = inverse, grav
        steps = np.arange(n)
        total = np.stack([np.interp(steps, grid, total[:, d]) for d in self.dof], axis=1)
        gravity = np.stack([np.interp(steps, grid, gravity[:, d]) for d in self.dof], axis=1)
        # implicitfast evaluates the velocity-dependent forces (servo kv, joint damping) at the step's new velocity,
        # i.e. dt * D * qdd lower than the continuous servo would: the controller's model adds that back.
        implicit = self.config.physics_dt_s * (self.kv + self.base_damping) * qdd_ref
        total += implicit + self.base_friction * np.tanh(qd_ref / COULOMB_SCALE_RAD_S)
        return total - gravity, total

    def plan(self, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rollout controls of the reference and its planned torque (see ``feed_forward``).

        Returns:
            ((n_steps, nu + neq) servo commands with every equality off, (n_steps, 6) planned torque in N*m). The
            last plan is kept, so the ``simulate`` of the reference the planner accepted does not redo it.
        """
        if self._plan is not None and self._plan[0] is q_ref:
            return self._plan[1], self._plan[2]
        m, dt = self.model, self.config.physics_dt_s
        qd_ref = np.gradient(q_ref, dt, axis=0)
        qdd_ref = np.gradient(qd_ref, dt, axis=0)
        ff, planned = self.feed_forward(q_ref, qd_ref, qdd_ref)
        control = np.zeros((q_ref.shape[0], m.nu + m.neq))
        control[:, self.servos] = self.kp * q_ref + self.kv * qd_ref + ff
        self._plan = (q_ref, control, planned)
        return control, planned

    def feasible(self, q_ref: np.ndarray, fraction: float) -> bool:
        """Whether the planned torque of ``q_ref`` stays within ``fraction`` of every drive torque."""
        _, planned = self.plan(q_ref)
        return bool(np.all(np.abs(planned) <= fraction * self.drive_torque))

    def prepare(self, params: dict) -> None:
        """Set the run's friction and payload and restore the nominal drive limits."""
        m = self.model
        scale = np.asarray(params["friction_scale"])
        m.dof_damping[self.dof] = self.base_damping * scale
        m.dof_frictionloss[self.dof] = self.base_friction * scale
        m.jnt_actfrcrange[self.joint_ids] = np.stack([-self.drive_torque, self.drive_torque], axis=1)
        mass = max(params["payload_kg"], 1e-3)
        m.body_mass[self.payload] = mass
        m.body_inertia[self.payload] = 0.4 * mass * 0.015**2  # solid sphere of radius 15 mm

    def simulate(self, q_ref: np.ndarray, params: dict, events: list[dict]) -> tuple[np.ndarray, list]:
        """Run the reference through the arm with the run's fault events.

        Args:
            q_ref: (n_steps, 6) joint reference at the physics rate, rad.
            params: the run's drawn parameters (payload, friction scales).
            events: physics events of ``faults.draw_fault`` (step, kind, joint, value); empty for a nominal run.

        Returns:
            (n_steps, 21) sensor rows [q (6), tool0 position (3), actuator torque (6), joint velocity (6)], row k at
            time k * dt (MuJoCo evaluates sensors before it integrates), and per event its lock angle (rad) or None.
        """
        m, d, cfg = self.model, self.data, self.config
        self.prepare(params)
        control, _ = self.plan(q_ref)
        mujoco.mj_resetData(m, d)
        d.qpos[self.qadr] = q_ref[0]
        d.ctrl[self.servos] = control[0, self.servos]
        mujoco.mj_step(m, d, nstep=int(round(cfg.settle_s / cfg.physics_dt_s)))  # settle under the payload
        self.last_warnings = warning_counts(d)
        d.time = 0.0
        state = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
        mujoco.mj_getState(m, d, state, STATE_SPEC)
        actions = [(e["step"], self._action(e)) for e in events]
        return rollout_with_events(m, d, state, control, actions, warnings=self.last_warnings)

    def _action(self, event: dict):
        """The model change of one physics event, as ``rollout_with_events`` calls it."""
        m, j = self.model, event["joint"]
        if event["kind"] == "lock":
            return lambda state, rest: lock_now(m, self.data, state, rest, JOINTS[j], f"lock_{j + 1}")

        def change(state: np.ndarray, rest: np.ndarray) -> None:
            if event["kind"] == "stiffen":
                m.dof_damping[self.dof[j]] *= event["value"]
                m.dof_frictionloss[self.dof[j]] *= event["value"]
            else:  # weaken
                m.jnt_actfrcrange[self.joint_ids[j]] = self.drive_torque[j] * event["value"] * np.array([-1.0, 1.0])
        return change
