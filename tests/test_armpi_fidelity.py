"""The ArmPi fidelity report: statistics, ratios, the C2ST on synthetic sources, the real runs' grid, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generators.armpi_fpv.lab import fidelity as F

N_CH = len(F.CHANNELS)


def _walks(seed: int, n_runs: int = 16, n: int = 3000, scale: float = 1.0) -> list[np.ndarray]:
    """Random walks (n, 18) around per-channel levels; ``scale`` multiplies every step."""
    rng = np.random.default_rng(seed)
    levels = np.linspace(10.0, 100.0, N_CH)
    return [levels + scale * np.cumsum(rng.normal(size=(n, N_CH)), axis=0) for _ in range(n_runs)]


def _source(name: str, runs: list[np.ndarray]) -> F.Source:
    return F.Source(name, runs, [f"{name}_{i}" for i in range(len(runs))], ["pick_and_place"] * len(runs))


def test_on_grid_holds_the_last_reading():
    t = np.array([10.0, 10.05, 10.1, 10.35, 10.4])
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(F.on_grid(t, x), [1.0, 3.0, 3.0, 3.0, 5.0])


def test_ratio_conventions():
    assert F.ratio(0.0, 0.0) == 1.0
    assert F.ratio(1.0, 0.0) == np.inf
    assert F.ratio(0.03, -0.02, zero=0.05) == 1.0
    assert F.ratio(-0.3, 0.3, zero=0.05) == -1.0 and not F.passes(-1.0)
    assert F.passes(1.49) and F.passes(0.67) and not F.passes(0.66) and not F.passes(1.51)


def test_identical_sources_give_ratio_one():
    runs = _walks(0, n_runs=4, n=1200)
    table = F.compare(F.statistics(runs, [x.shape[0] for x in runs]), F.statistics(runs))
    ratios = [v["ratio"] for row in table.values() for v in row.values()]
    np.testing.assert_allclose(ratios, 1.0)
    assert all(v["pass"] in (True, None) for row in table.values() for v in row.values())


def test_doubled_changes_give_ratio_two_and_fail():
    real = _walks(1, n_runs=4, n=1200)
    levels = np.linspace(10.0, 100.0, N_CH)
    sim = [levels + 2.0 * (x - levels) for x in real]
    table = F.compare(F.statistics(sim, [x.shape[0] for x in real]), F.statistics(real))
    for name in ("range", "sd", "sd_all", "abs_change_1s_mean", "abs_change_60s_q95"):
        for v in table[name].values():
            assert v["ratio"] == pytest.approx(2.0, rel=1e-6) and v["pass"] is False
    for v in table["psd_0.05-0.15hz"].values():
        assert v["ratio"] == pytest.approx(4.0, rel=1e-6)
    for v in table["acf_changes_1s"].values():  # a correlation does not scale
        assert v["pass"] is True


def test_range_is_measured_over_the_real_runs_lengths():
    ramp = np.repeat(np.arange(1000.0)[:, None], N_CH, axis=1)
    short = ramp[:200]
    sim = F.statistics([ramp], [short.shape[0]], window_s=5.0)
    real = F.statistics([short], window_s=5.0)
    np.testing.assert_allclose(sim["range"], real["range"])
    np.testing.assert_allclose(sim["range_whole"] / real["range_whole"], 999 / 199)


def test_flicker_has_negative_autocorrelation_of_changes():
    flicker = np.tile(np.r_[30.0, 31.0], 400)[:, None].repeat(N_CH, axis=1)
    walk = _walks(2, n_runs=1, n=800)[0]
    assert F.statistics([flicker], window_s=5.0)["acf_changes_0.1s"] == pytest.approx(np.full(N_CH, -1.0))
    assert np.all(np.abs(F.statistics([walk], window_s=5.0)["acf_changes_0.1s"]) < 0.15)


def test_c2st_same_process_near_half_scaled_near_one():
    real = _walks(3)
    same = F.c2st(_walks(4), real, list(range(N_CH)), seed=0)
    doubled = F.c2st(_walks(4, scale=2.0), real, list(range(N_CH)), seed=0)
    assert 0.3 < same["auc_pooled"] < 0.7 and same["auc_mean"] < 0.7
    assert doubled["auc_mean"] > 0.9 and doubled["auc_pooled"] > 0.9
    assert same["windows_sim"] == same["windows_real"] == 16 * 5
    assert same == F.c2st(_walks(4), real, list(range(N_CH)), seed=0)


def test_report_counts_and_markdown():
    rep = F.report(_source("sim", _walks(5, n_runs=6)), _source("real", _walks(6, n_runs=6)), folds=3)
    assert set(rep["c2st"]) == {"all", *F.FAMILIES, "all_vs_real_pick_and_place"}
    tested = len(rep["tested"])
    assert rep["passed_per_family"]["temperature"]["of"] == 6 * tested
    assert all(0 <= c["passed"] <= tested for c in rep["passed"].values())
    text = F.markdown(rep)
    assert "| all |" in text and "### temperature" in text


@pytest.fixture(scope="module")
def tiny_pair(tmp_path_factory):
    """(sim, real) folders: the tiny ``armpi_fpv`` and ``armpi_real`` presets (seed 7)."""
    from dtsim.generation.dataset import generate
    from dtsim.registry import load_system, preset
    from generators import REGISTRY

    root = tmp_path_factory.mktemp("fidelity")
    return tuple(generate(REGISTRY, name, preset(load_system(REGISTRY, name), "tiny"), root / name, root_seed=7,
                          workers=1, progress=False) for name in ("armpi_fpv", "armpi_real"))


def test_cli_on_tiny_datasets(tiny_pair, tmp_path):
    sim, real = tiny_pair
    args = ["--sim", str(sim), "--real", str(real), "--min-run-s", "5", "--window-s", "5", "--folds", "2"]
    assert F.main([*args, "--out", str(tmp_path / "a")]) == 0
    assert F.main([*args, "--out", str(tmp_path / "b")]) == 0
    text = (tmp_path / "a" / "fidelity.json").read_text()
    assert text == (tmp_path / "b" / "fidelity.json").read_text()
    rep = json.loads(text)
    assert rep["real_runs"] and all(c["rows"] > 0 for c in rep["real_cuts"])
    assert all(c["kept"] == (c["stamped_s"] >= 5) for c in rep["real_cuts"])
    assert (tmp_path / "a" / "fidelity.png").stat().st_size > 0
    assert (tmp_path / "a" / "fidelity.md").read_text().startswith("# ArmPi FPV fidelity")


def test_cli_bad_paths_exit_2(tiny_pair, tmp_path, capsys):
    sim, real = tiny_pair
    assert F.main(["--sim", str(tmp_path / "nowhere"), "--real", str(real), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --sim") and err.count("\n") == 1
    assert F.main(["--sim", str(sim), "--real", str(sim), "--out", str(tmp_path), "--min-run-s", "5"]) == 2
    assert "not a recording dataset" in capsys.readouterr().err
    assert not (tmp_path / "fidelity.json").exists()
