"""The scene protocol's inputs: what a robot has at the moment it is told what to do.

A command and the current observation (joints and vision at t = 0), nothing recorded after
it: no later vision, and no length (CLANT's lengths are fixed per action, so a recording's
length alone narrows 12 actions to 5). The action encoder reads the one frame; the action
decoder reads that frame's vision at every step and predicts ``horizon`` steps, the first
frame included. Training (``crossllm/tasks/signals.py``) and inference (``CrossModel.execute``)
both build their inputs here, so they cannot drift apart.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import torch

from .lstm import ActionBatch
from ..configuration.schema import ActionConfig

EXECUTE_PROMPT = "execute: {command}"
# lerobot's names for a robot's proprioceptive state and for non-image scene features
STATE_KEY, SCENE_KEY = "observation.state", "observation.environment_state"


def execute_prompt(command: str) -> str:
    """The execute prompt of a command; a command that already is one is kept."""
    command = command.strip()
    return command if command.lower().startswith("execute:") else EXECUTE_PROMPT.format(command=command)


def scene_batch(joints: Sequence[np.ndarray], vision: Sequence[np.ndarray], horizon: int,
                encoder_joints: Sequence[np.ndarray] | None = None,
                encoder_vision: Sequence[np.ndarray] | None = None,
                decoder_vision: Sequence[np.ndarray] | None = None) -> ActionBatch:
    """Normalised first frames ``joints`` (J,) and ``vision`` (V,) -> an ActionBatch whose
    decoder starts at ``joints``, reads ``decoder_vision`` (default: ``vision``) at every one of
    ``horizon`` steps, and whose encoder reads the frame alone (or ``encoder_*``: (T, F)
    sequences, the observed action of describe and repeat action)."""
    j0 = torch.as_tensor(np.stack(joints), dtype=torch.float32)
    v0 = torch.as_tensor(np.stack(vision), dtype=torch.float32)
    b = len(j0)
    if encoder_joints is None:
        features, lengths = torch.cat([v0, j0], -1)[:, None], torch.ones(b, dtype=torch.long)
    else:
        rows = [torch.as_tensor(np.concatenate([v, j], -1), dtype=torch.float32)
                for j, v in zip(encoder_joints, encoder_vision)]
        lengths = torch.tensor([len(r) for r in rows], dtype=torch.long)
        features = torch.nn.utils.rnn.pad_sequence(rows, batch_first=True)
    dv = v0 if decoder_vision is None else torch.as_tensor(np.stack(decoder_vision), dtype=torch.float32)
    return ActionBatch(features, lengths, dv[:, None].expand(-1, horizon, -1).contiguous(), j0,
                       torch.full((b,), horizon, dtype=torch.long))


def held_to(rows: Sequence[np.ndarray], horizon: int) -> np.ndarray:
    """(T_i, J) trajectories -> (B, horizon, J): each cut to the horizon or held at its last pose."""
    out = []
    for r in rows:
        r = np.asarray(r, dtype=np.float32)[:horizon]
        out.append(np.concatenate([r, np.repeat(r[-1:], horizon - len(r), axis=0)]))
    return np.stack(out)


def _frame(value: Any, width: int, what: str, i: int) -> np.ndarray:
    a = np.asarray(value, dtype=np.float32)
    if a.ndim == 2 and a.shape[0] == 1:
        a = a[0]
    if a.shape != (width,):
        raise ValueError(f"observation {i}: {what} must be one frame of shape ({width},) or (1, {width}), "
                         f"got {a.shape}; the scene protocol reads the current frame only, not a recording")
    if not np.isfinite(a).all():
        raise ValueError(f"observation {i}: {what} has non-finite values")
    return a


def split_observation(observation: Any, cfg: ActionConfig, i: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(joints_deg, vision)`` or a mapping with ``joints``/``vision`` (or lerobot's
    ``observation.state``/``observation.environment_state``) -> two checked frames."""
    if isinstance(observation, Mapping):
        keys = [(STATE_KEY, SCENE_KEY), ("joints", "vision")]
        pair = next(((observation[a], observation[b]) for a, b in keys if a in observation and b in observation),
                    None)
        if pair is None:
            raise ValueError(f"observation {i}: a mapping needs the keys 'joints' and 'vision' (or "
                             f"{STATE_KEY!r} and {SCENE_KEY!r}); got {sorted(map(str, observation))}")
    elif isinstance(observation, (tuple, list)) and len(observation) == 2:
        pair = observation
    else:
        raise ValueError(f"observation {i}: expected (joints_deg, vision) or a mapping, got {type(observation).__name__}")
    return _frame(pair[0], cfg.joint_dim, "joints", i), _frame(pair[1], cfg.vision_dim, "vision", i)


def observation_batch(observations: Sequence[Any], normalizers, cfg: ActionConfig) -> ActionBatch:
    """Raw observations (degrees, raw visual features) -> the scene protocol's ActionBatch."""
    frames = [split_observation(o, cfg, i) for i, o in enumerate(observations)]
    if not frames:
        raise ValueError("no observations given")
    joints = [normalizers.joints.transform(j[None])[0] for j, _ in frames]
    vision = [normalizers.vision.transform(v[None])[0] for _, v in frames]
    return scene_batch(joints, vision, cfg.output_horizon())
