"""The MuJoCo physics judge (crossllm/sim): scene built from the URDF, the recorded trajectories
do what their codes say, and the judge tells a wrong or weak motion from a right one.

Skips without MuJoCo (an optional dependency) and, for the CLANT tests, without the data set."""
from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from crossllm.evaluation.kinematics import REST_POSE_DEG, default_urdf_path, palm_positions  # noqa: E402
from crossllm.sim import (JudgeConstants, PhysicsSim, SceneConstants, action_direction,  # noqa: E402
                          judge_physics, setpoints)
from crossllm.sim.scene import ACTUATED_JOINTS, build_mjcf  # noqa: E402

needs_urdf = pytest.mark.skipif(not default_urdf_path().is_file(), reason="NICO URDF not found")


@pytest.fixture(scope="module")
def sim():
    if not default_urdf_path().is_file():
        pytest.skip("NICO URDF not found")
    return PhysicsSim()


@pytest.fixture(scope="module")
def refs(clant_path):
    from crossllm.evaluation.judge import references_from_clant

    return references_from_clant(clant_path)


@pytest.fixture(scope="module")
def test_split(clant_path):
    from crossllm.data import load_clant

    return load_clant(clant_path).test


def test_action_directions():
    assert tuple(action_direction("PUSH-L")) == (1, 0)
    assert tuple(action_direction("PULL-R")) == (-1, 0)
    assert tuple(action_direction("SLIDE-M-L")) == (0, 1)
    assert tuple(action_direction("SLIDE-L-R")) == (0, -1)
    with pytest.raises(ValueError):
        action_direction("JUMP-L")


@needs_urdf
def test_scene_joints_follow_the_urdf(sim):
    """Hinges, axes and limits come from the URDF; the palm sits where kinematics.py puts it."""
    import xml.etree.ElementTree as ET

    m = sim.model
    joints = {j.get("name"): j for j in ET.parse(default_urdf_path()).getroot().iter("joint")}
    for name in ACTUATED_JOINTS:
        jid = m.joint(name).id
        limit = joints[name].find("limit")
        assert m.jnt_range[jid] == pytest.approx([float(limit.get("lower")), float(limit.get("upper"))])
        axis = np.array([float(v) for v in joints[name].find("axis").get("xyz").split()])
        assert m.jnt_axis[jid] == pytest.approx(axis / np.linalg.norm(axis))
    d = mujoco.MjData(m)
    pose = np.array([10, 30, -5, -60, 20, -15, -10, 5, 70, -30], dtype=float)
    d.qpos[sim.index.arm_qpos] = np.deg2rad(pose)
    mujoco.mj_kinematics(m, d)
    fk = palm_positions(pose[None])[0]
    assert d.xpos[m.body("right_palm:11").id] == pytest.approx(fk[0], abs=1e-6)
    assert d.xpos[m.body("left_palm:11").id] == pytest.approx(fk[1], abs=1e-6)


@needs_urdf
def test_setpoints_interpolate_frames_and_hold_the_last(sim):
    traj = np.zeros((3, 10))
    traj[1, 3], traj[2, 3] = -10.0, -20.0
    ctrl = setpoints(traj, sim.model)
    per_frame = round(0.1 / sim.model.opt.timestep)
    assert np.rad2deg(ctrl[per_frame - 1, 3]) == pytest.approx(-10.0)
    assert np.rad2deg(ctrl[per_frame // 2 - 1, 3]) == pytest.approx(-5.0)
    assert np.rad2deg(ctrl[-1, 3]) == pytest.approx(-20.0)
    assert len(ctrl) == round((2 * 0.1 + 1.0) / sim.model.opt.timestep)


@needs_urdf
def test_the_arm_at_rest_moves_no_cube(sim):
    replay = sim.replay(np.tile(np.array(REST_POSE_DEG, dtype=float), (60, 1)))
    assert not replay.touched.any()
    assert np.abs(replay.displacement).max() < 1e-3


@needs_urdf
def test_mjcf_is_built_from_the_urdf_file():
    xml = build_mjcf(SceneConstants.load())
    assert 'name="r_elbow_y"' in xml and 'name="fingertip:11"' in xml


def _calibrated_passing() -> set[str]:
    import json

    from crossllm.sim.scene import CALIBRATION_FILE

    data = json.loads(CALIBRATION_FILE.read_text())
    return {code for code, ok in data["recorded_successful"].items() if ok}


def test_the_recorded_actions_do_what_the_calibration_says(sim, refs):
    """All 12 recordings replayed in the calibrated scene: the successful ones are those
    calibration.json lists (and they are perfect: they set the reference), at least 10 of 12."""
    report = judge_physics(list(refs.values()), list(refs), sim=sim)
    table = report.per_action()
    assert set(table) == set(refs) and len(table) == 12
    passing = {v.action for v in report.verdicts if v.successful}
    assert passing == _calibrated_passing(), report.format_table()
    assert len(passing) >= 10, report.format_table()
    assert all(v.perfect for v in report.verdicts if v.successful)
    assert {c for c, row in table.items() if row["reference_ok"]} == passing


@pytest.mark.xfail(reason="the aim: 2 of 12 recordings (PULL-L, PULL-R) still fail in the primitive-hand scene "
                          "(see calibration.json's recorded_successful); strict: it must be noticed when it passes", strict=True)
def test_every_recorded_action_is_successful(sim, refs):
    report = judge_physics(list(refs.values()), list(refs), sim=sim)
    assert report.successful_rate == 1.0, report.format_table()


def test_the_test_split_is_judged_like_its_recordings(sim, test_split):
    """Every test sample's recording against its own command (360 replays): successful exactly
    for the actions whose recording is, and perfect whenever successful."""
    report = judge_physics([s.joints for s in test_split], test_split, sim=sim)
    passing = _calibrated_passing()
    assert [v.successful for v in report.verdicts] == [s.action in passing for s in test_split]
    assert all(v.perfect for v in report.verdicts if v.successful)
    assert report.verdicts[0].colours == dict(zip("LMR", test_split[0].arrangement))
    assert len(report.per_action()) == 12


def test_a_trajectory_for_another_cube_fails(sim, refs):
    """PUSH-L's motion judged as "push the middle cube": the middle cube does not move and the
    left one is touched."""
    report = judge_physics([refs["PUSH-L"], refs["PUSH-M"]], ["PUSH-M", "PUSH-L"], sim=sim)
    assert not any(v.successful for v in report.verdicts)
    assert report.verdicts[0].touched["L"] and report.verdicts[0].move < 0.005


def test_the_cube_moved_elsewhere_makes_the_recording_fail(sim, refs):
    """The recorded PUSH-M with the middle cube placed 8 cm further right than calibrated."""
    from crossllm.sim.judge import verdict_of

    constants = JudgeConstants.load()
    x, y = sim.constants.cube_xy["M"]
    replay = sim.replay(refs["PUSH-M"], cube_xy={"M": (x, y - 0.08)})
    assert not verdict_of(replay, "PUSH-M", constants).successful


@pytest.mark.parametrize("code", ["PULL-M", "PUSH-M", "PUSH-R", "SLIDE-L-L", "SLIDE-L-R",
                                  "SLIDE-M-L", "SLIDE-M-R", "SLIDE-R-L", "SLIDE-R-R"])
def test_half_the_motion_is_not_perfect(sim, refs, code):
    """The recording scaled to half its motion about the rest pose it starts from. (Every action
    whose recording passes except PUSH-L: halving its joint angles about the rest pose gives a
    different, more central stroke that pushes the cube 6.4 cm, further than the recording's
    5.0 cm, which hits it off-centre.)"""
    traj = refs[code]
    half = traj[0] + 0.5 * (traj - traj[0])
    verdict = judge_physics([half], [code], sim=sim).verdicts[0]
    assert not verdict.perfect
    assert verdict.move < verdict.reference_move
