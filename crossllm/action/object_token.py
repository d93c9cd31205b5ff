"""The observed motion's object, as one more step of the action encoding the CMT reads.

Describe must name the colour of the cube the arm moved. An action encoder that reads the raw
vision learns that as a conjunction of where the arm went and the colour features there, for
the (colour, position) pairs of the training data only (compositional split: describe 0 %).
With the policy head's object pointer (a data set that labels each object's class), the
conjunction is computed instead: which object the joints moved toward (from their
displacement, supervised by the sample's ``target`` label) times the class distribution the
pointer's reader sees at each object. The token then means the same colour wherever the cube
stands, and the encoder reads the joints only, so the token is where the colour comes from.
"""
from __future__ import annotations

import zlib

import torch
from torch import Tensor, nn

MOVED = "moved"  # the motion's object estimate, among the auxiliary outputs (label: the target)


class ObjectToken(nn.Module):
    """``forward(features, lengths, object_logits) -> (token (B, width), moved logits (B, objects))``."""

    def __init__(self, vision_dim: int, joint_dim: int, objects: int, classes: int, width: int, hidden: int = 64):
        super().__init__()
        self.vision_dim = vision_dim
        with torch.random.fork_rng(devices=[]):  # its first weights: not from what was built before it
            torch.manual_seed(zlib.crc32(b"object_token"))
            self.moved = nn.Sequential(nn.Linear(3 * joint_dim, hidden), nn.GELU(), nn.Linear(hidden, objects))
            self.embed = nn.Linear(classes, width)

    def blind(self, features: Tensor) -> Tensor:
        """The encoder's input without its vision: the objects' classes reach the CMT through the token only."""
        return torch.cat([torch.zeros_like(features[..., :self.vision_dim]), features[..., self.vision_dim:]], -1)

    def moved_logits(self, features: Tensor, lengths: Tensor) -> Tensor:
        """Which object the observed joints went to, from their displacement: the first-to-last
        change, the largest and the mean change of each joint (one frame: no displacement)."""
        joints = features[..., self.vision_dim:]
        lengths = lengths.to(joints.device)
        steps = torch.arange(joints.shape[1], device=joints.device)
        valid = (steps[None, :] < lengths[:, None]).unsqueeze(-1).to(joints.dtype)
        change = (joints - joints[:, :1]) * valid
        last = change[torch.arange(len(joints), device=joints.device), (lengths - 1).clamp(min=0)]
        mean = change.sum(1) / valid.sum(1).clamp(min=1)
        return self.moved(torch.cat([last, change.abs().amax(1), mean], -1))

    def forward(self, features: Tensor, lengths: Tensor, object_logits: Tensor) -> tuple[Tensor, Tensor]:
        moved = self.moved_logits(features, lengths)
        # each part learns from its own label: the language loss must not teach them a prior
        classes = torch.einsum("bk,bkc->bc", torch.softmax(moved.detach().float(), -1),
                               torch.softmax(object_logits.detach().float(), -1))
        return self.embed(classes.to(self.embed.weight.dtype)), moved
