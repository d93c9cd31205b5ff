"""Greedy decoding that checks a guess of each row's output in one forward pass.

Some outputs are known before they are decoded: the split model's translate signal should
repeat its frozen LLM's own output, which evaluation computes (and caches) anyway. Decoding
it token by token costs one pass over the weights per token, at a decoding step's matmul
rate. Here the prompt and the guessed tokens run as one sequence instead (a prefill, whose
matmuls are large): the argmax at the position of guessed token t is the model's greedy
token after the prompt and the guess's first t tokens. The longest prefix of the guess that
equals those argmaxes, plus the argmax that follows it, is exactly what greedy decoding
writes, since each argmax reads the same tokens there. A row whose confirmed tokens end it
(EOS or the budget) is done; the others go on decoding from there (``greedy.py``). A wrong
guess costs that one pass and never changes the output: it is speculative decoding with a
fixed draft (HF's assisted generation makes the same test on an assistant model's drafts).
"""
from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from .budgets import row_budgets

# ``logits_at(ids, mask, positions, rows, wanted)``: the logits (N, V) at the N positions where
# the (B, W) bool ``wanted`` is set, of a pass over the left-padded ``ids`` of batch rows ``rows``
LogitsAt = Callable[[Tensor, Tensor, Tensor, Tensor, Tensor], Tensor]

# A verification pass runs on about this many padded tokens (rows of similar total length),
# and holds at most this many logits (SmolLM2's 49 k vocabulary: 16 rows of 160 drafted
# tokens; Gemma 3's 262 k: 4 rows; counted as if every row had the longest draft).
DRAFT_CHUNK_TOKENS = 4096
DRAFT_CHUNK_LOGITS = 1 << 27


def clip(tokens: Sequence[int], budget: int, eos: set[int]) -> list[int]:
    """``tokens`` up to and including the first EOS, at most ``budget`` of them."""
    out = []
    for t in list(tokens)[:budget]:
        out.append(int(t))
        if t in eos:
            break
    return out


def ended(tokens: list[int], budget: int, eos: set[int]) -> bool:
    return len(tokens) >= budget or (bool(tokens) and tokens[-1] in eos)


def append_tokens(input_ids: Tensor, attention_mask: Tensor, positions: Tensor, rows: Sequence[int],
                  tails: Sequence[Sequence[int]], pad_token_id: int) -> tuple[Tensor, Tensor, Tensor]:
    """Rows ``rows`` of a left-padded batch with ``tails[i]`` appended to row ``rows[i]``,
    left-padded again to the longest; the appended tokens' positions continue the prompt's."""
    lengths = attention_mask.long().sum(1)
    width = max(int(lengths[r]) + len(t) for r, t in zip(rows, tails))
    ids = input_ids.new_full((len(rows), width), pad_token_id)
    mask = attention_mask.new_zeros((len(rows), width))
    pos = positions.new_zeros((len(rows), width))
    for i, (r, tail) in enumerate(zip(rows, tails)):
        n, k = int(lengths[r]), len(tail)
        tail_t = torch.as_tensor(list(tail), dtype=input_ids.dtype, device=input_ids.device)
        ids[i, width - n - k:] = torch.cat([input_ids[r, input_ids.shape[1] - n:], tail_t])
        mask[i, width - n - k:] = 1
        last = positions[r, -1]
        pos[i, width - n - k:] = torch.cat([positions[r, positions.shape[1] - n:],
                                            last + torch.arange(1, k + 1, device=pos.device, dtype=pos.dtype)])
    return ids, mask, pos


@torch.no_grad()
def verify_drafts(llm: nn.Module, input_ids: Tensor, attention_mask: Tensor, positions: Tensor,
                  drafts: Sequence[Sequence[int]], max_new_tokens: int | Sequence[int], pad_token_id: int,
                  eos_token_ids: list[int], on_rows: Callable[[Tensor, Tensor], None] | None = None,
                  max_tokens: int = DRAFT_CHUNK_TOKENS, max_logits: int = DRAFT_CHUNK_LOGITS,
                  logits_at: LogitsAt | None = None) -> list[list[int]]:
    """Per row of a left-padded batch, the greedy tokens its draft confirms (module doc): at
    least one token, at most ``max_new_tokens`` (one int, or one per row); a row with an empty
    draft gets none (nothing to check). ``on_rows(rows, positions)`` is told the rows of each
    pass, as in greedy.py. ``logits_at``: how a pass is computed (default: ``llm``'s forward
    pass, the head on the checked positions only); a split model gives its own, which can
    reuse what it has computed below the split (``CrossModel.lower_states_reused``)."""
    eos = set(eos_token_ids)
    lengths = attention_mask.long().sum(1).tolist()
    budgets = row_budgets(max_new_tokens, len(drafts))
    guesses = [clip(d, b, eos) for d, b in zip(drafts, budgets)]
    # the tokens each pass runs: a guess that ends its row (EOS, its budget) without its last
    # token, since nothing reads what would follow it (and the sequence is then the one its
    # greedy decoding ran, whose lower-stack states the frozen reference may have kept)
    runs = [g[:-1] if ended(g, b, eos) else g for g, b in zip(guesses, budgets)]
    order = sorted((r for r in range(len(guesses)) if guesses[r]), key=lambda r: -(lengths[r] + len(runs[r])))
    head = llm.get_output_embeddings()
    vocab = int(head.weight.shape[0]) if head is not None else int(llm.config.get_text_config().vocab_size)
    confirmed: list[list[int]] = [[] for _ in guesses]
    start = 0
    while start < len(order):
        width = lengths[order[start]] + len(runs[order[start]])  # sorted: the chunk's longest
        rows = order[start:start + max(1, max_tokens // width)]
        longest = 1 + max(len(runs[r]) for r in rows)
        rows = rows[:max(1, max_logits // (longest * vocab))]
        start += len(rows)
        ids, mask, pos = append_tokens(input_ids, attention_mask, positions, rows, [runs[r] for r in rows],
                                       pad_token_id)
        index = torch.tensor(rows, dtype=torch.long, device=input_ids.device)
        if on_rows is not None:
            on_rows(index, pos)
        # left-padded: each row's guessed tokens, and the position before them, end the sequence
        sizes = [len(runs[r]) + 1 for r in rows]
        wanted = torch.arange(ids.shape[1], device=ids.device)[None] >= \
            ids.shape[1] - torch.tensor(sizes, device=ids.device)[:, None]
        flat = (logits_at or functools.partial(llm_logits_at, llm))(ids, mask, pos, index, wanted).argmax(-1).tolist()
        for off, size, r in zip(itertools.accumulate(sizes, initial=0), sizes, rows):
            guess = guesses[r]
            argmax = flat[off:off + size]  # argmax[t]: the token after the guess's first t
            k = 0
            while k < len(guess) and argmax[k] == guess[k]:  # an ending guess: argmax has len(guess)
                k += 1
            confirmed[r] = clip(guess[:k] + argmax[k:k + 1], budgets[r], eos)  # all of an ending guess: itself
    return confirmed


def llm_logits_at(llm: nn.Module, ids: Tensor, mask: Tensor, positions: Tensor, _rows: Tensor,
                  wanted: Tensor) -> Tensor:
    """``LogitsAt`` of the LLM's own forward pass (with whatever hooks are in place). HF hands
    the head the last positions any row wants; the head reads the wanted ones only (selected on
    its input, so that whatever the family does after it, such as Gemma's soft-capping, stays
    HF's own)."""
    keep = ids.shape[1] - int(wanted.long().argmax(1).min())  # columns from the first wanted one
    wanted = wanted[:, -keep:]
    head = llm.get_output_embeddings()
    handle = head.register_forward_pre_hook(lambda _m, args: (args[0][wanted],)) if head is not None else None
    try:
        logits = llm(input_ids=ids, attention_mask=mask, position_ids=positions, use_cache=False,
                     logits_to_keep=keep).logits
    finally:
        if handle is not None:
            handle.remove()
    return logits if handle is not None else logits[wanted]
