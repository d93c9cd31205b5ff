"""Generation throughput: KV-cached vs uncached, batched vs one prompt at a time.

    python benchmarks/eval_throughput.py --models t5-small --samples 64 --tokens 60

Every prompt generates exactly ``--tokens`` tokens (min_new_tokens = max_new_tokens), so
the modes do the same amount of decoding; random weights rarely emit EOS, and a trained
model that does would stop earlier (HF ends the loop once every sequence has ended). The
prompts are translate prompts of the test split with the "at rest" action input, as the
evaluation of translation uses them. The CMT's residual is randomly initialised so that it
changes the LLM's output. Slow modes run on the first ``--slow-samples`` prompts only;
every mode's texts are compared with the batched cached ones on the prompts they share.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from common import load_data, machine, model_dirs, peak_memory, print_table, write_json  # noqa: E402

MODES = {  # name: (batched, use_cache, slow)
    "batched, KV cache": (True, True, False),
    "batched, no cache": (True, False, True),
    "one by one, KV cache": (False, True, True),
    "one by one, no cache": (False, False, True),
}


def run_mode(model, prompts: list[str], batched: bool, use_cache: bool, tokens: int, batch: int):
    kw = dict(max_new_tokens=tokens, min_new_tokens=tokens, use_cache=use_cache)
    t0 = time.perf_counter()
    if batched:
        texts = [t for i in range(0, len(prompts), batch) for t in model.generate_text(prompts[i:i + batch], **kw)]
    else:
        texts = [model.generate_text([p], **kw)[0] for p in prompts]
    return texts, time.perf_counter() - t0


def bench_model(name: str, path: str, dataset, args) -> list[dict]:
    from crossllm import CrossModel
    from crossllm.configuration.config import TaskConfig
    from crossllm.tasks.signals import translate_prompt

    model = CrossModel.from_pretrained(path, cmt={"residual_init": "random"}).to(args.device).eval()
    prompts = [translate_prompt(model, TaskConfig(), s.sentence) for s in dataset.split("test")[: args.samples]]
    model.generate_text(prompts[:2], max_new_tokens=2)  # warm-up
    reference, rows = None, []
    for mode, (batched, use_cache, slow) in MODES.items():
        subset = prompts[: args.slow_samples] if slow else prompts
        texts, seconds = run_mode(model, subset, batched, use_cache, args.tokens, args.batch)
        if reference is None:
            reference = texts
        same = texts == reference[: len(texts)]
        rows.append({"model": name, "mode": mode, "samples": len(subset), "s_total": seconds,
                     "s_per_sample": seconds / len(subset), "samples_per_s": len(subset) / seconds,
                     "tokens_per_s": len(subset) * args.tokens / seconds, "same_text": same})
        print_table([rows[-1]], COLUMNS)
    return rows


COLUMNS = ["model", "mode", "samples", "s_total", "s_per_sample", "samples_per_s", "tokens_per_s", "same_text"]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="t5-small", help="comma-separated: t5-small, tiny-t5, smollm2")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--slow-samples", type=int, default=8, help="prompts for the slow modes (all but batched, cached)")
    ap.add_argument("--batch", type=int, default=64, help="prompts per generate call in the batched modes")
    ap.add_argument("--tokens", type=int, default=60)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "crossllm-bench"))
    ap.add_argument("--json", default="benchmarks/results/eval_throughput.json")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    dataset, source = load_data()
    print(f"data: {source}; {machine()}")
    rows = []
    for name, path in model_dirs(args.models.split(","), dataset, Path(args.work)).items():
        rows += bench_model(name, path, dataset, args)
    print()
    print_table(rows, COLUMNS)
    report = {"command": " ".join(sys.argv), "machine": machine(), "tokens": args.tokens, "data": source,
              "rows": rows, **peak_memory()}
    write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
