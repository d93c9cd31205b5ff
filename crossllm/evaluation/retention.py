"""Translate retention: does the CrossModel still translate as its frozen LLM did?

The "unsplit" output is the frozen LLM's own greedy output on the same tokens, with the split,
the CMT and every hook bypassed (and a LoRA method's adapter disabled). A fresh zero-initialised
CrossModel reproduces it exactly (tests/test_core.py checks that per family), so any difference
is what training changed. Decoder-only LLMs decode it with crossllm's greedy loop, which equals
HF's ``generate`` token for token (tests/test_greedy.py) and drops rows that have ended;
encoder-decoder LLMs with HF's ``generate``.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from tqdm.auto import tqdm

from crossllm.adapters.budgets import hf_generate, row_budgets, take_budgets
from crossllm.adapters.drafted import clip
from crossllm.adapters.greedy import eos_ids
from crossllm.adapters.split_states import SplitStates
from crossllm.training.checkpoint import llm_fingerprint
from crossllm.data.fetch import default_cache_dir
from crossllm.evaluation.common import write_json
from crossllm.evaluation.metrics import bleu2, exact_match
from crossllm.evaluation.signals_eval import length_order, stop_kwargs
from crossllm.model.lower_memo import read_states, write_states
from crossllm.model.modeling import generate_in_chunks


@torch.no_grad()
def generate_unsplit(model, prompts: Sequence[str], max_new_tokens: int | Sequence[int], batch_size: int | None = None,
                     on_finish: Callable[[int], None] | None = None) -> list[str]:
    """The frozen LLM's greedy output for ``prompts``, tokenised exactly as ``generate_text`` does
    (``batch_size`` rows in flight, as there: the same slots, so the same batches);
    ``max_new_tokens``: one budget, or one per prompt."""
    return _unsplit_with_ids(model, list(prompts), max_new_tokens, batch_size, on_finish)[0]


def _unsplit_with_ids(model, prompts: list[str], max_new_tokens: int | Sequence[int], batch_size: int | None,
                      on_finish: Callable[[int], None] | None) -> tuple[list[str], list[list[int]]]:
    """``generate_unsplit``'s texts and, for decoder-only LLMs, each row's new token ids up to
    its EOS (the split model's drafts: ``generate_text(drafts=...)``; empty lists otherwise)."""
    kw = dict(max_new_tokens=max_new_tokens, num_beams=1, do_sample=False,
              pad_token_id=model.tokenizer.pad_token_id, **stop_kwargs(model))
    none: list[list[int]] = [[] for _ in prompts]
    if batch_size is not None and batch_size < len(prompts) and not model.adapter.refills(kw):
        texts = generate_in_chunks(lambda part, _, max_new_tokens: generate_unsplit(model, part, max_new_tokens),
                                   prompts, None, batch_size, on_finish, max_new_tokens=max_new_tokens)
        return texts, none
    text = model.tokenize(prompts, left_pad=not model.is_encoder_decoder)
    record = None
    with model.adapter_disabled():  # LoRA methods: the base LLM is the one with its adapter off
        if model.is_encoder_decoder:
            ids = hf_generate(model.llm, offset=1, input_ids=text.input_ids, attention_mask=text.attention_mask, **kw)
            if on_finish is not None:
                on_finish(len(prompts))
        else:  # no hook is in place: the adapter's loop runs the LLM as it is; new ids only
            memo = getattr(model, "_lower_memo", None)  # CrossModel.lower_states_reused
            record = None if memo is None else SplitStates(len(prompts))
            ids = model.adapter.generate(text.input_ids, text.attention_mask, slots=batch_size,
                                         on_finish=on_finish, split_states=record, **kw)
    texts = [s.strip() for s in model.tokenizer.batch_decode(ids, skip_special_tokens=True)]
    if model.is_encoder_decoder:
        return texts, none
    eos = set(eos_ids(model.llm, kw))
    new = [clip(row, b, eos) for row, b in zip(ids.tolist(), row_budgets(max_new_tokens, len(prompts)))]
    if record is not None:
        _keep_lower_states(memo, record, text, new)
    return texts, new


def _keep_lower_states(memo, record: SplitStates, text, new: list[list[int]]) -> None:
    """Hand the split model what decoding computed below the split: each prompt followed by its
    new tokens but the last, the sequence its drafted check runs (``drafted.verify_drafts``),
    and the prompt alone, which its trajectory pass runs. Nothing there differs between the
    frozen LLM and the split model (no CMT below the split, a LoRA method's adapter above it)."""
    for r, (seq, n) in enumerate(_checked_sequences(text, new)):
        states = record.states(r)
        if new[r] and states.shape[0] == len(seq):  # none where the loop did not record (no slots)
            memo.put(seq, states, prefixes=[n])


def _checked_sequences(text, new: list[list[int]]) -> list[tuple[list[int], int]]:
    """Per row of a left-padded batch: its prompt followed by its new tokens but the last, and
    the prompt's length."""
    width = text.input_ids.shape[1]
    return [(row[width - n:] + tokens[:-1], n)
            for row, n, tokens in zip(text.input_ids.tolist(), text.attention_mask.sum(1).tolist(), new)]


def _states_file(cache: Path, model) -> Path:
    """Where the lower-stack states of a cached reference's decoding are kept: beside its
    outputs, named by the split too (they are the states at the split)."""
    return cache.with_name(f"{cache.stem}.lower-{model.adapter.split}.safetensors")


def _reference_sequences(model, prompts: list[str], ids: list[list[int]]) -> list[tuple[list[int], int]]:
    """The sequences the drafted check of these outputs runs (``_checked_sequences``), for the
    rows with new tokens, with their prompt lengths."""
    return [seq for seq, new in zip(_checked_sequences(model.tokenize(prompts, left_pad=True), ids), ids) if new]


def _save_lower_states(memo, sequences: list[tuple[list[int], int]], path: Path) -> None:
    """Write what the memo holds of ``sequences``, so that an evaluation reading these outputs
    from the cache needs no lower stack for their check either."""
    rows = [(seq, n, states) for seq, n in sequences if (states := memo.peek(seq)) is not None]
    try:
        if rows:
            write_states(path, rows)
    except OSError:
        pass  # a read-only cache only costs time


def _restore_lower_states(model, memo, sequences: list[tuple[list[int], int]], path: Path) -> int:
    """Put the saved states of ``sequences`` into the memo: only rows whose tokens and prefix are
    those, in the width and dtype of this model. Returns how many rows it put."""
    wanted = {tuple(seq): n for seq, n in sequences}
    put = 0
    for tokens, n, states in read_states(path):
        if wanted.get(tokens) == n and states.shape[1] == model.adapter.hidden_size and states.dtype == model.llm.dtype:
            memo.put(tokens, states.to(model.device), prefixes=[n])
            put += 1
    return put


def _compute_lower_states(model, memo, sequences: list[tuple[list[int], int]], path: Path,
                          rows_per_call: int = 48) -> None:
    """Where no saved states serve (a cache written before they were kept, a damaged file): run
    ``sequences`` below the split now, into the memo, and write them for the next evaluation.
    The drafted check would run them anyway, and then finds them in the memo."""
    for start in range(0, len(sequences), rows_per_call):
        part = sequences[start:start + rows_per_call]
        width = max(len(seq) for seq, _ in part)
        tokens = torch.tensor([seq + [0] * (width - len(seq)) for seq, _ in part], device=model.device)
        mask = torch.tensor([[1] * len(seq) + [0] * (width - len(seq)) for seq, _ in part], device=model.device)
        model.lower_of_distinct(tokens, mask, prefixes=[n for _, n in part])
    _save_lower_states(memo, sequences, path)


def _cache_file(model, prompts: list[str], max_new_tokens: int | Sequence[int]) -> Path | None:
    """Where the frozen LLM's own outputs for these prompts are kept: they depend on the base
    LLM, its dtype and the prompts only, so every checkpoint and seed of a study shares them
    (the full CLANT test split takes minutes per evaluation on a CPU)."""
    resolved = getattr(model, "resolved", None)
    if resolved is None:
        return None
    key = json.dumps({"path": str(Path(resolved.path).expanduser().resolve()) if Path(resolved.path).exists()
                      else resolved.path, "gguf": resolved.gguf_file, "revision": model.config.revision,
                      "dtype": model.config.dtype, "llm": llm_fingerprint(model.llm), "prompts": prompts,
                      # version 2: rows in flight refill freed slots (greedy.py), so the batches differ;
                      # 3: the token ids are kept too
                      "max_new_tokens": take_budgets(max_new_tokens, range(len(prompts))),
                      "version": 3}, sort_keys=True)
    return default_cache_dir() / "unsplit" / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.json"


def generate_unsplit_batched(model, prompts: Sequence[str], max_new_tokens: int | Sequence[int], batch_size: int,
                             progress: bool = True, desc: str = "unsplit LLM") -> list[str]:
    """``generate_unsplit`` in batches of similar prompt length; outputs in the order of ``prompts``.
    Cached on disk (JSON, ``$CROSSLLM_CACHE/unsplit``) by base LLM, prompts and token budget."""
    return unsplit_reference(model, prompts, max_new_tokens, batch_size, progress, desc)[0]


def unsplit_reference(model, prompts: Sequence[str], max_new_tokens: int | Sequence[int], batch_size: int,
                      progress: bool = True, desc: str = "unsplit LLM") -> tuple[list[str], list[list[int]]]:
    """``generate_unsplit_batched``'s texts and their token ids (``_unsplit_with_ids``). Inside
    ``CrossModel.lower_states_reused``, the states at the split that decoding computed are kept on
    disk beside them (safetensors; SmolLM2's 360 test translations: about 80 MB per split) and
    come back into the memo when the outputs are read from the cache. Where no saved states
    serve, they are computed then and written (``_compute_lower_states``)."""
    prompts = list(prompts)
    cache = _cache_file(model, prompts, max_new_tokens)
    # inside CrossModel.lower_states_reused, decoder-only: the states at the split go with the outputs
    memo = None if model.is_encoder_decoder else getattr(model, "_lower_memo", None)
    saved = _read_cached(cache, len(prompts)) if cache is not None else None
    if saved is not None:
        if memo is not None:
            sequences, states = _reference_sequences(model, prompts, saved[1]), _states_file(cache, model)
            if not _restore_lower_states(model, memo, sequences, states):
                _compute_lower_states(model, memo, sequences, states)
        return saved
    out = _generate_unsplit_batched(model, prompts, max_new_tokens, batch_size, progress, desc)
    if cache is not None:
        if memo is not None:
            _save_lower_states(memo, _reference_sequences(model, prompts, out[1]), _states_file(cache, model))
        try:
            write_json(cache, {"texts": out[0], "ids": out[1]}, indent=None)
        except OSError:
            pass  # a read-only cache only costs time
    return out


def _read_cached(cache: Path, n: int) -> tuple[list[str], list[list[int]]] | None:
    """The cached texts and token ids of ``n`` prompts; None if absent or not such a file."""
    try:
        saved = json.loads(cache.read_text(encoding="utf-8"))
        texts, ids = saved["texts"], saved["ids"]
    except (OSError, ValueError, KeyError, TypeError):
        return None  # unreadable: generate again and rewrite it
    if (isinstance(texts, list) and isinstance(ids, list) and len(texts) == len(ids) == n
            and all(isinstance(x, str) for x in texts)
            and all(isinstance(row, list) and all(isinstance(t, int) for t in row) for row in ids)):
        return texts, ids
    return None


def _generate_unsplit_batched(model, prompts: list[str], max_new_tokens: int | Sequence[int], batch_size: int,
                              progress: bool, desc: str) -> tuple[list[str], list[list[int]]]:
    order = length_order(model, prompts)
    with tqdm(total=len(prompts), desc=desc, disable=not progress, leave=False) as bar:
        texts, ids = _unsplit_with_ids(model, [prompts[r] for r in order], take_budgets(max_new_tokens, order),
                                       batch_size, bar.update)
    out: list[str] = [""] * len(prompts)
    out_ids: list[list[int]] = [[] for _ in prompts]
    for r, text, row in zip(order, texts, ids):
        out[r], out_ids[r] = text, row
    return out, out_ids


def _pair(preds: list[str], refs: list[str]) -> dict:
    return {"exact_match": exact_match(preds, refs), "bleu2": bleu2(preds, refs)}


def retention_metrics(crossmodel: list[str], unsplit: list[str], references: list[str]) -> dict:
    """BLEU-2 and exact-match share: CrossModel vs unsplit LLM, and each vs the references."""
    return {"n": len(crossmodel),
            "crossmodel_vs_unsplit": _pair(crossmodel, unsplit),
            "crossmodel_vs_reference": _pair(crossmodel, references),
            "unsplit_vs_reference": _pair(unsplit, references)}
