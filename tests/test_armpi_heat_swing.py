"""The ArmPi heat-swing check: minute means and swings, changes after the start, the heat a one-node
sensor's readings imply, lead correlation, and the command line on the tiny simulated preset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generators.armpi_fpv.lab import heat_swing as H


def test_minute_swing_of_a_level_that_steps_every_minute():
    minute = 600
    steps = np.repeat(np.array([0.0, 2.0, 0.0, 2.0]), minute)[:, None]
    assert H.minute_means(steps).ravel().tolist() == [0.0, 2.0, 0.0, 2.0]
    assert H.minute_swing([steps])[0] == pytest.approx(1.0)
    assert H.minute_swing([np.ones((4 * minute, 1))])[0] == 0.0
    # a run shorter than two minutes holds no swing; alone it gives NaN
    assert np.isnan(H.minute_swing([steps[:minute + 10]])[0])
    assert H.minute_swing([steps, steps[:minute + 10]])[0] == pytest.approx(1.0)


def test_change_after_the_start_leaves_the_start_transient_out():
    t = np.arange(6000) * 0.1
    x = (np.minimum(t, 100.0) * 0.1)[:, None]  # 10 K over the first 100 s, then flat
    assert H.mean_abs_change([x], 60.0)[0] > 0.5
    assert H.mean_abs_change([x], 60.0, start_s=100.0)[0] == 0.0
    assert np.isnan(H.mean_abs_change([x[:500]], 60.0)[0])


def test_implied_heat_recovers_the_heat_of_a_one_node_sensor():
    r, c, heat, ambient = 2.9, 26.2, 3.0, np.array([25.0, 20.0])
    t = np.arange(3000) * 0.1
    rise = r * heat * (1.0 - np.exp(-t / (r * c)))
    temperature = np.stack([ambient[0] + rise, ambient[1] + 2.0 * rise], axis=1)
    implied = H.implied_heat(temperature, ambient, r, c)
    assert implied.shape == (3000 - 600, 2)
    np.testing.assert_allclose(implied[:, 0], heat, rtol=0.02)
    np.testing.assert_allclose(implied[:, 1], 2.0 * heat, rtol=0.02)
    assert H.implied_heat(temperature[:500], ambient, r, c).shape == (0, 2)


def test_lead_corr_sees_an_input_that_drives_the_reading():
    rng = np.random.default_rng(0)
    drive = np.repeat(rng.normal(size=200), 600)[:, None]  # a level held for a minute, then a new one
    heated = np.cumsum(drive, axis=0) * 0.1  # the reading rises while the input is high: 1 / sqrt(2)
    assert H.lead_corr([drive], [heated])[0] > 0.5
    assert H.lead_corr([drive], [drive])[0] < -0.5  # a reading that only shows the input's level
    assert H.minute_corr([drive], [drive * 3.0 + 1.0])[0] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def tiny_sim(tmp_path_factory):
    """The tiny ``armpi_fpv`` preset (seed 7)."""
    from dtsim.generation.dataset import generate
    from dtsim.registry import load_system, preset
    from generators import REGISTRY

    root = tmp_path_factory.mktemp("heat_swing")
    return generate(REGISTRY, "armpi_fpv", preset(load_system(REGISTRY, "armpi_fpv"), "tiny"), root / "sim",
                    root_seed=7, workers=1, progress=False)


def test_cli_on_the_tiny_preset(tiny_sim, tmp_path):
    args = ["--sim", str(tiny_sim), "--minute-s", "5", "--start-s", "5"]
    assert H.main([*args, "--out", str(tmp_path / "a")]) == 0
    assert H.main([*args, "--out", str(tmp_path / "b")]) == 0
    text = (tmp_path / "a" / "heat_swing.json").read_text()
    assert text == (tmp_path / "b" / "heat_swing.json").read_text()
    rep = json.loads(text)
    rows = rep["rows"]
    assert len(rep["real_runs"]) == 21 and "not_moving" in rep["real_activities"]
    assert all(len(v) == 6 for v in rows.values())
    assert all(v is not None and v > 0 for v in rows["heat_swing_sim"] + rows["change_real"])
    ratio = np.array(rows["change_model_on_real"]) / np.array(rows["change_real"])
    np.testing.assert_allclose(rows["model_factor"], ratio, atol=2e-3)
    assert (tmp_path / "a" / "heat_swing.md").read_text().startswith("# ArmPi FPV: the heat's swings")


def test_cli_bad_input_exits_2(tiny_sim, tmp_path, capsys):
    assert H.main(["--sim", str(tmp_path / "nowhere"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --sim") and err.count("\n") == 1
    assert H.main(["--sim", str(tiny_sim), "--minute-s", "0.5", "--out", str(tmp_path)]) == 2
    assert "--minute-s" in capsys.readouterr().err
    assert not (tmp_path / "heat_swing.json").exists()
