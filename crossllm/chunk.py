"""The scene protocol's action decoder: the whole trajectory at once, from the command and the scene.

PTAE's LSTM decoder (``crossllm/action.py``) draws a trajectory step by step, each step
reading that step's vision: the recorded vision is its clock and shows the motion. From the
first frame alone it has neither, and it learns the 12 CLANT motions slowly: given the very
action code as its context (no language at all), 300 steps of batch 16 leave it at 0 %
successful, where this decoder is at 100 % (docs/recipe.md, ``benchmarks/scene_decoder.py``).

What the trajectory depends on is a conjunction: the command names a colour, the scene shows
where that colour is. ``c ⊙ e`` makes that a product of first order (the colour at each
position is nearly linear in the visual features, so "the named colour is at position p" is
bilinear in command and scene); an MLP over ``[c, e]`` alone found it in none of the probe's
runs. The output is a chunk of ``horizon - 1`` joint vectors, as ACT's and Diffusion
Policy's action chunks, added to the first joints before the tanh (joints stay in [-1, 1]).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class ChunkDecoder(nn.Module):
    """``forward(context, first_joints, vision, steps, lengths) -> (B, steps, J)``, the
    interface of :class:`crossllm.action.ActionDecoder`; reads ``vision[:, 0]`` only."""

    def __init__(self, context_size: int, vision_dim: int, joint_dim: int, horizon: int, hidden: int = 512,
                 film: int = 256, command_size: int = 0, slots: int = 0):
        super().__init__()
        self.horizon, self.joint_dim = horizon, joint_dim
        self.command = nn.Linear(context_size, film)
        if command_size:  # the frozen LLM's state of the command, standardised (fit_command_statistics)
            self.words = nn.Linear(command_size, film)
            self.register_buffer("command_mean", torch.zeros(command_size))
            self.register_buffer("command_std", torch.ones(command_size))
        # the scene through one hidden layer: the colour at each position is nearly linear in
        # the visual features, but one layer more found the command's cube in fewer steps
        self.scene = nn.Sequential(nn.Linear(vision_dim + joint_dim, film), nn.GELU(), nn.Linear(film, film))
        if slots:  # a pointer at one of `slots` things in the scene (why: see _point)
            self.slot_keys = nn.Linear(film, slots * film)
            self.slot_query = nn.Linear(film, film)
            self.slot_values = nn.Parameter(torch.randn(slots, film))
        self.hidden = nn.Linear(3 * film, hidden)
        self.out = nn.Linear(hidden, (horizon - 1) * joint_dim)

    @torch.no_grad()
    def fit_command_statistics(self, features: Tensor) -> None:
        """Per-feature mean and spread of the command states ``features`` (N, command_size) of
        the training commands. The LLM is frozen, so they never go stale. Why: the commands'
        states share most of their value (a probe: the spread between commands is a few
        percent of it in many features), and Adam, whose steps are the same size for every
        weight, then needs hundreds of steps more to read them (docs/recipe.md)."""
        self.command_mean.copy_(features.mean(0))
        self.command_std.copy_(features.std(0).clamp(min=1e-3 * float(features.std(0).max()) + 1e-8))

    def _point(self, c: Tensor, e: Tensor) -> tuple[Tensor, Tensor]:
        """Which thing of the scene the command names, as a learned embedding of that slot.
        Without it the decoder blends the motions of two cubes in proportion to how sure it
        is of the colours; a softmax over slots saturates, and the blend goes."""
        keys = self.slot_keys(e).view(e.shape[0], -1, e.shape[-1])  # (B, S, film)
        score = torch.einsum("bf,bsf->bs", self.slot_query(c), keys) / keys.shape[-1] ** 0.5
        return torch.softmax(score, -1) @ self.slot_values.to(c.dtype), score

    def forward(self, context: Tensor, first_joints: Tensor, vision: Tensor, steps: int,
                lengths: Tensor | None = None, command: Tensor | None = None,
                return_pointer: bool = False) -> Tensor | tuple[Tensor, Tensor | None]:
        """``return_pointer``: also the pointer's logits over the scene slots (None without)."""
        if steps > self.horizon - 1:
            raise ValueError(f"the chunk decoder predicts {self.horizon - 1} steps after the first "
                             f"(action.horizon = {self.horizon}), {steps} were asked for")
        c = self.command(context)
        if hasattr(self, "words"):
            if command is None:
                raise ValueError("this chunk decoder reads the command's state: pass command=")
            c = c + self.words(((command - self.command_mean) / self.command_std).to(c.dtype))
        e = self.scene(torch.cat([vision[:, 0], first_joints], -1).to(c.dtype))
        pointer = None
        if hasattr(self, "slot_keys"):  # the scene reaches the chunk only through the pointer
            e, pointer = self._point(c, e)
        h = F.gelu(self.hidden(torch.cat([c, e, c * e], -1)))
        delta = self.out(h).view(-1, self.horizon - 1, self.joint_dim)[:, :steps]
        start = torch.atanh(first_joints.clamp(-0.999, 0.999)).to(delta.dtype)
        joints = torch.tanh(start[:, None] + delta)
        return (joints, pointer) if return_pointer else joints
