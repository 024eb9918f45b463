"""How much of the real servo temperatures do the recordings' own inputs carry? Flexible learners on the same folds.

The calibration's physics model (:mod:`.calibration`) scores about 3.2 degC by run-wise cross-validation against
3.6 for the first reading held constant. Is that the physics' fault or the recordings'? This check fits learners
with no physics in them on the same inputs and the same 5-fold split by run, and scores them the same way
(per-run RMSE per servo at 0.1 s, averaged over the 21 runs):

- ``hgb_own``: gradient-boosted trees (scikit-learn ``HistGradientBoostingRegressor``) per servo, of the rise above
  the run's first reading, from causal exponential means (time constants :data:`TAUS_S`) of every heat term of
  :func:`.servo_model.features` of that servo (bus drop, own drop, holding torque, winding loss, speed, end stop,
  supply), the time since the start and the run's first readings (its own and the coolest servo's);
- ``hgb_all``: the same with every servo's terms and first readings (the arm's whole recorded state: 176 inputs);
- ``ridge_all``: a ridge regression on ``hgb_all``'s inputs (a linear filter bank);
- ``run_mean``: each run's own mean temperature held constant, an oracle that knows the run's level (it sees the
  held-back run) and leaves only its swings: what remains for any model that gets the level right and the
  swings wrong;
- ``constant``: the first reading held, as in the calibration.

The shipped model's figures are read from ``params.json`` (the calibration's CV, same folds). Every learner is
causal: its inputs at t depend on the recording up to t only (a test checks it).

Example:
    python -m generators.armpi_fpv.lab.information_check --out results/armpi_information_check   (5-15 min)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.signal import lfilter
from threadpoolctl import threadpool_limits

from generators.armpi_fpv.config import PARAMS_FILE
from generators.armpi_fpv.lab import fitting
from generators.armpi_fpv.lab.calibration import FOLDS, load_runs
from generators.armpi_fpv.recorded.recordings import DEFAULT_SOURCE

#: Heat terms of :func:`.servo_model.features` given to the learners.
TERMS = ("bus", "own", "holding", "winding_held", "motion", "stop", "idle_v")
#: Time constants (s) of the causal exponential means.
TAUS_S = (10.0, 30.0, 100.0, 300.0)
DT_S = 0.1
#: Every ``SUBSAMPLE``-th 0.1 s sample trains the learners (neighbours are nearly equal; all are scored).
SUBSAMPLE = 10


def causal_means(x: np.ndarray, taus_s: tuple[float, ...] = TAUS_S, dt: float = DT_S) -> np.ndarray:
    """(n, m) -> (n, m * len(taus)): exponential means ``s_t = s_(t-1) + a (x_t - s_(t-1))``, starting at x_0."""
    out = []
    for tau in taus_s:
        a = dt / tau
        zi = (1.0 - a) * x[:1]  # so that s_0 = x_0
        out.append(lfilter([a], [1.0, a - 1.0], x, axis=0, zi=zi)[0])
    return np.concatenate(out, axis=1)


def inputs(run: dict, servo: int | None) -> np.ndarray:
    """(n, p) learner inputs of one run at 0.1 s: its own servo's (``servo`` 0..5) or every servo's (None)."""
    cols = slice(None) if servo is None else slice(servo, servo + 1)
    feats = np.concatenate([run["feats"][t][:, cols] for t in TERMS], axis=1)
    n = feats.shape[0]
    first = run["first"] if servo is None else run["first"][[servo]]
    static = np.concatenate([first, [run["first"].min()]])
    return np.column_stack([causal_means(feats), np.arange(n) * DT_S, np.repeat(static[None, :], n, axis=0)])


def _learner(kind: str):
    if kind == "ridge":
        from sklearn.linear_model import RidgeCV
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        return make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-2, 4, 13)))
    from sklearn.ensemble import HistGradientBoostingRegressor

    return HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, max_leaf_nodes=15, min_samples_leaf=100,
                                         l2_regularization=1.0, early_stopping=False, random_state=0)


def crossval_learner(runs: list[dict], kind: str, own: bool, folds: int = FOLDS) -> np.ndarray:
    """(runs, 6) degC per-run RMSE per servo of one learner, by the calibration's folds (run i in fold i mod K)."""
    table = np.zeros((len(runs), 6))
    cache = {(i, k): inputs(r, k if own else None) for i, r in enumerate(runs) for k in (range(6) if own else [None])}
    for train, test in fitting.run_folds(runs, folds):
        for k in range(6):
            scope = k if own else None
            x = np.vstack([cache[i, scope][::SUBSAMPLE] for i in train])
            y = np.concatenate([(runs[i]["temperature"][:, k] - runs[i]["first"][k])[::SUBSAMPLE] for i in train])
            w = np.concatenate([np.full(cache[i, scope][::SUBSAMPLE].shape[0], 1.0 / runs[i]["temperature"].shape[0])
                                for i in train])
            model = _learner(kind)
            if kind == "ridge":
                model.fit(x, y, ridgecv__sample_weight=w)
            else:
                model.fit(x, y, sample_weight=w)
            for i in test:
                pred = model.predict(cache[i, scope]) + runs[i]["first"][k]
                table[i, k] = np.sqrt(np.mean((pred - runs[i]["temperature"][:, k]) ** 2))
    return table


def check(root: Path = DEFAULT_SOURCE, folds: int = FOLDS, learners: tuple[str, ...] = ("hgb_own", "hgb_all",
                                                                                          "ridge_all")) -> dict:
    """Every learner's CV table beside the shipped model's, the constant and the run-mean oracle."""
    runs = load_runs(root)
    fitting.featurise(runs)
    out: dict = {"runs": len(runs), "folds": folds, "learners": {}}
    for name in learners:
        kind, scope = name.split("_")
        with threadpool_limits(1):  # OpenMP trees on a shared 2-core machine: one thread is many times faster
            table = crossval_learner(runs, kind, scope == "own", folds)
        print(f"{name}: {table.mean():.3f} degC", file=sys.stderr, flush=True)
        out["learners"][name] = {"per_servo_c": table.mean(axis=0).round(3).tolist(),
                                 "mean_c": round(float(table.mean()), 3)}
    const = np.array([fitting.rmse(r["first"], r) for r in runs])
    level = np.array([fitting.rmse(r["temperature"].mean(axis=0), r) for r in runs])
    for name, table in (("constant", const), ("run_mean", level)):
        out["learners"][name] = {"per_servo_c": table.mean(axis=0).round(3).tolist(),
                                 "mean_c": round(float(table.mean()), 3)}
    if PARAMS_FILE.exists():
        cv = json.loads(PARAMS_FILE.read_text())["cv"]
        out["learners"]["shipped_model"] = {"per_servo_c": cv["model_c"], "mean_c": cv["model_mean_c"]}
    return out


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: writes ``information_check.json`` into ``--out`` and prints the table."""
    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.information_check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/armpi_information_check"))
    args = parser.parse_args(argv)
    report = check()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "information_check.json").write_text(json.dumps(report, indent=1))
    print(f"{'learner':<14} " + " ".join(f"{k:>5}" for k in range(1, 7)) + "   mean   (degC, CV by run)")
    for name, v in report["learners"].items():
        print(f"{name:<14} " + " ".join(f"{x:5.2f}" for x in v["per_servo_c"]) + f"  {v['mean_c']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
