"""PTAE's crossmodal transformer (CMT): language queries attend to the action encoding.

Structure follows PTAE/CrossT5: each modality is projected (linear, ReLU, dropout,
LayerNorm), sinusoidal positions are added to the language query, then N post-norm
layers of cross-attention + feed-forward. There is no self-attention between language
positions, so every position depends only on itself and the action: in a decoder-only
model the CMT keeps causality by construction.

Differences from the released code, each deliberate:
- padding is masked (the original attended to zero-padded action steps);
- each modality has its own input LayerNorm (the original shared one between them);
- with N > 1 layers every layer attends to the action (the original fed layer i's
  language-length output to layer i+1 as key/value); N = 1, the default, is identical;
- the language output is residual, ``hidden + W·h``, with W zero-initialised by default;
- the language query reads the split's states through the LLM's own next-block norm
  (``cmt.query_norm``): a decoder-only residual stream is unnormalised, and its scale
  differs by two orders of magnitude between the attention-sink position and the rest.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def sinusoidal_positions(positions: Tensor, dim: int) -> Tensor:
    """(..., ) integer positions -> (..., dim) sin/cos table, interleaved as in PTAE."""
    half = torch.arange(dim // 2, device=positions.device, dtype=torch.float32)
    freq = torch.exp(-math.log(10000.0) * 2 * half / dim)
    angles = positions.float().unsqueeze(-1) * freq
    out = torch.zeros(*positions.shape, dim, device=positions.device)
    out[..., 0::2] = torch.sin(angles)
    out[..., 1::2] = torch.cos(angles)[..., : dim // 2]
    return out


@dataclass
class ActionMemory:
    """Per-layer keys/values of the action encoding, computed once per batch or generation."""

    keys: list[Tensor]  # (B, heads, T, d_head) per layer
    values: list[Tensor]
    mask: Tensor  # (B, T) bool, True = valid step
    # the memory of the "no action" input (rest pose, no vision) of the same lengths: with it
    # the CMT writes W·(x(action) − x(no action)) (cmt.null_baseline)
    baseline: "ActionMemory | None" = None

    def expand(self, batch: int) -> "ActionMemory":
        """Repeat each sample for beams / sampled continuations (HF expands the batch in place)."""
        return self.select(None, batch)

    def select(self, index: Tensor | None, batch: int | None = None) -> "ActionMemory":
        """Rows ``index`` (a (B',) long tensor), or each row repeated to make ``batch`` rows."""
        if index is None:
            b = self.mask.shape[0]
            if batch == b:
                return self
            if batch % b:
                raise ValueError(f"cannot expand action memory of batch {b} to {batch}")
            index = torch.arange(b, device=self.mask.device).repeat_interleave(batch // b)
        pick = lambda t: t.index_select(0, index)  # noqa: E731
        return ActionMemory([pick(k) for k in self.keys], [pick(v) for v in self.values], pick(self.mask),
                            None if self.baseline is None else self.baseline.select(index))


class CrossAttentionLayer(nn.Module):
    def __init__(self, width: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.k = nn.Linear(width, width)
        self.v = nn.Linear(width, width)
        self.o = nn.Linear(width, width)
        self.attn_norm = nn.LayerNorm(width)
        self.ff = nn.Sequential(nn.Linear(width, ff), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ff, width))
        self.ff_norm = nn.LayerNorm(width)
        self.dropout = nn.Dropout(dropout)
        for lin in (self.q, self.k, self.v, self.o):  # PTAE's init
            nn.init.xavier_normal_(lin.weight)
            nn.init.zeros_(lin.bias)

    def _split(self, x: Tensor) -> Tensor:
        b, n, w = x.shape
        return x.view(b, n, self.heads, w // self.heads).transpose(1, 2)

    def memory(self, action: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """Keys and values from the valid steps ``action`` (N, width) of the (B, T) ``mask``;
        padded steps get zeros (attention never reads them)."""
        full = lambda x: x.new_zeros(*mask.shape, x.shape[-1]).index_put((mask,), x)  # noqa: E731
        return self._split(full(self.k(action))), self._split(full(self.v(action)))

    def forward(self, x: Tensor, keys: Tensor, values: Tensor, mask: Tensor, tokens: "Tokens") -> Tensor:
        """``x``: (N, width), the valid language tokens; ``mask``: (B, T) valid action steps."""
        q = self._split(tokens.unpack(self.q(x)))  # attention runs per sample on the (B, L) grid
        att = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask[:, None, None, :])
        att = self.o(tokens.pack(att.transpose(1, 2).flatten(2)))
        x = self.attn_norm(x + self.dropout(att))
        return self.ff_norm(x + self.dropout(self.ff(x)))


class Tokens:
    """The valid positions of a (B, L) language mask as one flat index.

    Every CMT operation but the attention itself is per position, and no position attends
    to another, so the CMT runs on the N valid tokens only (translate batches are about
    half padding) and puts them back on the (B, L) grid where the attention needs it.
    """

    def __init__(self, mask: Tensor):
        self.shape = tuple(mask.shape)
        self.index = mask.reshape(-1).nonzero()[:, 0]

    def pack(self, x: Tensor) -> Tensor:
        """(B, L, ...) -> (N, ...)"""
        return x.reshape(-1, *x.shape[2:])[self.index]

    def unpack(self, x: Tensor, base: Tensor | None = None) -> Tensor:
        """(N, ...) -> (B, L, ...), with ``base`` (default zeros) at the other positions."""
        flat = x.new_zeros(self.shape[0] * self.shape[1], *x.shape[1:]) if base is None else base.flatten(0, 1)
        return flat.index_copy(0, self.index, x).view(*self.shape, *x.shape[1:])


class CrossmodalTransformer(nn.Module):
    """``forward(hidden, positions, memory, mask) -> (hidden + W·h, h)``; h feeds the action decoder."""

    def __init__(self, hidden_size: int, action_size: int, width: int | None = None, layers: int = 1,
                 heads: int = 4, ff: int = 1024, dropout: float = 0.25, residual_init: str = "zero",
                 query_norm: Callable[[Tensor], Tensor] | None = None, activation: str = "relu"):
        super().__init__()
        # the frozen LLM's own norm for the states at the split (SplitAdapter.query_norm); a
        # plain function, not a submodule: its weights belong to the LLM and stay frozen
        self.query_norm = query_norm
        self.activation = getattr(F, activation)
        width = width or hidden_size
        if width % heads:
            raise ValueError(f"CMT width {width} is not divisible by {heads} heads")
        self.width = width
        self.lang_in = nn.Linear(hidden_size, width)
        self.lang_norm = nn.LayerNorm(width)
        self.action_in = nn.Linear(action_size, width)
        self.action_norm = nn.LayerNorm(width)
        self.dropout = nn.Dropout(dropout)
        self.layers = nn.ModuleList(CrossAttentionLayer(width, heads, ff, dropout) for _ in range(layers))
        self.residual = nn.Linear(width, hidden_size)  # W: the CMT's way back into the LLM
        if residual_init == "zero":
            nn.init.zeros_(self.residual.weight)
            nn.init.zeros_(self.residual.bias)

    def memory(self, action: Tensor, mask: Tensor) -> ActionMemory:
        # projections at the valid steps only: a third of CLANT's padded (B, T) grid is padding
        mask = mask.bool()
        a = self.action_norm(self.dropout(self.activation(self.action_in(action[mask]))))
        kv = [layer.memory(a, mask) for layer in self.layers]
        return ActionMemory([k for k, _ in kv], [v for _, v in kv], mask)

    def forward(self, hidden: Tensor, positions: Tensor, memory: ActionMemory,
                mask: Tensor | None = None, change: bool = False) -> tuple[Tensor, Tensor]:
        """``mask`` (B, L): the language positions to compute (None: all). Elsewhere the
        output is ``hidden`` unchanged and h is zero; nothing downstream reads them.
        ``change`` (with a null baseline): h is x(action) − x(no action), what the action
        changes, instead of x(action)."""
        memory = memory.expand(hidden.shape[0])
        tokens = Tokens(torch.ones(hidden.shape[:2], dtype=torch.bool, device=hidden.device) if mask is None
                        else mask.bool())
        low = tokens.pack(hidden)
        query = low if self.query_norm is None else self.query_norm(low)
        q = self.lang_norm(self.dropout(self.activation(self.lang_in(query.to(self.lang_in.weight.dtype)))))
        q = q + sinusoidal_positions(tokens.pack(positions), self.width).to(q.dtype)
        x = self._attend(q, memory, tokens)
        if memory.baseline is None:
            write = self.residual(x)
        else:  # only what the action changes reaches the LLM: W·x(a) − W·x(none), bias cancelled
            x = x - self._attend(q, memory.baseline, tokens) if change else x
            delta = x if change else x - self._attend(q, memory.baseline, tokens)
            write = F.linear(delta, self.residual.weight)
        out = tokens.unpack(low + write.to(hidden.dtype), base=hidden)
        return out, tokens.unpack(x)

    def _attend(self, x: Tensor, memory: ActionMemory, tokens: Tokens) -> Tensor:
        for layer, k, v in zip(self.layers, memory.keys, memory.values):
            x = layer(x, k, v, memory.mask, tokens)
        return x
