"""Time evaluation's translate signal with and without reusing the frozen lower stack's states.

``crossllm eval`` keeps, per token sequence, the states below the split that it has computed
(``CrossModel.lower_states_reused``, ``crossllm/model/lower_memo.py``). The frozen reference's
decoding hands its states to the split model's drafted check, and the check hands the prompts'
states to the trajectory pass. This script runs the translate signal as ``crossllm eval
--signals translate`` does on a first evaluation (the frozen LLM's translations decoded, not read
from the disk cache), with the reuse on and off, alternating in one process so that a drifting
machine slows both alike, and compares texts and scores:

    python benchmarks/eval_reuse.py runs/s0/final --repeats 2 --json out.json

With ``--cached DIR`` the frozen LLM's translations are read from the disk cache in ``DIR`` (a
``CROSSLLM_CACHE``; decoded there first if absent), as every evaluation after the first on a
machine reads them. Both setups then reuse states within the evaluation; they differ in the
states of the cached decoding, put back from disk (``retention._restore_lower_states``) or not
(nor computed ahead, ``_compute_lower_states``: the check runs the lower stack itself).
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=None, help="at most this many samples (default: the whole split)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--json", help="also write the result here")
    ap.add_argument("--cached", metavar="DIR", help="read the frozen LLM's outputs from this cache directory")
    args = ap.parse_args()
    if args.cached:
        import os
        os.environ["CROSSLLM_CACHE"] = args.cached

    import torch

    import crossllm.evaluation.retention as retention
    from crossllm.training.checkpoint import read_meta
    from crossllm.evaluation.checkpoints import run_config_of
    from crossllm.evaluation.runner import Evaluator, load_eval_dataset
    from crossllm.model.factory import load_checkpoint

    torch.set_grad_enabled(False)
    restore, compute = retention._restore_lower_states, retention._compute_lower_states
    if not args.cached:
        retention._cache_file = lambda *a, **k: None  # decode the frozen LLM's outputs every time
    cfg = run_config_of(read_meta(args.checkpoint))
    dataset = load_eval_dataset(cfg, None)
    model = load_checkpoint(args.checkpoint).eval()
    reuse = model.lower_states_reused
    if args.cached:  # fill the cache (a no-op where it holds these outputs and their states)
        Evaluator(model, dataset, cfg, [args.split], ["translate"], limit=args.limit, progress=False).evaluate(model)
    seconds: dict[str, list[float]] = {}
    results: dict[str, tuple] = {}
    for _ in range(args.repeats):
        for name, ctx in (("reused", reuse), ("not_reused", contextlib.nullcontext)):
            if args.cached:  # the memo in both; the cached decoding's states restored or not
                on = name == "reused"
                retention._restore_lower_states = restore if on else (lambda *a, **k: 0)
                retention._compute_lower_states = compute if on else (lambda *a, **k: None)
            else:
                model.lower_states_reused = ctx
            ev = Evaluator(model, dataset, cfg, [args.split], ["translate"], limit=args.limit, progress=False)
            t0 = time.perf_counter()
            out = ev.evaluate(model)
            seconds.setdefault(name, []).append(round(time.perf_counter() - t0, 2))
            run = out.runs[("translate", args.split)]
            results[name] = (run.outputs, [p.tolist() for p in run.predicted], out.scores)
            print(name, seconds[name][-1], flush=True)
    model.lower_states_reused = reuse
    retention._restore_lower_states, retention._compute_lower_states = restore, compute
    (texts_a, traj_a, scores_a), (texts_b, traj_b, scores_b) = results["reused"], results["not_reused"]
    worst = max(abs(x - y) for a, b in zip(traj_a, traj_b) for ra, rb in zip(a, b) for x, y in zip(ra, rb))
    result = {"checkpoint": args.checkpoint, "split": args.split, "samples": len(texts_a),
              "reference": "cached" if args.cached else "decoded", "seconds": seconds,
              "ratio_reused_over_not": [round(a / b, 3) for a, b in zip(seconds["reused"], seconds["not_reused"])],
              "texts_equal": texts_a == texts_b, "trajectories_max_abs_diff_deg": worst,
              "scores": {"reused": scores_a, "not_reused": scores_b}, "machine": machine()}
    print(json.dumps({k: v for k, v in result.items() if k != "scores"}))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
