"""Why do the simulated temperatures move slower than the real ones? The heat's minute-scale swings, sim against real.

The fidelity report (:mod:`.fidelity`) finds the simulated temperatures changing 0.12-0.45 as much as the
real ones over 10 and 60 s. The simulated sensor node is the calibrated one of :mod:`..servo_model` (one node, time
constant R C = 77 s), so its temperature can only move as fast as its heat input swings on that time scale. This
check splits the gap into its two factors, each measured on the same grid (0.1 s) and the same statistics:

- **the model**: the shipped model fed the real recordings (the calibration's replay of the real normal runs of at
  least 30 s, :func:`.calibration.load_runs`, at the shipped ``params.json``): how fast does *its* temperature move
  against the measured one (mean absolute 60 s change, model / measured)?
- **the inputs**: the simulated sessions' own heat against the heat the same model draws from the real readings
  (the within-run SD of the heat's minute means, :func:`minute_swing`), and the bus drops that carry it (the model's
  ``bus`` term: the cable drop of each servo, :func:`.servo_model.bus_drops_mv` of the 1 s mean readings).

Beside them: the heat the real temperatures themselves imply through the shipped node,
``C dT/dt + (T - T_a) / R`` of the 30 s centred mean reading (:func:`implied_heat`); the simulated 60 s changes
after the first :data:`START_S` (a session starts from a drawn first reading and relaxes towards the level its
heat sets, so its early minutes move for that reason alone); the real runs by activity (the arm not moving against
moving); and how the real drops' minute means go with the rigid-body current of the replay (``|tau| / K_t``, the
current the simulated supply draws its drops from, :mod:`..supply`), with the supply as servo 6 reads it (a load
current sags both), with the servo's own reading and with the heat it implies, and whether a drop leads the
reading (:func:`lead_corr`).

Example:
    python -m generators.armpi_fpv.lab.heat_swing --sim data/armpi_fpv --out results/armpi_heat_swing
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dtsim.errors import UsageError
from generators.armpi_fpv import servo_model
from generators.armpi_fpv.config import KT_NM_PER_A, PARAMS_FILE, structure_of
from generators.armpi_fpv.kinematics import SERVO_IDS

DT_S = 0.1
#: Length of the heat's means, s (the node's time constant is 77 s: a swing slower than this moves the reading).
MINUTE_S = 60.0
#: Lag of the temperature change, s (the fidelity report's slowest).
LAG_S = 60.0
#: The simulated sessions' start transient left out of the "after the start" change, s (4 time constants).
START_S = 300.0
#: Centred mean of the real readings before the implied heat's derivative, s (the readings are 1 K steps).
SMOOTH_S = 30.0
#: Real runs in which the arm does not move (the recordings' "Not moving" activity).
RESTING = ("not_moving",)


def minute_means(x: np.ndarray, minute_s: float = MINUTE_S, dt: float = DT_S) -> np.ndarray:
    """(m, c): the means of ``x`` (n, c) over consecutive non-overlapping ``minute_s`` pieces (the tail dropped)."""
    k = int(round(minute_s / dt))
    m = x.shape[0] // k
    return x[:m * k].reshape(m, k, x.shape[1]).mean(axis=1)


def minute_swing(runs: list[np.ndarray], minute_s: float = MINUTE_S, dt: float = DT_S) -> np.ndarray:
    """(c,): the SD of each run's :func:`minute_means` within the run, averaged over the runs with two or more.

    NaN where no run is two pieces long.
    """
    sds = [minute_means(x, minute_s, dt).std(axis=0) for x in runs if x.shape[0] >= 2 * round(minute_s / dt)]
    return np.mean(sds, axis=0) if sds else np.full(runs[0].shape[1], np.nan)


def mean_abs_change(runs: list[np.ndarray], lag_s: float = LAG_S, start_s: float = 0.0,
                    dt: float = DT_S) -> np.ndarray:
    """(c,): the mean of ``|x(t + lag) - x(t)|`` pooled over every ``t >= start_s`` of every run (NaN: none)."""
    lag, start = int(round(lag_s / dt)), int(round(start_s / dt))
    d = [np.abs(x[start + lag:] - x[start:-lag]) for x in runs if x.shape[0] > start + lag]
    return np.concatenate(d).mean(axis=0) if d else np.full(runs[0].shape[1], np.nan)


def implied_heat(temperature: np.ndarray, ambient: np.ndarray, r_k_per_w: float, c_j_per_k: float,
                 smooth_s: float = SMOOTH_S, dt: float = DT_S) -> np.ndarray:
    """(n - 2h, c) W: the heat ``C dT/dt + (T - T_a) / R`` that moves the one-node sensor along ``temperature``.

    Args:
        temperature: (n, c) degC readings.
        ambient: (c,) degC, each servo's surroundings.
        r_k_per_w: R, K/W.
        c_j_per_k: C, J/K.
        smooth_s: the centred moving mean taken first (h = its samples; the first and last h samples are dropped,
            where the mean runs off the run).
        dt: s, the grid step.
    """
    h = int(round(smooth_s / dt))
    kernel = np.ones(h) / h
    smooth = np.stack([np.convolve(temperature[:, j], kernel, mode="same") for j in range(temperature.shape[1])],
                      axis=1)
    heat = c_j_per_k * np.gradient(smooth, dt, axis=0) + (smooth - ambient) / r_k_per_w
    return heat[h:-h] if heat.shape[0] > 2 * h else heat[:0]


def minute_corr(a: list[np.ndarray], b: list[np.ndarray], minute_s: float = MINUTE_S,
                dt: float = DT_S) -> np.ndarray:
    """(c,): the correlation of the minute means of ``a`` and ``b`` per column, each centred within its run, pooled."""
    xs, ys = [], []
    for x, y in zip(a, b, strict=True):
        mx, my = minute_means(x, minute_s, dt), minute_means(y, minute_s, dt)
        if mx.shape[0] >= 2:
            xs.append(mx - mx.mean(axis=0))
            ys.append(my - my.mean(axis=0))
    x, y = np.concatenate(xs), np.concatenate(ys)
    return np.array([np.corrcoef(x[:, k], y[:, k])[0, 1] for k in range(x.shape[1])])


def lead_corr(a: list[np.ndarray], b: list[np.ndarray], minute_s: float = MINUTE_S, dt: float = DT_S) -> np.ndarray:
    """(c,): the correlation of ``a``'s minute mean (centred within its run) with ``b``'s change over the next minute.

    A heat input that drives a reading leads it: the reading rises in the minute after the input is high.
    """
    xs, ys = [], []
    for x, y in zip(a, b, strict=True):
        mx, my = minute_means(x, minute_s, dt), minute_means(y, minute_s, dt)
        if mx.shape[0] >= 3:
            xs.append((mx - mx.mean(axis=0))[:-1])
            ys.append(np.diff(my, axis=0))
    x, y = np.concatenate(xs), np.concatenate(ys)
    return np.array([np.corrcoef(x[:, k], y[:, k])[0, 1] for k in range(x.shape[1])])


def real_side(root: Path, params_path: Path = PARAMS_FILE) -> dict:
    """The real normal runs through the shipped model: readings, model heat and prediction, implied heat, drops.

    Returns:
        per run (lists): ``temperature``, ``predicted`` degC, ``heat`` W (the model's, from the real readings),
        ``implied`` W, ``implied_drop`` mV (the drops on the implied heat's samples), ``drop`` mV (1 s mean
        cable drops), ``current`` A (rigid-body ``|tau| / K_t``), ``supply`` mV (servo 6's reading, first on the chain,
        in all six columns), and ``names``, ``activities``.
    """
    from generators.armpi_fpv.lab import calibration, fitting
    from generators.armpi_fpv.recorded import recordings

    model = json.loads(Path(params_path).read_text())["model"]
    structure, coef = structure_of(model), np.asarray(model["coef"], float)
    r_s, c_s = model["thermal"][0], model["thermal"][1]
    w = model.get("room_fraction", 1.0) if model.get("local_ambient") else 1.0
    out: dict = {key: [] for key in ("temperature", "predicted", "heat", "implied", "implied_drop", "drop", "current",
                                     "supply", "names", "activities")}
    h = int(round(SMOOTH_S / DT_S))
    folders = {Path(f).name: root / f for f in recordings.NORMAL_RUNS}
    for run in calibration.load_runs(root):
        fitting.add_features(run, np.asarray(model["bus_offset_mv"], float))
        first = run["first"]
        ambient = first - w * (first - first.min()) - model["ambient_below_k"]
        out["temperature"].append(run["temperature"])
        out["predicted"].append(fitting.predict_run(model, run))
        out["heat"].append(servo_model.heat_w(structure, coef, run["feats"]))
        out["implied"].append(implied_heat(run["temperature"], ambient, r_s, c_s))
        out["drop"].append(servo_model.bus_drops_mv(servo_model.smooth_voltage(run["voltage"])))
        out["implied_drop"].append(out["drop"][-1][h:h + out["implied"][-1].shape[0]])
        out["current"].append(np.abs(run["tau"]) / KT_NM_PER_A)
        out["supply"].append(np.repeat(run["voltage"][:, 5:6], 6, axis=1))
        out["names"].append(run["name"])
        out["activities"].append(recordings.activity(recordings.description(folders[run["name"]])))
    return out


def sim_side(path: Path) -> dict:
    """The simulated sessions without a labelled step: ``temperature`` (readings), ``truth``, ``heat``, ``drop``."""
    from dtsim.data import ShardDataset

    if not (Path(path) / "manifest.json").is_file():
        raise UsageError(f"{path} is not a dataset folder (no manifest.json)")
    names = [f"{q}_{k}" for q in ("temperature", "temperature_true", "heat_w", "voltage") for k in SERVO_IDS]
    ds = ShardDataset(path, channels=names)  # a dataset without these channels: a one-line UsageError
    out: dict = {"temperature": [], "truth": [], "heat": [], "drop": []}
    for k in range(len(ds.runs)):
        record = ds.read_run(k)
        if record.step_class.any():
            continue
        x = record.channels.astype(float)
        out["temperature"].append(x[:, :6])
        out["truth"].append(x[:, 6:12])
        out["heat"].append(x[:, 12:18])
        out["drop"].append(servo_model.bus_drops_mv(servo_model.smooth_voltage(x[:, 18:24])))
    if not out["heat"]:
        raise UsageError(f"{path}: no run without a labelled step")
    return out


def report(real: dict, sim: dict, minute_s: float = MINUTE_S, lag_s: float = LAG_S,
           start_s: float = START_S) -> dict:
    """Every row of the check, (6,) per servo (lists, servo IDs 1..6), and the ratios that split the gap."""
    def pick(key: str, resting: bool) -> list[np.ndarray]:
        return [x for x, a in zip(real[key], real["activities"], strict=True) if (a in RESTING) == resting]

    rows = {
        "change_real": mean_abs_change(real["temperature"], lag_s),
        "change_model_on_real": mean_abs_change(real["predicted"], lag_s),
        "change_sim": mean_abs_change(sim["temperature"], lag_s),
        "change_sim_after_start": mean_abs_change(sim["temperature"], lag_s, start_s),
        "heat_swing_implied_real": minute_swing(real["implied"], minute_s),
        "heat_swing_model_on_real": minute_swing(real["heat"], minute_s),
        "heat_swing_sim": minute_swing(sim["heat"], minute_s),
        "drop_swing_real_moving": minute_swing(pick("drop", False), minute_s),
        "drop_swing_real_resting": minute_swing(pick("drop", True), minute_s) if pick("drop", True) else
        np.full(6, np.nan),
        "drop_swing_sim": minute_swing(sim["drop"], minute_s),
        "corr_drop_current_real": minute_corr(real["drop"], real["current"], minute_s),
        "corr_drop_supply_real": minute_corr(real["drop"], real["supply"], minute_s),
        "corr_drop_temperature_real": minute_corr(real["drop"], real["temperature"], minute_s),
        "corr_drop_implied_real": minute_corr(real["implied_drop"], real["implied"], minute_s),
        "lead_drop_temperature_real": lead_corr(real["drop"], real["temperature"], minute_s),
        "mean_heat_model_on_real": np.mean([h.mean(axis=0) for h in real["heat"]], axis=0),
        "mean_heat_sim": np.mean([h.mean(axis=0) for h in sim["heat"]], axis=0),
    }
    rows["model_factor"] = rows["change_model_on_real"] / rows["change_real"]
    rows["input_factor"] = rows["change_sim"] / rows["change_model_on_real"]
    rows["heat_swing_ratio"] = rows["heat_swing_sim"] / rows["heat_swing_model_on_real"]
    return {"minute_s": minute_s, "lag_s": lag_s, "start_s": start_s, "real_runs": real["names"],
            "real_activities": real["activities"], "sim_sessions": len(sim["heat"]),
            "rows": {k: [None if not np.isfinite(v) else round(float(v), 3) for v in x] for k, x in rows.items()}}


#: The markdown table's rows: key, label.
LABELS = (
    ("change_real", "mean abs. {lag} s change, real readings, K"),
    ("change_model_on_real", "... the shipped model fed the real readings, K"),
    ("change_sim", "... simulated readings, K"),
    ("change_sim_after_start", "... simulated readings after the first {start} s, K"),
    ("model_factor", "model factor: model on real / real"),
    ("input_factor", "input factor: sim / model on real"),
    ("heat_swing_implied_real", "SD of the {minute} s mean heat, implied by the real readings, W"),
    ("heat_swing_model_on_real", "... the model's heat from the real readings, W"),
    ("heat_swing_sim", "... the simulated heat, W"),
    ("heat_swing_ratio", "heat swing, sim / model on real"),
    ("mean_heat_model_on_real", "mean heat, model on the real readings, W"),
    ("mean_heat_sim", "mean heat, simulated, W"),
    ("drop_swing_real_moving", "SD of the {minute} s mean bus drop, real runs that move, mV"),
    ("drop_swing_real_resting", "... real runs not moving, mV"),
    ("drop_swing_sim", "... simulated, mV"),
    ("corr_drop_current_real", "real, {minute} s means: corr(drop, rigid-body current)"),
    ("corr_drop_supply_real", "real, {minute} s means: corr(drop, servo 6's supply reading) (servo 6: -1 by "
                              "definition)"),
    ("corr_drop_temperature_real", "real, {minute} s means: corr(drop, own reading)"),
    ("corr_drop_implied_real", "real, {minute} s means: corr(drop, implied heat)"),
    ("lead_drop_temperature_real", "real: corr(drop's {minute} s mean, the reading's change over the next {minute} s)"),
)


def markdown(rep: dict) -> str:
    """The report as a markdown table, servo 1..6."""
    fmt = {"lag": f"{rep['lag_s']:g}", "start": f"{rep['start_s']:g}", "minute": f"{rep['minute_s']:g}"}
    lines = ["# ArmPi FPV: the heat's swings, simulated against real", "",
             f"{len(rep['real_runs'])} real normal runs, {rep['sim_sessions']} simulated sessions.", "",
             "| | " + " | ".join(f"servo {k}" for k in SERVO_IDS) + " |", "|---|" + "---|" * 6]
    for key, label in LABELS:
        values = ["–" if v is None else f"{v:.2f}" for v in rep["rows"][key]]
        lines.append(f"| {label.format(**fmt)} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: ``heat_swing.json`` and ``heat_swing.md`` into ``--out``."""
    from generators.armpi_fpv.recorded import recordings

    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.heat_swing", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim", type=Path, default=Path("data/armpi_fpv"), help="simulated dataset (armpi_fpv)")
    parser.add_argument("--recordings", type=Path, default=recordings.DEFAULT_SOURCE,
                        help="the real recordings folder (default: the vendored one)")
    parser.add_argument("--out", type=Path, default=Path("results/armpi_heat_swing"))
    parser.add_argument("--minute-s", type=float, default=MINUTE_S, help="length of the heat's means, s")
    parser.add_argument("--start-s", type=float, default=START_S, help="simulated start transient left out, s")
    args = parser.parse_args(argv)
    try:
        for label, path in (("--sim", args.sim), ("--recordings", args.recordings)):
            if not path.is_dir():
                raise UsageError(f"{label} {path}: no such folder")
        if args.minute_s < 1.0 or args.start_s < 0.0:
            raise UsageError("--minute-s must be >= 1 and --start-s >= 0")
        sim = sim_side(args.sim)
        rep = report(real_side(args.recordings), sim, args.minute_s, LAG_S, args.start_s)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "heat_swing.json").write_text(json.dumps(rep, indent=1) + "\n")
    text = markdown(rep)
    (args.out / "heat_swing.md").write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
