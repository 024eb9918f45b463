"""The real-recording reader: every public time format, unlabelled runs, malformed files, and a failed import."""

from __future__ import annotations

import numpy as np
import pytest

from dtsim.errors import UsageError
from generators.armpi_fpv.recorded import csvrun, timestamps

HEADER5 = "time,position,temperature,voltage,label"
HEADER4 = "time,position,temperature,voltage"


def _write_run(folder, times, header=HEADER5, label="0", per_servo_times=None, n=None):
    """Six files with the given time cells; servo k reads position 100 k + row, temperature 30 + k, 7000 + k mV."""
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(1, 7):
        cells = (per_servo_times or {}).get(k, times)
        lines = [header]
        for i, t in enumerate(cells[:n]):
            row = [t, str(100 * k + i), str(30 + k), str(7000 + k)]
            if header == HEADER5:
                row.append(label)
            lines.append(",".join(row))
        (folder / f"data_motor_{k}.csv").write_text("\n".join(lines) + "\n")
    return folder


def _check_arrays(data, n):
    assert data["position"].shape == data["temperature"].shape == data["voltage"].shape == (n, 6)
    np.testing.assert_array_equal(data["position"][:, 2], 300 + np.arange(n))
    np.testing.assert_array_equal(data["temperature"][0], 31 + np.arange(6))
    np.testing.assert_array_equal(data["voltage"][-1], 7001 + np.arange(6))
    assert np.all(np.diff(data["time"]) > 0)


def test_seconds_as_numbers(tmp_path):
    data = csvrun.read_run(_write_run(tmp_path / "r", ["79234.0152", "79234.1160", "79234.2149"]))
    _check_arrays(data, 3)
    np.testing.assert_allclose(data["time"] - data["time"][0], [0.0, 0.1008, 0.1997], atol=1e-9)
    assert data["labelled"] and not data["notes"] and (data["label"] == 0).all()


@pytest.mark.parametrize("cells, step", [
    (["2023-12-15 14:29:29", "2023-12-15 14:29:30", "2023-12-15 14:29:31"], 1.0),
    (["20-Nov-2023 10:41:19", "20-Nov-2023 10:41:20", "20-Nov-2023 10:41:21"], 1.0),
    (["16:03:03.178", "16:03:03.279", "16:03:03.380"], 0.101),
    (["23:59:59.900", "00:00:00.000", "00:00:00.100"], 0.1),  # a time of day wrapping past midnight
])
def test_date_time_text(tmp_path, cells, step):
    data = csvrun.read_run(_write_run(tmp_path / "r", cells))
    _check_arrays(data, 3)
    assert data["time"][1] - data["time"][0] == pytest.approx(step, abs=1e-6)
    assert not data["notes"]


def test_one_second_stamps_over_several_rows_are_spread_evenly(tmp_path):
    cells = ["2023-12-15 14:29:29"] * 4 + ["2023-12-15 14:29:30"] * 5
    data = csvrun.read_run(_write_run(tmp_path / "r", cells))
    _check_arrays(data, 9)
    np.testing.assert_allclose(data["time"] - data["time"][0], [0, 0.25, 0.5, 0.75, 1.0, 1.2, 1.4, 1.6, 1.8])
    assert any("spread evenly" in note for note in data["notes"])


def test_minute_stamps_in_one_file_align_on_row_order(tmp_path):
    seconds = [f"11/20/2023 15:22:{s:02d}" for s in (50, 55, 59)] + ["11/20/2023 15:23:04"]
    minutes = ["11/20/2023 15:22"] * 3 + ["11/20/2023 15:23"]
    data = csvrun.read_run(_write_run(tmp_path / "r", seconds, per_servo_times={3: minutes}))
    _check_arrays(data, 4)
    np.testing.assert_allclose(data["time"] - data["time"][0], [0, 5, 9, 14])
    assert any("data_motor_3.csv has 60 s stamps" in note for note in data["notes"])


def test_four_columns_and_empty_labels_are_unlabelled_runs(tmp_path):
    for name, kwargs in (("four", {"header": HEADER4}), ("empty", {"label": ""})):
        data = csvrun.read_run(_write_run(tmp_path / name, ["1.0", "1.1", "1.2"], **kwargs))
        _check_arrays(data, 3)
        assert not data["labelled"] and (data["label"] == csvrun.UNLABELLED).all()


@pytest.mark.parametrize("damage, message", [
    ("header", r"data_motor_2.csv: row 1: header"),
    ("cell", r"data_motor_2.csv: row 3: temperature 'hot' is not a number"),
    ("short", r"data_motor_2.csv: row 4: 4 cells, the header has 5"),
    ("time", r"data_motor_2.csv: row 3: time 'noon' does not match"),
    ("label", r"data_motor_2.csv: row 2: label '7' is not 0, 1 or empty"),
    ("backwards", r"data_motor_1.csv: row 4: time does not increase"),
    ("disagree", r"data_motor_2.csv: row 2: time differs from data_motor_1.csv"),
    ("rows", r"different row counts \[3, 2, 3, 3, 3, 3\]"),
    ("missing", r"data_motor_2.csv: missing"),
])
def test_malformed_files_fail_in_one_line_naming_file_row_and_problem(tmp_path, damage, message):
    times = ["2023-12-15 14:29:29", "2023-12-15 14:29:30", "2023-12-15 14:29:31"]
    if damage == "backwards":
        times = ["1.0", "1.2", "1.1"]
    folder = _write_run(tmp_path / "r", times)
    path = folder / "data_motor_2.csv"
    lines = path.read_text().splitlines()
    if damage == "header":
        lines[0] = "time,pos,temperature,voltage,label"
    elif damage == "cell":
        lines[2] = lines[2].replace(",32,", ",hot,")
    elif damage == "short":
        lines[3] = lines[3].rsplit(",", 1)[0]
    elif damage == "time":
        lines[2] = "noon" + lines[2][len(times[1]):]
    elif damage == "label":
        lines[1] = lines[1][:-1] + "7"
    elif damage == "disagree":
        lines[1] = lines[1].replace("14:29:29", "14:31:29")
    elif damage == "rows":
        lines = lines[:-1]
    path.write_text("\n".join(lines) + "\n")
    if damage == "missing":
        path.unlink()
    with pytest.raises(UsageError, match=message) as err:
        csvrun.read_run(folder)
    assert "\n" not in str(err.value)


def test_unreadable_time_layout_names_the_row():
    with pytest.raises(timestamps.TimeError) as err:
        timestamps.parse_times(["next tuesday", "later"])
    assert err.value.row == 0


def test_a_failed_import_writes_nothing(tmp_path, capsys):
    from generators.__main__ import main

    src = tmp_path / "src"
    _write_run(src / "good", ["1.0", "1.1", "1.2"])
    bad = _write_run(src / "bad", ["1.0", "1.1", "1.2"])
    text = (bad / "data_motor_5.csv").read_text().replace(",35,", ",x,", 1)
    (bad / "data_motor_5.csv").write_text(text)
    out = tmp_path / "out"
    args = ["generate", "armpi_real", "--out", str(out), "--seed", "0", "--set", f"source_dir={src}",
            "--set", 'runs=["good", "bad"]']
    assert main(args) == 2
    assert "data_motor_5.csv: row 2: temperature 'x' is not a number" in capsys.readouterr().err
    assert not out.exists()
    _write_run(src / "bad", ["1.0", "1.1", "1.2"])  # repaired: the next import runs (nothing was left behind)
    assert main(args) == 0
    assert (out / "armpi_real" / "manifest.json").is_file()


def test_normal_runs_are_the_runs_without_a_label():
    from generators.armpi_fpv.recorded import recordings

    def labelled(run):  # the label column of the six files, read directly (not through the reader)
        return any(np.loadtxt(recordings.DEFAULT_SOURCE / run / f"data_motor_{k}.csv", delimiter=",", skiprows=1,
                              usecols=4).any() for k in range(1, 7))

    normal = tuple(run for run in recordings.DEFAULT_RUNS if not labelled(run))
    assert recordings.NORMAL_RUNS == normal


def test_eq1_on_real_runs_injects_in_the_test_runs_only(tmp_path):
    from dtsim.generation.dataset import generate
    from dtsim.storage.shards import iter_dataset
    from generators import REGISTRY
    from generators.armpi_fpv.recorded import real

    config = real.PRESETS["tiny_eq1"]
    out = generate(REGISTRY, "armpi_real", config, tmp_path, root_seed=3, workers=1, progress=False)
    runs = list(iter_dataset(out))
    assert [r.split for r in runs] == ["train"] * 4 + ["valid", "test"]
    for r in runs[:5]:
        assert not r.step_class.any() and r.fault["kind"] == "none" and "temperature_6_clean" not in r.extras
    test = runs[-1]
    events = test.fault["events"]
    assert test.fault["kind"] == "eq1" and len(events) == 2
    recorded = real.read_run(config.root / config.runs[-1])["temperature"]
    np.testing.assert_array_equal(test.extras["temperature_6_clean"], recorded[:, 5])
    changed = test.channels[:, 17] != recorded[:, 5]
    labelled = test.step_class == 1
    assert changed.sum() > 0 and not (changed & ~labelled).any()
    assert labelled.sum() == sum(e["n_samples"] for e in events)
    np.testing.assert_array_equal(test.channels[:, 12:17], recorded[:, :5])
