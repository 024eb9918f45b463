"""ArmPi FPV generator throughput against a bare ``mj_step`` loop of the same model, and the paper preset wall time."""

from __future__ import annotations

import time

import mujoco
import numpy as np

from benchmarks.preset import paper_preset
from dtsim.seeding import run_rng
from generators import armpi_fpv as arm

#: A short session (10 tasks, about 100 s of robot time, 52,000 physics steps) keeps the benchmark quick.
BENCH = arm.Config(n_sessions=20, tasks_per_session=10)


def _generator(n_runs: int = 3) -> tuple[float, float, list[np.ndarray]]:
    """Physics steps per second of ``Generator.run`` end to end (IK, physics, thermal, supply, sensors), one process."""
    gen = arm.Generator(BENCH)
    gen.run(0, run_rng(0, 0))  # build the model outside the timing
    steps, started = 0, time.perf_counter()
    for i in range(n_runs):
        gen.run(i, run_rng(0, i))
        steps += sum(c.shape[0] for c in gen.sim.last_controls) + round(BENCH.settle_s / BENCH.physics_dt_s)
    elapsed = time.perf_counter() - started
    return steps / elapsed, elapsed / n_runs, gen.sim.last_controls


def _bare(controls: list[np.ndarray]) -> float:
    """A plain Python loop of single ``mj_step`` calls replaying the last session's servo and equality commands."""
    model = mujoco.MjModel.from_xml_path(str(arm.SCENE))
    model.opt.timestep = BENCH.physics_dt_s
    data = mujoco.MjData(model)
    rows = np.concatenate(controls)
    best = 0.0
    for _ in range(2):
        mujoco.mj_resetData(model, data)
        data.qpos[:6] = arm.units_to_q(np.array(arm.REST_UNITS))[:6]
        started = time.perf_counter()
        for row in rows:
            data.ctrl[:] = row[:model.nu]
            data.eq_active[:] = row[model.nu:]
            mujoco.mj_step(model, data)
        best = max(best, rows.shape[0] / (time.perf_counter() - started))
    return best


def bench(paper: bool = True) -> dict[str, float]:
    """All ArmPi numbers; ``paper`` also times the paper preset (1,000 tasks) on 2 workers."""
    generator, per_run, controls = _generator()
    bare = _bare(controls)
    out = {"bare_mj_step_steps_per_s": bare, "generator_steps_per_s": generator,
           "generator_to_bare_ratio": generator / bare, "seconds_per_10_task_session": per_run}
    if paper:
        out.update(paper_preset("armpi_fpv", arm.PAPER))
    return {k: float(np.float64(v)) for k, v in out.items()}
