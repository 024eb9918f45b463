"""Figures and the summary table of the LSTM digital-twin study (``training.lstm_twin``).

PNG figures (matplotlib, Agg backend; confusion matrices through ``training.plots``) and ``summary.md``: our metrics
beside the paper's (Li, Hu and Zeng, "Robot Fault Detection using Digital Twin and Deep Learning", section 5) and the
public linear-regression RPU reference, which are only ever shown in their own labelled columns.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from training.plots import confusion_matrix_png  # noqa: E402

METRICS = ("accuracy", "precision", "recall", "f1")
MODES = {"no_rpu": "without RPU", "rpu_paper": "RPU, paper's window", "rpu_cumulative": "RPU, cumulative",
         "rise_threshold": "floor: temperature rise, no model"}
COLOURS = {"no_rpu": "tab:orange", "rpu_paper": "tab:blue", "rpu_cumulative": "tab:green", "rise_threshold": "grey"}


def title(text: str, quick: bool) -> str:
    """Figure title, marked when the run was a quick one."""
    return f"[QUICK RUN] {text}" if quick else text


def loss_curves_png(history: dict, best_epoch: int, path: Path, heading: str) -> None:
    """Training and validation MSE (standardised temperature) per epoch, best epoch marked.

    Args:
        history: ``train_loss`` and ``valid_loss`` lists, one value per epoch.
        best_epoch: the epoch whose weights were kept (1-based).
        path: PNG file.
        heading: figure title.
    """
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(epochs, history["train_loss"], marker="o", ms=3, label="train")
    ax.plot(epochs, history["valid_loss"], marker="o", ms=3, label="validation")
    if best_epoch:
        ax.axvline(best_epoch, color="grey", linestyle=":", label=f"best epoch {best_epoch}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (standardised temperature_6)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(heading)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def residual_histogram_png(signed: np.ndarray, threshold: dict, path: Path, heading: str) -> None:
    """Histogram of the validation residuals T6_hat(t) - T6(t) (degC) with +-epsilon_max and the raw maximum."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.hist(signed, bins=80, color="tab:blue", alpha=0.8)
    for sign in (-1, 1):
        ax.axvline(sign * threshold["used"], color="red", linestyle="--",
                   label=f"epsilon_max = {threshold['used']:.2f} degC" if sign > 0 else None)
        ax.axvline(sign * threshold["raw_max"], color="orange", linestyle=":",
                   label=f"max |residual| = {threshold['raw_max']:.2f} degC" if sign > 0 else None)
    ax.set_yscale("log")
    ax.set_xlabel("validation residual of the last point, degC")
    ax.set_ylabel("windows")
    ax.set_title(heading)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def metric_bars_png(ours: dict, paper: dict | None, path: Path, heading: str) -> None:
    """Accuracy, precision, recall and F1 of every mode (mean, std over seeds as error bars), the paper's apart.

    Args:
        ours: mode -> {metric: ``detection.mean_std`` over seeds} (``over_seeds`` of metrics.json).
        paper: the paper's metrics with RPU, or None.
        path: PNG file.
        heading: figure title.
    """
    bars = [(MODES[m], {k: ours[m][k]["mean"] for k in METRICS}, {k: ours[m][k]["std"] for k in METRICS},
             {"color": COLOURS[m]}) for m in MODES if m in ours]
    if paper is not None:
        bars.append(("paper (with RPU)", paper, {}, {"hatch": "//", "color": "lightgrey", "edgecolor": "black"}))
    width = 0.8 / len(bars)
    x = np.arange(len(METRICS))
    fig, ax = plt.subplots(figsize=(7.5, 4))
    for i, (name, values, stds, style) in enumerate(bars):
        heights = [values[k] or 0.0 for k in METRICS]
        errors = [stds.get(k) or 0.0 for k in METRICS]
        rects = ax.bar(x + (i - (len(bars) - 1) / 2) * width, heights, width, yerr=errors, capsize=2, label=name,
                       **style)
        ax.bar_label(rects, labels=["n/a" if values[k] is None else f"{values[k]:.3f}" for k in METRICS],
                     fontsize=7, padding=1)
    ax.set_xticks(x, METRICS)
    ax.set_ylim(0, 1.25)
    ax.set_ylabel("score (per sample), mean +- std over seeds")
    ax.legend(fontsize=8, loc="upper center", ncol=len(bars))
    ax.set_title(heading)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pick_event(results: list[dict]) -> tuple[dict, tuple[int, int]] | None:
    """The event where RPU changes the most alarms (ties: the longest); None when there is no scored event."""
    best, best_key = None, None
    for r in results:
        for start, stop in r["events"]:
            if stop <= r["last"][0]:
                continue
            span = slice(start, stop)
            gain = int(r["rpu_paper"]["alarm_full"][span].sum()) - int(r["no_rpu"]["alarm_full"][span].sum())
            key = (gain, stop - start)
            if best_key is None or key > best_key:
                best, best_key = (r, (start, stop)), key
    return best


def fault_event_png(results: list[dict], threshold: float, dt: float, path: Path, heading: str) -> bool:
    """Time plot of one fault event: measured and predicted T6 without and with RPU, threshold band, labels, alarms.

    Args:
        results: per-run detection results of ``training.lstm_twin.evaluate.detect``.
        threshold: epsilon_max, degC.
        dt: sample interval, s.
        path: PNG file.
        heading: figure title.

    Returns:
        False (and no file) when no run has a scored fault event.
    """
    picked = _pick_event(results)
    if picked is None:
        return False
    r, (start, stop) = picked
    last = r["last"]
    lo, hi = max(int(last[0]), start - 150), min(int(last[-1]) + 1, stop + 150)
    sel = (last >= lo) & (last < hi)
    t = last[sel] * dt
    fig, (ax, ax_alarm) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.axvspan(start * dt, (stop - 1) * dt, color="red", alpha=0.12, label="labelled fault")
    ax.plot(t, r["truth"][sel], color="black", lw=1.2, label="measured T6")
    ax.plot(t, r["no_rpu"]["pred"][sel], color=COLOURS["no_rpu"], lw=1.6, label="predicted T6, without RPU")
    ax.plot(t, r["rpu_paper"]["pred"][sel], color=COLOURS["rpu_paper"], lw=1, label="predicted T6, with RPU")
    band = r["rpu_paper"]["pred"][sel]
    ax.fill_between(t, band - threshold, band + threshold, color=COLOURS["rpu_paper"],
                    alpha=0.15, label=f"with-RPU prediction +- epsilon_max ({threshold:.2f} degC)")
    ax.set_ylabel("temperature_6, degC")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{heading}: run {r['run_index']}, fault steps {start}-{stop - 1}")
    shown = [m for m in MODES if m in r]
    for row, mode in enumerate(shown):
        hits = t[r[mode]["alarm"][sel]]
        ax_alarm.scatter(hits, np.full(hits.size, row), marker="|", color=COLOURS[mode], s=60)
    ax_alarm.axvspan(start * dt, (stop - 1) * dt, color="red", alpha=0.12)
    ax_alarm.set_yticks(range(len(shown)), [f"alarm, {MODES[m]}" for m in shown], fontsize=6)
    ax_alarm.set_ylim(-0.7, len(shown) - 0.3)
    ax_alarm.set_xlabel("time in run, s (sample index x dt)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _confusions(out: Path, prefix: str, matrices: dict, heading: str) -> None:
    """One confusion-matrix PNG per mode of ``matrices`` ({mode: [[tn, fp], [fn, tp]]})."""
    for mode, words in [(m, w) for m, w in MODES.items() if m in matrices]:
        matrix = np.asarray(matrices[mode])
        counts = f"TN {matrix[0, 0]} FP {matrix[0, 1]} FN {matrix[1, 0]} TP {matrix[1, 1]}"
        confusion_matrix_png(matrix, ["normal", "fault"], out / f"{prefix}_{mode}.png",
                             f"{heading}, {words}\n{counts}")


def _summed(detections: list[dict]) -> dict:
    """{mode: confusion matrix summed over seeds} of per-seed ``{mode: {"confusion_matrix": ...}}``."""
    return {m: np.sum([d[m]["confusion_matrix"] for d in detections], axis=0) for m in detections[0]}


def _seeds_words(metrics: dict) -> str:
    seeds = metrics["seeds"]
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"summed over seeds {', '.join(map(str, seeds))}"


#: Experiment -> the words its figures and summary use for its data.
DATA_WORDS = {"sim": "sim", "sim_stall": "sim stall", "real_eq1": "real + Eq. 1"}


def seed_figures(folder: Path, entry: dict, signed: np.ndarray, quick: bool, words: str) -> None:
    """The training figures of one seed's twin into its folder: loss curves and validation residuals.

    Args:
        folder: the seed's folder (``seed_<seed>/``).
        entry: the seed's ``per_seed`` entry (``training``, ``threshold``).
        signed: its signed validation residuals, degC.
        quick: a quick run (titles say so).
        words: the data and seed, for the titles.
    """
    info = entry["training"]
    loss_curves_png(info["history"], info["best_epoch"], folder / "loss_curves.png", title(f"LSTM twin ({words})",
                                                                                           quick))
    residual_histogram_png(signed, entry["threshold"], folder / "residual_histogram.png",
                           title(f"validation residuals ({words})", quick))


def detection_figures(out: Path, metrics: dict, results: list[dict], threshold: float, dt: float, quick: bool,
                      words: str, paper: dict | None) -> None:
    """The test-set figures of an experiment of the paper's protocol or of ``sim_stall`` into ``out``.

    Confusion matrices summed over seeds, per-sample metric bars (mean +- std over seeds) and one fault event of
    the first seed's twin (``results``, its epsilon_max ``threshold``).
    """
    _confusions(out, "confusion", _summed([e["detection"] for e in metrics["per_seed"]]),
                title(f"{words} test set, {_seeds_words(metrics)}", quick))
    metric_bars_png(metrics["over_seeds"], paper, out / "metrics_bar.png",
                    title(f"{words} test set, per-sample metrics over seeds {metrics['seeds']}", quick))
    fault_event_png(results, threshold, dt, out / "fault_event.png",
                    title(f"{words} test fault event, seed {metrics['seeds'][0]}", quick))


def real_figures(out: Path, metrics: dict, fold0: list[dict], sim_results: list[dict] | None, threshold0: float,
                 dt: float, quick: bool) -> None:
    """Every figure of the real-robot experiment into ``out`` (events: the first seed's twins)."""
    per_seed, seed = metrics["per_seed"], metrics["seeds"][0]
    _confusions(out, "confusion_real_trained", _summed([p["settings"][0]["pooled"] for p in per_seed]),
                title(f"real faulty runs, real-trained twins (all folds, {_seeds_words(metrics)})", quick))
    if len(per_seed[0]["settings"]) > 1:
        _confusions(out, "confusion_sim_trained", _summed([p["settings"][1]["pooled"] for p in per_seed]),
                    title(f"real faulty runs, sim-trained twin ({_seeds_words(metrics)})", quick))
    settings = metrics["over_seeds"]
    fig, ax = plt.subplots(figsize=(8, 4))
    names = [f"{s['name']}\nepsilon: {s['threshold_source']}" for s in settings]
    x = np.arange(len(settings))
    width = 0.8 / len(MODES)
    for i, (mode, words) in enumerate(MODES.items()):
        stats = [s["per_run_f1"].get(mode, {}) for s in settings]
        means = [st.get("mean") or 0.0 for st in stats]
        stds = [st.get("std") or 0.0 for st in stats]
        ax.bar(x + (i - (len(MODES) - 1) / 2) * width, means, width, yerr=stds, capsize=3, label=words,
               color=COLOURS[mode])
    ref = metrics["linear_rpu_reference"]
    ax.axhline(ref["f1_mean"], color="black", linestyle="--",
               label=f"reference: linear-regression RPU, F1 {ref['f1_mean']:.2f} +- {ref['f1_std']:.2f} over runs")
    ax.axhspan(ref["f1_mean"] - ref["f1_std"], ref["f1_mean"] + ref["f1_std"], color="grey", alpha=0.15)
    ax.set_xticks(x, names, fontsize=7)
    ax.set_ylim(0, 1.3)
    ax.set_ylabel(f"per-run F1 (mean over runs),\nmean +- std over seeds {metrics['seeds']}", fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title(title("real robot, motor-6 fault runs", quick))
    fig.tight_layout()
    fig.savefig(out / "per_run_f1.png", dpi=110)
    plt.close(fig)
    fault_event_png(fold0, threshold0, dt, out / "fault_event_real_trained.png",
                    title(f"real fault, real-trained twin (seed {seed}, fold 0)", quick))
    if sim_results is not None:
        fault_event_png(sim_results, per_seed[0]["settings"][1]["thresholds"][0]["used"], dt,
                        out / "fault_event_sim_trained.png", title(f"real fault, sim-trained twin (seed {seed})",
                                                                   quick))


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.2f} %"


def _num(value: float | None, fmt: str = ".1f") -> str:
    return "–" if value is None else format(value, fmt)


def _pm(stats: dict, percent: bool = True) -> str:
    """``mean +- std`` of a ``detection.mean_std`` over seeds (the mean alone for one seed; why, when undefined)."""
    if stats["mean"] is None:
        return f"undefined ({stats.get('undefined', 'no value')})"
    scale, unit, fmt = (100, " %", ".2f") if percent else (1, "", ".3f")
    text = format(scale * stats["mean"], fmt) + ("" if stats["std"] is None else
                                                 f" +- {format(scale * stats['std'], fmt)}") + unit
    return text + (f" ({stats['undefined']} for some seed)" if stats.get("undefined") else "")


def _detection_table(summary: dict, paper: dict | None) -> list[str]:
    """Per-sample metrics and event recall of each mode over seeds, with the paper's column where it applies."""
    modes = [m for m in MODES if m in summary]
    tail = " | paper, with RPU |" if paper else " |"
    lines = ["| metric (per sample), mean +- std over seeds | " + " | ".join(f"ours, {MODES[m]}" for m in modes)
             + tail, "|---|" + "---|" * (len(modes) + bool(paper))]
    for k in METRICS:
        lines.append(f"| {k} | " + " | ".join(_pm(summary[m][k]) for m in modes)
                     + (f" | {_pct(paper[k])} |" if paper else " |"))
    lines.append("| event recall | " + " | ".join(_pm(summary[m]["event_recall"]) for m in modes)
                 + (" | – |" if paper else " |"))
    return lines


def _seed_table(m: dict) -> list[str]:
    """One line per seed: its training, epsilon_max, F1 of every mode and the paper's RPU's detection delay."""
    entries = m["per_seed"]
    modes = [k for k in MODES if k in entries[0]["detection"]]
    trained = "training" in entries[0]
    head = "| seed | " + ("epochs run (best) | training, min | " if trained else "") + "epsilon_max, degC (raw max) | "
    lines = [head + " | ".join(f"F1, {MODES[k]}" for k in modes) + " | mean detection delay, RPU (paper's window), "
             "samples |", "|---|" + "---|" * ((2 if trained else 0) + 2 + len(modes))]
    for e in entries:
        tr, th, det = e.get("training"), e["threshold"], e["detection"]
        cells = [str(e["seed"])]
        if trained:
            cells += [f"{tr['epochs_run']} ({tr['best_epoch']})", f"{tr['train_seconds'] / 60:.1f}"]
        cells += [f"{th['used']:.3f} ({th['raw_max']:.3f})", *(_pct(det[k]["samples"]["f1"]) for k in modes),
                  _num(det["rpu_paper"]["events"]["delay_mean_samples"])]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _old_layout(experiment: str, m: dict) -> list[str] | None:
    """A note in place of a section whose metrics.json predates the seeds (one seed, no ``per_seed``)."""
    if "per_seed" in m:
        return None
    return [f"## {experiment}: its metrics.json predates the seeds (one seed, the old layout); run it again", ""]


def _sim_section(m: dict, paper: dict) -> list[str]:
    """Summary lines of an experiment of the paper's protocol (``sim``, ``real_eq1``) from its metrics.json."""
    sim = m.get("experiment", "sim") == "sim"
    old = _old_layout(m.get("experiment", "sim"), m)
    if old:
        return old
    th = m["per_seed"][0]["threshold"]
    lines = []
    if m["quick"]:
        lines += ["**QUICK RUN** (`--quick`: few epochs, subsampled training windows): not a reproduction.", ""]
    heading = "Simulated ArmPi" if sim else "Real ArmPi normal runs with Eq. 1 injected (the paper's protocol)"
    lines += [
        f"## {heading} (`{m['dataset']['path']}`), test runs {m['runs']['test']}", "",
        f"Windows train/valid/test {m['windows']['train']}/{m['windows']['valid']}/{m['windows']['test']}"
        + (" (paper 72,761/15,561/15,561)" if sim else "") + f"; seeds {m['seeds']}, one twin each (max "
        f"{m['config']['max_epochs']} epochs, patience {m['config']['patience']}). Threshold rule `{th['rule']}` + "
        f"margin {th['margin']} degC on each twin's own validation residuals (paper: 3 degC).",
        "", *_detection_table(m["over_seeds"], paper if sim else None), "", "Per seed:", "", *_seed_table(m)]
    regs = [e["regression"]["valid"]["last_point"] for e in m["per_seed"]]
    lines += ["Validation, last point, per seed: " + "; ".join(
        f"MSE {r['mse_c2']:.4f} degC^2, R^2 {_num(r['r2'], '.4f')}" for r in regs) + ".", ""]
    return lines + _sensitivity_table(m["per_seed"])


def _sensitivity_table(entries: list[dict]) -> list[str]:
    """Per-sample F1 (precision / recall) of every mode at each seed's epsilon_max and one sensor step above it."""
    modes = [m for m in MODES if m in entries[0]["threshold_sensitivity"][0]]
    lines = ["Sensitivity to epsilon_max (test runs, each seed's threshold fixed from validation, then one sensor "
             "step added; shown, never used to choose): F1 (precision / recall).", "",
             "| seed | epsilon_max | " + " | ".join(MODES[m] for m in modes) + " |", "|---|---|" + "---|" * len(modes)]
    for e in entries:
        for r in e["threshold_sensitivity"]:
            cells = [f"{_pct(r[m]['f1'])} ({_pct(r[m]['precision'])} / {_pct(r[m]['recall'])})" for m in modes]
            label = "rule" if r["added_steps"] == 0 else f"rule + {r['added_steps']} step"
            lines.append(f"| {e['seed']} | {r['epsilon']:.1f} degC ({label}) | " + " | ".join(cells) + " |")
    return lines + [""]


def _stall_section(m: dict) -> list[str]:
    """Summary lines of the ``sim_stall`` experiment from its metrics.json contents."""
    old = _old_layout("sim_stall", m)
    if old:
        return old
    lines = ["**QUICK RUN** (the twin was trained with `--quick`): not a reproduction.", ""] if m["quick"] else []
    return lines + [
        f"## Simulated base stall (`{m['dataset']['path']}`), the sim twins unchanged, test runs {m['runs']['test']}",
        "", f"{m['windows']['test']} test windows; seeds {m['seeds']}: each seed's sim twin with its epsilon_max "
        f"from the {m['per_seed'][0]['threshold']['source']}; the floor's threshold from this dataset's validation "
        "runs (no fault).", "", *_detection_table(m["over_seeds"], None), "", "Per seed:", "", *_seed_table(m)]


def _mean_std(f: dict) -> str:
    """``mean +- std`` of a per-run F1 summary, or a dash where the setting has none."""
    return "–" if f["f1_mean"] is None else f"{f['f1_mean']:.3f} +- {_num(f['f1_std'], '.3f')}"


def _real_row(s: dict, eps: str, reference: dict) -> str:
    """One table row of a real-experiment setting over seeds (``over_seeds`` entry) with its epsilon_max values."""
    f = {k: s["per_run_f1"].get(k) for k in MODES}
    cells = [_pm(f[k], percent=False) if f[k] else "–" for k in MODES]
    return (f"| {s['name']} | {s['threshold_source']} | {eps} | " + " | ".join(cells)
            + f" | {_pm(s['pooled_f1']['no_rpu'], False)} / {_pm(s['pooled_f1']['rpu_paper'], False)} "
            f"| {_pm(s['pooled_precision']['rpu_paper'], False)} / {_pm(s['pooled_recall']['rpu_paper'], False)} "
            f"| {_pm(s['event_recall']['rpu_paper'])} | {reference['f1_mean']:.2f} +- {reference['f1_std']:.2f} |")


def _real_section(m: dict, reference: dict) -> list[str]:
    """Summary lines of the real-robot experiment from its metrics.json contents."""
    old = _old_layout("real", m)
    if old:
        return old
    lines = ["**QUICK RUN** (real experiment): not a reproduction.", ""] if m["quick"] else []
    lines += [f"## Real ArmPi (`{m['dataset']['path']}`): {len(m['runs']['motor6_fault'])} motor-6 fault runs, "
              f"{len(m['runs']['normal'])} normal runs, {m['n_folds']}-fold CV by run for (i), seeds {m['seeds']}",
              "", "Per-run F1 of a seed: the mean over faulty runs (and folds for (i)); every cell below: mean +- std "
              "over seeds (the spread over runs is in the per-seed table). Pooled: all their samples together.",
              "", "| twin | epsilon_max from | epsilon_max, degC, per seed | per-run F1 without RPU "
              "| per-run F1, RPU (paper's window) | per-run F1, RPU (cumulative) "
              "| per-run F1, floor: temperature rise, no model (its threshold from the same normal runs) "
              "| pooled F1 without / with RPU (paper's window) "
              "| pooled precision / recall, RPU (paper's window) | event recall, RPU (paper's window) "
              "| reference: linear-regression RPU, per-run F1 over runs |", "|---" * 11 + "|"]
    for k, s in enumerate(m["over_seeds"]):
        eps = "; ".join(", ".join(f"{t['used']:.2f}" for t in p["settings"][k]["thresholds"]) for p in m["per_seed"])
        lines.append(_real_row(s, eps, reference))
    lines += ["", "Per seed: per-run F1, mean +- std over the faulty runs (population std).", "",
              "| seed | twin | epsilon_max from | " + " | ".join(MODES.values()) + " |",
              "|---|---|---|" + "---|" * len(MODES)]
    none = {"f1_mean": None, "f1_std": None}
    for p in m["per_seed"]:
        for s in p["settings"]:
            lines.append(f"| {p['seed']} | {s['name']} | {s['threshold_source']} | "
                         + " | ".join(_mean_std(s["per_run_f1"].get(k, none)) for k in MODES) + " |")
    if m["sim_model_skipped"]:
        lines += ["", f"Settings (ii) and (iii) skipped: {m['sim_model_skipped']}."]
    return lines + [""]


def write_summary(out: Path, paper: dict, reference: dict) -> Path:
    """Write ``out/summary.md`` from each experiment's ``out/<experiment>/metrics.json`` (those present).

    Args:
        out: results folder.
        paper: the paper's test metrics with RPU (shown in its own column).
        reference: linear-regression RPU per-run F1 ``{"f1_mean", "f1_std"}`` (shown in its own column).

    Returns:
        The summary's path.
    """
    lines = ["# LSTM digital twin with Recursive Prediction Update: ours beside the paper's", ""]
    sections = {"sim": lambda m: _sim_section(m, paper), "sim_stall": _stall_section,
                "real_eq1": lambda m: _sim_section(m, paper), "real": lambda m: _real_section(m, reference)}
    for experiment, section in sections.items():
        path = out / experiment / "metrics.json"
        if path.exists():
            lines += section(json.loads(path.read_text()))
    lines += ["Paper values (Li, Hu and Zeng, section 5) and the linear-regression reference are quoted, never used "
              "in any computation here.", ""]
    path = out / "summary.md"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path
