"""Greedy decoding for decoder-only LLMs that stops computing a row once it has ended.

HF's ``generate`` keeps every row of a batch in the forward pass until the last one ends,
the finished ones producing padding. Evaluation batches mix short and long outputs (a chat
model's translations: 20 to 128 tokens in one batch of 32), so most of the late steps would
run on rows that are already done. Here each step's finished rows leave the batch, the KV
cache included (``DynamicCache.batch_select_indices``); the others go on unchanged.

The result equals HF's greedy output token for token (tests/test_greedy.py, per family):
the same model call with the same cache, positions and mask, argmax, EOS then padding. It
is only used where HF would apply no logits processor (``plain_greedy``); anything else
(beams, sampling, a repetition penalty in the model's generation config) goes to HF.

The KV cache is HF's ``DynamicCache`` with each full-attention layer in a buffer sized for
the whole generation (``_PreallocatedLayer``): HF's layer appends a token by ``torch.cat``,
which allocates and copies the whole cache at every step (O(T²) memory traffic; 12–18 % of
a SmolLM2 translate batch's time on CPU, docs/benchmarks.md).
"""
from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch import Tensor, nn

# generate() arguments the loop implements; any other one goes to HF's generate
HANDLED = frozenset({"max_new_tokens", "num_beams", "do_sample", "pad_token_id", "eos_token_id"})
# generation-config fields (and their neutral values) under which greedy decoding is a plain argmax
NEUTRAL = {"repetition_penalty": 1.0, "no_repeat_ngram_size": 0, "bad_words_ids": None, "min_length": 0,
           "min_new_tokens": None, "forced_bos_token_id": None, "forced_eos_token_id": None,
           "suppress_tokens": None, "begin_suppress_tokens": None, "sequence_bias": None,
           "encoder_repetition_penalty": 1.0, "exponential_decay_length_penalty": None}


@functools.cache
def _preallocated_layer_class():
    from transformers.cache_utils import DynamicLayer

    class _PreallocatedLayer(DynamicLayer):
        """A ``DynamicLayer`` (same keys/values, same results) that writes each new token into
        a buffer of ``capacity`` positions and hands out views of its filled part. The filled
        length is that of ``self.keys``, so HF's ``crop`` and ``reset`` keep working."""

        def __init__(self, capacity: int):
            super().__init__()
            self.capacity = capacity

        def lazy_initialization(self, key_states: Tensor, value_states: Tensor) -> None:
            self.device = key_states.device
            b, h, _, d = key_states.shape
            self.key_buffer = key_states.new_empty(b, h, self.capacity, d)
            self.value_buffer = value_states.new_empty(b, h, self.capacity, value_states.shape[-1])
            self.keys, self.values = self.key_buffer[:, :, :0], self.value_buffer[:, :, :0]
            self.is_initialized = True

        def update(self, key_states: Tensor, value_states: Tensor, *args, **kwargs) -> tuple[Tensor, Tensor]:
            if not self.is_initialized:
                self.lazy_initialization(key_states, value_states)
            start = self.get_seq_length()
            end = start + key_states.shape[-2]
            if end > self.capacity:  # only if the caller's capacity was too small: grow by doubling
                self.capacity = max(end, 2 * self.capacity)
                grow = lambda buf: torch.cat(  # noqa: E731
                    [buf, buf.new_empty(*buf.shape[:2], self.capacity - buf.shape[2], buf.shape[3])], 2)
                self.key_buffer, self.value_buffer = grow(self.key_buffer), grow(self.value_buffer)
            self.key_buffer[:, :, start:end] = key_states
            self.value_buffer[:, :, start:end] = value_states
            self.keys, self.values = self.key_buffer[:, :, :end], self.value_buffer[:, :, :end]
            return self.keys, self.values

        def batch_select_indices(self, indices: Tensor) -> None:
            if self.is_initialized:
                n = self.get_seq_length()
                self.key_buffer, self.value_buffer = self.key_buffer[indices], self.value_buffer[indices]
                self.keys, self.values = self.key_buffer[:, :, :n], self.value_buffer[:, :, :n]

    return DynamicLayer, _PreallocatedLayer


def preallocated_cache(config, capacity: int):
    """HF's ``DynamicCache`` for ``config`` whose plain (full-attention) layers hold ``capacity``
    positions without reallocating; sliding-window and other layer kinds stay HF's."""
    from transformers import DynamicCache

    plain, preallocated = _preallocated_layer_class()
    cache = DynamicCache(config=config)
    cache.layers = [preallocated(capacity) if type(layer) is plain else layer for layer in cache.layers]
    return cache


def eos_ids(llm: nn.Module, gen_kwargs: dict) -> list[int]:
    eos = gen_kwargs.get("eos_token_id", getattr(llm.generation_config, "eos_token_id", None))
    if eos is None:
        return []
    return [int(e) for e in (eos if isinstance(eos, (list, tuple)) else [eos])]


def plain_greedy(llm: nn.Module, gen_kwargs: dict) -> bool:
    """True when HF's generate would do nothing but argmax, EOS and padding."""
    if set(gen_kwargs) - HANDLED or gen_kwargs.get("num_beams", 1) != 1 or gen_kwargs.get("do_sample"):
        return False
    if gen_kwargs.get("max_new_tokens") is None or gen_kwargs.get("pad_token_id") is None:
        return False
    cfg = llm.generation_config
    return all(_neutral(getattr(cfg, k, None), v) for k, v in NEUTRAL.items())


def _neutral(value, default) -> bool:
    return value is None or value == default or (isinstance(value, (list, tuple, dict)) and not value) \
        or (default is None and value == 0)


@torch.no_grad()
def greedy_generate(llm: nn.Module, input_ids: Tensor, attention_mask: Tensor, positions: Tensor,
                    max_new_tokens: int, pad_token_id: int, eos_token_ids: list[int],
                    on_rows: Callable[[Tensor, Tensor], None] | None = None) -> Tensor:
    """(B, ≤ max_new_tokens) new ids, left-padded prompts in, padding after each row's EOS.

    ``on_rows(rows, positions)`` is called before every forward pass with the indices (into
    the original batch) of the rows in it and their position ids, so that whatever a hook
    injects per row (the CMT's action memory) can follow the shrinking batch."""
    batch = input_ids.shape[0]
    out = input_ids.new_full((batch, max_new_tokens), pad_token_id)
    rows = torch.arange(batch, device=input_ids.device)
    eos = torch.tensor(eos_token_ids, dtype=input_ids.dtype, device=input_ids.device)
    cache = preallocated_cache(llm.config, input_ids.shape[1] + max_new_tokens)
    ids, mask, pos = input_ids, attention_mask, positions
    steps = 0
    for t in range(max_new_tokens):
        if on_rows is not None:
            on_rows(rows, pos)
        logits = llm(input_ids=ids, attention_mask=mask, position_ids=pos, cache=cache,
                     use_cache=True, logits_to_keep=1).logits[:, -1]
        nxt = logits.argmax(-1)
        out[rows, t] = nxt
        steps = t + 1
        alive = ~torch.isin(nxt, eos)
        if not bool(alive.any()):
            break
        if not bool(alive.all()):
            keep = alive.nonzero()[:, 0]
            cache.batch_select_indices(keep)
            rows, nxt, mask, pos = rows[keep], nxt[keep], mask[keep], pos[keep]
        mask = torch.cat([mask, mask.new_ones(len(rows), 1)], 1)
        pos = pos[:, -1:] + 1
        ids = nxt[:, None]
    return out[:, :steps]
