"""Figures of the calibration: measured vs predicted temperatures of every held-back run, and the servo steps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dtsim.plot import save


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def cv_figure(runs: list[dict], predictions: dict[str, np.ndarray], structure: str, path: Path) -> None:
    """One panel per run: the six measured temperatures (solid) and the model's CV prediction (dashed)."""
    plt = _plt()
    cols = 3
    rows = math.ceil(len(runs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(15, 2.6 * rows), squeeze=False)
    for ax, r in zip(axes.ravel(), sorted(runs, key=lambda r: r["name"]), strict=False):
        pred = predictions[r["name"]]
        err = np.sqrt(((pred - r["temperature"]) ** 2).mean(axis=0))
        for j in range(6):
            line, = ax.plot(r["time"], r["temperature"][:, j], linewidth=0.8, label=f"{j + 1}")
            ax.plot(r["time"], pred[:, j], "--", color=line.get_color(), linewidth=1.1)
        ax.set_title(f"{r['name']}: RMSE " + " ".join(f"{e:.1f}" for e in err), fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(runs):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6, ncol=6, title="servo", title_fontsize=6)
    fig.suptitle(f"ArmPi servo temperatures, degC: measured (solid) vs model '{structure}' predicting each run "
                 "from its first readings, fitted on the other folds (dashed); x: time s", fontsize=10)
    fig.tight_layout()
    save(fig, path, dpi=80)
    plt.close(fig)


def step_figure(steps: list[dict], path: Path) -> None:
    """The recorded servo steps (dots) against the MJCF servo (line)."""
    if not steps:
        return
    plt = _plt()
    fig, axes = plt.subplots(2, 4, figsize=(14, 6), squeeze=False)
    for ax, s in zip(axes.ravel(), steps, strict=False):
        ax.plot(s["time_s"], s["real"], ".", markersize=2, label="real")
        ax.plot(s["time_s"], s["sim"], label="MJCF servo")
        ax.set_title(f"{s['file'][:24]}: RMSE {s['rmse_deg']:.2f} deg", fontsize=8)
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save(fig, path, dpi=90)
    plt.close(fig)
