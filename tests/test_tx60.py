"""TX60 physics and kinematics against exact answers: IK, drives, joint locks, partial and compound faults, labels."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest

from dtsim.generation.dataset import generate
from dtsim.physics.kinematics import opw_ik
from dtsim.seeding import run_rng
from dtsim.storage.shards import iter_dataset, validate_dataset, validate_shard
from generators import REGISTRY
from generators import staubli_tx60 as tx
from generators.staubli_tx60.config import switch_on
from generators.staubli_tx60.lab.figure import tool_path
from generators.staubli_tx60.lab.tracking import tracking

CLEAN = dataclasses.replace(
    tx.TINY, randomisation=dataclasses.replace(tx.TINY.randomisation, noise_q_rad=(0.0, 0.0), noise_ee_m=(0.0, 0.0))
)


@pytest.fixture(scope="module")
def generator():
    return tx.Generator(CLEAN)


def test_the_package_imports_no_mujoco_until_the_generator_is_used():
    code = ("import sys; import generators.staubli_tx60 as tx; tx.PRESETS; tx.Config; a = 'mujoco' in sys.modules; "
            "tx.Generator; print(a, 'mujoco' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    assert done.stdout.split() == ["False", "True"]


def test_opw_ik_reproduces_mujoco_forward_kinematics():
    model = mujoco.MjModel.from_xml_path(str(tx.SCENE))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    site = model.site("tool0").id
    for _ in range(100):
        q = rng.uniform([-2.5, -1.5, 0.2, -2.5, 0.2, -2.5], [2.5, 1.5, 2.3, 2.5, 2.2, 2.5])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        rot, pos = data.site_xmat[site].reshape(3, 3).copy(), data.site_xpos[site].copy()
        q_ik = opw_ik(tx.TX60_OPW, rot[None], pos[None])[0]
        data.qpos[:] = q_ik
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site_xpos[site], pos, atol=1e-12)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), rot, atol=1e-12)


def test_dm_control_ik_agrees_with_the_closed_form_ik():
    """dm_control's numerical IK (damped least squares on the same MJCF) as an independent check of the OPW solver."""
    from dm_control import mujoco as dm_mujoco
    from dm_control.utils.inverse_kinematics import qpos_from_site_pose

    physics = dm_mujoco.Physics.from_xml_path(str(tx.SCENE))
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform([-2.0, -1.0, 0.5, -2.0, 0.5, -2.0], [2.0, 1.0, 2.0, 2.0, 2.0, 2.0])
        physics.named.data.qpos[list(tx.JOINTS)] = q
        physics.forward()
        pos = physics.named.data.site_xpos["tool0"].copy()
        rot = physics.named.data.site_xmat["tool0"].reshape(3, 3).copy()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        q_opw = opw_ik(tx.TX60_OPW, rot[None], pos[None])[0]
        # Start dm_control 0.05 rad away from the closed-form answer: it must converge back onto it.
        physics.named.data.qpos[list(tx.JOINTS)] = q_opw + rng.uniform(-0.05, 0.05, 6)
        result = qpos_from_site_pose(physics, "tool0", target_pos=pos, target_quat=quat, joint_names=list(tx.JOINTS),
                                     tol=1e-12, max_steps=200, inplace=False)
        assert result.success
        np.testing.assert_allclose(result.qpos, q_opw, atol=1e-5)


def test_opw_marks_unreachable_poses():
    far = opw_ik(tx.TX60_OPW, np.eye(3)[None], np.array([[2.0, 0.0, 0.5]]))
    assert np.isnan(far).all()


def test_class_map_is_six_joints_by_eight_onsets_plus_nominal(generator):
    classes = generator.classes
    assert len(classes) == 49
    assert classes[0].fault == {"kind": "none"}
    pairs = {(c.fault["joint"], c.fault["onset_time"]) for c in classes[1:]}
    assert pairs == {(j, t) for j in tx.JOINTS for t in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)}
    assert [c.class_id for c in classes] == list(range(49))


@pytest.mark.parametrize("joint", range(6))
def test_locked_joint_holds_its_angle_while_the_others_move(generator, joint):
    onset_slot = joint % 8  # a different onset per joint: 0.1 ... 0.6 s
    run_index = 1 + joint * 8 + onset_slot
    run = generator.run(run_index, run_rng(3, run_index))
    assert run.fault["joint"] == tx.JOINTS[joint]
    onset = run.fault["onset_index"]
    q = run.channels[:, :6]
    after = q[onset:]
    assert np.abs(after[:, joint] - run.fault["lock_angle_rad"]).max() < 1e-3
    # The controller keeps driving the others: every other joint still moves after the onset.
    others = [k for k in range(6) if k != joint]
    assert (np.ptp(after[:, others], axis=0) > 1e-3).all()
    # The reference of the locked joint keeps moving too (the fault is in the mechanism, not the controller).
    assert np.ptp(run.channels[onset:, 9 + joint]) > 1e-3
    # Physically locked, not clamped in the recording: the nominal run of the same trajectory moves that joint.
    q_ref, params = _reference(generator, run_index)
    nominal = generator.sim.simulate(q_ref, params, [])[0]
    stride = round(generator.dt / CLEAN.physics_dt_s)
    assert np.ptp(nominal[::stride][onset:, joint]) > 5e-3


def _reference(generator, run_index):
    rng = run_rng(3, run_index)
    params, q_ref = generator.draw_trajectory(rng)
    params.update(payload_kg=0.0, friction_scale=[1.0] * 6)
    return q_ref, params


@pytest.mark.parametrize("preset", ["paper", "randomised"])
def test_nominal_runs_trace_their_squares_without_saturating(preset):
    """On a few runs: tool within max(1 mm, 2 % of the side), every drive below its torque, on both set-ups."""
    generator = tx.Generator(tx.PRESETS[preset])
    for run_index in (0, 49, 98, 147):
        params, q_ref, _, _ = generator.draw_run(run_rng(11, run_index), generator.classes[0])
        sensors, _ = generator.sim.simulate(q_ref, params, [])
        error = np.linalg.norm(sensors[:, 6:9] - tool_path(generator, q_ref), axis=1).max()
        assert error <= max(1e-3, 0.02 * params["side_m"])
        assert (np.abs(sensors[:, 9:15]) < 0.95 * generator.sim.drive_torque).all()
        assert (np.abs(np.gradient(q_ref, CLEAN.physics_dt_s, axis=0)) <= tx.RATED_SPEED_RAD_S).all()


def test_tracking_reports_one_figure_for_the_paper_squares():
    """``lab.tracking``: the paper preset's nominal runs are one motion, so all percentiles of the tool error agree."""
    figures = tracking("tiny_paper", n_runs=3)
    errors = list(figures["tool_error_mm"].values())
    assert 0.0 < errors[0] == errors[-1] <= 1.0
    assert figures["runs_within_target_pct"] == 100.0 and figures["runs_saturated_pct"] == 0.0
    assert max(figures["largest_torque_over_drive"]) < 0.95


def test_config_rejects_out_of_range_values():
    with pytest.raises(ValueError, match="runs_per_class"):
        dataclasses.replace(tx.TINY, runs_per_class=0)
    with pytest.raises(ValueError, match="record_rate_hz"):
        dataclasses.replace(tx.TINY, record_rate_hz=300.0)
    with pytest.raises(ValueError, match="side_m"):
        dataclasses.replace(tx.TINY.trajectory, side_m=(0.05, 0.01))
    with pytest.raises(ValueError, match="plane_yaw_deg"):
        dataclasses.replace(tx.TINY.trajectory, plane_yaw_deg=(0.0, 120.0))
    with pytest.raises(ValueError, match="load rating"):
        dataclasses.replace(tx.TINY.randomisation, payload_kg=(0.0, 8.0))
    with pytest.raises(ValueError, match="fault.kind"):
        tx.FaultConfig(kind="melt")


@pytest.fixture(scope="module")
def tiny_paper(tmp_path_factory):
    """The tiny paper preset (one run per class), seed 7, as ``tiny_datasets`` makes the tiny randomised one."""
    return generate(REGISTRY, "staubli_tx60", tx.PRESETS["tiny_paper"], tmp_path_factory.mktemp("tx60_paper"),
                    root_seed=7, workers=1, progress=False)


@pytest.mark.parametrize("preset, at_least", [("tiny", 40), ("tiny_paper", 42)])
def test_every_lock_class_departs_from_its_nominal_twin_within_0_1_s(request, preset, at_least):
    """Observability: the locked run leaves its twin by >= 10 sensor sigmas within 0.1 s, unless the joint is at rest.

    Exception, stated: a lock cannot show while the locked joint would not have moved. At 0.4 s the arm holds still
    (square 1 ends at 0.4 s, square 2 starts at 0.5 s), so every J*@0.4s class is at rest for the whole 0.1 s; on
    other instants a run counts as at rest when its locked joint's reference moves less than 10 sigma_q in the window.
    The paper's squares are chosen so that no joint rests after any other instant: all 42 classes must show.
    """
    folder = (request.getfixturevalue("tiny_datasets")["staubli_tx60"] if preset == "tiny"
              else request.getfixturevalue("tiny_paper"))
    gen = tx.Generator(tx.PRESETS[preset])
    at_rest, observed = [], []
    for run in iter_dataset(folder):
        if run.class_id == 0:
            continue
        twin = gen.nominal_twin(run.run_index, run_rng(7, run.run_index))
        onset, joint = run.fault["onset_index"], tx.JOINTS.index(run.fault["joint"])
        window = slice(onset, onset + 11)  # the onset sample and the 0.1 s after it
        diff = np.abs(run.channels[window] - twin.channels[window])
        sigma_q, sigma_ee = run.params["noise_q_rad"], run.params["noise_ee_m"]
        ratio = max((diff[:, :6] / sigma_q).max(), (diff[:, 6:9] / sigma_ee).max())
        command = twin.channels[window, 9 + joint]
        moving = np.abs(command - command[0]).max() >= 10 * sigma_q
        if run.fault["onset_time"] == 0.4:
            assert ratio < 10 and not moving, "the 0.4 s hold is no longer at rest: update the data card"
            at_rest.append(run.class_id)
        elif moving:
            assert ratio >= 10, f"{gen.classes[run.class_id].name}: departs by {ratio:.1f} sigma only"
            observed.append(run.class_id)
        else:
            at_rest.append(run.class_id)
    assert len(observed) + len(at_rest) == 48
    assert len(observed) >= at_least  # 6 classes at 0.4 s, and (randomised) at most 2 others whose joint rests


# ------------------------------------------------------------------------------- the paper's set-up and its ablation
#: What each factor of the ablation draws, by the keys of a run's ``params``.
FACTOR_PARAMS = {"paths": {"side_m", "centre_m", "plane_frame", "tool_rotation"}, "speed": {"side_time_fractions"},
                 "payload": {"payload_kg"}, "friction": {"friction_scale"}, "noise": {"noise_q_rad", "noise_ee_m"}}


def test_the_paper_preset_runs_one_motion_that_only_the_fault_and_the_noise_change(tiny_paper):
    """Every run, whatever its class: the same commanded path and parameters, the same physics up to the onset."""
    runs = sorted(iter_dataset(tiny_paper), key=lambda r: r.run_index)
    assert len({r.class_id for r in runs}) == 49
    first = runs[0]
    assert first.class_id == 0
    for run in runs[1:]:
        assert run.params == first.params
        np.testing.assert_array_equal(run.channels[:, 9:15], first.channels[:, 9:15])  # q_cmd: the commanded path
        onset = run.fault["onset_index"]
        np.testing.assert_array_equal(run.channels[:onset, 15:21], first.channels[:onset, 15:21])  # tau, noise-free
        # The measured angles differ by the two runs' sensor noise only (sigma_q each), until the onset.
        diff = run.channels[:onset, :6] - first.channels[:onset, :6]
        assert 0.0 < np.abs(diff).max() < 6 * np.sqrt(2) * first.params["noise_q_rad"]


@pytest.mark.parametrize("preset", ["paper", "randomised", *(f"paper_plus_{f}" for f in tx.FACTORS)])
def test_each_preset_draws_exactly_its_factors_per_run(preset):
    """``paper`` draws nothing per run, ``paper_plus_<f>`` only factor f, ``randomised`` all five."""
    gen, paper = tx.Generator(tx.PRESETS[preset]), tx.Generator(tx.PAPER)
    drawn = [gen.draw_run(run_rng(3, i), gen.classes[0]) for i in range(6)]
    params = [d[0] for d in drawn]
    varying = {k for k in params[0] if any(p[k] != params[0][k] for p in params)}
    factors = (set(tx.FACTORS) if preset == "randomised" else {preset.removeprefix("paper_plus_")} & set(tx.FACTORS))
    assert varying == set().union(*(FACTOR_PARAMS[f] for f in factors))
    fixed = paper.draw_run(run_rng(3, 0), paper.classes[0])[0]
    assert all(params[0][k] == fixed[k] for k in set(fixed) - varying)  # the rest at the paper's values
    same_path = not factors & {"paths", "speed"}
    assert all(np.array_equal(d[1], drawn[0][1]) for d in drawn) == same_path


def test_the_paper_values_lie_inside_the_randomised_ranges():
    """Where the paper gives no number we fix one inside the randomised range; all five factors on = randomised."""
    for section, names in tx.FACTORS.values():
        fixed, drawn = getattr(tx.PAPER, section), getattr(tx.RANDOMISED, section)
        for name in names:
            value, allowed = getattr(fixed, name), getattr(drawn, name)
            if isinstance(value, tuple):
                assert value[0] == value[1] and allowed[0] <= value[0] <= allowed[1], name
    assert tx.PAPER.trajectory.tool_yaw_deg == 0.0 < tx.RANDOMISED.trajectory.tool_yaw_deg
    assert tx.PAPER.trajectory.fixed_speed_profile and not tx.RANDOMISED.trajectory.fixed_speed_profile
    every = functools.reduce(switch_on, tx.FACTORS, tx.PAPER)
    assert dataclasses.replace(every, dataset_name=tx.RANDOMISED.dataset_name) == tx.RANDOMISED


# ---------------------------------------------------------------------------------------------- beyond the paper
def _run_pair(preset, name, seed=5, **changes):
    config = dataclasses.replace(tx.PRESETS[preset], randomisation=CLEAN.randomisation, **changes)
    gen = tx.Generator(config)
    info = next(c for c in gen.classes if c.name == name)
    run = gen.run(info.class_id, run_rng(seed, info.class_id))
    return gen, run, gen.nominal_twin(info.class_id, run_rng(seed, info.class_id))


def test_a_stiffened_joint_dissipates_more():
    """The drive's work on J2 after the onset grows by what the extra friction dissipates (same path, same energy)."""
    gen, run, twin = _run_pair("tiny_partial", "J2 friction x8")
    onset, dt = run.fault["onset_index"], gen.dt
    assert run.fault["kind"] == "stiffening" and run.fault["severity"] == 8.0

    def work(r):  # J2's drive work after the onset (tau_2 * qd_2), J
        return float(np.sum(r.channels[onset:, 16] * r.channels[onset:, 22]) * dt)

    scale, qd = run.params["friction_scale"][1], twin.channels[onset:, 22]
    dissipated = float(np.sum(gen.sim.base_damping[1] * scale * qd**2 + gen.sim.base_friction[1] * scale * np.abs(qd)))
    extra = 7.0 * dissipated * dt  # factor 8: seven times the nominal friction's dissipation
    assert extra > 1.0  # J
    assert work(run) - work(twin) > 0.5 * extra
    np.testing.assert_array_equal(run.channels[:onset], twin.channels[:onset])  # nothing before the onset


def test_a_weakened_drive_saturates_at_its_reduced_torque():
    gen, run, twin = _run_pair("tiny_partial", "J3 drive 5%")
    onset = run.fault["onset_index"]
    reduced = 0.05 * gen.sim.drive_torque[2]
    tau_after = np.abs(run.channels[onset + 1:, 17])
    assert tau_after.max() <= reduced * (1 + 1e-6) and tau_after.max() >= reduced * (1 - 1e-6)
    assert np.abs(twin.channels[onset + 1:, 17]).max() > 2 * reduced  # the nominal drive would have used more
    assert np.abs(run.channels[:, 2] - run.channels[:, 11]).max() > 0.01  # so J3 falls behind its reference


def test_a_compound_run_locks_both_joints_at_their_instants():
    gen, run, twin = _run_pair("tiny_compound", "J2+J5 lock")
    first, second = run.fault["locks"]
    assert {first["joint"], second["joint"]} == {"joint_2", "joint_5"}
    assert first["onset_time"] < second["onset_time"] == run.fault["onset_time"]
    a, b = tx.JOINTS.index(first["joint"]), tx.JOINTS.index(second["joint"])
    i, k = first["onset_index"], second["onset_index"]
    q = run.channels[:, :6]
    assert np.abs(q[i + 1:, a] - first["lock_angle_rad"]).max() < 1e-3
    assert np.abs(q[k + 1:, b] - second["lock_angle_rad"]).max() < 1e-3
    assert np.ptp(q[i + 1:k, b]) > 1e-3  # the second joint still moves between the two locks
    single = next(c.class_id for c in gen.classes if c.name == f"J{a + 1} lock")
    assert (run.step_class[:i] == 0).all() and (run.step_class[i:k] == single).all()
    assert (run.step_class[k:] == run.class_id).all()
    assert run.fault["stages"] == [{"onset_index": i, "class_id": single}, {"onset_index": k, "class_id": run.class_id}]


def test_the_validator_checks_a_compound_run_against_its_stages(tmp_path):
    folder = generate(REGISTRY, "staubli_tx60", tx.PRESETS["tiny_compound"], tmp_path, root_seed=3, workers=1,
                      progress=False)
    shard = sorted(folder.glob("shard_*.h5"))[0]
    with h5py.File(shard, "r+") as f:
        group = next(g for g in f["runs"].values() if "stages" in json.loads(g.attrs["fault"]))
        first = json.loads(group.attrs["fault"])["stages"][0]["onset_index"]
        group["labels/step_class"][first] = 0  # the first lock labelled one step late
    assert any("stages" in p for p in validate_shard(shard))


@pytest.mark.parametrize("preset, n_classes", [("tiny_onset", 7), ("tiny_partial", 37), ("tiny_compound", 22)])
def test_new_presets_write_valid_labelled_datasets(tmp_path, preset, n_classes):
    config = tx.PRESETS[preset]
    folder = generate(REGISTRY, "staubli_tx60", config, tmp_path, root_seed=3, workers=1, progress=False)
    assert validate_dataset(folder) == []
    runs = list(iter_dataset(folder))
    gen = tx.Generator(config)
    assert len(gen.classes) == n_classes and {r.class_id for r in runs} == set(range(n_classes))
    low, high = config.fault.onset_s
    for run in runs:
        fault = run.fault
        if run.class_id == 0:
            assert fault == {"kind": "none"} and (run.step_class == 0).all()
            continue
        spec = gen.classes[run.class_id].fault
        assert {k: fault[k] for k in spec} == spec  # the record carries its class's fault spec
        first = fault["locks"][0]["onset_time"] if "locks" in fault else fault["onset_time"]
        assert low - 1e-9 <= first <= high + 1e-9
        assert fault["onset_index"] == round(fault["onset_time"] / gen.dt)
        assert (run.step_class[fault["onset_index"]:] == run.class_id).all()
