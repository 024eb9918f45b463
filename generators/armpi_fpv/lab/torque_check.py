"""Does the rigid-body holding torque explain the real servos' heating? The investigation behind the data card.

Three checks on the calibration's real normal runs (:func:`.calibration.load_runs`):

1. **The unit -> joint mapping** (:mod:`.kinematics`): the grasp waypoint of the robot's recorded trajectory test
   (servo units 99, 598, 72, 601, 304, 942 of IDs 1..6) through the planar forward kinematics, for the shipped
   signs of servos 5/4/3 and the alternatives: the tool point's height above the base underside and its tilt from
   straight down.
2. **Static torque against heating**: each servo's gravity torque (``mj_inverse`` at the recorded pose, zero speed
   and acceleration) and its temperature over 30 s windows (every 15 s): correlation of the window's mean
   |torque| with its rate of change dT/dt (pooled over runs, and within each run that moves) and with its level
   above the run's coolest servo; likewise dT/dt against the bus drop and the sag of every servo.
3. **Cross-validation** (:func:`.fitting.crossval`, the calibration's folds) of the shipped structure with the
   ``holding`` term added, at gear-friction thresholds 0, 0.2 and 0.35 N m; with a ``sag`` term (each servo's
   reading below the run's supply level: the whole chain's drop up to it), alone and with ``holding`` at 0.2 N m;
   each candidate's mean per-run difference from the shipped one, with its standard error (paired by run).

Example:
    python -m generators.armpi_fpv.lab.torque_check --out results/armpi_torque_check
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import mujoco
import numpy as np

from dtsim.plot import save
from generators.armpi_fpv import kinematics, servo_model
from generators.armpi_fpv.config import Structure
from generators.armpi_fpv.lab import fitting
from generators.armpi_fpv.lab.calibration import CANDIDATES, FOLDS, load_runs
from generators.armpi_fpv.lab.replay import _REPLAY, Replay
from generators.armpi_fpv.recorded.recordings import DEFAULT_SOURCE
from generators.armpi_fpv.servo_model import HOLD_FRICTION_NM

GRASP_UNITS = (99.0, 598.0, 72.0, 601.0, 304.0, 942.0)
WINDOW_S, STEP_S = 30, 15
THRESHOLDS_NM = (0.0, 0.2, 0.35)
SHIPPED = next(s for s in CANDIDATES if s.name == "one node: idle+bus+local ambient + winding loss")


def grasp_pose(signs: tuple[float, float, float]) -> tuple[float, float]:
    """Tool height (m above the base underside) and tilt from straight down (deg) at the grasp waypoint.

    Args:
        signs: q = sign (u - 500) 0.24 deg for servos 5, 4, 3.
    """
    u = dict(zip((5, 4, 3), (GRASP_UNITS[4], GRASP_UNITS[3], GRASP_UNITS[2]), strict=True))
    lean = [-s * (u[k] - 500.0) * kinematics.UNIT_RAD for s, k in zip(signs, (5, 4, 3), strict=True)]
    b2, b23, b234 = lean[0], lean[0] + lean[1], sum(lean)
    z = (kinematics.SHOULDER_Z + kinematics.L_UPPER * math.cos(b2) + kinematics.L_FORE * math.cos(b23)
         + kinematics.L_TOOL * math.cos(b234))
    return z, math.degrees(abs(math.pi - abs(b234)))


def static_torque(replay: Replay, units: np.ndarray) -> np.ndarray:
    """(n, 6) N m: gravity torque of every servo (IDs 1..6) at the recorded poses (1 s samples)."""
    m, d = replay.model, replay.data
    q = kinematics.units_to_q(units)
    q[:, 5] = np.clip(q[:, 5], 0.0, m.joint("r_joint").range[1])
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        d.qpos[:] = m.qpos0
        d.qpos[replay.qadr] = q[k]
        d.qpos[replay.mimic] = -q[k, 5]
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        out[k] = d.qfrc_inverse[replay.dof]
    return out[:, kinematics.ID_ORDER]


def windows(runs: list[dict]) -> list[dict]:
    """Per run, 30 s windows of servos 1..6 (every 15 s) and the 1 s static torque.

    Returns:
        per run: ``rate`` K/s, ``tau`` mean |N m|, ``above`` K over the coolest servo, ``drops`` {``bus``,
        ``sag``: window means, 100 mV}, each (windows, 6); ``tau_series`` (n, 6) N m.
    """
    replay = _REPLAY[0] if _REPLAY else Replay()
    out = []
    for r in runs:
        temp1 = r["temp1"]
        n = temp1.shape[0]
        tau = np.abs(static_torque(replay, r["position"][:n * 10:10]))
        starts = range(0, n - WINDOW_S, STEP_S)
        out.append({"name": r["name"], "tau_series": tau,
                    "rate": np.array([(temp1[s + WINDOW_S - 1] - temp1[s]) / WINDOW_S for s in starts]),
                    "tau": np.array([tau[s:s + WINDOW_S].mean(axis=0) for s in starts]),
                    "above": np.array([(temp1[s:s + WINDOW_S] - temp1[s:s + WINDOW_S].min(axis=1,
                                        keepdims=True)).mean(axis=0) for s in starts]),
                    "drops": {key: np.array([r["feats1"][key][s:s + WINDOW_S].mean(axis=0) for s in starts])
                              for key in ("bus", "sag")}})
    return out


def correlations(win: list[dict]) -> dict:
    """Per servo 3, 4, 5: pooled r(dT/dt, |tau|), r(level above coolest, |tau|), median within-run r.

    And per servo 1..6: pooled r(dT/dt, bus drop) and r(dT/dt, sag), and the median within-run r(dT/dt, sag).
    """
    out = {}
    moving = [w for w in win if w["rate"].size]
    for k in range(6):
        rate = np.concatenate([w["rate"][:, k] for w in moving])
        sag_within = [float(np.corrcoef(w["rate"][:, k], w["drops"]["sag"][:, k])[0, 1]) for w in moving
                      if w["rate"].shape[0] >= 8 and w["drops"]["sag"][:, k].std() > 0.05 and w["rate"][:, k].std() > 0]
        out[f"drops_servo_{k + 1}"] = {
            **{f"r_rate_{key}": round(float(np.corrcoef(rate, np.concatenate([w["drops"][key][:, k]
                                                                            for w in moving]))[0, 1]), 3)
               for key in ("bus", "sag")},
            "r_rate_sag_within_run_median": round(float(np.median(sag_within)), 3) if sag_within else None,
            "runs_within": len(sag_within)}
    for k in (2, 3, 4):
        rate = np.concatenate([w["rate"][:, k] for w in win if w["rate"].size])
        tau = np.concatenate([w["tau"][:, k] for w in win if w["rate"].size])
        above = np.concatenate([w["above"][:, k] for w in win if w["rate"].size])
        within = [float(np.corrcoef(w["rate"][:, k], w["tau"][:, k])[0, 1]) for w in win
                  if w["rate"].shape[0] >= 8 and w["tau"][:, k].std() > 0.03 and w["rate"][:, k].std() > 0]
        out[f"servo_{k + 1}"] = {"windows": int(rate.size), "r_rate_tau": round(float(np.corrcoef(rate, tau)[0, 1]), 3),
                                 "r_level_tau": round(float(np.corrcoef(above, tau)[0, 1]), 3),
                                 "r_rate_tau_within_run_median": round(float(np.median(within)), 3),
                                 "runs_within": len(within)}
    return out


def holding_cv(runs: list[dict], max_iter: int = 60) -> dict:
    """CV of the shipped structure, and of it with the ``holding`` term (each of :data:`THRESHOLDS_NM`) or ``sag``."""
    scores = {SHIPPED.name: fitting.crossval(SHIPPED, runs, FOLDS, max_iter)}
    for thr in THRESHOLDS_NM:
        for r in runs:
            _set_holding(r, thr)
        s = Structure(f"one node: idle+bus+holding({thr:g} N m)+local ambient",
                      SHIPPED.terms + (("holding", True),), True, True, SHIPPED.fixed)
        scores[s.name] = fitting.crossval(s, runs, FOLDS, max_iter)
        scores[s.name]["fit_all"] = fitting.fit(s, runs, max_iter)
    _add_sag(runs)
    for terms in ((("sag", True),), (("sag", True), ("holding", True))):
        for r in runs:
            _set_holding(r, HOLD_FRICTION_NM)
        s = Structure("one node: idle+bus+" + "+".join(t for t, _ in terms) + "+local ambient", SHIPPED.terms + terms,
                      True, True, SHIPPED.fixed)
        scores[s.name] = fitting.crossval(s, runs, FOLDS, max_iter)
        scores[s.name]["fit_all"] = fitting.fit(s, runs, max_iter)
    kept = np.array([np.mean(v["model"]) for v in scores[SHIPPED.name]["per_run"].values()])
    for sc in scores.values():
        diff = np.array([np.mean(sc["per_run"][k]["model"]) for k in scores[SHIPPED.name]["per_run"]]) - kept
        sc["paired_vs_kept_c"] = [round(float(diff.mean()), 3), round(float(diff.std(ddof=1) / np.sqrt(diff.size)), 3)]
        sc["se_c"] = round(float(np.std([np.mean(v["model"]) for v in sc["per_run"].values()], ddof=1)
                                 / np.sqrt(kept.size)), 3)
    return {name: {k: v for k, v in sc.items() if k in ("model_c", "model_mean_c", "constant_c", "linear_c",
                                                        "fit_all", "paired_vs_kept_c", "se_c")}
            for name, sc in scores.items()}


def _set_holding(run: dict, threshold: float) -> None:
    """Set the run's ``holding`` feature (0.1 s and 1 s means) for a gear-friction threshold, N m."""
    h = np.maximum(np.abs(run["tau"]) - threshold, 0.0)
    n = run["temp1"].shape[0]
    run["feats"]["holding"] = h
    run["feats1"]["holding"] = h[:n * 10].reshape(n, 10, 6).mean(axis=1)


def _add_sag(runs: list[dict]) -> None:
    """Add the ``sag`` feature: each servo's reading below the run's supply level, less its no-load value, 100 mV.

    The level is the run's 95th percentile of servo 6's 1 s trailing-mean readings (as for the base's bus term); the
    no-load value the 5th percentile over the runs (as the bus offsets).
    """
    sags = [np.percentile(v[:, 5], 95.0) - v for v in (servo_model.smooth_voltage(r["voltage"]) for r in runs)]
    offset = np.percentile(np.concatenate(sags), 5.0, axis=0)
    for r, sag in zip(runs, sags, strict=True):
        f = np.maximum(sag - offset, 0.0) / 100.0
        n = r["temp1"].shape[0]
        r["feats"]["sag"] = f
        r["feats1"]["sag"] = f[:n * 10].reshape(n, 10, 6).mean(axis=1)


def figure(runs: list[dict], win: list[dict], path: Path) -> None:
    """Top: temperatures and |gravity torque| of servos 3-5 in three runs; bottom: dT/dt vs |torque| windows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(14, 7.5))
    by_name = {w["name"]: (r, w) for r, w in zip(runs, win, strict=True)}
    for j, name in enumerate(("20240105_164214", "20240325_135213", "20240529_124333")):
        r, w = by_name[name]
        a, b = ax[0, j], ax[0, j].twinx()
        t = np.arange(w["tau_series"].shape[0])
        for k, c in ((2, "tab:green"), (3, "tab:blue"), (4, "tab:red")):
            a.plot(t, r["temp1"][:, k], c=c, label=f"servo {k + 1}")
            b.plot(t, w["tau_series"][:, k], c=c, ls=":", lw=1)
        a.set_title(name, fontsize=9)
        a.set_xlabel("s")
        a.set_ylabel("temperature, degC (solid)")
        b.set_ylabel("|gravity torque|, N m (dotted)")
    ax[0, 0].legend(fontsize=8)
    for j, k in enumerate((2, 3, 4)):
        rate = np.concatenate([w["rate"][:, k] for w in win if w["rate"].size])
        tau = np.concatenate([w["tau"][:, k] for w in win if w["rate"].size])
        ax[1, j].scatter(tau, rate, s=6, alpha=0.5)
        ax[1, j].set_title(f"servo {k + 1}: 30 s windows, r = {np.corrcoef(rate, tau)[0, 1]:+.2f}", fontsize=9)
        ax[1, j].set_xlabel("mean |gravity torque|, N m")
        ax[1, j].set_ylabel("dT/dt over the window, K/s")
    fig.tight_layout()
    save(fig, path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the three checks; write ``torque_check.json`` and ``armpi_torque_heating.png`` into ``--out``."""
    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.torque_check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", type=Path, default=DEFAULT_SOURCE)
    parser.add_argument("--out", type=Path, default=Path("results/armpi_torque_check"))
    parser.add_argument("--no-cv", action="store_true", help="skip the cross-validation (3-6 min)")
    args = parser.parse_args(argv)
    runs = load_runs(args.source)
    fitting.featurise(runs)
    report = {"grasp_pose": {str(s): [round(v, 3) for v in grasp_pose(s)]
                             for s in itertools.product((1.0, -1.0), repeat=3)},
              "shipped_signs_5_4_3": [kinematics.SIGN[k] for k in (5, 4, 3)]}
    _add_sag(runs)
    win = windows(runs)
    report["correlations"] = correlations(win)
    if not args.no_cv:
        report["cv"] = holding_cv(runs)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "torque_check.json").write_text(json.dumps(report, indent=1))
    figure(runs, win, args.out / "armpi_torque_heating.png")
    print(json.dumps({k: v for k, v in report.items() if k != "cv"}, indent=1))
    for name, sc in report.get("cv", {}).items():
        print(f"{name}: {sc['model_mean_c']:.3f} per servo {sc['model_c']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
