"""Mean and spread over seeds of the headline figures, from ``crossllm eval`` outputs.

    python benchmarks/seed_table.py runs/s0/eval/metrics.json runs/s1/... runs/s2/... [--labels "seed 0,seed 1,seed 2"]
    python benchmarks/seed_table.py runs/s0/eval/metrics.json,runs/s0/eval-translate/metrics.json ...

One argument per seed; comma-joined files of one seed (separate ``crossllm eval`` runs, e.g.
translate alone) are merged, later files adding the signals the earlier ones lack. Prints a
Markdown table: one row per figure of ``crossllm/evaluation/headline.py``, the per-seed values,
mean and (max - min). docs/results.md renders the same rows from results/ (scripts/results.py).
"""
from __future__ import annotations

import argparse
import json

from crossllm.evaluation.headline import ROWS, cell, value


def _merged(files: list[str]) -> dict:
    out: dict = {}
    for f in files:
        for key, v in json.loads(open(f).read()).items():
            if out.get(key) is None:
                out[key] = v
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="mean and spread over seeds of crossllm eval's figures")
    parser.add_argument("paths", nargs="+", help="one metrics.json per seed (comma-join several of one seed)")
    parser.add_argument("--labels", help="column names, comma-separated (default: seed 0, seed 1, ...)")
    args = parser.parse_args(argv)
    paths = args.paths
    labels = args.labels.split(",") if args.labels else [f"seed {i}" for i in range(len(paths))]
    if len(labels) != len(paths):
        parser.error(f"--labels names {len(labels)} columns for {len(paths)} seeds")
    metrics = [_merged(p.split(",")) for p in paths]
    print("| figure | " + " | ".join(labels) + " | mean | spread |")
    print("|---|" + "---:|" * (len(paths) + 2))
    for row in ROWS:
        vals = [value(row, m) for m in metrics]
        nums = [v for v in vals if isinstance(v, (int, float))]
        full = len(nums) == len(vals) and nums
        mean = cell(row, sum(nums) / len(nums)) if full else ""
        spread = cell(row, max(nums) - min(nums)) if full else ""
        print(f"| {row.label} | " + " | ".join(cell(row, v) for v in vals) + f" | {mean} | {spread} |")


if __name__ == "__main__":
    main()
