"""A synthetic scene data set of any shape: a robot data set that is not CLANT.

``make_shaped_synthetic(joints=7, objects=4, colours=5, horizon=50)``: each scene holds
``objects`` things of distinct colours in a row; each action is a verb done to one of them,
commanded as "<verb> <colour>". Every (verb, object position) pair has its own smooth joint
trajectory, drawn from the seed; the vision is a fixed random linear map of the scene (which
colour is where) and the arm state, so a model must read both. The sample format is CLANT's
(``ActionSample``), with action codes ``<VERB>-<position index>``; a model trained on it needs
``model.action`` sized to match (``shaped_action_overrides``). Nothing in crossllm knows
these sizes beyond that.
"""
from __future__ import annotations

import numpy as np

from .synthetic import SENTENCE_PAIRS
from .types import ActionDataset, ActionSample

PALETTE = ("red", "green", "blue", "yellow", "violet", "orange", "white", "black")
VERBS = ("push", "pull", "lift", "turn", "tap", "sweep")


def make_shaped_synthetic(joints: int = 7, objects: int = 4, colours: int = 5, verbs: int = 3,
                          horizon: int = 50, vision_dim: int = 24, scenes: int = 40,
                          seed: int = 0) -> ActionDataset:
    """``scenes`` random scenes x (``verbs`` x ``objects``) actions; a quarter of each action's
    scenes are test samples. Trajectories last between 60 % of ``horizon`` and ``horizon``."""
    if not 2 <= colours <= len(PALETTE) or not 1 <= verbs <= len(VERBS) or not 1 <= objects <= colours:
        raise ValueError(f"need 2 <= colours <= {len(PALETTE)}, 1 <= verbs <= {len(VERBS)}, "
                         f"1 <= objects <= colours; got colours={colours}, verbs={verbs}, objects={objects}")
    if joints < 1 or horizon < 4 or vision_dim < 1 or scenes < 4:
        raise ValueError("need joints >= 1, horizon >= 4, vision_dim >= 1 and scenes >= 4")
    rng = np.random.default_rng([seed, 7])
    palette = PALETTE[:colours]
    words = VERBS[:verbs]
    trajectories = {(v, k): _trajectory(rng, joints, int(rng.integers(int(0.6 * horizon), horizon + 1)))
                    for v in range(verbs) for k in range(objects)}
    trajectories[(0, 0)] = _trajectory(rng, joints, horizon)  # one action spans the horizon
    scene_map = rng.normal(0.0, 1.0 / np.sqrt(objects), (objects * colours, vision_dim))
    arm_map = rng.normal(0.0, 1.0 / np.sqrt(joints), (joints, vision_dim))
    arrangements = [tuple(rng.permutation(colours)[:objects]) for _ in range(scenes)]
    train, test = [], []
    for a, (v, k) in enumerate(trajectories):
        test_scenes = set(rng.choice(scenes, scenes // 4, replace=False).tolist())
        for s, arrangement in enumerate(arrangements):
            traj = trajectories[(v, k)]
            scene = np.zeros(objects * colours)
            scene[[p * colours + c for p, c in enumerate(arrangement)]] = 1.0
            vision = scene @ scene_map + (traj / 60.0) @ arm_map + rng.normal(0, 0.03, (len(traj), vision_dim))
            index = a * scenes + s
            sentence, translation = SENTENCE_PAIRS[index % len(SENTENCE_PAIRS)]
            sample = ActionSample(index=index, split="test" if s in test_scenes else "train",
                                  joints=traj.copy(), vision=vision.astype(np.float32),
                                  descriptions=[f"{words[v]} {palette[arrangement[k]]}"],
                                  sentence=sentence, translation=translation, action=f"{words[v].upper()}-{k}",
                                  arrangement=tuple(palette[c] for c in arrangement))
            (test if sample.split == "test" else train).append(sample)
    meta = {"split_scheme": "published", "seed": seed, "shape": {
        "joints": joints, "objects": objects, "colours": colours, "verbs": verbs, "horizon": horizon,
        "vision_dim": vision_dim}}
    return ActionDataset(train=train, test=test, name="shaped-synthetic", root=None, meta=meta)


def shaped_action_overrides(dataset: ActionDataset) -> list[str]:
    """The ``--set`` overrides that size ``model.action`` for ``dataset`` (rest pose: zeros)."""
    shape = dataset.meta["shape"]
    rest = ", ".join("0.0" for _ in range(shape["joints"]))
    return [f"model.action.joint_dim={shape['joints']}", f"model.action.vision_dim={shape['vision_dim']}",
            f"model.action.rest_pose=[{rest}]", f"model.action.max_steps={shape['horizon']}",
            f"model.action.rest_steps={min(50, shape['horizon'])}"]


def _trajectory(rng: np.random.Generator, joints: int, length: int) -> np.ndarray:
    """(length, joints) degrees: from rest (0) through two random key poses, minimum-jerk, held."""
    keys = [np.zeros(joints), rng.uniform(-60, 60, joints), rng.uniform(-60, 60, joints)]
    times = np.array([0.0, 0.45, 0.85, 1.0])
    poses = [*keys, keys[-1]]
    t = np.linspace(0.0, 1.0, length)
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = (t - times[seg]) / (times[seg + 1] - times[seg])
    smooth = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    out = np.stack([poses[s] + w * (poses[s + 1] - poses[s]) for s, w in zip(seg, smooth)])
    return out.astype(np.float32)
