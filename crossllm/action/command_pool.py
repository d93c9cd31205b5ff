"""What the chunk decoder reads of the command's frozen states: one vector per prompt.

"last" (the prompt's last token) and "mean" (the average over its tokens) need no weights.
Both fail on rephrased commands in their own way: "push the red cube" ends in "cube", and the
mean of "Would you please push red" is mostly "Would you please" (docs/recipe.md, "Reading
the scene", 4). "attention" learns which tokens to read: a score per token, softmaxed over
the prompt. Trained with rephrased commands (``task.phrasing_share``), it learns to read the
colour and verb words and to pass over the rest.
"""
from __future__ import annotations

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
