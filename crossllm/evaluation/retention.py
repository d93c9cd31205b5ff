"""Translate retention: does the CrossModel still translate as its frozen LLM did?

The "unsplit" output is the frozen LLM's own ``generate`` on the same tokens, with the split,
the CMT and every hook bypassed (and a LoRA method's adapter disabled). A fresh zero-initialised
CrossModel reproduces it exactly (tests/test_core.py checks that per family), so any difference
is what training changed.
"""
from __future__ import annotations

from collections.abc import Sequence
from contextlib import nullcontext

import torch
from tqdm.auto import tqdm

from crossllm.evaluation.common import chunks
from crossllm.evaluation.metrics import bleu2, exact_match
from crossllm.evaluation.signals_eval import length_order, stop_kwargs


@torch.no_grad()
def generate_unsplit(model, prompts: Sequence[str], max_new_tokens: int) -> list[str]:
    """The frozen LLM's greedy output for ``prompts``, tokenised exactly as ``generate_text`` does."""
    text = model.tokenize(list(prompts), left_pad=not model.is_encoder_decoder)
    # LoRA methods: the base LLM is the one with its adapter switched off
    off = model.adapter_disabled() if hasattr(model, "adapter_disabled") else nullcontext()
    with off:
        ids = model.llm.generate(input_ids=text.input_ids, attention_mask=text.attention_mask,
                                 max_new_tokens=max_new_tokens, num_beams=1, do_sample=False,
                                 pad_token_id=model.tokenizer.pad_token_id, **stop_kwargs(model))
    if not model.is_encoder_decoder:  # decoder-only generate returns prompt + continuation
        ids = ids[:, text.input_ids.shape[1]:]
    return [s.strip() for s in model.tokenizer.batch_decode(ids, skip_special_tokens=True)]


def generate_unsplit_batched(model, prompts: Sequence[str], max_new_tokens: int, batch_size: int,
                             progress: bool = True, desc: str = "unsplit LLM") -> list[str]:
    """``generate_unsplit`` in batches of similar prompt length; outputs in the order of ``prompts``."""
    prompts = list(prompts)
    out: list[str] = [""] * len(prompts)
    for rows in tqdm(list(chunks(length_order(model, prompts), batch_size)), desc=desc, disable=not progress,
                     leave=False):
        for r, text in zip(rows, generate_unsplit(model, [prompts[r] for r in rows], max_new_tokens)):
            out[r] = text
    return out


def _pair(preds: list[str], refs: list[str]) -> dict:
    return {"exact_match": exact_match(preds, refs), "bleu2": bleu2(preds, refs)}


def retention_metrics(crossmodel: list[str], unsplit: list[str], references: list[str]) -> dict:
    """BLEU-2 and exact-match share: CrossModel vs unsplit LLM, and each vs the references."""
    return {"n": len(crossmodel),
            "crossmodel_vs_unsplit": _pair(crossmodel, unsplit),
            "crossmodel_vs_reference": _pair(crossmodel, references),
            "unsplit_vs_reference": _pair(unsplit, references)}
