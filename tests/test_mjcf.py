"""Every scene in assets/mjcf compiles and steps with pseudo-random controls and no MuJoCo warning."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

ASSETS = Path(__file__).resolve().parent.parent / "assets" / "mjcf"
SCENES = sorted(ASSETS.glob("*/scene*.xml"))
#: Model sizes pinned per model folder: (nq, nv, nu, nbody).
SIZES = {"staubli_tx60": (6, 6, 6, 10), "point_machine": (1, 1, 1, 2), "armpi_fpv": (14, 13, 6, 11)}


def test_every_model_folder_is_pinned_and_documented():
    folders = {p.parent.name for p in SCENES}
    assert folders == set(SIZES)
    for folder in folders:
        assert (ASSETS / folder / "README.md").exists()
        assert (ASSETS / folder / "LICENSE").exists()
        assert (ASSETS / folder / f"{folder}.xml").exists()


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_scene_compiles_and_steps_without_warnings(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    assert (model.nq, model.nv, model.nu, model.nbody) == SIZES[scene.parent.name]
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(0)
    home = data.ctrl.copy()
    low, high = model.actuator_ctrlrange.T
    # Unlimited position-like actuators (bias -kp q): perturb the target by about 0.1 rad.
    scale = np.where(model.actuator_biasprm[:, 1] < 0, 0.1 * np.abs(model.actuator_biasprm[:, 1]), 1.0)
    for _ in range(20):
        ctrl = home + scale * rng.standard_normal(model.nu)
        data.ctrl[:] = np.where(model.actuator_ctrllimited, np.clip(ctrl, low, high), ctrl)
        mujoco.mj_step(model, data, nstep=25)
    assert np.isfinite(data.qpos).all()
    assert [w.number for w in data.warning] == [0] * len(data.warning)
