"""How precisely a checkpoint draws each of the data set's motions in execute: per action code,
the FK judge's successful share, the hand's largest distance from the recorded path, and the
joint whose error is largest, with its target and prediction in the normalised range [-1, 1].

    python benchmarks/execute_by_action.py runs/s0/final

A prediction at ±1.000 where the target is well inside the range is a joint held at its bound
(a saturated tanh: docs/recipe.md, "Drawing the motion"). The canonical commands of the test
split (``--split train`` for the training split; ``--every n``: every n-th sample). Prints a
table; ``--json PATH`` also writes it. About a minute on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from crossllm.evaluation.checkpoints import run_config_of  # noqa: E402
from crossllm.evaluation.judge import SampleContext  # noqa: E402
from crossllm.evaluation.runner import load_eval_dataset  # noqa: E402
from crossllm.evaluation.signals_eval import make_judge, run_signal  # noqa: E402
from crossllm.model.factory import load_checkpoint  # noqa: E402
from crossllm.tasks import TASKS  # noqa: E402
from crossllm.training.checkpoint import read_meta  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="execute's precision per action code (FK judge, worst joint)")
    parser.add_argument("checkpoint")
    parser.add_argument("--split", default="test", choices=("train", "test"))
    parser.add_argument("--every", type=int, default=1, help="every n-th sample of the split (default 1: all)")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    cfg = run_config_of(read_meta(args.checkpoint))
    model = load_checkpoint(args.checkpoint).eval()
    dataset = load_eval_dataset(cfg, None)
    task = TASKS.get(cfg.task.name)(cfg, dataset, model)
    judge, why = make_judge(dataset)
    if judge is None:
        parser.error(f"no FK judge for this data set: {why}")
    samples = task.samples(args.split)
    indices = list(range(0, len(samples), max(1, args.every)))
    run = run_signal(model, task, "execute", args.split, indices, 48, language=False, progress=False)
    joints = model.normalizers.joints
    by_code: dict[str, list[tuple]] = defaultdict(list)
    for predicted, target, i in zip(run.predicted, run.target, indices):
        verdict = judge.judge(predicted, SampleContext(samples[i].action))
        error = np.abs(predicted[:len(target)] - target)
        step, joint = np.unravel_index(error.argmax(), error.shape)
        by_code[samples[i].action].append((verdict.successful, verdict.max_dev_m * 100, float(error[step, joint]),
                                           int(joint), float(joints.transform(target)[step, joint]),
                                           float(joints.transform(predicted[:len(target)])[step, joint])))
    rows = []
    print("| action | n | successful (%) | hand off the path, max (cm) | worst joint | its error (deg) "
          "| target / prediction (normalised) |\n| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for code in sorted(by_code):
        got = by_code[code]
        worst = max(got, key=lambda g: g[2])
        row = {"action": code, "n": len(got), "successful": float(np.mean([g[0] for g in got])),
               "max_dev_cm": max(g[1] for g in got), "worst_joint": worst[3], "worst_error_deg": worst[2],
               "target_norm": worst[4], "predicted_norm": worst[5]}
        rows.append(row)
        print(f"| {code} | {row['n']} | {100 * row['successful']:.1f} | {row['max_dev_cm']:.2f} | {worst[3]} "
              f"| {worst[2]:.1f} | {worst[4]:+.3f} / {worst[5]:+.3f} |", flush=True)
    result = {"checkpoint": args.checkpoint, "split": args.split, "machine": machine(), "rows": rows}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
