"""Run every benchmark and write results/bench.json plus a short table.

Example:
    python -m benchmarks                # all
    python -m benchmarks --skip-paper   # throughput only, no paper-preset generation
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

from benchmarks import armpi_fpv, point_machine, staubli_tx60


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--skip-paper", action="store_true", help="skip the paper-preset wall-time runs")
    parser.add_argument("--out", type=Path, default=Path("results/bench.json"))
    args = parser.parse_args(argv)
    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "python": platform.python_version()}
    results = {"machine": machine, "staubli_tx60": staubli_tx60.bench(paper=not args.skip_paper),
               "point_machine": point_machine.bench(paper=not args.skip_paper),
               "armpi_fpv": armpi_fpv.bench(paper=not args.skip_paper)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(f"\n{'benchmark':<44} {'value':>14}")
    for system, numbers in results.items():
        if system == "machine":
            continue
        for key, value in numbers.items():
            print(f"{system + ' ' + key:<44} {value:>14.4g}" if isinstance(value, float) else
                  f"{system + ' ' + key:<44} {value!s:>14}")
    print(f"\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
