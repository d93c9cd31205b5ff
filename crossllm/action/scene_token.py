"""The scene as the CMT reads it with ``model.action.scene_token``: one token, the colour of
the cube the observed action moved.

Describe must name the colour of the cube the arm moved. An action encoder that reads the raw
vision learns that as a conjunction of where the arm went and the colour features there,
and it learns it for the (colour, position) pairs of the training data only: on the
compositional split "red at L" became the colour training showed at L for 80 of 80 samples
(docs/results.md). Here the conjunction is computed, not learned: which position the joints
moved (``moved``, from the joint displacements, supervised by the manipulated position) times
the colour the chunk decoder's reader sees at each position. The token then means the same
colour wherever the cube stands, and the encoder reads the joints only, so it is the one
place the colour comes from.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn


class SceneToken(nn.Module):
    """``forward(features, lengths, scene_logits) -> (token (B, width), motion logits (B, slots +
    verbs))``: where the observed joints went, then (``verbs`` > 0) which of the verbs they did."""

    def __init__(self, vision_dim: int, joint_dim: int, slots: int, colours: int, width: int, hidden: int = 64,
                 verbs: int = 0):
        super().__init__()
        self.vision_dim, self.slots = vision_dim, slots
        self.moved = nn.Sequential(nn.Linear(3 * joint_dim, hidden), nn.GELU(), nn.Linear(hidden, slots + verbs))
        self.embed = nn.Linear(colours, width)

    def blind(self, features: Tensor) -> Tensor:
        """The encoder's input without its vision: the colour reaches the CMT through the token only."""
        return torch.cat([torch.zeros_like(features[..., :self.vision_dim]), features[..., self.vision_dim:]], -1)

    def moved_logits(self, features: Tensor, lengths: Tensor) -> Tensor:
        """Which scene position the observed joints went to, from their displacement: the
        first-to-last change, the largest and the mean change of each joint (a single frame:
        no displacement, and the logits are the same for every scene)."""
        joints = features[..., self.vision_dim:]
        steps = torch.arange(joints.shape[1], device=joints.device)
        valid = (steps[None, :] < lengths[:, None].to(joints.device)).unsqueeze(-1).to(joints.dtype)
        change = (joints - joints[:, :1]) * valid
        last = change[torch.arange(len(joints), device=joints.device), (lengths.to(joints.device) - 1).clamp(min=0)]
        mean = change.sum(1) / valid.sum(1).clamp(min=1)
        return self.moved(torch.cat([last, change.abs().amax(1), mean], -1))

    def forward(self, features: Tensor, lengths: Tensor, scene_logits: Tensor) -> tuple[Tensor, Tensor]:
        motion = self.moved_logits(features, lengths)
        moved = motion[:, :self.slots]
        # each trained by its own cross-entropy; the language loss must not teach them a prior
        colour = torch.einsum("bs,bsk->bk", torch.softmax(moved.detach().float(), -1),
                              torch.softmax(scene_logits.detach().float(), -1))
        return self.embed(colour.to(self.embed.weight.dtype)), motion
