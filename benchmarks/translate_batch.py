"""Time one translate batch of ``crossllm eval`` on a checkpoint: the split model's generation.

Takes the batch the evaluation runs first (the test split's ``--batch`` longest prompts,
chat-templated where the recipe says so) and a token budget (the longest reference + margin,
at most 2 × data.max_language_tokens; with ``--per-row`` each prompt's own reference + margin,
as ``crossllm eval`` sizes it since 2026-12-20), generates once to warm up, then
times one ``generate_text`` call. ``--save`` writes the texts, so that two code versions can
be compared on the same prompts (run the older one with PYTHONPATH set to its checkout):

    python benchmarks/translate_batch.py runs/s0/final --save /tmp/new.json
    PYTHONPATH=/tmp/old python benchmarks/translate_batch.py runs/s0/final --save /tmp/old.json

``--cache both --repeats 2`` times the greedy loop's preallocated KV cache against HF's
``DynamicCache`` (which appends by ``torch.cat``) in one process, alternating, and checks
that the texts are equal. ``--unsplit`` times the frozen LLM's own outputs (the retention
reference, ``generate_unsplit``) through HF's ``generate`` and through crossllm's greedy loop
instead, and checks that they are equal. ``--refill both`` times calls of ``--call-size`` prompts
one after another against one call that keeps that many rows in flight and gives each
finished row's slot to the next prompt (continuous batching), and checks the texts.
``--drafts`` adds, per ``--call-size``, one call given the frozen LLM's own outputs as drafts
(what ``crossllm eval`` does for translate: ``crossllm/adapters/drafted.py``); those outputs
are generated first, in the same process, and timed apart (``reference_seconds``).
``--prefix`` times the frozen LLM's outputs as the evaluation computes them (one call with
``--call-size`` rows in flight) with the prompts' shared prefix run once and with it run in every
prefill (``greedy.SHARED_PREFIX_MIN`` out of reach), alternating, and checks the texts.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402


def _emit(result: dict, path: str | None) -> None:
    print(json.dumps(result))
    if path:
        Path(path).write_text(json.dumps(result, indent=1), encoding="utf-8")


@contextlib.contextmanager
def _hf_generate():
    """Send the adapters' plain greedy decoding to HF's ``generate`` instead of crossllm's loop."""
    import crossllm.adapters.base as base

    own = base.plain_greedy
    base.plain_greedy = lambda llm, kwargs: False
    try:
        yield
    finally:
        base.plain_greedy = own


def _part(tokens, start: int, size: int, n: int):
    """The budget(s) of prompts ``start`` .. ``start + size`` of ``n``."""
    from crossllm.adapters.budgets import take_budgets

    return take_budgets(tokens, range(start, min(n, start + size)))


def _time_prefix(model, prompts: list[str], tokens, size: int, repeats: int) -> dict:
    import crossllm.adapters.greedy as greedy
    from crossllm.evaluation.retention import _generate_unsplit_batched

    share = greedy.SHARED_PREFIX_MIN
    seconds, outputs = {}, {}
    for _ in range(repeats):
        for name, least in (("prefix_shared", share), ("prefix_in_every_prefill", 10 ** 9)):
            greedy.SHARED_PREFIX_MIN = least
            try:
                t0 = time.perf_counter()
                outputs[name] = _generate_unsplit_batched(model, prompts, tokens, size, False, "")[0]
                seconds.setdefault(name, []).append(round(time.perf_counter() - t0, 2))
            finally:
                greedy.SHARED_PREFIX_MIN = share
    tokenized = model.tokenizer(prompts)["input_ids"]
    common = next((i for i in range(min(map(len, tokenized))) if len({row[i] for row in tokenized}) > 1), 0)
    return {"reference_seconds": seconds, "texts_equal": outputs["prefix_shared"] == outputs["prefix_in_every_prefill"],
            "prompt_tokens": sum(map(len, tokenized)), "shared_prefix_tokens": common}


def _time_unsplit(model, prompts: list[str], tokens, size: int, repeats: int) -> dict:
    from crossllm.evaluation.retention import generate_unsplit

    seconds, outputs = {}, {}
    for _ in range(repeats):
        for name, ctx in (("hf_generate", _hf_generate), ("crossllm_loop", contextlib.nullcontext)):
            with ctx():
                t0 = time.perf_counter()
                outputs[name] = [t for i in range(0, len(prompts), size)
                                 for t in generate_unsplit(model, prompts[i:i + size], _part(tokens, i, size, len(prompts)))]
                seconds.setdefault(name, []).append(round(time.perf_counter() - t0, 2))
    return {"unsplit_seconds": seconds, "unsplit_texts_equal": outputs["hf_generate"] == outputs["crossllm_loop"]}


@contextlib.contextmanager
def _kv_cache(kind: str):
    """Run crossllm's greedy loop on HF's concatenating DynamicCache (``dynamic``) or its own."""
    import crossllm.adapters.greedy as greedy

    own = greedy.preallocated_cache
    if kind == "dynamic":
        from transformers import DynamicCache
        greedy.preallocated_cache = lambda config, capacity: DynamicCache(config=config)
    try:
        yield
    finally:
        greedy.preallocated_cache = own


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--tokens", type=int, default=0, help="0: the evaluation's budget")
    ap.add_argument("--save", help="write the generated texts here (JSON list)")
    ap.add_argument("--cache", choices=["preallocated", "dynamic", "both"], default="preallocated",
                    help="the KV cache of crossllm's greedy loop: its own, HF's DynamicCache, or both in turn")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--call-size", default="",
                    help="comma-separated rows per generate call, e.g. 32,96: the --batch prompts are "
                         "generated in calls of that many rows, each size in turn (the eval's --batch)")
    ap.add_argument("--refill", choices=["off", "both", "only"], default="off",
                    help="per --call-size: calls of that many prompts one after another (off), one call that "
                         "keeps that many rows in flight and refills finished rows' slots (only), or both")
    ap.add_argument("--unsplit", action="store_true",
                    help="time the frozen LLM's own outputs: HF's generate vs crossllm's greedy loop")
    ap.add_argument("--drafts", action="store_true",
                    help="also time one call per --call-size with the frozen LLM's outputs as drafts")
    ap.add_argument("--prefix", action="store_true",
                    help="time the frozen LLM's outputs with the prompts' shared prefix run once and in every prefill")
    ap.add_argument("--per-row", action="store_true",
                    help="each prompt's budget is its own reference + the margin, as `crossllm eval` sizes it "
                         "(default: the longest reference's for all, the earlier evaluation's budget)")
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()

    import torch

    from crossllm.training.checkpoint import read_meta
    from crossllm.evaluation.checkpoints import run_config_of
    from crossllm.evaluation.runner import load_eval_dataset
    from crossllm.evaluation.signals_eval import length_order, stop_kwargs, token_budgets
    from crossllm.model.factory import load_checkpoint
    from crossllm.tasks.signals import translate_prompt

    torch.set_grad_enabled(False)
    cfg = run_config_of(read_meta(args.checkpoint))
    dataset = load_eval_dataset(cfg, None)
    model = load_checkpoint(args.checkpoint).eval()
    samples = dataset.split("test")
    prompts = [translate_prompt(model, cfg.task, s.sentence) for s in samples]
    order = length_order(model, prompts)[: args.batch]
    prompts = [prompts[r] for r in order]
    cap = 2 * cfg.data.max_language_tokens
    tokens = args.tokens or (token_budgets(model, [samples[r].translation for r in order], cap) if args.per_row
                             else max(token_budgets(model, [s.translation for s in samples], cap)))
    kw = stop_kwargs(model)
    model.generate_text(prompts[:2], max_new_tokens=2, **kw)  # warm-up
    seconds, outputs = {}, {}
    kinds = ["dynamic", "preallocated"] if args.cache == "both" else [args.cache]
    sizes = [int(c) for c in args.call_size.split(",")] if args.call_size else [len(prompts)]
    if args.prefix:
        _emit({"checkpoint": args.checkpoint, "prompts": len(prompts), "per_row_budget": args.per_row,
               **_time_prefix(model, prompts, tokens, max(sizes), args.repeats), "machine": machine()}, args.json)
        return
    if args.unsplit:
        _emit({"checkpoint": args.checkpoint, "prompts": len(prompts), "max_new_tokens": tokens,
               **_time_unsplit(model, prompts, tokens, max(sizes), args.repeats), "machine": machine()}, args.json)
        return
    runs = [(kind, size, refill) for kind in kinds for size in sizes
            for refill in {"off": (False,), "both": (False, True), "only": (True,)}[args.refill]]
    for _ in range(args.repeats):
        for kind, size, refill in runs:
            name = (kind if len(sizes) == 1 else f"{kind}/{size}") + ("/refill" if refill else "")
            with _kv_cache(kind):
                t0 = time.perf_counter()
                if refill:
                    outputs[name] = model.generate_text(prompts, max_new_tokens=tokens, batch_size=size, **kw)
                else:
                    outputs[name] = [t for i in range(0, len(prompts), size)
                                     for t in model.generate_text(prompts[i:i + size],
                                                                  max_new_tokens=_part(tokens, i, size, len(prompts)), **kw)]
                seconds.setdefault(name, []).append(round(time.perf_counter() - t0, 2))
    extra = {}
    if args.drafts:
        from crossllm.evaluation.retention import _unsplit_with_ids

        t0 = time.perf_counter()
        reference, drafts = _unsplit_with_ids(model, prompts, tokens, max(sizes), None)
        extra["reference_seconds"] = round(time.perf_counter() - t0, 2)
        for _ in range(args.repeats):
            for size in sizes:
                name = f"{size}/drafts"
                t0 = time.perf_counter()
                outputs[name] = model.generate_text(prompts, max_new_tokens=tokens, batch_size=size, drafts=drafts, **kw)
                seconds.setdefault(name, []).append(round(time.perf_counter() - t0, 2))
        extra["identical_to_reference"] = sum(a == b for a, b in zip(outputs[name], reference))
    texts = list(outputs.values())[-1]
    lengths = [len(model.tokenizer(t, add_special_tokens=False)["input_ids"]) for t in texts]
    result = {"checkpoint": args.checkpoint, "prompts": len(prompts), "max_new_tokens": tokens,
              "seconds": seconds if len(seconds) > 1 or args.repeats > 1 else next(iter(seconds.values()))[0],
              "texts_equal": len({json.dumps(o) for o in outputs.values()}) == 1,
              "output_tokens_max": max(lengths), "output_tokens_mean": round(sum(lengths) / len(lengths), 1),
              **extra, "machine": machine()}
    _emit(result, args.json)
    if args.save:
        Path(args.save).write_text(json.dumps(texts), encoding="utf-8")


if __name__ == "__main__":
    main()
