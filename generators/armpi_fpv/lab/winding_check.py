"""Does the loop current's winding loss, or the servo's own share of the chain's drops, change the CV score?

The shipped heat structure (one node: idle + bus + local ambient) is cross-validated by run (the calibration's
folds and machinery, :func:`.fitting.crossval`) without the winding's copper loss, with it at its datasheet size
(``winding``: no friction share; ``winding_held``: the gear train's static friction carrying the first
``HOLD_FRICTION_NM``, the shipped one), and with two other candidate terms: ``own`` (a servo's own current
as the difference of two cable drops) and ``idle_v`` (an idle loss that depends on the supply voltage). Each is
reported per servo, with its paired difference from the structure without the winding loss (mean per-run
difference ± its standard error, runs better) and the parameters its fit on all runs puts on a bound.

Example:
    python -m generators.armpi_fpv.lab.winding_check --out results/armpi_winding_check   (about 3 min)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from generators.armpi_fpv.config import Structure
from generators.armpi_fpv.lab import fitting
from generators.armpi_fpv.lab.calibration import FOLDS, load_runs
from generators.armpi_fpv.recorded.recordings import DEFAULT_SOURCE

_I, _B, _O, _V = ("idle", True), ("bus", True), ("own", True), ("idle_v", True)
#: (label, structure); the first is the reference of the paired differences.
VARIANTS = (
    ("idle + bus, no winding loss", Structure("no winding", (_I, _B), True, True)),
    ("idle + bus + winding loss (no friction share)", Structure("winding", (_I, _B), True, True, ("winding",))),
    ("idle + bus + winding loss (friction share 0.2 N m, shipped)",
     Structure("winding_held", (_I, _B), True, True, ("winding_held",))),
    ("idle + own", Structure("own", (_I, _O), True, True)),
    ("idle + bus + own", Structure("bus+own", (_I, _B, _O), True, True)),
    ("idle + own + winding loss (no friction share)", Structure("own+winding", (_I, _O), True, True, ("winding",))),
    ("idle_v + bus + winding loss (friction share)",
     Structure("idle_v", (_V, _B), True, True, ("winding_held",))),
)


def paired(scores: dict, reference: str, name: str) -> dict:
    """Mean per-run difference of ``name`` from ``reference`` (degC), its standard error, runs better."""
    runs = list(scores[reference]["per_run"])
    diff = np.array([np.mean(scores[name]["per_run"][r]["model"]) - np.mean(scores[reference]["per_run"][r]["model"])
                     for r in runs])
    se = float(diff.std(ddof=1) / np.sqrt(diff.size)) if diff.size > 1 else 0.0
    return {"mean_c": round(float(diff.mean()), 3), "se_c": round(se, 3), "runs_better": int((diff < 0).sum()),
            "runs": int(diff.size)}


def check(root: Path = DEFAULT_SOURCE, variants: tuple = VARIANTS, folds: int = FOLDS, max_iter: int = 60) -> dict:
    """CV of every variant on the real normal runs, with fits on all runs and paired differences."""
    runs = load_runs(root)
    fitting.featurise(runs)
    scores, report = {}, {}
    for label, structure in variants:
        scores[label] = fitting.crossval(structure, runs, folds, max_iter)
        model = fitting.fit(structure, runs, max_iter)
        report[label] = {k: scores[label][k] for k in ("model_c", "constant_c", "linear_c", "model_mean_c")}
        report[label].update(thermal=model["thermal"][:2], coef=model["coef"], on_bounds=fitting.on_bounds(
            structure, model), room_fraction=model["room_fraction"], ambient_below_k=model["ambient_below_k"])
    reference = variants[0][0]
    for label, _ in variants:
        report[label]["paired_vs_reference"] = paired(scores, reference, label)
    return {"reference": reference, "runs": len(runs), "folds": folds, "variants": report}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: writes ``winding_check.json`` into ``--out`` and prints the table."""
    parser = argparse.ArgumentParser(prog="python -m generators.armpi_fpv.lab.winding_check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/armpi_winding_check"))
    args = parser.parse_args(argv)
    report = check()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "winding_check.json").write_text(json.dumps(report, indent=1))
    for label, v in report["variants"].items():
        d = v["paired_vs_reference"]
        print(f"{label:<62} " + " ".join(f"{x:5.2f}" for x in v["model_c"]) + f"  {v['model_mean_c']:.3f}  "
              f"paired {d['mean_c']:+.3f} ± {d['se_c']:.3f} ({d['runs_better']}/{d['runs']} better); "
              f"R, C {v['thermal']}; on bounds: {', '.join(v['on_bounds']) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
