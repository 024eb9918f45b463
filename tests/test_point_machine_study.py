"""Point machine study: models, splits, SMOTE, the --runs subset generation, and `all` on tiny datasets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dtsim.dataset import generate
from dtsim.registry import load_system, preset
from dtsim.shards import iter_dataset, load_manifest, validate_dataset
from generators import REGISTRY
from generators import __main__ as gen_cli
from training import point_machine as pm
from training import point_machine_data as pmd
from training import point_machine_deep as deep
from training.point_machine_models import CNN1D, CNNLSTM, MODELS, LSTMNet, build_model


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Tiny Generator A, Generator B and degradation datasets (7 sequences, so every split has one)."""
    from dtsim import config as cfg

    root = tmp_path_factory.mktemp("pm_study") / "data"
    module = load_system(REGISTRY, "point_machine")
    out = {}
    for name, overrides in (("tiny", []), ("tiny_b", []), ("tiny_degradation", ["degradation.n_sequences=7"])):
        config = cfg.with_overrides(preset(module, name), overrides)
        out[name] = generate(REGISTRY, "point_machine", config, root, root_seed=7, workers=1, progress=False)
    return out


def _args(tiny, out, *extra):
    return ["--data", str(tiny["tiny"]), "--data-b", str(tiny["tiny_b"]), "--data-degradation",
            str(tiny["tiny_degradation"]), "--out", str(out), "--ablation-root", str(out / "ablation"),
            "--ablation-preset", "tiny", "--seeds", "0,1", "--max-epochs", "2", "--deg-max-epochs", "2",
            "--max-steps", "2", "--window", "5", "--horizon", "5", "--latency-records", "5", "--rf-trees", "10",
            "--no-progress", *extra]


def test_models_have_the_paper_sizes():
    cnn = CNN1D()
    convs = [m for m in cnn.modules() if isinstance(m, torch.nn.Conv1d)]
    dense = [m for m in cnn.modules() if isinstance(m, torch.nn.Linear)]
    assert [c.out_channels for c in convs] == [32, 64, 128]
    assert [d.out_features for d in dense] == [128, 64, 5]
    lstm = LSTMNet()
    assert (lstm.lstm1.hidden_size, lstm.lstm2.hidden_size, lstm.n_steps, lstm.lstm1.input_size) == (64, 32, 100, 40)
    hybrid = CNNLSTM()
    assert [c.out_channels for c in hybrid.modules() if isinstance(c, torch.nn.Conv1d)] == [32, 64]
    assert hybrid.lstm.hidden_size == 64
    # He init for convolutions (std ~ sqrt(2 / fan_in)), Xavier for dense layers (bound sqrt(6 / (in + out))).
    w = convs[1].weight
    assert abs(float(w.detach().std()) - np.sqrt(2.0 / (w.shape[1] * w.shape[2]))) < 0.01
    assert float(dense[0].weight.detach().abs().max()) <= np.sqrt(6.0 / (128 + 128)) + 1e-6


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("task", ["classification", "regression"])
def test_each_model_trains_a_few_steps(name, task):
    rng = np.random.default_rng(0)
    if task == "classification":
        x = rng.random((16, 1, 4000), dtype=np.float32)
        y = rng.integers(0, 5, 16)
    else:
        x = rng.normal(size=(16, 13, 50)).astype(np.float32)
        y = rng.random(16).astype(np.float32)
    n_outputs = 5 if task == "classification" else 1
    result = deep.train(name, task, (x, y), (x[:4], y[:4]), n_outputs=n_outputs, seed=0, max_epochs=3, patience=3,
                        batch_size=8, progress=False)
    assert len(result.history["train_loss"]) == 3 and np.isfinite(result.history["train_loss"]).all()
    assert deep.predict(result.model, x).shape == (16, n_outputs)
    again = deep.train(name, task, (x, y), (x[:4], y[:4]), n_outputs=n_outputs, seed=0, max_epochs=3, patience=3,
                       batch_size=8, progress=False)
    assert again.history["train_loss"] == result.history["train_loss"]  # seeded: repeatable
    assert build_model(name, task, x.shape[1], x.shape[2], n_outputs)(torch.from_numpy(x[:2])).shape == (2, n_outputs)


def test_chronological_split_never_trains_on_a_later_record(tiny, tmp_path):
    curves = pmd.load_curves(tiny["tiny"], tmp_path)
    pmd.check_chronological(curves)
    stamps = {s: curves.timestamp_s[curves.split == s] for s in ("train", "valid", "test")}
    assert stamps["train"].max() < stamps["valid"].min() <= stamps["valid"].max() < stamps["test"].min()
    shuffled = curves.subset(np.arange(curves.y.size))
    shuffled.split = shuffled.split[::-1].copy()
    with pytest.raises(ValueError, match="chronological"):
        pmd.check_chronological(shuffled)


def test_smote_touches_only_training_data(tiny, tmp_path, monkeypatch):
    curves = pmd.load_curves(tiny["tiny"], tmp_path)
    seen = []
    real = pmd.smote

    def recording(x, y, seed):
        seen.append((x.copy(), y.copy()))
        return real(x, y, seed)

    monkeypatch.setattr(pm, "smote", recording)
    sets = pm.prepare_classification(pm.Config(cache=str(tmp_path)), curves, 1.0)
    train = curves.part("train")
    assert len(seen) == 2  # features and curves, both of the training part only
    assert np.array_equal(seen[1][0], train.x) and np.array_equal(seen[0][1], train.y)
    assert seen[0][0].shape == train.features.shape
    for split in ("valid", "test"):
        assert np.array_equal(sets[split].x, curves.part(split).x)
        assert np.array_equal(sets[split].features, curves.part(split).features)
        assert np.array_equal(sets[split].y, curves.part(split).y)
    counts = np.bincount(sets["y_curves_train"])
    assert (counts == counts.max()).all() and sets["y_curves_train"].size >= train.y.size
    # originals first, unchanged; the synthetic curves follow
    assert np.array_equal(sets["curves_train"][:train.y.size], train.x)


def test_smote_balances_and_keeps_the_originals():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(30, 4))
    y = np.array([0] * 20 + [1] * 6 + [2] * 4)
    xs, ys = pmd.smote(x, y, seed=0)
    assert np.bincount(ys).tolist() == [20, 20, 20]
    assert np.array_equal(xs[:30], x) and np.array_equal(ys[:30], y)


def test_training_subset_is_stratified_and_nested_in_the_training_part():
    y = np.array([0] * 40 + [1] * 20 + [2] * 8)
    half = pmd.training_subset(y, 0.5, 0)
    assert np.bincount(y[half]).tolist() == [20, 10, 4]
    assert np.array_equal(pmd.training_subset(y, 0.5, 0), half)
    assert pmd.training_subset(y, 1.0, 0).size == y.size


def test_windows_do_not_overlap_and_target_the_horizon():
    values = np.arange(40, dtype=float)[:, None].repeat(2, axis=1)
    indicator = np.arange(40, dtype=float) / 100
    x, y, last = pmd.make_windows(values, indicator, window=5, horizon=3, stride=5)
    assert last.tolist() == [4, 9, 14, 19, 24, 29, 34]
    assert x.shape == (7, 2, 5) and np.array_equal(x[1, 0], [5, 6, 7, 8, 9])
    np.testing.assert_allclose(y, indicator[last + 3])


def test_generate_runs_subset_keeps_seeds_and_splits(tiny, tmp_path, capsys):
    full = {r.run_index: r for r in iter_dataset(tiny["tiny"])}
    code = gen_cli.main(["generate", "point_machine", "--preset", "tiny", "--seed", "7", "--runs", "8:12",
                         "--out", str(tmp_path), "--workers", "1", "--no-progress"])
    assert code == 0
    folder = tmp_path / "point_machine"
    manifest = load_manifest(folder)
    assert manifest["runs"] == [8, 12] and manifest["n_runs"] == 4 and validate_dataset(folder) == []
    for record in iter_dataset(folder):
        original = full[record.run_index]
        assert record.split == original.split and record.params == original.params
        np.testing.assert_array_equal(record.channels, original.channels)
    for bad in ("8:99", "8-9", "5:5"):
        code = gen_cli.main(["generate", "point_machine", "--preset", "tiny", "--seed", "7", "--runs", bad,
                             "--out", str(tmp_path / "bad"), "--no-progress"])
        assert code == 2
        assert capsys.readouterr().err.count("\n") == 1
    assert not (tmp_path / "bad").exists()


def test_bad_input_exits_2(tmp_path, capsys):
    assert pm.main(["classification", "--data", str(tmp_path / "missing")]) == 2
    assert "no dataset" in capsys.readouterr().err
    assert pm.main(["classification", "--data", str(tmp_path), "--seeds", "a,b"]) == 2


def test_all_runs_end_to_end_on_tiny_datasets(tiny, tmp_path):
    out = tmp_path / "results"
    assert pm.main(["all", *_args(tiny, out, "--ablation-variants", "emi", "--fractions", "1,0.5")]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    cls = metrics["classification"]
    assert set(cls["models"]) == {"logreg", "svm", "rf", "cnn", "lstm", "cnn_lstm"}
    assert [s["epochs_run"] for s in cls["models"]["cnn"]["seeds"]] == [2, 2]
    assert set(metrics["reduced"]["fractions"]) == {"1.0", "0.5"}
    assert metrics["cross"]["n_records"] == 6
    emi = metrics["ablation"]["variants"]["emi"]
    assert emi["dataset"]["runs"] == metrics["ablation"]["runs"]
    assert load_manifest(out / "ablation" / f"emi_off-{metrics['ablation']['runs'][0]}-"
                         f"{metrics['ablation']['runs'][1]}")["config"]["artefacts"]["emi"] is False
    for name in ("cnn", "lstm", "cnn_lstm", "rf"):
        assert metrics["efficiency"]["models"][name]["inference"]["median_ms"] > 0
    assert set(metrics["degradation"]["models"]) == {"ridge", "svr", "rf", "cnn", "lstm", "cnn_lstm"}
    report = (out / "report.md").read_text()
    for table in ("Table 5", "Table 6", "Table 7", "Table 8", "Table 10", "Table 11"):
        assert table in report
    for png in ("fig4_confusion_cnn.png", "fig5_degradation_forecast.png", "fig6_f1_vs_training_data.png"):
        assert (out / png).stat().st_size > 10_000
    # a second ablation reuses the cached regenerated set
    stamp = (out / "ablation").stat().st_mtime_ns
    assert pm.main(["ablation", *_args(tiny, out, "--ablation-variants", "emi")]) == 0
    assert (out / "ablation").stat().st_mtime_ns == stamp
