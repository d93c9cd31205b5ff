"""What the chunk decoder reads of the command's frozen states: one vector per prompt.

"last" (the prompt's last token) and "mean" (the average over its tokens) need no weights.
Both fail on rephrased commands in their own way: "push the red cube" ends in "cube", and the
mean of "Would you please push red" is mostly "Would you please" (docs/recipe.md, "Reading
the scene", 4). "attention" learns which tokens to read: a score per token, softmaxed over
the prompt. Trained with rephrased commands (``task.phrasing_share``), it learns to read the
colour and verb words and to pass over the rest.

``model.action.command_layer`` pools another block's frozen states than the split's
(:class:`CommandStates`).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import torch
from torch import Tensor, nn


class AttentionPool(nn.Module):
    """``forward(states (B, T, H), mask (B, T)) -> (B, H)``: a softmax-weighted average of the
    standardised token states. The score starts at zero, so the pool starts as the mean."""

    def __init__(self, size: int):
        super().__init__()
        self.score = nn.Linear(size, 1)
        nn.init.zeros_(self.score.weight)
        nn.init.zeros_(self.score.bias)
        # per-feature statistics of the training commands' tokens (fit): the tokens share most
        # of their value, and a score on raw states would first have to learn to subtract it
        self.register_buffer("token_mean", torch.zeros(size))
        self.register_buffer("token_std", torch.ones(size))

    @torch.no_grad()
    def fit(self, states: Tensor, mask: Tensor) -> None:
        tokens = states[mask.bool()].float()
        self.token_mean.copy_(tokens.mean(0))
        std = tokens.std(0)
        self.token_std.copy_(std.clamp(min=1e-3 * float(std.max()) + 1e-8))

    def _weights(self, z: Tensor, mask: Tensor) -> Tensor:
        score = self.score(z).squeeze(-1).masked_fill(~mask.bool(), float("-inf"))
        return torch.softmax(score, -1)

    def weights(self, states: Tensor, mask: Tensor) -> Tensor:
        """(B, T) how much of each prompt token the pool reads."""
        return self._weights((states.float() - self.token_mean) / self.token_std, mask)

    def forward(self, states: Tensor, mask: Tensor) -> Tensor:
        z = (states.float() - self.token_mean) / self.token_std  # standardised once, for score and sum
        return torch.einsum("bt,bth->bh", self._weights(z, mask), z)


def pool_command(states: Tensor, mask: Tensor, how: str, attention: AttentionPool | None = None) -> Tensor:
    """(B, T, H) token states and (B, T) prompt mask -> (B, H), by ``how`` (schema.COMMAND_POOLS)."""
    if how == "attention":
        return attention(states, mask)
    if how == "mean":
        w = mask.unsqueeze(-1).to(states.dtype)
        return (states * w).sum(1) / w.sum(1).clamp(min=1.0)
    steps = torch.arange(mask.shape[1], device=mask.device)
    last = (mask.long() * (steps + 1)).argmax(1)  # left or right padding
    return states[torch.arange(states.shape[0], device=states.device), last]


class CommandStates:
    """``states(input_ids, prompt_mask) -> (B, H)``: each row's prompt, pooled by ``pool`` from
    the frozen states that ``run(ids, mask)`` computes (another block than the split's). The LLM
    is frozen and a prompt's states depend on its tokens only, so each distinct prompt runs once
    and is kept: training meets the same few thousand commands for thousands of steps, and
    repeats then cost nothing. At most ``limit`` prompts are kept, the least recently used go."""

    def __init__(self, run: Callable[[Tensor, Tensor], Tensor], pool: str, limit: int = 1 << 15):
        self.run, self.pool, self.limit = run, pool, limit
        self._kept: OrderedDict[bytes, Tensor] = OrderedDict()

    @torch.no_grad()
    def __call__(self, input_ids: Tensor, prompt_mask: Tensor) -> Tensor:
        prompts = [ids[m.bool()] for ids, m in zip(input_ids, prompt_mask)]  # left or right padding
        keys = [p.cpu().numpy().tobytes() for p in prompts]
        new = list({k: i for i, k in enumerate(keys) if k not in self._kept}.values())
        if new:
            rows = [prompts[i] for i in new]
            n = max(len(r) for r in rows)
            ids = input_ids.new_zeros(len(rows), n)
            mask = prompt_mask.new_zeros(len(rows), n)
            for j, r in enumerate(rows):  # right-padded: positions and causal states as in the batch
                ids[j, :len(r)] = r
                mask[j, :len(r)] = 1
            pooled = pool_command(self.run(ids, mask), mask, self.pool).float()
            for j, i in enumerate(new):
                self._kept[keys[i]] = pooled[j]
        out = torch.stack([self._kept[k].to(input_ids.device) for k in keys])  # kept before a .to(device)?
        for k in keys:
            self._kept.move_to_end(k)
        while len(self._kept) > self.limit:
            self._kept.popitem(last=False)
        return out
