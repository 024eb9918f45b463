"""TX60 classifier: window labelling rule, splits, learning on separable data, and a tiny-preset run whose saved
metrics are recomputed from its checkpoint."""

from __future__ import annotations

import json
import runpy
import sys

import numpy as np
import pytest
import torch

from dtsim.storage.shards import read_header, shard_paths
from training.gru_classifier import classifier as gc


def test_windows_keep_only_80_percent_pure_windows():
    channels = np.arange(30, dtype=np.float32)[:, None]
    labels = np.array([0] * 15 + [7] * 15, dtype=np.int16)
    x, y = gc.make_windows(channels, labels, window=10, purity=0.8)
    starts = x[:, 0, 0].astype(int)
    # Window starting at s holds 15 - s nominal steps: kept as 0 while s <= 7, as 7 from s >= 13.
    assert starts.tolist() == list(range(0, 8)) + list(range(13, 21))
    assert y.tolist() == [0] * 8 + [7] * 8
    np.testing.assert_array_equal(x[3, :, 0], np.arange(3, 13))


def test_window_split_is_stratified_and_run_split_keeps_runs_apart():
    rng = np.random.default_rng(0)
    n = 2000
    w = gc.Windows(x=rng.normal(size=(n, 10, 3)).astype(np.float32), y=rng.integers(0, 4, n),
                   run=np.repeat(np.arange(100), 20), split=np.repeat(rng.choice(["train", "valid", "test"], 100), 20))
    by_run = gc.split_windows(w, "run", 0)
    runs = {k: set(w.run[v]) for k, v in by_run.items()}
    assert not (runs["train"] & runs["test"] or runs["train"] & runs["valid"] or runs["valid"] & runs["test"])
    by_window = gc.split_windows(w, "window", 0)
    assert sum(v.size for v in by_window.values()) == n
    assert abs(by_window["test"].size / n - 0.2) < 0.01
    assert abs(by_window["valid"].size / n - 0.16) < 0.01


def _separable(n_per_class: int, n_classes: int, rng: np.random.Generator) -> gc.Windows:
    """Windows whose class k has feature k raised by 2 (unit noise elsewhere): separable at a glance."""
    y = np.repeat(np.arange(n_classes), n_per_class)
    x = rng.normal(size=(y.size, 10, n_classes)).astype(np.float32)
    x[np.arange(y.size), :, y] += 2.0
    split = rng.choice(["train", "train", "train", "valid", "test"], y.size)
    return gc.Windows(x=x, y=y, run=np.arange(y.size), split=split)


@pytest.mark.parametrize("model", ["gru", "lstm"])
def test_classifier_learns_an_easily_separable_problem_in_a_few_epochs(model):
    torch.set_num_threads(1)
    n_classes = 4
    w = _separable(150, n_classes, np.random.default_rng(0))
    index = gc.split_windows(w, "run", 0)
    sets = {k: (torch.from_numpy(w.x[v]), torch.from_numpy(w.y[v])) for k, v in index.items()}
    cfg = gc.Config(model=model, max_epochs=4, patience=4)
    net, history, best_epoch = gc.train_model(cfg, sets, n_classes, progress=False, verbose=False)
    _, predicted = gc._evaluate(net, *sets["test"])
    accuracy = float((predicted == sets["test"][1].numpy()).mean())
    assert accuracy > 0.9, f"chance is {1 / n_classes:.2f}, got {accuracy:.3f}"  # random weights score ~0.25
    assert best_epoch >= 1 and history["valid_loss"][best_epoch - 1] == min(history["valid_loss"])


@pytest.mark.parametrize("model", ["gru", "lstm"])
def test_classifier_trains_a_few_steps_and_writes_its_results(tiny_datasets, tmp_path, model):
    data = tiny_datasets["staubli_tx60"]
    code = gc.main(["--data", str(data), "--out", str(tmp_path), "--model", model, "--max-epochs", "2",
                    "--no-progress"])
    assert code == 0
    out = tmp_path / f"{model}-run-split"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs_run"] == 2
    assert metrics["history"]["train_loss"][1] < metrics["history"]["train_loss"][0]
    assert (out / "confusion_matrix.png").stat().st_size > 10_000
    assert (out / "training_curves.png").exists()
    summary = (tmp_path / "summary.md").read_text()
    assert f"| {model.upper()} | run |" in summary and "Recall per locked joint" in summary
    assert set(metrics["per_joint_accuracy"]) >= {"all", "nominal", "joint_1"} and metrics["piece"]["config_hash"]
    assert metrics["device"]["type"] == "cpu" and metrics["wall_s"] >= metrics["train_seconds"] > 0
    checkpoint = torch.load(out / "checkpoint.pt", weights_only=False)
    assert checkpoint["inputs"] == read_header(shard_paths(data)[0])["default_inputs"]
    assert set(checkpoint["dataset_sha256"]) == {p.name for p in data.glob("shard_*.h5")}
    _check_metrics_against_checkpoint(data, metrics, checkpoint)


def _check_metrics_against_checkpoint(data, metrics: dict, checkpoint: dict) -> None:
    """Rebuild the test windows, predict them with the saved model, and recompute every saved score by hand."""
    windows, _ = gc.load_windows(gc.Config(data=str(data)))
    test = gc.split_windows(windows, "run", 0)["test"]
    assert test.size == metrics["windows"]["test"] > 0
    model = gc.RecurrentClassifier(**checkpoint["model"])
    model.load_state_dict(checkpoint["model_state"])
    x = (windows.x[test] - checkpoint["scaler_mean"]) / checkpoint["scaler_scale"]
    _, predicted = gc._evaluate(model, torch.from_numpy(x.astype(np.float32)), torch.from_numpy(windows.y[test]))
    n_classes = checkpoint["model"]["n_classes"]
    matrix = np.zeros((n_classes, n_classes), int)
    np.add.at(matrix, (windows.y[test], predicted), 1)
    assert matrix.tolist() == metrics["confusion_matrix"] and matrix.sum() == test.size
    tp, predicted_n, true_n = np.diag(matrix), matrix.sum(axis=0), matrix.sum(axis=1)
    precision = np.divide(tp, predicted_n, out=np.zeros(n_classes), where=predicted_n > 0)
    recall = np.divide(tp, true_n, out=np.zeros(n_classes), where=true_n > 0)
    f1 = np.divide(2 * precision * recall, precision + recall, out=np.zeros(n_classes), where=precision + recall > 0)
    m = metrics["metrics"]
    assert m["accuracy"] == pytest.approx(tp.sum() / test.size)
    assert (m["macro_precision"], m["macro_recall"], m["macro_f1"]) == pytest.approx(
        (precision.mean(), recall.mean(), f1.mean()))
    assert m["weighted_f1"] == pytest.approx(float((f1 * true_n).sum() / true_n.sum()))
    assert metrics["fault_location_accuracy"] >= m["accuracy"]  # merging onset classes can only add hits


def test_model_has_the_paper_layer_sizes():
    model = gc.RecurrentClassifier(9, 49, "gru")
    assert (model.rnn1.hidden_size, model.rnn2.hidden_size) == (64, 32)
    assert [m.out_features for m in model.head if isinstance(m, torch.nn.Linear)] == [64, 49]
    assert model(torch.zeros(5, 10, 9)).shape == (5, 49)


def test_missing_dataset_exits_2(tmp_path, capsys):
    assert gc.main(["--data", str(tmp_path / "none")]) == 2
    assert "make datasets" in capsys.readouterr().err


def _tiny_sets(n_classes: int = 3) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    w = _separable(40, n_classes, np.random.default_rng(1))
    index = gc.split_windows(w, "run", 0)
    return {k: (torch.from_numpy(w.x[v]), torch.from_numpy(w.y[v])) for k, v in index.items()}


def test_training_interrupted_mid_epoch_resumes_to_bit_equal_weights(tmp_path, cut_training):
    torch.set_num_threads(1)
    sets, cfg = _tiny_sets(), gc.Config(model="gru", max_epochs=3, patience=3, batch_size=16)
    reference, ref_history, _ = gc.train_model(cfg, sets, 3, progress=False, verbose=False)
    state, key = tmp_path / "train_state.pt", {"config_hash": "x"}
    per_epoch = -(-sets["train"][0].shape[0] // cfg.batch_size)
    # two batches into the second epoch
    with pytest.raises(RuntimeError, match="cut after"), cut_training(per_epoch + 2):
        gc.train_model(cfg, sets, 3, progress=False, verbose=False, state_path=state, key=key)
    assert torch.load(state, weights_only=False)["result"]["epochs_run"] == 1
    resumed, history, _ = gc.train_model(cfg, sets, 3, progress=False, verbose=False, state_path=state,
                                         resume=True, key=key)
    assert history["valid_loss"] == ref_history["valid_loss"]
    for (name, a), b in zip(reference.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    # A state written for another key is not resumed: a fresh run starts (and still matches the reference).
    again, _, _ = gc.train_model(cfg, sets, 3, progress=False, verbose=False, state_path=state, resume=True,
                                 key={"config_hash": "other"})
    assert all(torch.equal(a, b) for a, b in zip(reference.state_dict().values(), again.state_dict().values(),
                                                 strict=True))


def test_device_cuda_without_cuda_is_a_one_line_error(tiny_datasets, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    code = gc.main(["--data", str(tiny_datasets["staubli_tx60"]), "--out", str(tmp_path), "--device", "cuda"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: --device cuda: no CUDA device")
    assert not any(tmp_path.iterdir())  # nothing half-written


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_training_on_cuda_learns_and_records_the_device(tiny_datasets, tmp_path):
    code = gc.main(["--data", str(tiny_datasets["staubli_tx60"]), "--out", str(tmp_path), "--max-epochs", "2",
                    "--device", "cuda", "--no-progress"])
    metrics = json.loads((tmp_path / "gru-run-split" / "metrics.json").read_text())
    assert code == 0 and metrics["device"]["type"] == "cuda"
    assert metrics["history"]["train_loss"][1] < metrics["history"]["train_loss"][0]


def test_inputs_all_adds_the_torques_and_joint_velocities(tiny_datasets):
    windows, header = gc.load_windows(gc.Config(data=str(tiny_datasets["staubli_tx60"]), inputs="all"))
    n_default = len(header["default_inputs"])
    assert header["inputs"][:n_default] == header["default_inputs"]
    units = {c["name"]: c["unit"] for c in header["channels"]}
    added = [c for c in header["channel_names"] if units[c] in ("N*m", "rad/s")]  # every torque and joint velocity
    assert added and header["inputs"][n_default:] == added  # in the shards' column order
    assert windows.x.shape[2] == len(header["inputs"])


def test_python_dash_m_entry_point_prints_the_study_help(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["python -m training.gru_classifier", "--help"])
    with pytest.raises(SystemExit) as exit_:
        runpy.run_module("training.gru_classifier", run_name="__main__")
    assert exit_.value.code == 0 and "--inputs" in capsys.readouterr().out
