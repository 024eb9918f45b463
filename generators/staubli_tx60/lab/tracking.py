"""Tracking and saturation of a preset's nominal runs: the data card's drive figures, noise-free at the physics rate.

Tool error = distance of ``tool0`` from the commanded square path (forward kinematics of the IK reference) at every
1 ms step; its target is max(1 mm, 2 % of the side). A saturated sample is one whose ``|tau_i|`` reaches the joint's
drive torque.

Example:
    python -m generators.staubli_tx60.lab.tracking --preset paper --runs 300
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from dtsim.seeding import run_rng
from generators.staubli_tx60.config import PRESETS, RATED_SPEED_RAD_S
from generators.staubli_tx60.generator import Generator
from generators.staubli_tx60.lab.figure import tool_path
from generators.staubli_tx60.simulator import EE, QD, TAU


def tracking(preset: str, n_runs: int = 300, seed: int = 0) -> dict:
    """The nominal runs 0 .. ``n_runs`` - 1 of ``preset`` (streams of root seed ``seed``) through the arm.

    Args:
        preset: a key of ``PRESETS``.
        n_runs: how many nominal runs: the dataset's first ``n_runs`` (run indices 0, n_classes, 2 n_classes, ...).
        seed: the root seed of the runs' streams.

    Returns:
        JSON-ready figures: percentiles 5/50/95/100 of the per-run largest tool error (mm) and of that error over
        the side (%), the share of runs within max(1 mm, 2 % side) and of runs with any saturated sample, the
        saturated share of samples per joint (%), the median per-run largest joint error (mrad), the largest torque
        over the drive torque and the largest reference speed over the rated speed per joint.
    """
    gen = Generator(PRESETS[preset])
    drive, rated = gen.sim.drive_torque, np.asarray(RATED_SPEED_RAD_S)
    error, ratio, within, saturated, joint_error, torque, speed = [], [], [], [], [], [], []
    for i in range(n_runs):
        index = i * len(gen.classes)  # the dataset's i-th nominal run
        params, q_ref, _, _ = gen.draw_run(run_rng(seed, index), gen.classes[0])
        sensors, _ = gen.sim.simulate(q_ref, params, [])
        e = float(np.linalg.norm(sensors[:, EE] - tool_path(gen, q_ref), axis=1).max())
        error.append(e)
        ratio.append(e / params["side_m"])
        within.append(e <= max(1e-3, 0.02 * params["side_m"]))
        tau = np.abs(sensors[:, TAU])
        saturated.append((tau >= drive * (1.0 - 1e-9)).mean(axis=0))
        joint_error.append(np.abs(sensors[:, :6] - q_ref).max(axis=0))
        torque.append(tau.max(axis=0) / drive)
        speed.append(np.abs(sensors[:, QD]).max(axis=0) / rated)
    percentiles = (5, 50, 95, 100)
    return {
        "preset": preset, "runs": n_runs, "seed": seed,
        "tool_error_mm": dict(zip(percentiles, np.percentile(np.array(error) * 1e3, percentiles).round(3).tolist(),
                                  strict=True)),
        "tool_error_over_side_pct": dict(zip(percentiles, np.percentile(np.array(ratio) * 100, percentiles)
                                             .round(2).tolist(), strict=True)),
        "runs_within_target_pct": 100.0 * float(np.mean(within)),
        "runs_saturated_pct": 100.0 * float(np.mean([s.any() for s in saturated])),
        "saturated_samples_pct": (100.0 * np.mean(saturated, axis=0)).round(3).tolist(),
        "joint_error_median_mrad": (1e3 * np.median(joint_error, axis=0)).round(2).tolist(),
        "largest_torque_over_drive": np.max(torque, axis=0).round(2).tolist(),
        "largest_speed_over_rated": np.max(speed, axis=0).round(2).tolist(),
    }


def main(argv: list[str] | None = None) -> None:
    """Print the tracking figures of one preset as JSON."""
    parser = argparse.ArgumentParser(prog="python -m generators.staubli_tx60.lab.tracking", description=__doc__)
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    parser.add_argument("--runs", type=int, default=300, help="nominal runs (default: 300)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    cli = parser.parse_args(argv)
    if cli.runs < 1:
        parser.error("--runs must be at least 1")
    print(json.dumps(tracking(cli.preset, cli.runs, cli.seed)))


if __name__ == "__main__":
    main()
