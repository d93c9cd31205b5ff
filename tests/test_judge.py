"""NICO forward kinematics and the kinematic action judge, on the real CLANT data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from crossllm.evaluation.judge import (
    ACTION_CODES,
    KinematicJudge,
    SampleContext,
    expected_action,
    hold_last,
    references_from_clant,
)
from crossllm.evaluation.judge_report import judge_noise_study, neighbour_check
from crossllm.evaluation.kinematics import (
    EMBEDDED_CHAINS,
    REST_POSE_DEG,
    default_urdf_path,
    palm_positions,
    parse_urdf_chains,
)


def _clant_root() -> Path:
    env = os.environ.get("CROSSLLM_DATA")
    if env:
        base = Path(env)
        return base if (base / "actionstcnoexc.txt").is_file() else base / "CLANT"
    return Path(__file__).resolve().parents[1].parent / "shared" / "CLANT"


CLANT = _clant_root()
needs_clant = pytest.mark.skipif(not (CLANT / "actionstcnoexc.txt").is_file(),
                                 reason=f"CLANT data set not found at {CLANT}")


@pytest.fixture(scope="module")
def references() -> dict[str, np.ndarray]:
    if not (CLANT / "actionstcnoexc.txt").is_file():
        pytest.skip(f"CLANT data set not found at {CLANT}")
    return references_from_clant(CLANT)


@pytest.fixture(scope="module")
def judge(references: dict[str, np.ndarray]) -> KinematicJudge:
    return KinematicJudge(references)


# --- forward kinematics -------------------------------------------------------------------

def test_rest_pose_is_mirrored_and_in_front() -> None:
    right, left = palm_positions(np.array([REST_POSE_DEG], dtype=float))[0]
    assert right[1] < 0 < left[1]                      # right hand on the robot's right (-y)
    assert right[1] == pytest.approx(-left[1], abs=0.005)
    assert right[[0, 2]] == pytest.approx(left[[0, 2]], abs=0.005)
    assert right[0] > 0.1                              # hands in front of the torso
    assert right[2] < EMBEDDED_CHAINS["right"][0].xyz[2]  # and below the shoulders


def test_embedded_chains_equal_parsed_urdf() -> None:
    path = default_urdf_path()
    if not path.is_file():
        pytest.skip(f"NICO URDF not found at {path}")
    assert parse_urdf_chains(path) == EMBEDDED_CHAINS


def test_fk_is_vectorised_and_checks_shapes() -> None:
    rng = np.random.default_rng(0)
    joints = rng.uniform(-60, 60, size=(7, 10))
    batch = palm_positions(joints, EMBEDDED_CHAINS)
    assert batch.shape == (7, 2, 3)
    for t in range(7):
        assert palm_positions(joints[t:t + 1], EMBEDDED_CHAINS)[0] == pytest.approx(batch[t])
    with pytest.raises(ValueError, match=r"\(T, 10\)"):
        palm_positions(np.zeros((5, 9)))
    with pytest.raises(ValueError, match="not found"):
        parse_urdf_chains("/nonexistent/nico.urdf")


# --- commanded action from language --------------------------------------------------------

def test_expected_action_examples() -> None:
    scene = ("blue", "red", "green")
    assert expected_action("push", "red", scene) == "PUSH-M"
    assert expected_action("move-up", "scarlet", scene) == "PUSH-M"
    assert expected_action("pull", "blue", "blue+red+green") == "PULL-L"
    assert expected_action("slide-to-right", "green", scene) == "SLIDE-R-R"
    assert expected_action("move-sideways-to-left", "azure", scene) == "SLIDE-L-L"
    with pytest.raises(ValueError, match="unknown verb"):
        expected_action("throw", "red", scene)
    with pytest.raises(ValueError, match="exactly once"):
        expected_action("push", "violet", scene)
    with pytest.raises(ValueError, match="3 colours"):
        expected_action("push", "red", ("red", "blue"))


@needs_clant
def test_expected_action_on_every_clant_sample() -> None:
    actions = [line.split()[0] for line in (CLANT / "actionstcnoexc.txt").read_text().splitlines()]
    scenes = (CLANT / "arrangementstcnoexc.txt").read_text().splitlines()
    # descriptionstcnoexc.txt holds 4 blocks of one line per sample: the description, the verb
    # synonym, the colour synonym, both synonyms.
    lines = (CLANT / "descriptionstcnoexc.txt").read_text().splitlines()
    n = len(actions)
    assert len(lines) == 4 * n and len(scenes) == n
    for i in range(n):
        for block in range(4):
            context = SampleContext.from_description(lines[block * n + i], scenes[i])
            assert context.commanded_action == actions[i], (i, lines[block * n + i])


# --- the judge -----------------------------------------------------------------------------

def test_references_cover_all_codes(references: dict[str, np.ndarray]) -> None:
    assert sorted(references) == sorted(ACTION_CODES)


def test_every_reference_is_successful_and_perfect(judge: KinematicJudge) -> None:
    for code, traj in judge.references.items():
        verdict = judge.judge(traj, SampleContext(code))
        assert verdict.predicted_action == code
        assert verdict.action_ok and verdict.successful and verdict.perfect, (code, verdict)
        assert verdict.max_dev_m == pytest.approx(0.0, abs=1e-9)
        assert verdict.reach == 1.0


def test_another_actions_trajectory_is_wrong(judge: KinematicJudge) -> None:
    for code in judge.references:
        for other, traj in judge.references.items():
            if other == code:
                continue
            verdict = judge.judge(traj, SampleContext(code))
            assert verdict.predicted_action == other
            assert not verdict.action_ok and not verdict.successful and not verdict.perfect


def test_neighbouring_cube_is_rejected(judge: KinematicJudge,
                                       references: dict[str, np.ndarray]) -> None:
    verdict = judge.judge(references["PUSH-M"], SampleContext("PUSH-L"))
    assert verdict.predicted_action == "PUSH-M" and not verdict.successful
    rows = neighbour_check(references)
    assert len(rows) == 16  # 6 actions x 2 edge positions x 1 + 6 actions x 1 middle x 2
    # Even the palm check on its own (ignoring which reference is nearest) rejects them all.
    assert not any(r.successful or r.path_alone_passes for r in rows)


def test_length_mismatch_is_handled(judge: KinematicJudge,
                                    references: dict[str, np.ndarray]) -> None:
    ref = references["PUSH-R"]
    longer = hold_last(ref, len(ref) + 25)  # robot holds the final pose a while longer
    assert judge.judge(longer, SampleContext("PUSH-R")).perfect
    # Stopping halfway along the stroke stays on the path but does not reach far enough.
    half = ref[: len(ref) // 2]
    verdict = judge.judge(half, SampleContext("PUSH-R"))
    assert verdict.max_dev_m < 0.025 and verdict.reach < 0.8 and not verdict.successful
    rest = np.tile(np.asarray(REST_POSE_DEG, dtype=float), (len(ref), 1))
    assert not judge.judge(rest, SampleContext("PUSH-R")).successful


def test_bad_inputs_raise(judge: KinematicJudge) -> None:
    with pytest.raises(ValueError, match="unknown action code"):
        SampleContext("PUSH-X")
    with pytest.raises(ValueError, match=r"\(T>0, 10\)"):
        judge.judge(np.zeros((5, 8)), SampleContext("PUSH-L"))
    with pytest.raises(ValueError, match="NaN"):
        judge.judge(np.full((5, 10), np.nan), SampleContext("PUSH-L"))
    with pytest.raises(ValueError, match="not a CLANT directory"):
        references_from_clant("/nonexistent")
    with pytest.raises(ValueError, match="description must be"):
        SampleContext.from_description("push", "red+green+blue")


def test_noise_study_is_monotone(references: dict[str, np.ndarray]) -> None:
    small, large = judge_noise_study(references, levels=(0.0025, 0.1), n=2, seed=0)
    assert small.n == large.n == 2 * len(references)
    assert small.success >= 0.9 and large.success == 0.0
    assert small.mean_nrmse == pytest.approx(0.25, rel=1e-6)
