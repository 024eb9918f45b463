"""Paper Fig. 2-4 for one drawn trajectory: the commanded squares, the tool path nominal vs. locked, every joint."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from dtsim.plot import save
from dtsim.seeding import run_rng
from generators.staubli_tx60.config import N_JOINTS, PAPER
from generators.staubli_tx60.generator import Generator
from generators.staubli_tx60.simulator import EE


def tool_path(gen: Generator, q_ref: np.ndarray) -> np.ndarray:
    """(n_steps, 3) forward kinematics of the joint reference: the commanded tool path, m."""
    m = gen.sim.model
    d = mujoco.MjData(m)
    site = m.site("tool0").id
    out = np.empty((q_ref.shape[0], 3))
    for k, q in enumerate(q_ref):
        d.qpos[gen.sim.qadr] = q
        mujoco.mj_kinematics(m, d)
        out[k] = d.site_xpos[site]
    return out


def figure(out_dir: Path, seed: int = 0, joint: int = 3, onset_time: float = 0.2) -> Path:
    """Draw ``tx60_runs.png``: run 0's squares, nominal vs. joint ``joint`` (0-5) locked at ``onset_time`` s.

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gen = Generator(PAPER)
    params, q_ref = gen.draw_trajectory(run_rng(seed, 0))
    params.update(payload_kg=0.0, friction_scale=[1.0] * N_JOINTS)
    nominal, _ = gen.sim.simulate(q_ref, params, [])
    lock = [{"step": int(round(onset_time / PAPER.physics_dt_s)), "kind": "lock", "joint": joint, "value": 1.0}]
    locked, (angle,) = gen.sim.simulate(q_ref, params, lock)
    commanded = tool_path(gen, q_ref)
    t = np.arange(1, q_ref.shape[0] + 1) * PAPER.physics_dt_s
    error = np.linalg.norm(nominal[:-1, EE] - commanded[1:], axis=1).max()
    fig = plt.figure(figsize=(14, 6.5))
    grid = fig.add_gridspec(3, 3)
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    ax3.plot(*commanded.T, ":", color="black", linewidth=1.0, label="commanded squares")
    ax3.plot(*nominal[:, EE].T, label=f"nominal (max error {error * 1e3:.2f} mm)")
    ax3.plot(*locked[:, EE].T, "--", label=f"J{joint + 1} locked at {onset_time:g} s")
    ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="tool0 path: two squares")
    ax3.set_box_aspect(np.ptp(np.concatenate([commanded, locked[:, EE]]), axis=0))  # true shape: equal metres
    ax3.legend(fontsize=8)
    for k in range(N_JOINTS):
        ax = fig.add_subplot(grid[k % 3, 1 + k // 3])
        ax.plot(t, np.degrees(nominal[:, k]), label="nominal")
        ax.plot(t, np.degrees(locked[:, k]), "--", label="locked")
        ax.axvline(onset_time, color="grey", linewidth=0.8)
        ax.set_ylabel(f"q{k + 1} (deg)")
        if k % 3 == 2:
            ax.set_xlabel("time (s)")
    fig.suptitle(f"TX60, side {params['side_m'] * 100:.1f} cm: joint {joint + 1} locked at {onset_time:g} s "
                 f"(lock angle {math.degrees(angle):.2f} deg)")
    fig.tight_layout()
    path = out_dir / "tx60_runs.png"
    save(fig, path, dpi=110)
    plt.close(fig)
    return path
