"""``summary.json``: one row per headline number of every study, ours beside the paper's.

A row is ``{"study", "experiment", "model", "metric", "ours", "ours_std", "paper", "settings", "device",
"wall_s"}``; ``settings`` is ``paper`` (the paper's epochs, patience, batch and learning rate), ``reduced`` (fewer),
``stale`` (a finished piece whose data or configuration changed since), ``not run`` (no finished piece yet: ``ours``
is None) or ``reference`` (a published figure no piece of ours trains). Each study reads its own rows from its
output folder (``training.studies.Study.rows``), with the papers' figures from its own package; they are only ever
printed beside ours.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from training.studies import Study


def row(study: str, experiment: str, model: str, metric: str, ours: float | None = None,
        ours_std: float | None = None, paper: Any = None, settings: str = "not run", device: str | None = None,
        wall_s: float | None = None) -> dict[str, Any]:
    """One summary row (the keys in the documented order).

    ``settings="reference"`` marks a published figure that no piece of ours trains (it stays so without ``ours``).
    """
    kept = ours is not None or settings == "reference"
    return {"study": study, "experiment": experiment, "model": model, "metric": metric, "ours": ours,
            "ours_std": ours_std, "paper": paper, "settings": settings if kept else "not run",
            "device": device if ours is not None else None, "wall_s": wall_s if ours is not None else None}


def device_text(record: dict | None) -> str | None:
    """``cpu: <model>`` / ``cuda: <GPU>`` from a metrics file's ``device`` record."""
    if not record:
        return None
    return f"{record.get('type')}: {record.get('name')}"


def settings_of(config: dict, paper: dict) -> str:
    """``paper`` when every field of ``paper`` has the paper's value in ``config``, else ``reduced``."""
    return "paper" if all(config.get(k) == v for k, v in paper.items()) else "reduced"


def write_summary_json(path: Path, root: Path, studies: Iterable[Study],
                       stale: Callable[[dict[str, Any]], bool] | None = None) -> list[dict[str, Any]]:
    """Write every study's rows, read from ``<root>/<study name>``, to ``path`` (JSON list); returns them.

    ``stale`` marks the rows of finished pieces whose data or configuration changed since: their ``settings``
    become ``stale`` (the numbers stay, for comparison, until the piece is run again).
    """
    rows = [r for study in studies for r in study.rows(Path(root) / study.name)]
    for r in rows:
        if stale is not None and r["ours"] is not None and stale(r):
            r["settings"] = "stale"
    Path(path).write_text(json.dumps(rows, indent=1) + "\n")
    return rows
