"""Turning raw robot data (degrees, raw visual features) into model inputs and back."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torch.nn.utils.rnn import pad_sequence

from .lstm import ActionBatch
from ..configuration.schema import ActionConfig
from ..data.normalize import MinMaxNormalizer


@dataclass
class Normalizers:
    """Min/max scaling of joints and vision, stored with every checkpoint and reused at inference."""

    joints: MinMaxNormalizer
    vision: MinMaxNormalizer
    source: str = "identity"

    @classmethod
    def identity(cls, vision_dim: int, joint_dim: int) -> "Normalizers":
        ident = lambda n: MinMaxNormalizer([-1.0] * n, [1.0] * n)  # noqa: E731
        return cls(ident(joint_dim), ident(vision_dim))

    @classmethod
    def from_fitted(cls, fitted: dict[str, MinMaxNormalizer], source: str) -> "Normalizers":
        return cls(fitted["joints"], fitted["vision"], source)

    def to_dict(self) -> dict:
        return {"joints": self.joints.to_dict(), "vision": self.vision.to_dict(), "source": self.source}

    @classmethod
    def from_dict(cls, data: dict) -> "Normalizers":
        return cls(MinMaxNormalizer.from_dict(data["joints"]), MinMaxNormalizer.from_dict(data["vision"]),
                   data.get("source", "unknown"))


def pad_sequences(rows: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack (T_i, F) arrays into a zero-padded (B, T, F) float tensor plus lengths."""
    tensors = [torch.as_tensor(np.asarray(r, dtype=np.float32)) for r in rows]
    return pad_sequence(tensors, batch_first=True), torch.tensor([len(t) for t in tensors], dtype=torch.long)


def make_action_batch(actions: Sequence[tuple[np.ndarray, np.ndarray]], normalizers: Normalizers,
                      cfg: ActionConfig) -> ActionBatch:
    """``[(joints_deg (T, J), vision (T, V)), ...]`` -> the full-sequence action input."""
    joints, vision = [], []
    for i, (j, v) in enumerate(actions):
        j, v = np.asarray(j, dtype=np.float32), np.asarray(v, dtype=np.float32)
        if j.ndim != 2 or j.shape[1] != cfg.joint_dim:
            raise ValueError(f"action {i}: joints must be (T, {cfg.joint_dim}), got {j.shape}")
        if v.ndim != 2 or v.shape[1] != cfg.vision_dim:
            raise ValueError(f"action {i}: vision must be (T, {cfg.vision_dim}), got {v.shape}")
        if len(j) != len(v) or not 2 <= len(j) <= cfg.max_steps:
            raise ValueError(f"action {i}: joints ({len(j)}) and vision ({len(v)}) must have the same "
                             f"length, between 2 and {cfg.max_steps} steps")
        joints.append(normalizers.joints.transform(j))
        vision.append(normalizers.vision.transform(v))
    j, lengths = pad_sequences(joints)
    v, _ = pad_sequences(vision)
    return ActionBatch(torch.cat([v, j], -1), lengths, v, j[:, 0])
