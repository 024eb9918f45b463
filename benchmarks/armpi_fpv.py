"""ArmPi FPV generator throughput against a bare ``mj_step`` loop of the same model, and the paper preset wall time.

Public interfaces only: runs come from ``dtsim.generation.dataset.make_run`` (as in the dataset), and the commands
the bare loop replays from ``Simulator.session(..., keep_controls=True)``.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from benchmarks.preset import paper_preset
from dtsim.generation.dataset import make_run
from dtsim.seeding import run_rng
from generators import armpi_fpv as arm
from generators.armpi_fpv.kinematics import JOINTS, REST_UNITS, units_to_q
from generators.armpi_fpv.simulator import SCENE, Simulator

#: A short session (10 tasks, about 100 s of robot time, 52,000 physics steps) keeps the benchmark quick.
BENCH = arm.Config(n_sessions=20, tasks_per_session=10)


def generator_rate(n_runs: int = 3) -> tuple[float, float]:
    """Physics steps per second of a run end to end (IK, physics, thermal, supply, sensors), one process.

    The steps of a run are its recorded samples times the physics steps per sample plus the settling steps
    (the at most ``stride - 1`` steps after the last sample are not counted: < 0.1 % of a session).

    Returns:
        (steps per second, seconds per session).
    """
    gen = arm.Generator(BENCH)
    stride = round(1.0 / (BENCH.record_rate_hz * BENCH.physics_dt_s))
    settle = round(BENCH.settle_s / BENCH.physics_dt_s)
    make_run(gen, 0, 0)  # build the model outside the timing
    steps, started = 0, time.perf_counter()
    for i in range(n_runs):
        run = make_run(gen, 0, i)
        steps += run.time.shape[0] * stride + settle
    elapsed = time.perf_counter() - started
    return steps / elapsed, elapsed / n_runs


def session_controls(run_index: int = 0) -> list[np.ndarray]:
    """The servo and equality commands of one benchmark session: (steps, nu + neq) arrays, ctrl then eq_active."""
    rng = run_rng(0, run_index)
    return Simulator(BENCH).session(rng, 0.03, [], keep_controls=True)["controls"]


def bare_rate(controls: list[np.ndarray], repeats: int = 2) -> float:
    """Steps per second of a plain Python loop of single ``mj_step`` calls replaying ``controls`` (best of repeats)."""
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    model.opt.timestep = BENCH.physics_dt_s
    data = mujoco.MjData(model)
    rows = np.concatenate(controls)
    rest = units_to_q(np.array(REST_UNITS))
    best = 0.0
    for _ in range(repeats):
        mujoco.mj_resetData(model, data)
        for joint, angle in zip(JOINTS, rest, strict=True):
            data.joint(joint).qpos[0] = angle
        started = time.perf_counter()
        for row in rows:
            data.ctrl[:] = row[:model.nu]
            data.eq_active[:] = row[model.nu:]
            mujoco.mj_step(model, data)
        best = max(best, rows.shape[0] / (time.perf_counter() - started))
    return best


def bench(paper: bool = True) -> dict[str, float]:
    """All ArmPi numbers; ``paper`` also times the paper preset (1,000 tasks) on 2 workers."""
    generator, per_run = generator_rate()
    bare = bare_rate(session_controls())
    out = {"bare_mj_step_steps_per_s": bare, "generator_steps_per_s": generator,
           "generator_to_bare_ratio": generator / bare, "seconds_per_10_task_session": per_run}
    if paper:
        out.update(paper_preset("armpi_fpv", arm.PAPER))
    return {k: float(np.float64(v)) for k, v in out.items()}
