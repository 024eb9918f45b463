"""Run one system's benchmark in the current process and add its peak memory (used in a fresh child process)."""

from __future__ import annotations

import importlib
import resource


def run_one(system: str, paper: bool) -> dict[str, float]:
    """``benchmarks.<system>.bench(paper)`` plus the peak resident set of this process and of its largest child.

    Args:
        system: module name under ``benchmarks``.
        paper: also time the paper presets.

    Returns:
        The benchmark's numbers with ``bench_process_peak_rss_mb`` and ``largest_worker_peak_rss_mb`` (the largest
        child process waited for; 0 when none was).
    """
    numbers = importlib.import_module(f"benchmarks.{system}").bench(paper=paper)
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {**numbers, "bench_process_peak_rss_mb": own, "largest_worker_peak_rss_mb": children}
