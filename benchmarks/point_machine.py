"""Point-machine generator throughput against a bare ``mj_step`` of the same many-machine model.

Also the many-machine model composed by ``dm_control.mjcf`` instead of ``MjSpec`` (build time and bare stepping
rate; ``docs/point_machine.md``, "Model composition"), and the wall time and peak memory of the paper presets on
2 workers.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

from dtsim.generation.dataset import run_splits, slots
from dtsim.seeding import run_rng
from generators import point_machine as pm
from generators.point_machine import degradation, simulator
from generators.point_machine import physics as ph

N_MACHINES = 100
#: Rounds of (generator, bare loop), alternately; the best of each is reported.
ROUNDS = 2


def dm_control_model(n_machines: int, n_table: int, dt: float) -> mujoco.MjModel:
    """The many-machine model of ``simulator.build_model`` composed with ``dm_control.mjcf`` (attach of copies).

    Each attachment becomes a static frame body, so the model has ``2 n - 1`` bodies besides the world (MjSpec's
    frames add none); joints, actuators and userdata are the same.
    """
    os.environ.setdefault("MUJOCO_GL", "disable")  # no rendering here: dm_control then loads no GLFW/X11 backend
    from dm_control import mjcf

    root = mjcf.from_path(str(simulator.MJCF))
    for k in range(1, n_machines):
        child = mjcf.from_path(str(simulator.MJCF))
        child.model = f"m{k}"
        root.attach(child).pos = [0.0, 0.05 * k, 0.0]
    root.size.nuserdata = ph.userdata_size(n_machines, n_table)
    root.option.timestep = dt
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def _composition(n_table: int, dt: float) -> dict[str, float]:
    """Build time of the 100-machine model by MjSpec and by dm_control.mjcf, and dm_control's bare stepping rate."""
    started = time.perf_counter()
    simulator.build_model.__wrapped__(N_MACHINES, n_table, dt)  # uncached
    spec_s = time.perf_counter() - started
    started = time.perf_counter()
    model = dm_control_model(N_MACHINES, n_table, dt)
    dmc_s = time.perf_counter() - started
    return {"model_build_s_mjspec": spec_s, "model_build_s_dm_control": dmc_s,
            "bare_mj_step_slider_steps_per_s_dm_control": _bare_slider_steps_per_second(model)}


def _bare_slider_steps_per_second(model: mujoco.MjModel, n_steps: int = 3000) -> float:
    """A plain loop of single ``mj_step`` calls on the same model, callbacks removed (MuJoCo's own cost).

    Timed in CPU time of this (single-threaded) process, as the generator is (``ratio``).
    """
    mujoco.set_mjcb_act_dyn(None)
    mujoco.set_mjcb_act_gain(None)
    mujoco.set_mjcb_passive(None)
    try:
        data = mujoco.MjData(model)
        started = time.process_time()
        for _ in range(n_steps):
            mujoco.mj_step(model, data)
        return n_steps * model.nv / (time.process_time() - started)
    finally:
        ph.install()


def _generator_slider_steps_per_second(warm_up: bool = True) -> tuple[float, float]:
    """Slider-steps per CPU second of ``run_batch`` end to end (draws, physics, sensors, phases, features).

    CPU time of this process (everything here is single-threaded): on a shared machine other processes' load
    stretches wall time but not the CPU time the generator itself needs. ``warm_up`` first runs a batch of other
    records outside the timing: it compiles the native code and builds the 100-machine model, as a worker does once
    for all its shards of that size (``simulator.build_model`` is cached per process).
    """
    cfg = pm.PRESETS["paper"]
    gen = pm.Generator(cfg)
    indices = list(range(N_MACHINES))
    run_slots = slots(run_splits(gen, 0))
    if warm_up:
        gen.run_batch(indices, [run_rng(1, i) for i in indices], run_slots[:N_MACHINES])
    started = time.process_time()
    runs = gen.run_batch(indices, [run_rng(0, i) for i in indices], run_slots[:N_MACHINES])
    elapsed = time.process_time() - started
    longest = max(r.time.size for r in runs)  # the batch steps until its longest curve ends
    steps = N_MACHINES * (longest - 1) * cfg.stride
    return steps / elapsed, elapsed / N_MACHINES


def _timed_generation(system: str, preset: str, out: Path) -> tuple[float, float]:
    """Wall time and peak resident memory (MB, parent plus workers) of one preset on 2 workers."""
    command = [sys.executable, "-m", "generators", "generate", system, "--preset", preset, "--out", str(out),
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
    cfg = pm.PRESETS["paper"]
    model = simulator.build_model(N_MACHINES, cfg.n_table, cfg.physics_dt_s)
    rates = []
    for _ in range(ROUNDS):  # alternately, so a change of the machine's load falls on both
        rates.append((*_generator_slider_steps_per_second(not rates), _bare_slider_steps_per_second(model)))
    generator, per_curve, bare = max(r[0] for r in rates), min(r[1] for r in rates), max(r[2] for r in rates)
    out = {"bare_mj_step_slider_steps_per_s": bare, "generator_slider_steps_per_s": generator,
           "generator_to_bare_ratio": generator / bare, "seconds_per_curve_one_core": per_curve,
           **_composition(cfg.n_table, cfg.physics_dt_s),
           "parent_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    if paper:
        total = 0.0
        with tempfile.TemporaryDirectory() as tmp:
            datasets = [*((pm.SYSTEM, p, p) for p in pm.DATASETS),
                        *((degradation.SYSTEM, p, "degradation" if p == "paper" else f"degradation_{p}")
                          for p in degradation.DATASETS)]
            for system, preset, name in datasets:
                wall, peak = _timed_generation(system, preset, Path(tmp))
                out[f"{name}_wall_s_2_workers"] = wall
                out[f"{name}_peak_rss_mb"] = peak
                total += wall
        out["all_presets_wall_s_2_workers"] = total
    return {k: float(v) for k, v in out.items()}
