"""make reproduce's driver: pieces run only when missing or stale, a second call rewrites the same report, QUICK
never writes under reports/, failures are reported, summary.json has a row per headline number."""

from __future__ import annotations

import json

import pytest

from training import reproduce, summary
from training.report_md import write_report
from training.reproduce import Piece, run_pieces


def _tx60_piece(data, name="tx60_gru_run", extra=()) -> Piece:
    return Piece(name, "tx60", "tiny TX60", "training.gru_classifier",
                 ("--data", str(data), "--model", "gru", "--split", "run", "--max-epochs", "1", *extra), (),
                 "tx60", "training.gru_classifier:plan")


def test_second_call_runs_nothing_and_rewrites_the_same_report(tiny_datasets, tmp_path):
    data = tiny_datasets["staubli_tx60"]
    root, piece = tmp_path / "reports", _tx60_piece(data)
    first = run_pieces([piece], root, quick=False)
    assert first["tx60_gru_run"]["returncode"] == 0
    report = write_report(root, data.parent, False, [piece]).read_text()
    summary_json = (root / "summary.json").read_text()
    assert "| tx60_gru_run | done | cpu:" in report
    assert run_pieces([piece], root, quick=False) == {}  # up to date: nothing runs
    assert write_report(root, data.parent, False, [piece]).read_text() == report
    assert (root / "summary.json").read_text() == summary_json
    rows = [r for r in json.loads(summary_json) if r["study"] == "tx60" and r["experiment"] == "run_split"
            and r["model"] == "gru"]
    assert {r["metric"] for r in rows} == set(summary.TX60_METRICS)
    assert all(r["settings"] == "reduced" and r["ours"] is not None and r["wall_s"] > 0 for r in rows)
    # A changed config (here the patience) makes the piece stale: it would run again.
    assert not reproduce.piece_status(_tx60_piece(data, extra=("--patience", "3")), root, False)[0]


def test_failed_piece_is_reported_and_quick_labels_every_table(tmp_path):
    root, data = tmp_path / "results", tmp_path / "data"
    (data / "tiny").mkdir(parents=True)
    (data / "tiny" / "manifest.json").write_text(json.dumps(
        {"system": "staubli_tx60", "n_runs": 49, "n_shards": 4, "root_seed": 7, "complete": True}))
    boom = Piece("boom", "tx60", "a piece that fails", "dtsim.cluster", ("compare",), (), "boom")
    records = run_pieces([boom], root, quick=True)
    assert records["boom"]["returncode"] == 2  # argparse: compare needs two folders
    report = write_report(root, data, quick=True, pieces=[boom]).read_text()
    assert report.startswith("# QUICK run") and "**FAILED** (exit 2" in report and "logs/boom.log" in report
    assert "| `" + str(data / "tiny") + "` | staubli_tx60 | 49 | 4 |" in report
    lines = report.splitlines()
    headers = [lines[i - 1] for i in range(1, len(lines)) if set(lines[i]) <= set("|-") and lines[i].startswith("|-")]
    assert headers and all(h.startswith("| QUICK") for h in headers)
    rows = json.loads((root / "summary.json").read_text())
    assert all(r["ours"] is None for r in rows)
    assert {r["model"] for r in rows if r["settings"] != "not run"} == {"lr_rpu_baseline"}  # a published figure
    assert all(r["settings"] == "reference" for r in rows if r["model"] == "lr_rpu_baseline")
    assert {r["study"] for r in rows} == {"tx60", "armpi_twin", "point_machine"}
    gru = {r["metric"]: r["paper"] for r in rows if r["study"] == "tx60" and r["experiment"] == "window_split"
           and r["model"] == "gru"}
    assert gru["accuracy"] == 0.8735 and gru["macro_f1"] == 0.8685  # Table 2 of the TX60 paper


def test_quick_never_writes_under_reports(capsys):
    assert reproduce.main(["--quick", "--root", str(reproduce.PUBLISHED / "x"), "--report-only"]) == 2
    assert "never writes under" in capsys.readouterr().err
    with pytest.raises(ValueError):
        reproduce.select("nope")
    assert [p.name for p in reproduce.select("tx60")][:2] == ["tx60_gru_window", "tx60_gru_run"]


def test_report_lists_datasets_but_not_hidden_copies(tmp_path):
    """A generation's temporary folder or an old copy kept during a move (hidden names) is not a dataset."""
    from training import report_md

    manifest = {"system": "point_machine", "n_runs": 3, "n_shards": 1, "root_seed": 0, "complete": True}
    for folder in ("point_machine", ".old/point_machine", "point_machine_ablation/all_off"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "manifest.json").write_text(json.dumps(manifest))
    table = report_md._datasets_table(tmp_path, "")
    assert f"`{tmp_path / 'point_machine'}`" in table and f"`{tmp_path / 'point_machine_ablation/all_off'}`" in table
    assert ".old" not in table


def test_piece_wall_time_comes_from_the_studys_wall_times_file_when_its_metrics_have_none(tmp_path):
    (tmp_path / "degradation.json").write_text(json.dumps({"piece": {}}))
    (tmp_path / "classification.json").write_text(json.dumps({"wall_s": 5.0}))
    (tmp_path / "wall_times.json").write_text(json.dumps({"degradation": 444.5, "classification": 9.0}))
    assert reproduce.metrics_of(tmp_path / "degradation.json")["wall_s"] == 444.5
    assert reproduce.metrics_of(tmp_path / "classification.json")["wall_s"] == 5.0  # its own record wins
    (tmp_path / "wall_times.json").unlink()
    assert "wall_s" not in reproduce.metrics_of(tmp_path / "degradation.json")
    assert reproduce.metrics_of(tmp_path / "missing.json") is None


def test_every_summary_row_belongs_to_exactly_one_piece_and_stale_pieces_mark_their_rows(tmp_path, monkeypatch):
    rows = summary.write_summary_json(tmp_path / "s.json", tmp_path / "tx60", tmp_path / "armpi", tmp_path / "pm")
    for r in rows:  # from empty folders: every row, none with a number
        owners = [p.name for p in reproduce.PIECES if reproduce.holds_row(p, r)]
        assert len(owners) == 1, (r["study"], r["experiment"], r["model"], owners)
    gru_all = next(p for p in reproduce.PIECES if p.name == "tx60_gru_window_all")
    assert reproduce.holds_row(gru_all, {"study": "tx60", "experiment": "window_split_all_inputs", "model": "gru"})
    assert not reproduce.holds_row(gru_all, {"study": "tx60", "experiment": "window_split", "model": "gru"})
    finished = [{**rows[0], "ours": 0.5, "settings": "paper"}, {**rows[1], "ours": None}]
    monkeypatch.setattr(summary, "tx60_rows", lambda folder: [dict(r) for r in finished])
    marked = summary.write_summary_json(tmp_path / "s.json", tmp_path, tmp_path, tmp_path, lambda r: True)
    assert marked[0]["settings"] == "stale" and marked[1]["settings"] == "not run"
    assert json.loads((tmp_path / "s.json").read_text())[0]["settings"] == "stale"
