"""The frozen LLM's token states of a command, where the policy head reads them.

The policy head reads the command after a low block of the frozen LLM, not at the split: a
low block has mixed the words less, so a synonym training never showed ("nudge") still sits
near the word it means, and the colour word is still its own token (docs/recipe.md).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import torch
from torch import Tensor


class CommandStates:
    """``states(input_ids, prompt_mask) -> (B, L, H), (B, L)``: each row's prompt tokens' states
    from ``run(ids, mask)``, right-aligned to the start. The LLM is frozen and a prompt's states
    depend on its tokens only, so each distinct prompt runs once and is kept: training meets the
    same few thousand commands for thousands of steps. At most ``limit`` prompts are kept, the
    least recently used go."""

    def __init__(self, run: Callable[[Tensor, Tensor], Tensor], limit: int = 1 << 13):
        self.run, self.limit = run, limit
        self._kept: OrderedDict[bytes, Tensor] = OrderedDict()

    @torch.no_grad()
    def __call__(self, input_ids: Tensor, prompt_mask: Tensor) -> tuple[Tensor, Tensor]:
        prompts = [ids[m.bool()] for ids, m in zip(input_ids, prompt_mask)]  # left or right padding
        keys = [p.cpu().numpy().tobytes() for p in prompts]
        new = list({k: i for i, k in enumerate(keys) if k not in self._kept}.values())
        if new:
            ids, mask = _right_padded([prompts[i] for i in new], input_ids)
            states = self.run(ids, mask).float()
            for j, i in enumerate(new):
                self._kept[keys[i]] = states[j, :len(prompts[i])].cpu()
        rows = [self._kept[k] for k in keys]
        for k in keys:
            self._kept.move_to_end(k)
        while len(self._kept) > self.limit:
            self._kept.popitem(last=False)
        n = max(len(r) for r in rows)
        out = torch.zeros(len(rows), n, rows[0].shape[-1])
        mask = torch.zeros(len(rows), n, dtype=torch.bool)
        for i, r in enumerate(rows):
            out[i, :len(r)], mask[i, :len(r)] = r, True
        return out.to(input_ids.device), mask.to(input_ids.device)


def _right_padded(rows: list[Tensor], like: Tensor) -> tuple[Tensor, Tensor]:
    """Right-padded ids and mask: positions and causal states as each prompt alone has them."""
    n = max(len(r) for r in rows)
    ids = like.new_zeros(len(rows), n)
    mask = like.new_zeros(len(rows), n)
    for j, r in enumerate(rows):
        ids[j, :len(r)] = r
        mask[j, :len(r)] = 1
    return ids, mask
