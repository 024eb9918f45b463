"""Signature report of the point-machine datasets, beside the paper's figures.

The paper's Fig. 2 (one curve per class with its phases), a per-class table of peak, steady-state and duration
statistics, the phase-detection error against the simulated truth, and degradation trajectories.

Example:
    python -m generators.point_machine --data data --out results/point_machine_data
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter

from dtsim.storage.shards import iter_dataset, read_header, shard_paths
from generators.point_machine.config import CLASS_NAMES
from generators.point_machine.features import FEATURE_NAMES, smooth

#: The paper's signatures (its Table 2 notes and the Fig. 2 text).
PAPER = {
    "C1_normal": "peak 480-560 W (~520), steady ~300 W, ~5.0 s",
    "C2_friction": "peak 620-740 W (~680), steady +30-40 %, ~5.8 s",
    "C3_obstruction": "peak 750-900 W (~820), variable Phase III",
    "C4_electrical": "peak ~460 W, high-frequency fluctuation",
    "C5_misadjustment": "normal peak, rising Phase III, Phase IV ~520 W",
}


def _stats(values: list[float]) -> str:
    a = np.asarray(values, dtype=float)
    return f"{np.median(a):.0f} ({np.percentile(a, 10):.0f}-{np.percentile(a, 90):.0f})"


_COLUMNS = ("peak", "max", "steady", "lock", "duration", "hf", "switch_on", "switch_on_ratio")
_BOUNDARY_NAMES = ("start", "I-II", "II-III", "III-IV", "end")


def _collect(folder: Path) -> dict:
    """Per-class signature values, phase errors, durations by machine type, stalls and one example per class."""
    rows: dict[int, dict[str, list]] = {k: {n: [] for n in _COLUMNS} for k in range(5)}
    errors, examples, types, stalls = [], {}, {}, 0
    for rec in iter_dataset(folder):
        f = dict(zip(FEATURE_NAMES, rec.extras["features"], strict=True))
        k = rec.class_id
        power = rec.channels[:, 0]
        r = rows[k]
        r["peak"].append(f["P_peak"])
        r["max"].append(float(np.max(smooth(power, 1e-3)[300:])))
        r["steady"].append(f["P_mean"])
        r["lock"].append(f["P_lock"])
        r["duration"].append(f["T_total"])
        current = rec.channels[:, 2]
        ripple = current - smooth(current, 1e-3, 0.02)
        r["hf"].append(float(1.4826 * np.median(np.abs(ripple - np.median(ripple)))))  # robust to outliers
        switch_on = float(np.max(median_filter(power[:300], size=5, mode="nearest")))  # first 0.3 s, no outliers
        r["switch_on"].append(switch_on)
        r["switch_on_ratio"].append(switch_on / f["P_peak"])
        truth = np.asarray(rec.extras["phase_times_true"])
        errors.append(np.abs(rec.extras["phases"] * 1e-3 - truth))
        types.setdefault((rec.params["machine_type"], k), []).append(f["T_total"])
        stalls += rec.termination.get("reason") == "stall"
        if k not in examples and rec.params["machine_type"] == "SP-6M" and not rec.fault.get("details", {}).get(
                "blurred", False):
            examples[k] = rec
    return {"rows": rows, "errors": np.array(errors), "examples": examples, "types": types, "stalls": stalls}


def _curves_figure(examples: dict, path: Path) -> None:
    """The paper's Fig. 2: one measured curve per class with its detected phase boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(11, 13), sharex=True)
    for k, ax in enumerate(axes):
        rec = examples.get(k)
        if rec is None:
            continue
        ax.plot(rec.time, rec.channels[:, 0], linewidth=0.4, color="0.6", label="measured P = U I")
        ax.plot(rec.time, smooth(rec.channels[:, 0], 1e-3), linewidth=1.2, color="C0", label="30 ms median/mean")
        for b, label in zip(rec.extras["phases"][1:4] * 1e-3, ("I|II", "II|III", "III|IV"), strict=True):
            ax.axvline(b, color="C3", linewidth=0.9)
            ax.text(b, 1080, label, color="C3", fontsize=8, ha="center")
        ax.set_ylim(0, 1150)
        ax.set_ylabel("power (W)")
        ax.set_title(f"{CLASS_NAMES[k]} ({rec.params['machine_type']}, {rec.params['direction']}, "
                     f"{rec.params['ambient_c']:.0f} degC)", fontsize=10)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Switching power curves per condition class with detected phase boundaries (paper Fig. 2)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def curve_report(folder: Path, out: Path) -> dict:
    """Table, figure and phase errors of a curve dataset; returns the numbers (also written as JSON)."""
    got = _collect(folder)
    rows, err = got["rows"], got["errors"]
    table = ["| class | records | Phase II peak, W | max after 0.3 s, W | steady (Phase III), W | Phase IV, W "
             "| duration, s | current ripple (MAD), A | switch-on max, W | switch-on / Phase II peak | paper |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    numbers = {}
    for k in range(5):
        r = rows[k]
        name = CLASS_NAMES[k]
        table.append(f"| {name} | {len(r['peak'])} | {_stats(r['peak'])} | {_stats(r['max'])} | {_stats(r['steady'])} "
                     f"| {_stats(r['lock'])} | {np.median(r['duration']):.2f} | {np.median(r['hf']):.3f} "
                     f"| {_stats(r['switch_on'])} | {np.median(r['switch_on_ratio']):.2f} | {PAPER[name]} |")
        numbers[name] = {key: float(np.median(v)) for key, v in r.items()}
    err_line = ", ".join(f"{n} {np.nanmedian(err[:, i]):.3f} s (p90 {np.nanpercentile(err[:, i], 90):.2f})"
                         for i, n in enumerate(_BOUNDARY_NAMES))
    durations = {f"{t} {CLASS_NAMES[k]}": float(np.median(v)) for (t, k), v in sorted(got["types"].items())}
    _curves_figure(got["examples"], out / f"{folder.name}_curves.png")
    ratio = numbers["C1_normal"]["hf"] and numbers["C4_electrical"]["hf"] / numbers["C1_normal"]["hf"]
    steady = numbers["C1_normal"]["steady"] and numbers["C2_friction"]["steady"] / numbers["C1_normal"]["steady"]
    text = (f"## {folder.name}\n\nThe Phase II peak is the feature P_peak (the switch-on transient of the first "
            f"~30 ms is outside Phase II); 'max after 0.3 s' is the largest 30 ms-smoothed power after it; "
            f"'switch-on max' the largest 5-sample median of the first 0.3 s. Values: median (10th-90th "
            f"percentile). C2 steady / C1 steady {steady:.3f}; C4 ripple / C1 ripple {ratio:.2f}.\n\n"
            + "\n".join(table) +
            f"\n\nStalled records: {got['stalls']}.\n\nPhase detection against the simulated truth (median absolute "
            f"error): {err_line}.\n\nMedian duration by machine type: "
            + ", ".join(f"{k} {v:.2f} s" for k, v in durations.items()) + "\n")
    return {"table": numbers, "markdown": text, "phase_error_s": np.nanmedian(err, axis=0).tolist(),
            "durations": durations, "stalls": got["stalls"]}


def degradation_report(folder: Path, out: Path) -> dict:
    """Degradation indicator trajectories (paper Fig. 5 without the model) and threshold statistics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    header = read_header(shard_paths(folder)[0])
    column = header["channel_names"].index("degradation_indicator")
    threshold = float(header["config"]["threshold"])
    fig, ax = plt.subplots(figsize=(10, 4.5))
    crossings, lengths, starts = [], [], []
    for i, rec in enumerate(iter_dataset(folder)):
        di = rec.channels[:, column]
        lengths.append(di.size)
        starts.append(float(np.median(di[:20])))
        onset = rec.fault.get("onset_index")
        crossings.append(onset / di.size if onset is not None else np.nan)
        if i < 8:
            ax.plot(di, linewidth=0.8)
    ax.axhline(threshold, color="k", linestyle="--", label=f"maintenance threshold {threshold:g}")
    ax.set_xlabel("switching cycle")
    ax.set_ylabel("degradation indicator")
    ax.legend()
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / f"{folder.name}_trajectories.png", dpi=110)
    plt.close(fig)
    c = np.asarray(crossings)
    text = (f"## {folder.name}\n\n{len(lengths)} sequences of {min(lengths)}-{max(lengths)} cycles; indicator at the "
            f"start {np.median(starts):.3f} (median); {np.isfinite(c).sum()} cross {threshold:g}, at "
            f"{np.nanmedian(c):.0%} of their length (median).\n")
    return {"sequences": len(lengths), "start_indicator": float(np.median(starts)),
            "crossing_fraction": float(np.nanmedian(c)) if np.isfinite(c).any() else None, "markdown": text}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="python -m generators.point_machine", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=Path("data"))
    parser.add_argument("--out", type=Path, default=Path("results/point_machine_data"))
    args = parser.parse_args(argv)
    report, parts = {}, ["# Point-machine datasets: signatures beside the paper\n"]

    def complete(name: str) -> bool:
        path = args.data / name / "manifest.json"
        return path.exists() and json.loads(path.read_text()).get("complete") is True

    for name in ("point_machine", "point_machine_b"):
        if complete(name):
            report[name] = curve_report(args.data / name, args.out)
            parts.append(report[name]["markdown"])
    if complete("point_machine_degradation"):
        report["point_machine_degradation"] = degradation_report(args.data / "point_machine_degradation", args.out)
        parts.append(report["point_machine_degradation"]["markdown"])
    if not report:
        print(f"error: no point-machine dataset under {args.data} (run `make datasets` first)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "report.md").write_text("\n".join(parts))
    (args.out / "report.json").write_text(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "markdown"}
                                                     for k, v in report.items()}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
