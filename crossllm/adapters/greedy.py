"""Greedy decoding for decoder-only LLMs that stops computing a row once it has ended.

HF's ``generate`` keeps every row of a batch in the forward pass until the last one ends,
the finished ones producing padding. Evaluation batches mix short and long outputs (a chat
model's translations: 20 to 128 tokens in one batch of 32), so most of the late steps would
run on rows that are already done. Here each step's finished rows leave the batch, the KV
cache included (``DynamicCache.batch_select_indices``); the others go on unchanged. Given
more prompts than ``slots``, a finished row's slot goes to the next waiting prompt instead
(continuous batching): the prompt is prefilled on its own and its keys/values are written
into the freed rows of the cache, aligned to the end like the left-padded rows already there.
One call then runs about as many steps as its rows' tokens fill, instead of each call of a
fixed chunk running as long as its longest row (the 360 translate prompts of CLANT's test
split: 236 s in chunks of 48, 201 s with 48 slots, equal texts; docs/history/benchmarks-2026-12.md).

The result equals HF's greedy output token for token (tests/test_greedy.py, per family):
the same model call with the same cache, positions and mask, argmax, EOS then padding. It
is only used where HF would apply no logits processor (``plain_greedy``); anything else
(beams, sampling, a repetition penalty in the model's generation config) goes to HF.

The KV cache is HF's ``DynamicCache`` with each full-attention layer in a buffer sized for
the whole generation (``_PreallocatedLayer``): HF's layer appends a token by ``torch.cat``,
which allocates and copies the whole cache at every step (O(T²) memory traffic; 12–18 % of
a SmolLM2 translate batch's time on CPU, docs/history/benchmarks-2026-12.md).

With slots and nothing injected per row (the plain LLM: evaluation's frozen reference), the
tokens every prompt starts with, such as a chat template's system message (30 of SmolLM2's 54
translate-prompt tokens on average), are run once; each prefill writes their keys/values into
its rows of the cache and runs the rest of each prompt from there (``_SlotDecoder.share_prefix``).
"""
from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from .budgets import cut_to_budgets, row_budgets
from .drafted import LogitsAt, append_tokens, clip, ended, verify_drafts
from .split_states import SplitStates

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

        def place(self, slots: Tensor, key_states: Tensor, value_states: Tensor) -> None:
            """Rows ``slots`` take new (prefilled) keys/values, aligned to the end of the filled part."""
            n, p = self.get_seq_length(), key_states.shape[-2]
            self.key_buffer[slots, :, n - p:n] = key_states
            self.value_buffer[slots, :, n - p:n] = value_states

        def shift(self, k: int) -> None:
            """Drop the first ``k`` positions (``k`` > 0) or put ``-k`` zero positions in front."""
            n = self.get_seq_length()
            if k > 0:
                for buf in (self.key_buffer, self.value_buffer):
                    buf[:, :, :n - k] = buf[:, :, k:n].clone()
            elif k < 0:
                self.capacity -= k
                moved = []
                for buf in (self.key_buffer, self.value_buffer):
                    new = buf.new_zeros(*buf.shape[:2], self.capacity, buf.shape[3])
                    new[:, :, -k:n - k] = buf[:, :, :n]
                    moved.append(new)
                self.key_buffer, self.value_buffer = moved
            self.keys, self.values = self.key_buffer[:, :, :n - k], self.value_buffer[:, :, :n - k]

        def batch_select_indices(self, indices: Tensor) -> None:
            if self.is_initialized:
                n = self.get_seq_length()
                self.key_buffer, self.value_buffer = self.key_buffer[indices], self.value_buffer[indices]
                self.keys, self.values = self.key_buffer[:, :, :n], self.value_buffer[:, :, :n]

    return DynamicLayer, _PreallocatedLayer


def preallocated_cache(config, capacity: int, sliding_in_full: bool = False):
    """HF's ``DynamicCache`` for ``config`` whose plain (full-attention) layers hold ``capacity``
    positions without reallocating; sliding-window and other layer kinds stay HF's.

    ``sliding_in_full``: sliding-window layers get a full buffer too (so that a freed slot can
    take a new prompt). They then keep every position, and the window is the attention mask's
    alone: HF builds the sliding mask from cache positions whatever the layer keeps, and a
    row's tokens are contiguous in the cache, so each query sees the same keys."""
    from transformers import DynamicCache
    from transformers.cache_utils import DynamicSlidingWindowLayer

    plain, preallocated = _preallocated_layer_class()
    kinds = (plain, DynamicSlidingWindowLayer) if sliding_in_full else (plain,)
    cache = DynamicCache(config=config)
    cache.layers = [preallocated(capacity) if type(layer) in kinds else layer for layer in cache.layers]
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


# A freed slot is refilled once this share of the slots is free: each refill is one extra
# forward pass (the new prompts) that reads all of the LLM's weights, like a decoding step.
REFILL_SHARE = 1 / 8
# Leading cache positions that are padding for every live row are dropped once there are this
# many: attention reads every position, padded or not.
TRIM_AT = 64
# A prefix of at least this many tokens that every prompt of a call starts with (a chat
# template's system message) is run once, and each prefill starts from its keys/values.
SHARED_PREFIX_MIN = 8


def refillable(cache) -> bool:
    """Whether a finished row's slot can take a new prompt mid-generation: every layer is a
    preallocated buffer (``preallocated_cache(..., sliding_in_full=True)``; other layer kinds,
    such as linear attention, keep their own layout)."""
    _, preallocated = _preallocated_layer_class()
    return all(type(layer) is preallocated for layer in cache.layers)


def _unpad(ids: Tensor, mask: Tensor, pos: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Drop the leading columns that are padding in every row (left-padded prompts)."""
    lead = int((mask.cumsum(1) == 0).sum(1).min())
    return ids[:, lead:], mask[:, lead:], pos[:, lead:]


@torch.no_grad()
def greedy_generate(llm: nn.Module, input_ids: Tensor, attention_mask: Tensor, positions: Tensor,
                    max_new_tokens: int | Sequence[int], pad_token_id: int, eos_token_ids: list[int],
                    on_rows: Callable[[Tensor, Tensor], None] | None = None, slots: int | None = None,
                    on_finish: Callable[[int], None] | None = None,
                    drafts: Sequence[Sequence[int]] | None = None, logits_at: LogitsAt | None = None,
                    split_states: SplitStates | None = None) -> Tensor:
    """(B, ≤ max_new_tokens) new ids, left-padded prompts in, padding after each row's EOS.
    ``max_new_tokens``: one budget for every row, or one per row (``budgets.py``): a row stops
    at its own, as if it were decoded alone.

    ``slots``: at most this many rows in a forward pass (default: all). A row that ends frees
    its slot; the next waiting prompt (in the given order) is prefilled and its keys/values
    are written into the freed rows of the cache (continuous batching), so late steps do not
    run on a few long rows while short ones wait for the next call. Rows come out in the
    given order. Where a cache layer cannot take a new row (neither full nor sliding-window
    attention) the prompts run in groups of ``slots`` instead.

    ``on_rows(rows, positions)`` is called before every forward pass with the indices (into
    the original batch) of the rows in it and their position ids, so that whatever a hook
    injects per row (the CMT's action memory) can follow the changing batch. ``on_finish(n)``
    is told each time ``n`` rows have ended (progress bars).

    ``drafts``: a guess of each row's new token ids (an empty one: no guess). The guesses are
    checked in prefill-sized passes first (``drafted.py``; ``logits_at``: how such a pass is
    computed, default ``llm``'s forward) and decoding goes on where one fails; the output is
    the same whatever they are, only the work differs.

    ``split_states``: told which rows and columns each pass runs, so that a hook at the split block
    can keep each row's states there (``split_states.py``; with slots, where every layer can
    take a new row, and no drafts: elsewhere it is told nothing)."""
    batch = input_ids.shape[0]
    budgets = row_budgets(max_new_tokens, batch)
    if batch == 0 or max(budgets) <= 0:
        return input_ids.new_full((batch, 0), pad_token_id)
    if drafts is not None:
        return _drafted(llm, input_ids, attention_mask, positions, budgets, pad_token_id, eos_token_ids,
                        on_rows, slots, on_finish, drafts, logits_at)
    slots = batch if slots is None else max(1, min(int(slots), batch))
    if slots < batch and not refillable(preallocated_cache(llm.config, 1, sliding_in_full=True)):
        outs = []
        for start in range(0, batch, slots):
            part = slice(start, start + slots)
            hook = None if on_rows is None else (lambda rows, pos, s=start: on_rows(rows + s, pos))
            outs.append(greedy_generate(llm, *_unpad(input_ids[part], attention_mask[part], positions[part]),
                                        budgets[part], pad_token_id, eos_token_ids, hook, None, on_finish))
        width = max(o.shape[1] for o in outs)
        return torch.cat([torch.nn.functional.pad(o, (0, width - o.shape[1]), value=pad_token_id) for o in outs])
    out = _SlotDecoder(llm, input_ids, attention_mask, positions, budgets, pad_token_id, eos_token_ids,
                       on_rows, on_finish, split_states).run(slots)
    return cut_to_budgets(out, budgets, pad_token_id)  # a row with budget 0 still got its first token


def _drafted(llm, input_ids, attention_mask, positions, budgets: list[int], pad_token_id, eos_token_ids,
             on_rows, slots, on_finish, drafts, logits_at) -> Tensor:
    """``greedy_generate`` with drafts: the confirmed tokens, then plain decoding for the rows
    they do not end, from their prompt and confirmed tokens (each row up to its own budget)."""
    if len(drafts) != input_ids.shape[0]:
        raise ValueError(f"{len(drafts)} drafts for {input_ids.shape[0]} prompts: give one per prompt (empty: no guess)")
    eos = set(eos_token_ids)
    confirmed = verify_drafts(llm, input_ids, attention_mask, positions, drafts, budgets, pad_token_id,
                              eos_token_ids, on_rows, logits_at=logits_at)
    open_rows = [r for r, toks in enumerate(confirmed) if not ended(toks, budgets[r], eos)]
    if on_finish is not None and len(confirmed) > len(open_rows):
        on_finish(len(confirmed) - len(open_rows))
    if open_rows:
        tails = [confirmed[r] for r in open_rows]
        ids, mask, pos = append_tokens(input_ids, attention_mask, positions, open_rows, tails, pad_token_id)
        index = torch.tensor(open_rows, dtype=torch.long, device=input_ids.device)
        hook = None if on_rows is None else (lambda rows, p: on_rows(index[rows], p))
        left = [budgets[r] - len(t) for r, t in zip(open_rows, tails)]
        rest = greedy_generate(llm, ids, mask, pos, left, pad_token_id, eos_token_ids, hook, slots, on_finish).tolist()
        for r, tail, more, n in zip(open_rows, tails, rest, left):
            confirmed[r] = tail + clip(more, n, eos)
    out = input_ids.new_full((input_ids.shape[0], max(len(t) for t in confirmed)), pad_token_id)
    for r, toks in enumerate(confirmed):
        out[r, :len(toks)] = torch.as_tensor(toks, dtype=out.dtype)
    return out


class _SlotDecoder:
    """The state of one greedy generation: which prompt each slot of the batch holds, the
    tokens written so far, and the prompts still waiting for a slot."""

    def __init__(self, llm, input_ids, attention_mask, positions, budgets: list[int], pad_token_id, eos_token_ids,
                 on_rows, on_finish, split_states: SplitStates | None = None):
        self.llm, self.ids, self.mask, self.pos = llm, input_ids, attention_mask, positions
        self.split_states = split_states
        self.max_new, self.pad, self.on_rows, self.on_finish = max(budgets), pad_token_id, on_rows, on_finish
        device = input_ids.device
        self.budget = torch.tensor(budgets, dtype=torch.long, device=device)
        self.eos = torch.tensor(eos_token_ids, dtype=input_ids.dtype, device=device)
        self.out = input_ids.new_full((input_ids.shape[0], self.max_new), pad_token_id)
        self.written = torch.zeros(input_ids.shape[0], dtype=torch.long, device=device)
        self.prompt_len = attention_mask.long().sum(1)
        self.queue = list(range(input_ids.shape[0]))
        self.prefix: list[tuple[Tensor, Tensor]] | None = None  # per layer: the shared prefix's keys, values

    def share_prefix(self) -> None:
        """Run the tokens every prompt starts with once (at most all but each prompt's last).

        Only where nothing is injected per row (``on_rows`` unset: the plain LLM, e.g. the frozen
        reference of evaluation), since above an inserted module the prefix's states depend on
        the row. A prefill then starts from these keys/values (``prefill``), and a row's cache
        is laid out as if its whole prompt had been run: the prefix's positions are its own."""
        lengths = self.prompt_len
        shortest = int(lengths.min())
        if self.on_rows is not None or shortest <= SHARED_PREFIX_MIN:
            return
        start = self.ids.shape[1] - lengths  # left-padded: where each prompt begins
        index = start[:, None] + torch.arange(shortest, device=self.ids.device)[None]
        heads = self.ids.gather(1, index)  # each prompt's first `shortest` tokens
        same = (heads == heads[:1]).all(0).long()
        p = min(int(same.cumprod(0).sum()), shortest - 1)
        if p < SHARED_PREFIX_MIN:
            return
        pos = self.pos.gather(1, index[:1, :p])
        part = preallocated_cache(self.llm.config, p, sliding_in_full=True)
        self.llm(input_ids=heads[:1, :p], attention_mask=torch.ones_like(heads[:1, :p]), position_ids=pos,
                 cache=part, use_cache=True, logits_to_keep=1)
        self.prefix = [(layer.keys, layer.values) for layer in part.layers]
        if self.split_states is not None:
            self.split_states.shared_prefix()

    def start_from_prefix(self, cache, mask: Tensor) -> int:
        """Write the shared prefix into ``cache`` for a left-padded group (``mask``): in each row
        it ends where the row's first prefix-length tokens end. Returns the columns it covers."""
        p = self.prefix[0][0].shape[2]
        pads = mask.shape[1] - mask.long().sum(1)  # leading padding per row
        at = torch.arange(p, device=mask.device)[None] - pads[:, None]  # prefix token in each column, <0: padding
        valid = (at >= 0)[:, None, :, None]
        for layer, (keys, values) in zip(cache.layers, self.prefix):
            take = lambda kv: torch.where(valid, kv[0][:, at.clamp(min=0)].transpose(0, 1), 0)  # noqa: E731
            layer.update(take(keys), take(values))
        return p

    def prefill(self, rows: list[int], cache) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Run the prompts of ``rows`` into ``cache``: their indices, mask, last position, first token."""
        index = torch.tensor(rows, dtype=torch.long, device=self.ids.device)
        ids, mask, pos = _unpad(self.ids[index], self.mask[index], self.pos[index])
        if self.on_rows is not None:
            self.on_rows(index, pos)
        done = self.start_from_prefix(cache, mask) if self.prefix is not None else 0
        logits = self.llm(input_ids=ids[:, done:], attention_mask=mask, position_ids=pos[:, done:], cache=cache,
                          use_cache=True, logits_to_keep=1).logits[:, -1]
        if self.split_states is not None:
            self.split_states.prefill(index, mask, done)
        return index, mask, pos[:, -1:], logits.argmax(-1)

    def record(self, rows: Tensor, tokens: Tensor) -> Tensor:
        """Write each row's next token; True where the row has ended."""
        self.out[rows, self.written[rows]] = tokens
        self.written[rows] += 1
        ended = torch.isin(tokens, self.eos) | (self.written[rows] >= self.budget[rows])
        if self.on_finish is not None and bool(ended.any()):
            self.on_finish(int(ended.sum()))
        return ended

    def take(self, n: int) -> list[int]:
        rows, self.queue = self.queue[:n], self.queue[n:]
        return rows

    def run(self, slots: int) -> Tensor:
        first = self.take(slots)
        width = int(self.prompt_len[first].max())
        # without a queue (one batch) sliding-window layers stay HF's: what tests compare with HF's generate
        can_refill = bool(self.queue)  # greedy_generate checked that every layer can take a new row
        cache = preallocated_cache(self.llm.config, width + self.max_new, sliding_in_full=can_refill)
        if can_refill:
            self.share_prefix()
        rows, mask, pos, nxt = self.prefill(first, cache)
        live = ~self.record(rows, nxt)
        refill_at = max(1, int(slots * REFILL_SHARE))
        while True:
            free = (~live).nonzero()[:, 0]
            while can_refill and self.queue and (len(free) >= refill_at or not bool(live.any())):
                new = self.take(len(free))
                free = free[:len(new)]
                n = cache.get_seq_length()
                need = int(self.prompt_len[new].max())
                if need > n:  # a prompt longer than every row in the cache: make room in front
                    for layer in cache.layers:
                        layer.shift(n - need)
                    mask = torch.nn.functional.pad(mask, (need - n, 0))
                    n = need
                part = preallocated_cache(self.llm.config, need, sliding_in_full=True)
                index, new_mask, new_pos, new_nxt = self.prefill(new, part)
                for layer, fresh in zip(cache.layers, part.layers):
                    layer.place(free, fresh.keys, fresh.values)
                rows[free], pos[free], nxt[free] = index, new_pos, new_nxt
                mask[free] = torch.nn.functional.pad(new_mask, (n - new_mask.shape[1], 0))
                live[free] = ~self.record(index, new_nxt)
                free = (~live).nonzero()[:, 0]
            if not bool(live.any()):
                break
            if not (can_refill and self.queue) and not bool(live.all()):  # nothing waits: drop ended rows
                keep = live.nonzero()[:, 0]
                cache.batch_select_indices(keep)
                rows, nxt, mask, pos, live = rows[keep], nxt[keep], mask[keep], pos[keep], live[keep]
            if can_refill:
                mask = self.trim(cache, mask, rows, live)
            mask[~live] = 1  # an ended row waiting for a new prompt computes on, unseen; never fully masked
            nxt = torch.where(live, nxt, torch.full_like(nxt, self.pad))
            mask = torch.cat([mask, mask.new_ones(len(rows), 1)], 1)
            pos = pos[:, -1:] + 1
            if self.on_rows is not None:
                self.on_rows(rows, pos)
            logits = self.llm(input_ids=nxt[:, None], attention_mask=mask, position_ids=pos, cache=cache,
                              use_cache=True, logits_to_keep=1).logits[:, -1]
            if self.split_states is not None:
                self.split_states.step(rows, live)
            nxt = logits.argmax(-1)
            ended = self.record(rows[live], nxt[live])
            live[live.clone()] = ~ended
        return self.out[:, :int(self.written.max())]

    def trim(self, cache, mask: Tensor, rows: Tensor, live: Tensor) -> Tensor:
        """Drop the cache's leading positions that no live row reads (each row's prompt and
        tokens sit at the end), keeping room for the longest waiting prompt."""
        n = cache.get_seq_length()
        held = self.prompt_len[rows[live]] + self.written[rows[live]] - 1  # positions each row has cached
        drop = n - int(held.max())
        if self.queue:
            drop = min(drop, n - int(self.prompt_len[self.queue].max()))
        if drop <= 0 or (drop < TRIM_AT and n + 1 <= cache.layers[0].capacity):
            return mask
        for layer in cache.layers:
            layer.shift(drop)
        return mask[:, drop:]
