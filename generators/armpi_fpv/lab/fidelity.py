"""How close are the simulated ArmPi FPV's readings to the real robot's? Statistics and a classifier two-sample test.

The fidelity report, simulated against real, for each of the 18 bus channels (position, voltage and
temperature of servos 1..6):

- **Statistics** of the simulated normal sessions (every step of class 0: the train and valid sessions of
  ``data/armpi_fpv``) and of the real normal runs (``params["normal"]`` of ``data/armpi_real``, at least
  :data:`MIN_RUN_S` long: the calibration's 21 runs), each within its run (no change, segment or spectrum crosses
  a run), then pooled over the runs; their ratio sim / real, passed when it lies in :data:`RATIO_BAND`:

  - ``range``, ``sd``: each run's range (max - min) and SD, averaged over the real runs; the simulated sessions
    are cut into non-overlapping pieces as long as each real run (a session shorter than one: whole), so both sides
    are measured over the same durations (a range grows with the time it is taken over);
  - ``sd_all``: the SD over all samples (the data card's "spread": levels and swings together);
  - ``abs_change_<L>s_q<P>``, ``abs_change_<L>s_mean``: the quantiles :data:`QUANTILES` and the mean of the absolute
    change over L = 1, 10, 60 s (every sample to the one L later in the same run);
  - ``acf_changes_<L>s``: the lag-1 autocorrelation of consecutive changes over L = 0.1, 1, 10 s (the run read every
    L, its first differences; -1 a reading that flips between two steps at every sample, -0.5 white noise on a
    steady level, 0 a random walk, > 0 persistent heating or cooling);
  - ``psd_<lo>-<hi>hz``: the power of the reading in the frequency bands :data:`BANDS_HZ` (Welch, Hann windows of
    :data:`WINDOW_S`, half overlapping, each window's mean removed, averaged over every window of every run).

  Where the real and simulated values are both within :data:`ZERO` of 0 (a quantile of 0 on both sides; an
  autocorrelation both sides call none) the ratio is 1. ``mean`` and ``range_whole`` (each whole run's range,
  the data card's figure) are reported beside them, not tested.

- **C2ST** (classifier two-sample test): scikit-learn's ``HistGradientBoostingClassifier`` separates simulated
  from real non-overlapping 60 s windows (:data:`WINDOW_S`) from :data:`FEATURES` of each channel (mean, SD,
  range, last - first, mean absolute 1 s change, lag-1 autocorrelation of the 0.1 s changes), cross-validated by
  run (``StratifiedGroupKFold``: every simulated session and real run is a group, and every fold holds both
  kinds); its ROC AUC (0.5: indistinguishable, 1: always told apart) is the mean +- SD over the folds and the
  pooled out-of-fold AUC, for the 18 channels, per family, and for the 18 channels against the real
  pick-and-place runs alone (the simulation does only pick and place).

The real runs are read on their recorded time stamps (``extras/time_s``: the logger's rows are 0.1 s apart only
nominally) and resampled to the simulator's 0.1 s grid by holding each reading until the next (quantised readings
stay quantised); the report lists, for every real run, its rows, stamped duration, rows x 0.1 s, largest gap and
60 s windows. Deterministic for a given seed (the folds and the trees).

Example:
    python -m generators.armpi_fpv.lab.fidelity --sim data/armpi_fpv --real data/armpi_real --out results/armpi_fidelity
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import welch

from dtsim.errors import UsageError
from generators.armpi_fpv.kinematics import SERVO_IDS
from generators.armpi_fpv.lab.two_sample import (
    CHANNELS,
    DT_S,
    FAMILIES,
    FEATURES,
    WINDOW_S,
    acf1,
    c2st,
    feature_aucs,
    steps,
    window_features,
)

UNITS = {"position": "units", "voltage": "mV", "temperature": "degC"}
MIN_RUN_S = 30.0
CHANGE_LAGS_S = (1.0, 10.0, 60.0)
ACF_SCALES_S = (0.1, 1.0, 10.0)
QUANTILES = (0.5, 0.9, 0.95, 0.99)
BANDS_HZ = ((1 / 60, 0.05), (0.05, 0.15), (0.15, 0.5), (0.5, 1.5), (1.5, 5.0))
#: sim / real within this band passes (within a factor 1.5 either way).
RATIO_BAND = (0.67, 1.5)
#: The C2ST's target on the 18 channels and per family.
AUC_TARGET = 0.70
#: |value| at or below which a statistic counts as 0 (autocorrelations: no correlation; the others: exactly 0).
ZERO = {"acf": 0.05}
#: Statistics reported beside the tested ones, not tested.
CONTEXT = ("mean", "range_whole")


@dataclass
class Source:
    """Runs of one side on the 0.1 s grid: ``runs`` (n_i, 18) in :data:`CHANNELS` order, their names and activities."""

    name: str
    runs: list[np.ndarray]
    names: list[str]
    activities: list[str] = field(default_factory=list)


def on_grid(time_s: np.ndarray, x: np.ndarray, dt: float = DT_S) -> np.ndarray:
    """Readings at their time stamps -> on a ``dt`` grid from the first stamp, each held until the next reading.

    Args:
        time_s: (n,) increasing stamps, s.
        x: (n, ...) readings.
        dt: the grid step, s.

    Returns:
        (m, ...) with m = floor((t_last - t_first) / dt) + 1: at grid time g the last reading stamped at or before g.
    """
    t = np.asarray(time_s, float) - float(time_s[0])
    grid = np.arange(int(np.floor(t[-1] / dt + 1e-9)) + 1) * dt
    return x[np.searchsorted(t, grid + 1e-9, side="right") - 1]


def _dataset(path: Path):
    from dtsim.data import ShardDataset

    if not (Path(path) / "manifest.json").is_file():
        raise UsageError(f"{path} is not a dataset folder (no manifest.json)")
    return ShardDataset(path, channels=list(CHANNELS))


def load_sim(path: Path) -> Source:
    """The simulated sessions of a dataset with no labelled step (the normal ones), as they are (0.1 s steps)."""
    ds = _dataset(path)
    runs, names = [], []
    for k in range(len(ds.runs)):
        record = ds.read_run(k)
        if not record.step_class.any():
            runs.append(record.channels.astype(float))
            names.append(f"sim_{int(ds.runs[k]['run_index']):03d}")
    if not runs:
        raise UsageError(f"{path}: no run without a labelled step")
    return Source("sim", runs, names, ["pick_and_place"] * len(runs))


def load_real(path: Path, min_run_s: float = MIN_RUN_S) -> tuple[Source, list[dict]]:
    """The real normal runs of an ``armpi_real`` dataset of at least ``min_run_s`` on the 0.1 s grid, and their cuts.

    Returns:
        the runs, and one row per normal run (kept or not): folder name, activity, rows, stamped duration,
        rows x 0.1 s, largest and smallest stamp interval, grid samples, 60 s windows, the reader's time notes.
    """
    ds = _dataset(path)
    runs, names, activities, cuts = [], [], [], []
    for k in range(len(ds.runs)):
        record = ds.read_run(k)
        if "normal" not in record.params or "time_s" not in record.extras:
            raise UsageError(f"{path}: not a recording dataset (runs without params['normal'] or extras/time_s)")
        if not record.params["normal"]:
            continue
        t = record.extras["time_s"]
        x = on_grid(t, record.channels.astype(float))
        name = Path(record.params["folder"]).name
        steps = np.diff(t)
        kept = float(t[-1] - t[0]) >= min_run_s
        cuts.append({"run": name, "activity": record.params["activity"], "kept": kept, "rows": int(t.size),
                     "stamped_s": round(float(t[-1] - t[0]), 2), "rows_x_dt_s": round(t.size * DT_S, 2),
                     "max_gap_s": round(float(steps.max()), 3), "min_gap_s": round(float(steps.min()), 3),
                     "grid_samples": int(x.shape[0]), "windows_60s": int(x.shape[0] // round(WINDOW_S / DT_S)),
                     "time_notes": list(record.params.get("time_notes", []))})
        if kept:
            runs.append(x)
            names.append(name)
            activities.append(record.params["activity"])
    if not runs:
        raise UsageError(f"{path}: no normal run of at least {min_run_s:g} s")
    return Source("real", runs, names, activities), cuts


def _pieces(runs: list[np.ndarray], length: int) -> list[np.ndarray]:
    """Non-overlapping pieces of ``length`` samples of every run (a run no longer than that: whole)."""
    out = []
    for x in runs:
        out += [x] if x.shape[0] <= length else [x[i:i + length] for i in range(0, x.shape[0] - length + 1, length)]
    return out


def band_powers(runs: list[np.ndarray], window_s: float = WINDOW_S) -> np.ndarray:
    """(bands, c): power in each band of :data:`BANDS_HZ` (units^2), Welch over every window of every run."""
    n = steps(window_s)
    total, weight = 0.0, 0
    for x in runs:
        if x.shape[0] < n:
            continue
        f, p = welch(x, fs=1 / DT_S, window="hann", nperseg=n, noverlap=n // 2, detrend="constant", axis=0)
        segments = (x.shape[0] - n) // (n // 2) + 1
        total, weight = total + p * segments, weight + segments
    if not weight:
        raise UsageError(f"no run of {window_s:g} s for the power spectrum")
    p, df = total / weight, f[1] - f[0]
    rows = []
    for i, (lo, hi) in enumerate(BANDS_HZ):
        top = f <= hi + 1e-9 if i == len(BANDS_HZ) - 1 else f < hi - 1e-9
        rows.append(p[(f >= lo - 1e-9) & top].sum(axis=0) * df)
    return np.array(rows)


def _band_name(lo: float, hi: float) -> str:
    return f"psd_{lo:.3g}-{hi:.3g}hz"


def statistics(runs: list[np.ndarray], lengths: list[int] | None = None, window_s: float = WINDOW_S) -> dict:
    """Every statistic of the module docstring: name -> (c,) array over the channels of ``runs``.

    Args:
        runs: (n_i, c) arrays on the 0.1 s grid.
        lengths: the durations (samples) ``range`` and ``sd`` are measured over: for each, the mean over the
            non-overlapping pieces of ``runs`` that long, then the mean over ``lengths``; None: each run whole.
        window_s: the power spectrum's window.
    """
    every = np.concatenate(runs)
    pieces = [[x] for x in runs] if lengths is None else [_pieces(runs, n) for n in lengths]
    out = {"mean": every.mean(axis=0), "sd_all": every.std(axis=0),
           "range": np.mean([np.mean([np.ptp(x, axis=0) for x in g], axis=0) for g in pieces], axis=0),
           "sd": np.mean([np.mean([x.std(axis=0) for x in g], axis=0) for g in pieces], axis=0),
           "range_whole": np.mean([np.ptp(x, axis=0) for x in runs], axis=0)}
    for lag_s in CHANGE_LAGS_S:
        lag = steps(lag_s)
        d = [np.abs(x[lag:] - x[:-lag]) for x in runs if x.shape[0] > lag]
        d = np.concatenate(d) if d else np.full((1, every.shape[1]), np.nan)  # no run that long: not measured
        for q in QUANTILES:
            out[f"abs_change_{lag_s:g}s_q{round(q * 100)}"] = np.quantile(d, q, axis=0)
        out[f"abs_change_{lag_s:g}s_mean"] = d.mean(axis=0)
    for scale_s in ACF_SCALES_S:
        out[f"acf_changes_{scale_s:g}s"] = acf1([np.diff(x[::steps(scale_s)], axis=0) for x in runs])
    for (lo, hi), p in zip(BANDS_HZ, band_powers(runs, window_s), strict=True):
        out[_band_name(lo, hi)] = p
    return out


def ratio(sim: float, real: float, zero: float = 0.0) -> float:
    """The ratio sim / real: 1 where both are within ``zero`` of 0, +-inf where only the real one is 0."""
    if abs(sim) <= zero and abs(real) <= zero:
        return 1.0
    if real == 0:
        return float(np.copysign(np.inf, sim))
    return sim / real


def passes(r: float) -> bool:
    """Whether a ratio lies in :data:`RATIO_BAND`."""
    return RATIO_BAND[0] <= r <= RATIO_BAND[1]


def compare(sim: dict, real: dict, channels: tuple[str, ...] = CHANNELS) -> dict:
    """Both sides' statistics side by side: name -> channel -> {sim, real, ratio, pass} (None: :data:`CONTEXT`)."""
    out: dict = {}
    for name in sim:
        zero = ZERO.get(name.split("_")[0], 0.0)
        out[name] = {}
        for j, ch in enumerate(channels):
            r = ratio(float(sim[name][j]), float(real[name][j]), zero)
            out[name][ch] = {"sim": _round(sim[name][j]), "real": _round(real[name][j]), "ratio": _round(r),
                             "pass": None if name in CONTEXT else passes(r)}
    return out


def _round(v: float) -> float | str:
    v = float(v)
    return str(v) if not np.isfinite(v) else float(f"{v:.4g}")


def comparison(sim: Source, real_runs: list[np.ndarray], window_s: float = WINDOW_S) -> dict:
    """Every statistic of both sides (the simulation cut to ``real_runs``' lengths), compared, and pass counts."""
    lengths = [x.shape[0] for x in real_runs]
    table = compare(statistics(sim.runs, lengths, window_s), statistics(real_runs, None, window_s))
    tested = [n for n in table if n not in CONTEXT]
    counts = {ch: {"passed": sum(table[n][ch]["pass"] for n in tested), "of": len(tested)} for ch in CHANNELS}
    families = {f: {"passed": sum(counts[f"{f}_{k}"]["passed"] for k in SERVO_IDS),
                    "of": len(tested) * len(SERVO_IDS)} for f in FAMILIES}
    return {"statistics": table, "passed": counts, "passed_per_family": families}


def report(sim: Source, real: Source, seed: int = 0, folds: int = 5, window_s: float = WINDOW_S) -> dict:
    """Both comparisons (every real normal run; the pick-and-place ones), the C2STs and the feature AUCs."""
    pnp = [x for x, a in zip(real.runs, real.activities, strict=True) if a == "pick_and_place"]
    tests = {"all": list(range(len(CHANNELS)))}
    tests.update({f: [j for j, ch in enumerate(CHANNELS) if ch.startswith(f)] for f in FAMILIES})
    auc = {name: c2st(sim.runs, real.runs, cols, seed, folds, window_s) for name, cols in tests.items()}
    if len(set(window_features(pnp, window_s)[1])) >= folds:
        auc["all_vs_real_pick_and_place"] = c2st(sim.runs, pnp, tests["all"], seed, folds, window_s)
    for v in auc.values():
        v["pass"] = v["auc_mean"] <= AUC_TARGET
    rep = {"channels": list(CHANNELS), "ratio_band": list(RATIO_BAND), "auc_target": AUC_TARGET, "seed": seed,
           "window_s": window_s, "features": list(FEATURES), "context": list(CONTEXT),
           "sim_runs": sim.names, "real_runs": real.names,
           "sim_hours": round(sum(x.shape[0] for x in sim.runs) * DT_S / 3600, 3),
           "real_hours": round(sum(x.shape[0] for x in real.runs) * DT_S / 3600, 3),
           **comparison(sim, real.runs, window_s), "c2st": auc,
           "feature_auc": feature_aucs(sim.runs, real.runs, window_s)}
    rep["tested"] = [n for n in rep["statistics"] if n not in CONTEXT]
    if pnp:
        rep["pick_and_place"] = {"real_runs": [n for n, a in zip(real.names, real.activities, strict=True)
                                               if a == "pick_and_place"], **comparison(sim, pnp, window_s)}
    return rep


def _family_tables(comp: dict, context: list[str]) -> list[str]:
    lines = []
    for fam in FAMILIES:
        chans = [f"{fam}_{k}" for k in SERVO_IDS]
        c = comp["passed_per_family"][fam]
        lines += ["", f"### {fam} ({UNITS[fam]}): {c['passed']} of {c['of']} pass", "",
                  "| statistic | " + " | ".join(f"servo {k}" for k in SERVO_IDS) + " |",
                  "|---|" + "---|" * len(SERVO_IDS)]
        for name, row in comp["statistics"].items():
            cells = []
            for ch in chans:
                v = row[ch]
                mark = "" if v["pass"] is None else (" ok" if v["pass"] else " **x**")
                cells.append(f"{_fmt(v['sim'])} / {_fmt(v['real'])} = {_fmt(v['ratio'])}{mark}")
            lines.append(f"| {name}{' (context)' if name in context else ''} | " + " | ".join(cells) + " |")
        lines.append("| passed | " + " | ".join(f"{comp['passed'][ch]['passed']} / {comp['passed'][ch]['of']}"
                                               for ch in chans) + " |")
    return lines


def markdown(rep: dict) -> str:
    """The report as Markdown: the C2STs, the feature AUCs, then per family every statistic per servo."""
    lines = ["# ArmPi FPV fidelity: simulated against real", "",
             f"{len(rep['sim_runs'])} simulated sessions ({rep['sim_hours']:.2f} h) against {len(rep['real_runs'])} "
             f"real normal runs ({rep['real_hours']:.2f} h). A statistic passes when sim / real lies in "
             f"{rep['ratio_band'][0]}-{rep['ratio_band'][1]}; the C2ST when its AUC is <= {rep['auc_target']}.", "",
             f"## C2ST (ROC AUC, simulated vs real {rep['window_s']:g} s windows, folds grouped by run)", "",
             "| channels | AUC mean +- SD over folds | pooled | windows sim / real | runs sim / real | pass |",
             "|---|---|---|---|---|---|"]
    for name, v in rep["c2st"].items():
        lines.append(f"| {name} | {v['auc_mean']:.3f} +- {v['auc_sd']:.3f} | {v['auc_pooled']:.3f} | "
                     f"{v['windows_sim']} / {v['windows_real']} | {v['groups_sim']} / {v['groups_real']} | "
                     f"{'yes' if v['pass'] else 'no'} |")
    lines += ["", "The single window features that separate best, per family (the AUC of the raw feature as the "
              "score; > 0.5: larger in the real windows):", ""]
    for fam in FAMILIES:
        top = sorted(((k, v) for k, v in rep["feature_auc"].items() if k.startswith(fam)),
                     key=lambda kv: -abs(kv[1] - 0.5))[:6]
        lines.append(f"- {fam}: " + ", ".join(f"{k} {v:.2f}" for k, v in top))
    lines += ["", "## Statistics, sim / real = ratio, against every real normal run"]
    lines += _family_tables(rep, rep["context"])
    if "pick_and_place" in rep:
        pnp = rep["pick_and_place"]
        lines += ["", f"## Statistics against the real pick-and-place runs only ({len(pnp['real_runs'])} runs)"]
        lines += _family_tables(pnp, rep["context"])
    return "\n".join(lines) + "\n"


def _fmt(v: float | str) -> str:
    return v if isinstance(v, str) else f"{v:.4g}"


def figure(rep: dict, sim: Source, real: Source, path: Path) -> None:
    """Top: the temperature changes over a window per servo, sim vs real; bottom: log2 ratios, the AUCs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dtsim.plot import save

    lag = steps(rep["window_s"])
    fig = plt.figure(figsize=(15, 9))
    grid = fig.add_gridspec(2, 6, height_ratios=(1, 1.6))
    for k in SERVO_IDS:
        ax = fig.add_subplot(grid[0, k - 1])
        j = CHANNELS.index(f"temperature_{k}")
        for src, colour in ((real, "tab:red"), (sim, "tab:blue")):
            d = np.concatenate([x[lag:, j] - x[:-lag, j] for x in src.runs if x.shape[0] > lag] or [[]])
            ax.hist(d, bins=np.arange(-20.5, 21.5), density=True, histtype="step", color=colour, label=src.name)
        ax.set_yscale("log")
        ax.set_title(f"servo {k}: change over {rep['window_s']:g} s, K", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.axes[0].legend(fontsize=7)
    ax = fig.add_subplot(grid[1, :4])
    names = rep["tested"]
    r = np.array([[_log2(rep["statistics"][n][ch]["ratio"]) for ch in CHANNELS] for n in names])
    image = ax.imshow(np.clip(r, -3, 3), cmap="RdBu_r", vmin=-3, vmax=3, aspect="auto")
    for i, name in enumerate(names):
        for j, ch in enumerate(CHANNELS):
            if not rep["statistics"][name][ch]["pass"]:
                ax.text(j, i, "x", ha="center", va="center", fontsize=6, color="white" if abs(r[i, j]) > 1.5 else "k")
    ax.set_xticks(range(len(CHANNELS)), [c.replace("temperature", "T").replace("voltage", "V").replace(
        "position", "P") for c in CHANNELS], fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    fig.colorbar(image, ax=ax, label="log2(sim / real); x: outside 0.67-1.5")
    ax = fig.add_subplot(grid[1, 4:])
    keys = list(rep["c2st"])
    ax.barh(range(len(keys)), [rep["c2st"][k]["auc_mean"] for k in keys],
            xerr=[rep["c2st"][k]["auc_sd"] for k in keys], color="tab:grey")
    ax.axvline(AUC_TARGET, color="tab:red", linestyle="--", label=f"target {AUC_TARGET}")
    ax.axvline(0.5, color="black", linewidth=0.8)
    ax.set_yticks(range(len(keys)), [k.replace("_vs_", "\nvs ") for k in keys], fontsize=7)
    ax.set_xlim(0.4, 1.02)
    ax.set_xlabel("C2ST ROC AUC (mean +- SD over folds)")
    ax.legend(fontsize=7)
    fig.suptitle("ArmPi FPV: simulated vs real normal runs", fontsize=10)
    fig.tight_layout()
    save(fig, path, dpi=80)
    plt.close(fig)


def _log2(v: float | str) -> float:
    v = float(v)
    return np.sign(v) * 9 if not np.isfinite(v) else (np.log2(v) if v > 0 else -9.0)


def _versions(path: Path) -> dict:
    manifest = json.loads((Path(path) / "manifest.json").read_text())
    return {"dataset": manifest.get("dataset"), "git_commit": manifest.get("versions", {}).get("git_commit")}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: ``fidelity.json``, ``fidelity.md`` and ``fidelity.png`` into ``--out``."""
    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.fidelity", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim", type=Path, default=Path("data/armpi_fpv"), help="simulated dataset (armpi_fpv)")
    parser.add_argument("--real", type=Path, default=Path("data/armpi_real"), help="real dataset (armpi_real)")
    parser.add_argument("--out", type=Path, default=Path("results/armpi_fidelity"))
    parser.add_argument("--seed", type=int, default=0, help="the C2ST's folds and trees")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--min-run-s", type=float, default=MIN_RUN_S, help="shortest real run kept")
    parser.add_argument("--window-s", type=float, default=WINDOW_S, help="C2ST and spectrum window")
    args = parser.parse_args(argv)
    try:
        for label, path in (("--sim", args.sim), ("--real", args.real)):
            if not path.is_dir():
                raise UsageError(f"{label} {path}: no such folder")
        if args.folds < 2 or args.window_s < 2.0:
            raise UsageError("--folds must be >= 2 and --window-s >= 2")
        sim = load_sim(args.sim)
        real, cuts = load_real(args.real, args.min_run_s)
        rep = {"sim_data": _versions(args.sim), "real_data": _versions(args.real), "min_run_s": args.min_run_s,
               **report(sim, real, args.seed, args.folds, args.window_s), "real_cuts": cuts}
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fidelity.json").write_text(json.dumps(rep, indent=1) + "\n")
    (args.out / "fidelity.md").write_text(markdown(rep))
    figure(rep, sim, real, args.out / "fidelity.png")
    for name, v in rep["c2st"].items():
        print(f"C2ST {name}: AUC {v['auc_mean']:.3f} +- {v['auc_sd']:.3f} (pooled {v['auc_pooled']:.3f})")
    for fam, c in rep["passed_per_family"].items():
        print(f"{fam}: {c['passed']} of {c['of']} statistics within {RATIO_BAND[0]}-{RATIO_BAND[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
