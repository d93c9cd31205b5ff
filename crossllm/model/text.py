"""Tokenisation conventions for the two kinds of model.

Encoder-decoder: the prompt goes to the encoder (the tokenizer appends EOS), the target
to the decoder as labels; padding labels are -100. Decoder-only: one sequence
``prompt + target + EOS``; only the target part is labelled, and a ``prompt_mask`` marks
the prompt so that pooling for the action decoder sees what it will see at inference.
A decoder-only target gets a leading space where the prompt does not end in one
(:func:`spaced_target`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from torch import Tensor

IGNORE = -100


@dataclass
class TextBatch:
    input_ids: Tensor
    attention_mask: Tensor
    prompt_mask: Tensor  # (B, L) 1 where the token belongs to the prompt
    labels: Tensor | None = None  # enc-dec: decoder labels; dec-only: aligned with input_ids

    def to(self, device) -> "TextBatch":
        f = lambda t: None if t is None else t.to(device)  # noqa: E731
        return TextBatch(f(self.input_ids), f(self.attention_mask), f(self.prompt_mask), f(self.labels))


def _pad(rows: list[list[int]], value: int, left: bool) -> Tensor:
    width = max((len(r) for r in rows), default=0)
    out = [([value] * (width - len(r)) + r) if left else (r + [value] * (width - len(r))) for r in rows]
    return torch.tensor(out, dtype=torch.long)


def _ids(tokenizer, texts: list[str], special: bool) -> list[list[int]]:
    if not texts:
        return []
    return tokenizer(list(texts), add_special_tokens=special)["input_ids"]


def _truncate(rows: list[list[int]], max_len: int | None, what: str, keep_last: int | None = None) -> list[list[int]]:
    if max_len is None:
        return rows
    out = []
    for r in rows:
        if len(r) > max_len:
            warnings.warn(f"{what} of {len(r)} tokens truncated to {max_len} (data.max_language_tokens)",
                          stacklevel=3)
            r = r[: max_len - 1] + [keep_last] if keep_last is not None else r[:max_len]
        out.append(r)
    return out


def decoder_only_prompt_ids(tokenizer, prompts: list[str]) -> list[list[int]]:
    """Prompt ids as the model's own tokenizer makes them, minus a trailing EOS that some
    tokenizers append (it would end the text before it starts)."""
    rows = _ids(tokenizer, prompts, special=True)
    eos = tokenizer.eos_token_id
    return [r[:-1] if (eos is not None and len(r) > 1 and r[-1] == eos) else r for r in rows]


def spaced_target(prompt: str, target: str) -> str:
    """A decoder-only target continues the prompt's text: after "describe:" it is " push red",
    which byte-level BPE tokenises as the words the LLM knows (' push', ' red'), not as 'push'
    glued to the colon. Decoded outputs are stripped, so the space never shows."""
    if target and not target[0].isspace() and prompt and not prompt[-1].isspace():
        return " " + target
    return target


def encode(tokenizer, prompts: list[str], targets: list[str] | None, encoder_decoder: bool,
           max_len: int | None = None, left_pad: bool = False) -> TextBatch:
    pad = tokenizer.pad_token_id
    eos = tokenizer.eos_token_id
    if encoder_decoder:
        src = _truncate(_ids(tokenizer, prompts, special=True), max_len, "input", keep_last=eos)
        ids = _pad(src, pad, left=False)
        mask = _pad([[1] * len(r) for r in src], 0, left=False)
        labels = None
        if targets is not None:
            tgt = _truncate(_ids(tokenizer, targets, special=True), max_len, "target", keep_last=eos)
            labels = _pad(tgt, IGNORE, left=False)
        return TextBatch(ids, mask, mask.clone(), labels)
    prompt_rows = _truncate(decoder_only_prompt_ids(tokenizer, prompts), max_len, "input")
    if targets is None:
        rows, label_rows = prompt_rows, [[IGNORE] * len(r) for r in prompt_rows]
    else:
        targets = [spaced_target(p, t) for p, t in zip(prompts, targets)]
        tgt = [t + [eos] for t in _truncate(_ids(tokenizer, targets, special=False), max_len, "target")]
        rows = [p + t for p, t in zip(prompt_rows, tgt)]
        label_rows = [[IGNORE] * len(p) + t for p, t in zip(prompt_rows, tgt)]
    ids = _pad(rows, pad, left=left_pad)
    mask = _pad([[1] * len(r) for r in rows], 0, left=left_pad)
    prompt_mask = _pad([[1] * len(p) + [0] * (len(r) - len(p)) for p, r in zip(prompt_rows, rows)], 0, left=left_pad)
    labels = _pad(label_rows, IGNORE, left=left_pad) if targets is not None else None
    return TextBatch(ids, mask, prompt_mask, labels)
