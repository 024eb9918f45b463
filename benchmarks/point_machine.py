"""Point-machine generator throughput against a bare ``mj_step`` of the same many-machine model.

Also the wall time and peak memory of the paper presets on 2 workers.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

from dtsim.seeding import run_rng
from generators import point_machine as pm
from generators import point_machine_physics as ph

N_MACHINES = 100


def _bare_slider_steps_per_second(model: mujoco.MjModel, n_steps: int = 3000) -> float:
    """A plain loop of single ``mj_step`` calls on the same model, callbacks removed (MuJoCo's own cost)."""
    mujoco.set_mjcb_act_dyn(None)
    mujoco.set_mjcb_act_gain(None)
    mujoco.set_mjcb_passive(None)
    try:
        data = mujoco.MjData(model)
        started = time.perf_counter()
        for _ in range(n_steps):
            mujoco.mj_step(model, data)
        return n_steps * model.nv / (time.perf_counter() - started)
    finally:
        ph.install()


def _generator_slider_steps_per_second() -> tuple[float, float]:
    """Slider-steps per second of ``run_batch`` end to end (draws, physics, sensors, phases, features)."""
    gen = pm.Generator(pm.PAPER)
    indices = list(range(N_MACHINES))
    gen.run_batch(indices[:2], [run_rng(1, i) for i in indices[:2]])  # compile the callbacks outside the timing
    started = time.perf_counter()
    runs = gen.run_batch(indices, [run_rng(0, i) for i in indices])
    elapsed = time.perf_counter() - started
    longest = max(r.time.size for r in runs)  # the batch steps until its longest curve ends
    steps = N_MACHINES * (longest - 1) * round(1.0 / (pm.PAPER.record_rate_hz * pm.PAPER.physics_dt_s))
    return steps / elapsed, elapsed / N_MACHINES


def _timed_generation(preset: str, out: Path) -> tuple[float, float]:
    """Wall time and peak resident memory (MB, parent plus workers) of one preset on 2 workers."""
    command = [sys.executable, "-m", "generators", "generate", "point_machine", "--preset", preset, "--out", str(out),
               "--workers", "2", "--seed", "0", "--no-progress"]
    peak = [0.0]
    started = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL)

    def watch() -> None:
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_rss_mb(proc.pid))
            time.sleep(0.5)

    watcher = threading.Thread(target=watch)
    watcher.start()
    proc.wait()
    watcher.join()
    if proc.returncode:
        raise RuntimeError(f"generation of {preset} failed")
    return time.perf_counter() - started, peak[0]


def _tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and all its descendants, MB (Linux /proc)."""
    out = subprocess.run(["ps", "-eo", "pid=,ppid=,rss="], capture_output=True, text=True).stdout.split()
    rows = np.array(out, dtype=np.int64).reshape(-1, 3)
    parent = dict(zip(rows[:, 0].tolist(), rows[:, 1].tolist(), strict=True))
    total = 0
    for p, rss in zip(rows[:, 0].tolist(), rows[:, 2].tolist(), strict=True):
        q = p
        while q not in (0, 1, pid) and q in parent:
            q = parent[q]
        total += rss if q == pid else 0
    return total / 1024.0


def bench(paper: bool = True) -> dict[str, float]:
    """All point-machine numbers; ``paper`` also generates the paper presets (long: see the data card)."""
    ph.install()
    generator, per_curve = _generator_slider_steps_per_second()
    n_table = int(round(pm.PAPER.max_duration_s * pm.PAPER.record_rate_hz)) + 1
    bare = _bare_slider_steps_per_second(pm._model(N_MACHINES, n_table, pm.PAPER.physics_dt_s))
    out = {"bare_mj_step_slider_steps_per_s": bare, "generator_slider_steps_per_s": generator,
           "generator_to_bare_ratio": generator / bare, "seconds_per_curve_one_core": per_curve,
           "parent_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    if paper:
        total = 0.0
        with tempfile.TemporaryDirectory() as tmp:
            for preset in pm.DATASETS:
                wall, peak = _timed_generation(preset, Path(tmp))
                out[f"{preset}_wall_s_2_workers"] = wall
                out[f"{preset}_peak_rss_mb"] = peak
                total += wall
        out["all_presets_wall_s_2_workers"] = total
    return {k: float(v) for k, v in out.items()}
