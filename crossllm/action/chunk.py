"""The scene protocol's action decoder: the whole trajectory at once, from the command and the scene.

PTAE's LSTM decoder (``crossllm/action/lstm.py``) draws a trajectory step by step, each step
reading that step's vision: the recorded vision is its clock and shows the motion. From the
first frame alone it has neither, and it learns the 12 CLANT motions slowly: given the very
action code as its context (no language at all), 300 steps of batch 16 leave it at 0 %
successful, where this decoder is at 100 % (docs/recipe.md, ``benchmarks/scene_decoder.py``).

What the trajectory depends on is a conjunction: the command names a colour, the scene shows
where that colour is. ``c ⊙ e`` makes that a product of first order (the colour at each
position is nearly linear in the visual features, so "the named colour is at position p" is
bilinear in command and scene); an MLP over ``[c, e]`` alone found it in none of the probe's
runs. The output is a chunk of ``horizon - 1`` joint vectors, as ACT's and Diffusion
Policy's action chunks, added to the first joints: before a tanh (PTAE's bound), or as they are
and clipped to the data's range [-1, 1] at inference (``output="linear"``, the SmolLM2 config's
and the quickstart's: a saturated tanh traps a joint at its bound, docs/recipe.md).

With ``colours`` and ``verbs`` (the shipped configs) the conjunction is built, not learned: a
pointer matches the command to the colour a linear reader sees at each slot, and the chunk
reads only which slot and which verb (plus the arm's start), so that a (colour, position) pair
training never asked for composes (issue 41; docs/recipe.md, "Reading the scene").
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass
class ChunkReadout:
    """What a chunk decoder read, as logits for the task's losses (None where it has no such part)."""

    pointer: Tensor | None  # (B, slots): which thing of the scene the command names
    scene: Tensor | None  # (B, slots, colours): the colour read at each slot
    verb: Tensor | None  # (B, verbs): which motion the command names
    moved: Tensor | None = None  # (B, slots): which position the observed action moved (SceneToken)


class ChunkDecoder(nn.Module):
    """``forward(context, first_joints, vision, steps, lengths) -> (B, steps, J)``, the
    interface of :class:`crossllm.action.lstm.ActionDecoder`; reads ``vision[:, 0]`` only."""

    def __init__(self, context_size: int, vision_dim: int, joint_dim: int, horizon: int, hidden: int = 512,
                 film: int = 256, command_size: int = 0, slots: int = 0, colours: int = 0, verbs: int = 0,
                 choice: str = "soft", output: str = "tanh"):
        super().__init__()
        self.horizon, self.joint_dim, self.choice, self.output = horizon, joint_dim, choice, output
        self.command = nn.Linear(context_size, film)
        if command_size:  # the frozen LLM's state of the command, standardised (fit_command_statistics)
            self.words = nn.Linear(command_size, film)
            self.register_buffer("command_mean", torch.zeros(command_size))
            self.register_buffer("command_std", torch.ones(command_size))
        # the scene through one hidden layer: the colour at each position is nearly linear in
        # the visual features, but one layer more found the command's cube in fewer steps
        if not (slots and colours):
            self.scene = nn.Sequential(nn.Linear(vision_dim + joint_dim, film), nn.GELU(), nn.Linear(film, film))
        if slots:  # a pointer at one of `slots` things in the scene (why: see _point)
            if colours:  # ... matching the command to the colour read at each slot
                self.reader = nn.Linear(vision_dim, slots * colours)
                self.pose = nn.Linear(joint_dim, film)  # the arm's start: no colour in it
                self.slot_keys = nn.Linear(colours, film)
            else:
                self.slot_keys = nn.Linear(film, slots * film)
            self.slot_query = nn.Linear(film, film)
            self.slot_values = nn.Parameter(torch.randn(slots, film))
        if verbs:  # the chunk reads the command only as which of `verbs` motions it names (why: forward)
            self.verb_head = nn.Linear(film, verbs)
            self.verb_values = nn.Parameter(torch.randn(verbs, film))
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

    def read_scene(self, vision0: Tensor) -> Tensor:
        """(B, V) first-frame vision -> (B, slots, colours) logits of the colour at each slot."""
        return self.reader(vision0).view(len(vision0), self.slot_values.shape[0], -1)

    def _point(self, c: Tensor, e: Tensor, scene: Tensor | None, chosen: Tensor | None = None,
               bias: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Which thing of the scene the command names, as a learned embedding of that slot.
        Without it the decoder blends the motions of two cubes in proportion to how sure it
        is of the colours; a softmax over slots saturates, and the blend goes.

        With a reader, a slot's key is its colour only, one map for every slot: "the named
        colour is here" then means the same at every position, and a colour the training
        data never asked for at a position is found there too. Keys read from the scene
        embedding ``e`` learn which colours the training commands named at each position
        instead (compositional split: 0.2 % action right, docs/results.md). The reader is
        trained by its own loss (train.scene_weight, the arrangement of the cubes); the
        pointer's gradient does not reach it, so it cannot learn that prior either."""
        if scene is not None:
            keys = self.slot_keys(torch.softmax(scene.detach().float(), -1).to(c.dtype))  # (B, S, film)
        else:
            keys = self.slot_keys(e).view(e.shape[0], -1, e.shape[-1])  # (B, S, film)
        score = torch.einsum("bf,bsf->bs", self.slot_query(c), keys) / keys.shape[-1] ** 0.5
        if bias is not None:
            score = score + bias.to(score.dtype)
        return self._choose(score, chosen) @ self.slot_values.to(c.dtype), score

    def _choose(self, logits: Tensor, chosen: Tensor | None) -> Tensor:
        """(B, K) weights of the K values the chunk reads: the teacher's one (``chosen``), the
        argmax at inference where ``choice`` says so, else the softmax."""
        if chosen is None and self.choice == "argmax" and not self.training:
            chosen = logits.argmax(-1)
        if chosen is None:
            return torch.softmax(logits, -1)
        return F.one_hot(chosen.to(logits.device), logits.shape[-1]).to(logits.dtype)

    def forward(self, context: Tensor, first_joints: Tensor, vision: Tensor, steps: int,
                lengths: Tensor | None = None, command: Tensor | None = None,
                return_readout: bool = False, teacher: tuple[Tensor | None, Tensor | None] | None = None,
                observed: tuple[Tensor, Tensor | None] | None = None) -> Tensor | tuple[Tensor, ChunkReadout]:
        """``return_readout``: also what the decoder read (:class:`ChunkReadout`). ``teacher``:
        (B,) slot and (B,) verb indices (each or both None) that the chunk reads in place of its
        pointer's and verb head's choices, as a decoder is fed the target tokens in training
        (``train.teacher_readout``); their logits are still returned for their losses.
        ``observed``: (B, slots) and (B, verbs) logits (or None) of an observed motion, added to
        the pointer's and the verb head's (``model.action.observed_readout``; zero where there
        is no motion to observe)."""
        if steps > self.horizon - 1:
            raise ValueError(f"the chunk decoder predicts {self.horizon - 1} steps after the first "
                             f"(action.horizon = {self.horizon}), {steps} were asked for")
        c = self.command(context)
        if hasattr(self, "words"):
            if command is None:
                raise ValueError("this chunk decoder reads the command's state: pass command=")
            c = c + self.words(((command - self.command_mean) / self.command_std).to(c.dtype))
        pointer = scene = e = None
        if hasattr(self, "reader"):
            scene = self.read_scene(vision[:, 0].to(c.dtype))
        else:
            e = self.scene(torch.cat([vision[:, 0], first_joints], -1).to(c.dtype))
        if hasattr(self, "slot_keys"):  # the scene reaches the chunk only through the pointer
            e, pointer = self._point(c, e, scene, None if teacher is None else teacher[0],
                                     None if observed is None else observed[0])
            if scene is not None:
                e = e + self.pose(first_joints.to(c.dtype))
        verb = None
        if hasattr(self, "verb_head"):
            # the motion, not the words: the command also names the colour, and a chunk that
            # reads it learns each colour's positions in training (compositional split: 4.2 %
            # successful with the pointer right for 100 %, 91.7 % through this bottleneck;
            # benchmarks/scene_decoder.py). The pointer has taken what the colour says.
            verb = self.verb_head(c)
            if observed is not None and observed[1] is not None:
                verb = verb + observed[1].to(verb.dtype)
            c = self._choose(verb.detach(), None if teacher is None else teacher[1]) @ self.verb_values.to(c.dtype)
        h = F.gelu(self.hidden(torch.cat([c, e, c * e], -1)))
        delta = self.out(h).view(-1, self.horizon - 1, self.joint_dim)[:, :steps]
        if self.output == "linear":  # no bound to saturate in training; the data's range at inference
            joints = first_joints[:, None].to(delta.dtype) + delta
            if not self.training:
                joints = joints.clamp(-1.0, 1.0)
        else:
            start = torch.atanh(first_joints.clamp(-0.999, 0.999)).to(delta.dtype)
            joints = torch.tanh(start[:, None] + delta)
        return (joints, ChunkReadout(pointer, scene, verb)) if return_readout else joints
