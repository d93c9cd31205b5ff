"""The states at the split of each row of a greedy generation, kept as the decoding runs.

The frozen reference of evaluation decodes each translate prompt with the plain LLM; the split
model then checks that output as its draft, a pass over the same tokens whose lower stack
(blocks below the split: no CMT there) is what the decoding already computed. The greedy loop
(``greedy._SlotDecoder``) tells this recorder which rows and columns each of its passes ran,
and a hook at the split block (``DecoderOnlyAdapter.generate(split_states=...)``) hands it each
pass's states. A row's states then cover its prompt and every new token but the last one
(which no pass ran: decoding stopped there).
"""
from __future__ import annotations

import torch
from torch import Tensor


class SplitStates:
    """Per row of one ``greedy_generate`` call: the states leaving block ``split - 1``."""

    def __init__(self, rows: int):
        self._parts: list[list[Tensor]] = [[] for _ in range(rows)]
        self._last: Tensor | None = None  # the latest pass's (B, L, H) states
        self._prefix: Tensor | None = None  # the shared prefix's (p, H)

    def see(self, hidden: Tensor) -> Tensor:
        """The hook's function: keep the pass's states, pass them on unchanged."""
        self._last = hidden.detach()
        return hidden

    def shared_prefix(self) -> None:
        """The pass just run was the prompts' shared prefix (one row)."""
        self._prefix = self._last[0]

    def prefill(self, rows: Tensor, mask: Tensor, done: int) -> None:
        """The pass ran the left-padded prompts of ``rows`` (``mask``) from column ``done``;
        the columns before it hold the shared prefix (``_SlotDecoder.start_from_prefix``)."""
        width = mask.shape[1]
        for i, (r, n) in enumerate(zip(rows.tolist(), mask.long().sum(1).tolist())):
            pads = width - n
            own = self._last[i, max(0, pads - done):]
            head = self._prefix[:max(0, done - pads)] if done else own[:0]
            self._parts[r] = [head, own]

    def step(self, rows: Tensor, live: Tensor) -> None:
        """The pass ran one token in each slot; ``rows[live]`` were real rows, not waiting slots."""
        hidden = self._last[live, -1]
        for r, h in zip(rows[live].tolist(), hidden):
            self._parts[r].append(h[None])

    def states(self, row: int) -> Tensor:
        """(n, H): row ``row``'s prompt, then its new tokens but the last."""
        return torch.cat(self._parts[row]) if self._parts[row] else torch.empty(0)
