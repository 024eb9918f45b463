"""How fast a blocked base heats in the simulation, beside the real base overloads of the vendored recordings.

Real: the runs in which the operator turned the base (servo 6) against an obstacle ("Turn motor 6 pad vertical",
"... mouse vertical" in their ``Test conditions.xlsx``). The rate is the slope of a least-squares line through
the measured servo-6 readings over :data:`REAL_WINDOW_S` from the start of the run, cut at the first labelled row
(the 2024 logger overwrote the temperature inside a label window with a synthetic staircase, so only rows
before it are measurements).

Simulated: the test sessions of a stall preset (:mod:`.config`), generated exactly as in the dataset; the rate
of each stall is the slope of the same line through ``temperature_true_6`` over the stall, and beside it the
share of the stall the base's loop spends at its current limit (its heat at least 90 % of the winding loss at
the limit, :func:`limit_heat_w`) and the heat. Nothing here is fitted: the stall heats through the calibrated
model and the winding's copper loss of the loop current (:func:`.servo_model.winding_w`).

Example:
    python -m generators.armpi_fpv.lab.stall_check --out results/armpi_stall_check
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dtsim.generation.dataset import make_run, run_splits
from generators.armpi_fpv import servo_model
from generators.armpi_fpv.config import PRESETS, Config
from generators.armpi_fpv.generator import Generator
from generators.armpi_fpv.recorded.csvrun import read_run
from generators.armpi_fpv.recorded.recordings import DEFAULT_SOURCE

_G1 = "projects/maintenance_industry_4_2024/dataset/additional_training_data_group_1"
#: The real base overloads: (run folder, what the operator did).
REAL_RUNS = ((f"{_G1}/20240529_122361", "pad"), (f"{_G1}/20240529_122994", "pad"),
             (f"{_G1}/20240529_123223", "mouse"), (f"{_G1}/20240529_123430", "mouse"))
#: Seconds from the start of a real run over which its rise is fitted (the base turns out against the
#: obstacle; in the pad runs the reading levels off after about 20-25 s).
REAL_WINDOW_S = 20.0


def slope(t: np.ndarray, y: np.ndarray) -> float:
    """K/s: the least-squares slope of ``y`` (degC) against ``t`` (s), both (n,)."""
    return float(np.polyfit(t, y, 1)[0])


def real_rates(root: Path = DEFAULT_SOURCE, window_s: float = REAL_WINDOW_S) -> list[dict]:
    """Per real overload run: its fitted stretch (s), readings at its ends (degC) and rise rate (K/s)."""
    out = []
    for folder, obstacle in REAL_RUNS:
        data = read_run(root / folder)
        t = data["time"] - data["time"][0]
        labelled = np.flatnonzero(data["label"][:, 5] == 1)
        end = min(window_s, t[labelled[0]] if labelled.size else np.inf)
        keep = t < end
        temp = data["temperature"][keep, 5]
        out.append({"run": Path(folder).name, "obstacle": obstacle, "stretch_s": [0.0, round(float(end), 1)],
                    "from_c": float(temp[0]), "to_c": float(temp[-1]),
                    "rate_k_per_s": round(slope(t[keep], temp), 3)})
    return out


def simulated_rates(config: Config, seed: int = 0) -> list[dict]:
    """Per stall of the test sessions of ``config`` (a stall preset) with root seed ``seed``: rate and heat."""
    gen = Generator(config)
    names = [c.name for c in gen.channels]
    temp_col, heat_col = names.index("temperature_true_6"), names.index("heat_w_6")
    at_limit = 0.9 * limit_heat_w(config)
    out = []
    for index, split in enumerate(run_splits(gen, seed)):
        if split != "test":
            continue
        run = make_run(gen, seed, index)
        for event in run.fault.get("events", []):
            a, n = event["onset_index"], event["n_samples"]
            temp, heat = run.channels[a:a + n, temp_col], run.channels[a:a + n, heat_col]
            before = run.channels[max(a - 50, 0):a, heat_col]
            out.append({"run": index, "onset_s": round(a * gen.dt, 1), "stall_s": round(n * gen.dt, 1),
                        "rate_k_per_s": round(slope(np.arange(n) * gen.dt, temp), 3),
                        "at_limit_share": round(float((heat >= at_limit).mean()), 3),
                        "heat_w": round(float(heat.mean()), 2),
                        "heat_before_w": round(float(before.mean()), 2) if before.size else None})
    return out


def limit_heat_w(config: Config) -> float:
    """W: the model's fixed (winding) heat of a servo whose loop pushes at its current limit (``I_max K_t``)."""
    el = config.electrical
    tau = np.full((1, 6), servo_model.CURRENT_LIMIT_A * el.kt_nm_per_a)
    feats = servo_model.features(np.full((1, 6), 500.0), np.full((1, 6), servo_model.SUPPLY_NOMINAL_MV), tau,
                                 np.zeros((1, 6)), np.zeros(6))
    return float(sum(feats[t][0, 5] for t in el.fixed_terms))


def summary(rates: list[float]) -> dict:
    """Mean, median, min and max of ``rates`` (K/s)."""
    r = np.asarray(rates, float)
    return {"n": int(r.size), "mean": round(float(r.mean()), 3), "median": round(float(np.median(r)), 3),
            "min": round(float(r.min()), 3), "max": round(float(r.max()), 3)}


def check(preset: str = "stall", seed: int = 0, root: Path = DEFAULT_SOURCE) -> dict:
    """The report: real and simulated rates, their summaries, and the physical rate at the current limit."""
    config = PRESETS[preset]
    el = config.electrical
    real = real_rates(root)
    sim = simulated_rates(config, seed)
    limit_w = limit_heat_w(config)
    c_s = el.thermal[1]
    pad = [r["rate_k_per_s"] for r in real if r["obstacle"] == "pad"]
    report = {"preset": preset, "seed": seed, "real": real, "simulated": sim,
              "real_pad": summary(pad), "simulated_summary": summary([s["rate_k_per_s"] for s in sim]),
              "limit_heat_w": round(limit_w, 2), "sensor_node_c_j_per_k": c_s,
              "rate_at_limit_k_per_s": round(limit_w / c_s, 3),
              "ratio_mean_sim_to_real_pad": None}
    if pad and sim:
        report["ratio_mean_sim_to_real_pad"] = round(report["simulated_summary"]["mean"] / float(np.mean(pad)), 2)
    return report


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: writes ``stall_check.json`` into ``--out`` and prints the summary."""
    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.stall_check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/armpi_stall_check"))
    parser.add_argument("--preset", choices=[k for k, v in PRESETS.items() if v.faults.kind == "stall"],
                        default="stall")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    report = check(args.preset, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stall_check.json").write_text(json.dumps(report, indent=1))
    for r in report["real"]:
        print(f"real {r['run']} ({r['obstacle']}), {r['stretch_s'][0]:g}-{r['stretch_s'][1]:g} s: "
              f"{r['from_c']:.0f} -> {r['to_c']:.0f} degC, {r['rate_k_per_s']:.3f} K/s")
    s = report["simulated_summary"]
    print(f"simulated stalls ({args.preset}, seed {args.seed}): {s['n']}, mean {s['mean']:.3f} K/s, median "
          f"{s['median']:.3f}, range {s['min']:.3f}..{s['max']:.3f}; at the current limit "
          f"{report['limit_heat_w']:.1f} W / {report['sensor_node_c_j_per_k']:g} J/K = "
          f"{report['rate_at_limit_k_per_s']:.2f} K/s; mean / real pad mean = {report['ratio_mean_sim_to_real_pad']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
