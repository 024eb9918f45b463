"""make reproduce's driver: a failing step is reported as failed, QUICK labels every table, numbers from files."""

from __future__ import annotations

import json
import re

from training import reproduce
from training.reproduce import Step, run_steps, write_report


def test_failed_step_is_reported_and_quick_labels_every_table(tmp_path):
    root, data = tmp_path / "results", tmp_path / "data"
    (data / "tiny").mkdir(parents=True)
    (data / "tiny" / "manifest.json").write_text(json.dumps(
        {"system": "staubli_tx60", "n_runs": 49, "n_shards": 4, "root_seed": 7, "complete": True}))
    boom = Step("boom", "Boom: a step that fails", "dtsim.cluster", ("compare",), (), "boom", "report.md")
    records = run_steps([boom], root, quick=True)
    assert records["boom"]["returncode"] == 2  # argparse: compare needs two folders
    assert (root / records["boom"]["log"]).read_text()
    report = write_report(root, data, quick=True, steps=[boom]).read_text()
    assert report.startswith("# QUICK run")
    assert "**FAILED** (exit 2)" in report and "logs/boom.log" in report
    assert "Failed steps: boom" in report
    assert "| `" + str(data / "tiny") + "` | staubli_tx60 | 49 | 4 |" in report
    lines = report.splitlines()
    headers = [lines[i - 1] for i in range(1, len(lines)) if re.match(r"^\|(---\|)+$", lines[i])]
    assert headers and all(h.startswith("| QUICK") for h in headers)


def test_headline_reads_the_metrics_files(tmp_path):
    run = tmp_path / "gru_classifier" / "gru-window-split"
    run.mkdir(parents=True)
    run.joinpath("metrics.json").write_text(json.dumps(
        {"metrics": {"accuracy": 0.5}, "paper": {"accuracy": 0.8735}, "epochs_run": 3}))
    rows = reproduce._gru_rows(tmp_path)
    assert ["TX60 GRU", "accuracy, stratified window split (the paper's)", "0.500", "0.874", "3 epochs"] in rows
    assert any("n/a (missing)" in r for r in rows)  # the other three runs are absent
