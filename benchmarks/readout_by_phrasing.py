"""Which part of the chunk decoder a rephrased command breaks: per phrasing, how often its
pointer picks the commanded cube's position and its verb head the commanded verb.

    python benchmarks/readout_by_phrasing.py runs/s0/final --every 3
    python benchmarks/readout_by_phrasing.py runs/s0/final --patterns PATTERN_FILE --by-verb

A checkpoint of a config with ``model.action.chunk_slots`` and ``chunk_verbs`` (the shipped
ones); the execute prompts of every ``--every``-th test sample, in the paper's 9 phrasings and
the canonical one. Prints a table; ``--json PATH`` also writes it. Minutes on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from crossllm.evaluation.checkpoints import run_config_of  # noqa: E402
from crossllm.evaluation.robustness import BASELINE_PATTERN, DEFAULT_PATTERNS, load_patterns, render  # noqa: E402
from crossllm.evaluation.runner import load_eval_dataset  # noqa: E402
from crossllm.model.factory import load_checkpoint  # noqa: E402
from crossllm.tasks import TASKS  # noqa: E402
from crossllm.tasks.signals import SIGNAL_PROMPTS  # noqa: E402
from crossllm.training.checkpoint import read_meta  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="pointer and verb-head accuracy per phrasing of execute")
    parser.add_argument("checkpoint")
    parser.add_argument("--every", type=int, default=3, help="every n-th test sample (default 3: 120 of 360)")
    parser.add_argument("--patterns", help="a pattern file (crossllm eval --patterns); default: the paper's 9")
    parser.add_argument("--by-verb", action="store_true", help="one row per phrasing and commanded verb")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    cfg = run_config_of(read_meta(args.checkpoint))
    model = load_checkpoint(args.checkpoint).eval()
    task = TASKS.get(cfg.task.name)(cfg, load_eval_dataset(cfg, None), model)
    samples = task.samples("test")
    indices = list(range(0, len(samples), args.every))
    patterns = [BASELINE_PATTERN] + (load_patterns(args.patterns) if args.patterns else list(DEFAULT_PATTERNS))
    rows = []
    print(f"| phrasing |{' verb |' if args.by_verb else ''} n | pointer right (%) | verb right (%) |\n"
          f"| --- |{' --- |' if args.by_verb else ''} ---: | ---: | ---: |")
    for pattern in patterns:
        counts: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])  # verb -> n, pointer right, verb right
        for start in range(0, len(indices), 40):
            chunk = indices[start:start + 40]
            batch = task.batch("execute", "test", chunk, None)
            if batch.pointer_target is None or batch.verb_target is None:
                parser.error("this checkpoint's decoder has no pointer and verb head (model.action.chunk_slots, chunk_verbs)")
            prompts = [SIGNAL_PROMPTS["execute"].format(description=render(pattern, samples[i].verb, samples[i].colour,
                                                                           cfg.data.replace_hyphens)) for i in chunk]
            with torch.no_grad():
                readout = model(model.tokenize(prompts), batch.action, logits=False).readout
            pointer_ok = (readout.pointer.argmax(-1).cpu() == batch.pointer_target).tolist()
            verb_ok = (readout.verb.argmax(-1).cpu() == batch.verb_target).tolist()
            for i, p_ok, v_ok in zip(chunk, pointer_ok, verb_ok):
                for key in ((samples[i].verb, "all") if args.by_verb else ("all",)):
                    counts[key][0] += 1
                    counts[key][1] += int(p_ok)
                    counts[key][2] += int(v_ok)
        for key in sorted(counts, key=lambda k: (k == "all", k)):
            n, p_right, v_right = counts[key]
            rows.append({"pattern": pattern, "verb": key, "n": n, "pointer_right": p_right / n, "verb_right": v_right / n})
            print(f"| {pattern} |{f' {key} |' if args.by_verb else ''} {n} | {100 * p_right / n:.1f} "
                  f"| {100 * v_right / n:.1f} |", flush=True)
    result = {"checkpoint": args.checkpoint, "machine": machine(), "rows": rows}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
