"""Point machine study: models, splits, SMOTE, shard-declared names, ablation sets, and `all` on tiny datasets."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from dtsim.generation.dataset import generate
from dtsim.registry import load_system, preset
from dtsim.storage.shards import iter_dataset, load_manifest, read_header, shard_paths, validate_dataset
from generators import REGISTRY
from generators import __main__ as gen_cli
from generators.point_machine.ablation import make_ablation_sets
from generators.point_machine.features import FEATURE_NAMES, FEATURE_UNITS
from training import pieces
from training.point_machine import ablation, experiments
from training.point_machine import data as pmd
from training.point_machine import train as deep
from training.point_machine.__main__ import main, plan
from training.point_machine.config import EXPERIMENTS, Config
from training.point_machine.models import CNN1D, CNNLSTM, MODELS, LSTMNet, build_model


@pytest.fixture(scope="module")
def tiny(tiny_datasets, tmp_path_factory):
    """The session's tiny Generator A and degradation datasets, a tiny Generator B (same seed), and the ``emi``
    ablation set of Generator A's test records, made by the generators' function."""
    root = tmp_path_factory.mktemp("pm_study")
    out = {"a": tiny_datasets["point_machine"], "deg": tiny_datasets["point_machine_degradation"]}
    out["b"] = generate(REGISTRY, "point_machine", preset(load_system(REGISTRY, "point_machine"), "tiny_b"),
                        root / "data", root_seed=7, workers=1, progress=False)
    out["ablation_root"] = root / "ablation"
    out["emi"] = make_ablation_sets(out["a"], ["emi"], out["ablation_root"], workers=1, progress=False)[0]
    return out


def _args(tiny, out, *extra):
    return ["--data", str(tiny["a"]), "--data-b", str(tiny["b"]), "--data-degradation", str(tiny["deg"]),
            "--out", str(out), "--ablation-root", str(tiny["ablation_root"]), "--seeds", "0,1", "--max-epochs", "2",
            "--deg-max-epochs", "2", "--max-steps", "2", "--window", "5", "--horizon", "5", "--latency-records", "5",
            "--rf-trees", "10", "--no-progress", *extra]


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


def test_interrupted_training_resumes_to_bit_equal_weights(tmp_path, cut_training):
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(24, 13, 50)).astype(np.float32), rng.random(24).astype(np.float32)
    kwargs = {"n_outputs": 1, "seed": 0, "max_epochs": 3, "patience": 3, "batch_size": 8, "progress": False}
    reference = deep.train("cnn", "regression", (x, y), (x[:8], y[:8]), **kwargs)
    state, key = tmp_path / "cnn.state.pt", {"piece": "cnn"}
    # three batches an epoch: two into the second epoch
    with pytest.raises(RuntimeError, match="cut after"), cut_training(5):
        deep.train("cnn", "regression", (x, y), (x[:8], y[:8]), state_path=state, key=key, **kwargs)
    resumed = deep.train("cnn", "regression", (x, y), (x[:8], y[:8]), state_path=state, key=key, resume=True,
                         **kwargs)
    assert resumed.history["valid_loss"] == reference.history["valid_loss"]
    for (name, a), b in zip(reference.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), name  # BatchNorm running statistics included


def test_chronological_split_never_trains_on_a_later_record(tiny, tmp_path):
    curves = pmd.load_curves(tiny["a"], tmp_path)
    pmd.check_chronological(curves)
    stamps = {s: curves.timestamp_s[curves.split == s] for s in ("train", "valid", "test")}
    assert stamps["train"].max() < stamps["valid"].min() <= stamps["valid"].max() < stamps["test"].min()
    shuffled = curves.subset(np.arange(curves.y.size))
    shuffled.split = shuffled.split[::-1].copy()
    with pytest.raises(ValueError, match="chronological"):
        pmd.check_chronological(shuffled)


def test_feature_names_and_units_come_from_the_shards(tiny, tmp_path):
    curves = pmd.load_curves(tiny["a"], tmp_path)
    assert curves.feature_names == list(FEATURE_NAMES) and curves.feature_units == list(FEATURE_UNITS)
    cached = pmd.load_curves(tiny["a"], tmp_path)  # the second read comes from the cache, names included
    assert (cached.feature_names, cached.feature_units) == (curves.feature_names, curves.feature_units)
    header = read_header(shard_paths(tiny["a"])[0])
    unnamed = {**header, "extras": [{**e, "columns": []} for e in header["extras"]]}
    with pytest.raises(ValueError, match="do not name the columns of extras/features"):
        pmd.extra_columns(unnamed, "features", tiny["a"])
    sequences = pmd.load_sequences(tiny["deg"])
    assert sequences.input_names == [*FEATURE_NAMES, "degradation_indicator"]
    assert sequences.input_units == [*FEATURE_UNITS, "1"]


def test_smote_touches_only_training_data(tiny, tmp_path, monkeypatch):
    curves = pmd.load_curves(tiny["a"], tmp_path)
    seen = []
    real = pmd.smote

    def recording(x, y, seed):
        seen.append((x.copy(), y.copy()))
        return real(x, y, seed)

    monkeypatch.setattr(experiments, "smote", recording)
    sets = experiments.prepare_classification(Config(cache=str(tmp_path)), curves, 1.0)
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
    full = {r.run_index: r for r in iter_dataset(tiny["a"])}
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


def _copy_set(tiny, folder, **changes):
    """A copy of the ``emi`` set at ``folder`` with manifest keys (``config.<key>`` for config fields) changed."""
    shutil.copytree(tiny["emi"], folder)
    manifest = load_manifest(folder)
    for key, value in changes.items():
        if key.startswith("config_"):
            manifest["config"] = {**manifest["config"], key.removeprefix("config_"): value}
        else:
            manifest[key] = value
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_ablation_sets_are_found_by_their_record_checked_and_never_made_here(tiny, tmp_path, capsys):
    study = Config(data=str(tiny["a"]), ablation_root=str(tiny["ablation_root"]), cache=str(tmp_path / "cache"))
    runs = tuple(load_manifest(tiny["emi"])["runs"])
    assert ablation.find_ablation_sets(study) == {"emi": tiny["emi"]}
    assert ablation.require_ablation_sets(study) == ({"emi": (tiny["emi"], ["emi"])}, runs)
    # found by the record in its manifest, whatever its folder is called; sets of another max_runs are left alone
    root = tmp_path / "renamed"
    _copy_set(tiny, root / "anything")
    record = load_manifest(tiny["emi"])["config"]["ablation"]
    _copy_set(tiny, root / "quick", config_ablation={**record, "max_runs": 150})
    moved = Config(data=study.data, ablation_root=str(root))
    assert ablation.find_ablation_sets(moved) == {"emi": root / "anything"}
    # a missing set: one line naming the generators' command, exit 2, and nothing generated
    assert main(["ablation", *_args(tiny, tmp_path / "out", "--ablation-variants", "emi,sags")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: ablation test sets of") and "(sags)" in err
    assert (f"`python -m generators ablation {tiny['a']} --variants sags --max-runs 0 --out "
            f"{tiny['ablation_root']} --workers 2`") in err
    assert sorted(p.name for p in tiny["ablation_root"].iterdir()) == [tiny["emi"].name]
    # a set of another root seed, another config or a switch it did not turn off is rejected
    artefacts = load_manifest(tiny["emi"])["config"]["artefacts"]
    for changes, problem in (({"root_seed": 8}, "root_seed 8 != 7"),
                             ({"config_runs_per_shard": 3}, "config differs"),
                             ({"config_artefacts": {**artefacts, "emi": True}}, "not all on in the source")):
        other = _copy_set(tiny, tmp_path / problem.split()[0] / "set", **changes)
        with pytest.raises(ValueError, match=problem):
            ablation.check_ablation_set(study, other)
    # two sets of one variant, or sets of different run ranges, stop the study
    _copy_set(tiny, root / "again")
    with pytest.raises(ValueError, match="two ablation sets of variant 'emi'"):
        ablation.find_ablation_sets(moved)
    shutil.rmtree(root / "again")
    _copy_set(tiny, root / "sags", runs=[runs[0], runs[1] + 1], config_ablation={**record, "variant": "sags"})
    with pytest.raises(ValueError, match="different run ranges"):
        ablation.require_ablation_sets(moved)


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["classification", "--data", str(tmp_path / "missing")]) == 2
    assert "no dataset" in capsys.readouterr().err
    assert main(["classification", "--data", str(tmp_path), "--seeds", "a,b"]) == 2


def test_all_runs_end_to_end_on_tiny_datasets(tiny, tmp_path):
    out = tmp_path / "results"
    stamp = tiny["ablation_root"].stat().st_mtime_ns
    assert main(["all", *_args(tiny, out, "--ablation-variants", "emi", "--fractions", "1,0.5")]) == 0
    assert tiny["ablation_root"].stat().st_mtime_ns == stamp  # the study only reads the ablation sets
    metrics = json.loads((out / "metrics.json").read_text())
    cls = metrics["classification"]
    assert set(cls["models"]) == {"logreg", "svm", "rf", "cnn", "lstm", "cnn_lstm"}
    assert cls["feature_names"] == list(FEATURE_NAMES)
    assert [s["epochs_run"] for s in cls["models"]["cnn"]["seeds"]] == [2, 2]
    assert [s["trained_with_seeds"] for s in cls["models"]["cnn"]["seeds"]] == [[0, 1], [0, 1]]
    assert (out / "models" / "cnn-f100-s0-1.state.pt").exists() and (out / "models" / "deg-lstm-s0-1.state.pt").exists()
    assert set(metrics["reduced"]["fractions"]) == {"1.0", "0.5"}
    assert not (out / "reduced.in_progress.json").exists()  # a partial Table 8 never carries the piece key
    assert metrics["cross"]["n_records"] == load_manifest(tiny["b"])["n_runs"]
    emi = metrics["ablation"]["variants"]["emi"]
    assert emi["dataset"]["runs"] == metrics["ablation"]["runs"] and emi["switched_off"] == ["emi"]
    for name in ("cnn", "lstm", "cnn_lstm", "rf"):
        assert metrics["efficiency"]["models"][name]["inference"]["median_ms"] > 0
    assert set(metrics["degradation"]["models"]) == {"ridge", "svr", "rf", "cnn", "lstm", "cnn_lstm"}
    report = (out / "report.md").read_text()
    for table in ("Table 5", "Table 6", "Table 7", "Table 8", "Table 10", "Table 11"):
        assert table in report
    assert "| EMI |" in report
    for png in ("fig4_confusion_cnn.png", "fig5_degradation_forecast.png", "fig6_f1_vs_training_data.png"):
        assert (out / png).stat().st_size > 10_000
    # Every experiment is a piece keyed by config hash and manifests: --resume runs none of them again.
    args = ["all", *_args(tiny, out, "--ablation-variants", "emi", "--fractions", "1,0.5"), "--resume"]
    planned = plan(args)
    assert [p.name for p, _ in planned] == [f"{e}.json" for e in EXPERIMENTS if e != "report"]
    assert all(pieces.is_current(p, key) for p, key in planned)
    before = {p: p.stat().st_mtime_ns for p, _ in planned}
    assert main(args) == 0 and all(p.stat().st_mtime_ns == t for p, t in before.items())


def test_device_cuda_without_cuda_exits_2(capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["classification", "--device", "cuda"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --device cuda: no CUDA device")


def test_an_interrupted_reduced_data_run_leaves_no_finished_piece(tmp_path, monkeypatch):
    """Table 8 writes each finished fraction for a look, but only the last write carries the piece key."""
    config = Config(out=str(tmp_path), fractions=(1.0, 0.5, 0.25))
    calls, killed = [], [True]

    def train(cfg, curves, fraction):
        calls.append(fraction)
        if fraction == 0.25 and killed[0]:
            raise RuntimeError("killed")  # during the second fraction
        return {"fraction": fraction}

    monkeypatch.setattr(experiments, "load_curves", lambda *a: None)
    monkeypatch.setattr(experiments, "read_json", lambda cfg, name: {"models": {}})
    monkeypatch.setattr(experiments, "stamp", lambda cfg, e: {"piece": {"key": e}})
    monkeypatch.setattr(experiments, "train_classifiers", train)
    with pytest.raises(RuntimeError, match="killed"):
        experiments.run_reduced(config)
    assert calls == [0.5, 0.25] and not (config.out_dir / "reduced.json").exists()
    progress = json.loads((config.out_dir / "reduced.in_progress.json").read_text())
    assert progress["piece"] is None and set(progress["fractions"]) == {"1.0", "0.5"}
    killed[0] = False  # the resumed run finishes
    experiments.run_reduced(config)
    done = json.loads((config.out_dir / "reduced.json").read_text())
    assert pieces.is_current(config.out_dir / "reduced.json", {"key": "reduced"}) and set(done["fractions"]) == {
        "1.0", "0.5", "0.25"}
    assert not (config.out_dir / "reduced.in_progress.json").exists()


def test_a_resumed_experiments_wall_time_counts_its_earlier_sittings(tmp_path, monkeypatch):
    """An interrupted sitting leaves its elapsed time; --resume with the same key adds it, a changed key does not."""
    from training.point_machine import __main__ as cli

    monkeypatch.setattr(Config, "piece_key", lambda self, e: {"experiment": e, "data": self.data})
    config = Config(out=str(tmp_path), resume=True)

    def killed(cfg):
        raise RuntimeError("killed")

    monkeypatch.setitem(cli.RUNNERS, "cross", killed)
    with pytest.raises(RuntimeError):
        cli.run(config, ["cross"])
    progress = tmp_path / "wall_times.in_progress.json"
    earlier = json.loads(progress.read_text())["cross"]
    assert earlier["key"] == {"experiment": "cross", "data": config.data}
    earlier["seconds"] = 600.0  # as if the killed sitting had run 10 min
    progress.write_text(json.dumps({"cross": earlier}))
    monkeypatch.setitem(cli.RUNNERS, "cross", lambda cfg: None)
    cli.run(config, ["cross"])
    assert 600.0 <= json.loads((tmp_path / "wall_times.json").read_text())["cross"] < 610.0
    assert not progress.exists()
    progress.write_text(json.dumps({"cross": {**earlier, "key": {"experiment": "cross", "data": "other"}}}))
    cli.run(config, ["cross"])  # another dataset: the earlier sitting's time is not this piece's
    assert json.loads((tmp_path / "wall_times.json").read_text())["cross"] < 10.0
