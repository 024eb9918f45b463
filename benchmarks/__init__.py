"""Benchmarks (``make bench``): throughput against bare ``mj_step`` and paper-preset wall times."""
