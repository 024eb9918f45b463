"""docs/adding_a_system.md builds: its worked system and study, written out as packages, registered at test time.

The guide's system code blocks (each beginning ``# <package>/<file>.py``) become a package in a temporary folder on
``sys.path``; a copy of the registry names it; it then generates, validates and loads through ``ShardDataset`` and
passes every registry-wide system check of tests/test_registry.py, with no edit to ``generators/`` or ``dtsim/``.
Its study blocks (``# training/<study>/<file>.py``) become a study package in a temporary folder added to the
``training`` package's path and one entry of ``STUDIES``; its piece runs on the guide system's data, and
``training.reproduce`` lists it and writes its row and section, with no edit to ``training/``.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from test_registry import SEED, SYSTEM_CHECKS

from dtsim.__main__ import main as dtsim_main
from dtsim.data import ShardDataset
from dtsim.generation.dataset import generate
from dtsim.registry import load_system, preset
from dtsim.render import nominal_twin
from dtsim.storage.shards import iter_dataset, read_header, shard_paths
from dtsim.system import check_system
from generators import REGISTRY

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "adding_a_system.md"
BLOCK = re.compile(r"```python\n# (\w+)/(\w+\.py)\n(.*?)```", re.S)
STUDY_BLOCK = re.compile(r"```python\n# training/(\w+)/(\w+\.py)\n(.*?)```", re.S)


def guide_files() -> dict[str, tuple[str, str]]:
    """File name -> (package, code) of every code block of the guide that names its file."""
    return {file: (package, code) for package, file, code in BLOCK.findall(GUIDE.read_text())}


@pytest.fixture(scope="module")
def guide_system(tmp_path_factory):
    """(registry with the guide's system, its name, folder of its tiny dataset made with 2 workers and seed 7)."""
    root = tmp_path_factory.mktemp("guide")
    files = guide_files()
    (package,) = {p for p, _ in files.values()}
    for file, (_, code) in files.items():
        (root / package).mkdir(exist_ok=True)
        (root / package / file).write_text(code)
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(root))
        mp.setenv("PYTHONPATH", os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))  # fresh workers
        from joblib.externals.loky import get_reusable_executor

        get_reusable_executor().shutdown(wait=True)  # workers started before hold the old sys.path
        table = {**REGISTRY, package: package}
        module = load_system(table, package)
        folder = generate(table, package, preset(module, "tiny"), root / "data", root_seed=SEED, workers=2,
                          progress=False)
        yield table, package, folder


def test_the_guide_has_the_three_files_of_a_system():
    assert sorted(guide_files()) == ["__init__.py", "config.py", "generator.py"]


def test_the_guide_system_meets_the_contract(guide_system):
    table, name, _ = guide_system
    assert name not in REGISTRY  # registered in the copy only
    assert check_system(name, load_system(table, name)) == []


def test_the_guide_system_generates_validates_and_loads(guide_system, capsys):
    table, name, folder = guide_system
    module = load_system(table, name)
    config = preset(module, "tiny")
    assert len(shard_paths(folder)) == -(-config.n_runs // config.runs_per_shard)
    assert dtsim_main(["validate", str(folder)]) == 0
    assert "valid" in capsys.readouterr().out
    train = ShardDataset(folder, split="train", window=10, label="last")
    x, y = train[0]
    assert tuple(x.shape) == (10, len(module.Generator(config).channels)) and int(y) in (0, 1)
    runs = ShardDataset(folder)
    assert len(runs) == config.n_runs
    labels = {int(runs[i][1].max()) for i in range(len(runs))}
    assert labels == {0, 1}  # nominal and faulty runs, labelled per step


def test_the_friction_fault_slows_the_cart_and_its_twin_does_not(guide_system):
    table, name, folder = guide_system
    record = next(r for r in iter_dataset(folder) if r.class_id == 1)
    twin = nominal_twin(table, read_header(shard_paths(folder)[0]), record)
    onset = record.fault["onset_index"]
    np.testing.assert_array_equal(twin.channels[:onset], record.channels[:onset])
    v = record.channels[onset + 1:, 1]
    assert np.abs(v).mean() < np.abs(twin.channels[onset + 1:, 1]).mean()


@pytest.mark.parametrize("check", SYSTEM_CHECKS, ids=lambda c: c.__name__)
def test_the_guide_system_passes_the_registry_checks(guide_system, check):
    table, name, folder = guide_system
    check(table, name, folder)


# ------------------------------------------------------------------------------------------- the guide's study


@pytest.fixture
def guide_study(guide_system, tmp_path, monkeypatch):
    """(study name, results root, datasets folder): the guide's study registered, its dataset at ``data/slider``."""
    import training
    from training import studies

    files = STUDY_BLOCK.findall(GUIDE.read_text())
    ((name,),) = {(n,) for n, _, _ in files}
    for _, file, code in files:
        (tmp_path / "ext" / name).mkdir(parents=True, exist_ok=True)
        (tmp_path / "ext" / name / file).write_text(code)
    monkeypatch.setattr(training, "__path__", [*training.__path__, str(tmp_path / "ext")])
    monkeypatch.setitem(studies.STUDIES, name, f"training.{name}.study:STUDY")
    studies.load_study.cache_clear()
    table, system, folder = guide_system
    config = dataclasses.replace(preset(load_system(table, system), "tiny"), dataset_name="slider")
    generate(table, system, config, tmp_path / "data", root_seed=SEED, workers=1, progress=False)
    monkeypatch.chdir(tmp_path)  # the piece reads data/slider
    yield name, tmp_path / "reports", tmp_path / "data"
    studies.load_study.cache_clear()


def test_the_guide_study_is_reported_with_no_edit_to_the_report_code(guide_study, capsys):
    from training import reproduce, studies

    name, root, data = guide_study
    study = studies.load_study(name)
    assert studies.check_study(name, study) == []
    assert reproduce.main(["--list", "--root", str(root), "--pieces", name]) == 0
    assert capsys.readouterr().out.split() == [f"{name}_nearest_mean", "to", "run", "(metrics.json:", "no",
                                               "metrics", "yet)"]
    (piece,) = study.pieces
    main = importlib.import_module(f"training.{name}.__main__").main
    assert main([*studies.module_args(piece, root, False), "--resume"]) == 0
    assert reproduce.main(["--list", "--root", str(root), "--pieces", name]) == 0
    assert capsys.readouterr().out.split() == [f"{name}_nearest_mean", "up", "to", "date"]
    assert reproduce.main(["--report-only", "--root", str(root), "--data", str(data)]) == 0
    (row,) = [r for r in json.loads((root / "summary.json").read_text()) if r["study"] == name]
    assert 0.0 <= row["ours"] <= 1.0 and row["settings"] == "paper"
    report = (root / "REPORT.md").read_text()
    assert f"## Study {name}" in report and "Test accuracy" in report and f"`{data / 'slider'}`" in report
