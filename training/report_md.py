"""``REPORT.md`` and ``summary.json`` of ``make reproduce``, from the files its pieces wrote.

Every number comes from a piece's metrics file (``summary.json`` rows: ``training.summary``); the papers' numbers
come from the study modules. Nothing here depends on the time it runs, so rewriting the report from the same files
gives the same bytes.
"""

from __future__ import annotations

import os
import platform
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from training import summary
from training.reproduce import QUICK_LABEL, REPO, Piece, _json, holds_row, piece_status

HEADLINE = {"tx60": ("accuracy", "macro_f1"), "armpi_twin": ("f1",), "point_machine": ("accuracy", "macro_f1")}
HEADLINE_EXPERIMENTS = {"armpi_twin": ("sim_eq1", "real_eq1", "real_motor6"),
                        "point_machine": ("table5_classification",)}
HEADLINE_MODELS = {"armpi_twin": ("no_rpu", "rpu_paper", "rpu_cumulative", "rise_threshold",
                                  "rpu_paper_real_trained", "rpu_paper_sim_trained", "rise_threshold_real_trained",
                                  "lr_rpu_baseline")}


def _fmt(value: Any, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec) if isinstance(value, int | float) else str(value)


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _minutes(seconds: float | None) -> str:
    return "–" if seconds is None else f"{seconds / 60:.1f} min"


def headline(rows: list[dict[str, Any]], q: str) -> str:
    """The headline table: the main metrics of every study, ours beside the paper's."""
    out = []
    for r in rows:
        wanted = HEADLINE_EXPERIMENTS.get(r["study"])
        models = HEADLINE_MODELS.get(r["study"])
        if r["metric"] in HEADLINE[r["study"]] and (wanted is None or r["experiment"] in wanted) and (
                models is None or r["model"] in models):
            ours = _fmt(r["ours"]) + (f" ± {_fmt(r['ours_std'])}" if r["ours_std"] is not None else "")
            out.append([r["study"], r["experiment"], r["model"], r["metric"], ours, _fmt(r["paper"]), r["settings"]])
    return _table([f"{q}study", "experiment", "model", "metric", "ours", "paper", "settings"], out)


def pieces_table(pieces: list[Piece], statuses: dict[str, tuple[bool, list[dict[str, Any]]]], root: Path, quick: bool,
                 q: str) -> tuple[str, float]:
    """Status, device and wall time of every piece (from its metrics files; failures from the last call's log).

    ``statuses``: piece name -> :func:`training.reproduce.piece_status`.
    """
    records = _json(root / "logs" / "pieces.json") or {}
    rows, total = [], 0.0
    for p in pieces:
        current, found = statuses[p.name]
        wall = sum(m.get("wall_s") or 0.0 for m in found) if found else None
        device = next((summary.device_text(m.get("device")) for m in found if m.get("device")), None)
        rec = records.get(p.name)
        if current:
            status = "done"
        elif rec is not None and rec["returncode"] != 0:
            status = f"**FAILED** (exit {rec['returncode']}, [{rec['log']}]({rec['log']}))"
        else:
            status = _in_progress(p, root, quick) or ("stale" if found else "not run")
        epochs = ", ".join(f"{m['epochs_run']} ({m.get('best_epoch')})" for m in found if "epochs_run" in m)
        total += wall or 0.0
        rows.append([p.name, status, device or "–", _minutes(wall), epochs or "–",
                     f"`python -m {p.module} {' '.join(p.args)}`"])
    return _table([f"{q}piece", "status", "device", "wall time", "epochs (best)", "command"], rows), total


def _in_progress(piece: Piece, root: Path, quick: bool) -> str | None:
    """"in progress (N epochs)" when a training state lies beside the piece's metrics file, else None."""
    import torch

    from training import pieces
    from training.reproduce import module_args

    if not piece.plan:
        return None
    module, _, function = piece.plan.partition(":")
    try:
        import importlib

        planned = getattr(importlib.import_module(module), function)(module_args(piece, root, quick))
    except (ValueError, OSError, SystemExit):
        return None
    for path, _ in planned:
        state = (Path(path) if Path(path).is_absolute() else REPO / path).parent / pieces.STATE_FILE
        if state.exists():
            try:
                epochs = torch.load(state, map_location="cpu", weights_only=False)["result"]["epochs_run"]
            except (OSError, RuntimeError, KeyError, EOFError):
                continue
            return f"in progress ({epochs} epoch{'' if epochs == 1 else 's'} done)"
    return None


def _datasets_table(data: Path, q: str) -> str:
    rows = []
    found = [*data.glob("*/manifest.json"), *data.glob("*/*/manifest.json")]
    # hidden folders (a generation in progress, an old copy kept during a move) are not datasets of the report
    folders = sorted(p.parent for p in found if not any(part.startswith(".") for part in p.relative_to(data).parts))
    if not folders:
        rows.append([f"no dataset under `{data}` (make datasets)", "", "", "", "", ""])
    for folder in folders:
        manifest = _json(folder / "manifest.json")
        if manifest is None:
            rows.append([f"`{folder}`", "unreadable manifest", "", "", "", ""])
            continue
        size = sum(p.stat().st_size for p in folder.glob("shard_*.h5"))
        rows.append([f"`{folder}`", manifest["system"], str(manifest["n_runs"]), str(manifest["n_shards"]),
                     f"{size / 2**20:.1f}", f"{manifest['root_seed']}" + ("" if manifest.get("complete") else
                                                                         " (incomplete!)")])
    return _table([f"{q}dataset", "system", "runs", "shards", "MiB", "root seed"], rows)


def _versions() -> list[list[str]]:
    from dtsim import versions

    out = dict(versions.collect())
    for package in ("torch", "sklearn", "imblearn", "joblib"):
        try:
            out[package] = __import__(package).__version__
        except ImportError:
            out[package] = "not installed"
    return [[k, str(v)] for k, v in out.items() if k not in ("date", "time", "hostname")]


def _embed(report: Path, root: Path, quick: bool) -> str:
    """A study's own Markdown report, headings two levels down, relative links rewritten from ``root``."""
    text = report.read_text()
    rel = report.parent.relative_to(root).as_posix()

    def link(match: re.Match) -> str:
        target = match.group(2)
        if re.match(r"^[a-z]+://|^#|^/", target):
            return match.group(0)
        return f"{match.group(1)}({rel}/{target})"

    text = re.sub(r"(!?\[[^\]]*\])\(([^)\s]+)\)", link, text)
    text = re.sub(r"^(#+) ", lambda m: "##" + m.group(1) + " ", text, flags=re.MULTILINE)
    if quick:  # every table of a quick run carries the label in its first header cell
        lines = text.splitlines()
        for i in range(1, len(lines)):
            if re.match(r"^\|[-:| ]+\|$", lines[i]) and lines[i - 1].startswith("|"):
                lines[i - 1] = "| QUICK " + lines[i - 1][1:].lstrip()
        text = "\n".join(lines)
    return text


def _study_reports(root: Path) -> dict[str, Path]:
    """Each study's own report, rewritten from its files first (the TX60 summary, the point machine report)."""
    from training.gru_classifier import write_summary as tx60_summary

    if any((root / "tx60").glob("*/metrics.json")):
        tx60_summary(root / "tx60")
    pm = root / "point_machine"
    if (pm / "classification.json").exists() or (pm / "degradation.json").exists():
        from training.point_machine.report import write_report as pm_report

        pm_report(SimpleNamespace(out=str(pm)))
    return {"tx60": root / "tx60" / "summary.md", "armpi_twin": root / "armpi_twin" / "summary.md",
            "point_machine": pm / "report.md"}


def write_report(root: Path, data: Path, quick: bool, pieces: list[Piece]) -> Path:
    """Write ``root/REPORT.md`` and ``root/summary.json`` from the files under ``root`` and ``data``."""
    from dtsim import versions

    q = "QUICK " if quick else ""
    label = f"{QUICK_LABEL} " if quick else ""
    statuses = {p.name: piece_status(p, root, quick) for p in pieces}
    stale = [p for p in pieces if not statuses[p.name][0] and statuses[p.name][1]]
    rows = summary.write_summary_json(root / "summary.json", root / "tx60", root / "armpi_twin",
                                      root / "point_machine", lambda r: any(holds_row(p, r) for p in stale))
    git = versions.git_state()
    lines = [f"# {'QUICK run: ' if quick else ''}dtsim: every study, ours beside the papers", ""]
    if quick:
        lines += [f"> {QUICK_LABEL}: `make reproduce QUICK=1` — reduced epochs, seeds and data. A smoke test of the "
                  "whole pipeline, **not a reproduction**: its numbers are not comparable to the papers'. "
                  "Every table below is labelled QUICK.", ""]
    lines += [f"Written by `python -m training.reproduce{' --quick' if quick else ''}` on "
              f"{platform.processor() or platform.machine()} ({os.cpu_count()} CPUs, {platform.system()}); git "
              f"commit `{git['git_commit']}`. `settings`: `paper` (the paper's epochs, patience, batch size and "
              "learning rate), `reduced`, `stale` (a finished piece whose dataset or configuration changed since: "
              "its numbers are of the old data until `make reproduce` runs it again), `not run` (no finished "
              "piece yet) or `reference` (a published baseline we do not train; paper column only). Every "
              "headline number, one row "
              "each, is in [summary.json](summary.json).", ""]
    not_run = sum(r["settings"] == "not run" for r in rows)
    lines += [f"## {label}Headline", "", headline(rows, q), "",
              f"{len(rows)} rows in summary.json, {not_run} not run yet. TX60: the paper split windows at random "
              "(our `window_split`); `run_split` keeps every window of a run on one side (unseen trajectories), "
              "its paper column repeats the paper's figure for reference.", ""]
    table, total = pieces_table(pieces, statuses, root, quick, q)
    lines += [f"## {label}Pieces: status, device and wall time", "", table, "",
              f"Total wall time of the finished pieces: {total / 3600:.2f} h.", ""]
    lines += [f"## {label}Datasets", "", _datasets_table(data, q), "",
              f"## {label}Versions", "", _table([f"{q}package", "version"], _versions()), ""]
    for study, report in _study_reports(root).items():
        lines += [f"## {label}Study {study}", ""]
        lines += [_embed(report, root, quick), ""] if report.exists() else [f"No report yet (`{study}`).", ""]
    path = root / "REPORT.md"
    path.write_text("\n".join(lines))
    return path
