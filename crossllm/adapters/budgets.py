"""Generation budgets per row: ``max_new_tokens`` as one int for the batch, or one per prompt.

Evaluation sizes each row's budget by its own reference (its tokens plus a margin), so that a
model that does not stop rambles for a few tokens past a short reference, not for as long as
the batch's longest one. A chat LLM's translations show why it pays: SmolLM2 ran 143 of
CLANT's 360 test translations to their shared 162-token budget, and per-row budgets cut the
tokens it decodes from 34,350 to 14,932 (docs/history/benchmarks-2026-12.md).

Greedy decoding is causal: a row's first ``b`` tokens do not depend on how many follow. So any
generation path may decode every row to the batch's largest budget and cut each row to its own
(``cut_to_budgets``), and get exactly what decoding the row alone with its budget gives;
crossllm's greedy loop (``greedy.py``) instead retires each row at its budget, which saves the
work. Beam search is not causal in that sense: with per-row budgets a beam row is the first
``b`` tokens of its beam search to the largest budget.
"""
from __future__ import annotations

import numbers
from collections.abc import Sequence

import torch
from torch import Tensor


def _one(max_new_tokens) -> bool:
    """An int (or a 0-d tensor) for the whole batch, rather than a budget per row."""
    return isinstance(max_new_tokens, numbers.Integral) or getattr(max_new_tokens, "ndim", None) == 0


def row_budgets(max_new_tokens: int | Sequence[int], rows: int) -> list[int]:
    """One budget per row: ``max_new_tokens`` for each, or the given one per row."""
    if _one(max_new_tokens):
        return [int(max_new_tokens)] * rows
    budgets = [int(b) for b in max_new_tokens]
    if len(budgets) != rows:
        raise ValueError(f"{len(budgets)} token budgets for {rows} prompts: give one int, or one budget per prompt")
    return budgets


def largest(max_new_tokens: int | Sequence[int]) -> int:
    """The budget a whole-batch loop (HF's ``generate``) runs to."""
    if _one(max_new_tokens):
        return int(max_new_tokens)
    return max((int(b) for b in max_new_tokens), default=0)


def take_budgets(max_new_tokens: int | Sequence[int], rows: Sequence[int]) -> int | list[int]:
    """The budgets of ``rows`` (positions into the batch); an int stays an int."""
    if _one(max_new_tokens):
        return int(max_new_tokens)
    budgets = list(max_new_tokens)
    return [int(budgets[r]) for r in rows]


def hf_generate(llm, max_new_tokens: int | Sequence[int], pad_token_id: int, offset: int, **kwargs) -> Tensor:
    """HF's ``generate`` with one budget or one per row: it runs to the largest, and each row is
    cut to its own (``offset``: the ids ahead of the new tokens in HF's output, the prompt of a
    decoder-only model or an encoder-decoder's decoder start token)."""
    out = llm.generate(max_new_tokens=largest(max_new_tokens), pad_token_id=pad_token_id, **kwargs)
    return cut_to_budgets(out, max_new_tokens, pad_token_id, offset)


def cut_to_budgets(ids: Tensor, max_new_tokens: int | Sequence[int], pad_token_id: int, offset: int = 0) -> Tensor:
    """(B, L) generated ids with each row's tokens past ``offset`` + its budget set to padding,
    and the columns no row fills any more dropped (``offset``: leading ids that are not new
    tokens, such as an encoder-decoder's decoder start token)."""
    if _one(max_new_tokens):
        return ids
    budgets = torch.tensor(row_budgets(max_new_tokens, ids.shape[0]), device=ids.device) + offset
    keep = torch.arange(ids.shape[1], device=ids.device)[None] < budgets[:, None]
    out = torch.where(keep, ids, torch.full_like(ids, pad_token_id))
    return out[:, :max(0, min(ids.shape[1], int(budgets.max())))] if len(budgets) else out
