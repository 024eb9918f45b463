"""Wall time of a whole paper preset on 2 workers, shared by the per-system benchmarks."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from dtsim.generation.dataset import generate
from dtsim.storage.shards import load_manifest
from generators import REGISTRY


def paper_preset(system: str, config: Any, workers: int = 2) -> dict[str, float]:
    """Generate ``config`` into a temporary folder; its wall time (s), runs, recorded steps and size (MB)."""
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        folder = generate(REGISTRY, system, config, Path(tmp), root_seed=0, workers=workers, progress=False)
        wall = time.perf_counter() - started
        manifest = load_manifest(folder)
        return {
            f"paper_preset_wall_s_{workers}_workers": wall,
            "paper_preset_runs": float(manifest["n_runs"]),
            "paper_preset_steps": float(sum(sum(s["label_counts"]["steps"].values()) for s in manifest["shards"])),
            "paper_preset_mb": sum(p.stat().st_size for p in folder.iterdir()) / 1e6,
        }
