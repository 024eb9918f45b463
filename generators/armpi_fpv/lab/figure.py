"""The fault figure: the paper's Eq. 1 injection beside a physical base stall on the same simulated session."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dtsim.generation.dataset import make_run
from dtsim.plot import save
from generators.armpi_fpv.config import Config, FaultConfig
from generators.armpi_fpv.generator import Generator

#: The session drawn: run 6 of a 7-session dataset is its only test session, so it carries the faults.
RUN_INDEX = 6


def figure(out_dir: Path, seed: int = 0, tasks: int = 12) -> Path:
    """The physical stall fault (b) beside the paper's Eq. 1 injection (a) on the same simulated session.

    Args:
        out_dir: folder for ``armpi_faults.png``.
        seed: root seed.
        tasks: tasks in the session.

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {}
    for kind in ("none", "eq1", "stall"):
        config = Config(n_sessions=7, tasks_per_session=tasks,
                        faults=FaultConfig(kind=kind, n_events=1, stall_s=(10.0, 10.0), min_gap_s=1.0))
        gen = Generator(config)
        runs[kind] = make_run(gen, seed, RUN_INDEX)
    names = [c.name for c in gen.channels]
    event = runs["stall"].fault["events"][0]
    eq1_event = runs["eq1"].fault["events"][0]
    dt = gen.dt  # each run on its own time axis: after a stall the cube may land elsewhere, so later tasks differ
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for kind, label in (("none", "normal"), ("eq1", "(a) Eq. 1 injected on the record"),
                        ("stall", "(b) base blocked in the simulation")):
        axes[0].plot(runs[kind].time, runs[kind].channels[:, names.index("temperature_true_6")], label=label)
    axes[0].set(ylabel="servo 6 temperature (degC)",
                title=f"same session: Eq. 1 at {eq1_event['onset_index'] * dt:.1f} s "
                      f"(dT_max {eq1_event['delta_t_max_c']:.1f} K), stall {event['onset_index'] * dt:.1f}-"
                      f"{(event['onset_index'] + event['n_samples']) * dt:.1f} s")
    axes[0].legend(fontsize=8)
    for kind in ("none", "stall"):
        t = runs[kind].time
        axes[1].plot(t, runs[kind].channels[:, names.index("heat_w_6")], label=kind)
        axes[2].plot(t, np.degrees(runs[kind].channels[:, names.index("position_rad_6")]), label=kind)
    axes[1].set(ylabel="servo 6 heat (W)")
    axes[2].set(ylabel="base yaw (deg)", xlabel="time (s)")
    for ax in axes:
        ax.axvspan(event["onset_index"] * dt, (event["onset_index"] + event["n_samples"]) * dt, color="red",
                   alpha=0.1)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "armpi_faults.png"
    save(fig, path, dpi=110)
    plt.close(fig)
    return path
