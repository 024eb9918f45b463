"""Reproduce every study, piece by piece, and publish the results: ``make reproduce`` (``QUICK=1``).

Every study of ``training.studies.STUDIES`` is a set of pieces, one per (model, split / seed, experiment); each piece
is one subprocess of its study's package, given ``--resume``::

    python -m training.<study> <the piece's arguments> --out <root>/<study> --no-progress --resume

A piece runs only when it is missing or stale: its study's ``plan`` function names the metrics JSON files a piece
writes and their key (the study's config hash and the sha256 of every dataset manifest it reads,
``training.pieces.piece_key``); when every one of them exists with that key the piece is up to date and skipped.
An interrupted piece continues from its last finished epoch (``--resume``). Then ``<root>/REPORT.md`` and
``<root>/summary.json`` are written from the files there: a second call right after runs nothing and rewrites the
same report.

Roots: ``reports/`` (tracked; the published results), or with ``--quick`` (reduced epochs and seeds, labelled
QUICK) ``results/quick/``; a QUICK run never writes under ``reports/``. Each piece's output goes to
``<root>/logs/<piece>.log``.

Examples:
    python -m training.reproduce --list                 # every piece and whether it is up to date
    python -m training.reproduce --pieces STUDY         # one study's pieces still missing, then the report
    python -m training.reproduce --quick                # minutes: results/quick/REPORT.md
    python -m training.reproduce --report-only          # rebuild reports/REPORT.md from the files there
"""

from __future__ import annotations

import argparse
import datetime as dt
import fcntl
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from training import pieces as mechanism
from training.report_md import write_report
from training.studies import REPO, STUDIES, Piece, all_pieces, module_args, piece_status, read_json, select

PUBLISHED = REPO / "reports"
#: ``--list``'s word for a piece's state (``training.studies.piece_status``: None when its datasets are not here).
LIST_STATUS = {True: "up to date", False: "to run", None: "datasets not here (key not checked)"}


def run_pieces(selected: list[Piece], root: Path, quick: bool) -> dict[str, dict[str, Any]]:
    """Run the pieces that are missing or stale, each a subprocess with ``--resume``; returns name -> record.

    Records (action, command, exit code, wall seconds of this sitting, log, start time) are merged into
    ``<root>/logs/pieces.json`` after every piece, so an interrupted call keeps what it measured. Only the pieces
    run by this call are returned.
    """
    logs = root / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    ran: dict[str, dict[str, Any]] = {}
    for piece in selected:
        if piece_status(piece, root, quick)[0]:
            print(f"[reproduce] {piece.name}: up to date", flush=True)
            continue
        cmd = [sys.executable, "-m", piece.module, *module_args(piece, root, quick), "--resume"]
        log = logs / f"{piece.name}.log"
        started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        print(f"[reproduce] {piece.name}: {' '.join(cmd[2:])} (log {log})", flush=True)
        t0 = time.perf_counter()
        with log.open("a") as handle:
            code = subprocess.run(cmd, cwd=REPO, stdout=handle, stderr=subprocess.STDOUT,
                                  env={**os.environ, "MPLBACKEND": "Agg"}).returncode
        wall = time.perf_counter() - t0
        print(f"[reproduce] {piece.name}: exit {code} after {wall / 60:.1f} min", flush=True)
        ran[piece.name] = {"command": " ".join(["python", *cmd[1:]]), "returncode": code, "wall_s": wall,
                           "log": str(log.relative_to(root)), "started": started, "quick": quick}
        _merge_record(logs / "pieces.json", piece.name, ran[piece.name])
    return ran


def _merge_record(path: Path, name: str, record: dict[str, Any]) -> None:
    """Merge one piece's record into ``pieces.json`` under an exclusive lock, re-reading the file first.

    So two ``reproduce`` calls running different pieces side by side keep each other's records.
    """
    with (path.parent / ".pieces.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        records = read_json(path) or {}
        records[name] = record
        mechanism.write_json(path, records)


def check_root(root: Path, quick: bool) -> None:
    """Refuse a QUICK run whose root lies under the published ``reports/`` (ValueError)."""
    resolved = root.resolve()
    if quick and (resolved == PUBLISHED or PUBLISHED in resolved.parents):
        raise ValueError(f"--quick never writes under {PUBLISHED} (the published results); choose another --root")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; 0 when every selected piece is done, 1 when one failed, 2 for bad input."""
    parser = argparse.ArgumentParser(prog="python -m training.reproduce", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="reduced epochs and seeds, into results/quick/")
    parser.add_argument("--root", type=Path, default=None, help="results root (default: reports/, or "
                                                                 "results/quick/ with --quick)")
    parser.add_argument("--data", type=Path, default=Path("data"), help="datasets folder (default: data/)")
    parser.add_argument("--pieces", "--steps", dest="pieces", default=None,
                        help=f"comma-separated piece names or studies ({', '.join(STUDIES)})")
    parser.add_argument("--report-only", action="store_true", help="rebuild REPORT.md from the files there")
    parser.add_argument("--list", action="store_true", help="list the pieces and whether each is up to date")
    args = parser.parse_args(argv)
    root = args.root or (Path("results/quick") if args.quick else PUBLISHED)
    try:
        chosen = select(args.pieces)
        check_root(root, args.quick)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.list:
        for p in chosen:
            current = piece_status(p, root, args.quick)[0]
            print(f"{p.name:32s} {LIST_STATUS[current]}")
        return 0
    root.mkdir(parents=True, exist_ok=True)
    records = {} if args.report_only else run_pieces(chosen, root, args.quick)
    path = write_report(root, args.data, args.quick, all_pieces())
    failed = [n for n, r in records.items() if r["returncode"] != 0]
    print(f"report: {path}" + (f" ({len(failed)} failed piece(s): {', '.join(failed)})" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
