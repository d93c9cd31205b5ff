"""Is the frozen LLM's greedy text the same whatever the batch shape? SmolLM2 (shipped config's
LLM), 60 translate prompts of CLANT's test split (every 6th), 128 new tokens, decoded with 48 and
with 12 rows in flight (crossllm's greedy loop, as evaluation does), in bf16 and in fp32.
Measured 2026-12-19 on a Zen 4 machine: bf16 25 of 60 identical, fp32 60 of 60 (selfcheck.json).

    python benchmarks/results/bf16-2026-12-19/selfcheck.py
"""
import json
import time
from pathlib import Path

from crossllm.configuration.config import load_config
from crossllm.evaluation.retention import _generate_unsplit_batched
from crossllm.evaluation.runner import load_eval_dataset
from crossllm.evaluation.signals_eval import task_batch
from crossllm.model.factory import build_model
from crossllm.tasks import TASKS

out = {}
for dtype in ("bfloat16", "float32"):
    cfg = load_config("configs/smollm2-135m.yaml", [f"model.dtype={dtype}"])
    model = build_model(cfg.model).eval()
    ds = load_eval_dataset(cfg, None)
    task = TASKS.get(cfg.task.name)(cfg, ds, model)
    prompts = list(task_batch(task, "translate", "test", list(range(0, 360, 6))).prompts)
    t = time.perf_counter()
    a = _generate_unsplit_batched(model, prompts, 128, 48, False, "48 rows")[0]
    b = _generate_unsplit_batched(model, prompts, 128, 12, False, "12 rows")[0]
    out[dtype] = sum(x == y for x, y in zip(a, b))
    print(f"{dtype}: identical with 48 and 12 rows in flight: {out[dtype]}/{len(a)} ({time.perf_counter() - t:.0f} s)")
(Path(__file__).parent / "selfcheck.json").write_text(json.dumps(out) + "\n")
