"""Seconds per training step of a real run, per mode signal, from its ``metrics.jsonl``.

    python benchmarks/step_times.py runs/smollm2-135m [--json out.json]

``crossllm train`` logs the seconds since the start (``time``) at every step, so the time of
step k is time(k) - time(k-1). Steps that ran an evaluation or a probe, or that follow a
resume, are left out (their gap is not a training step). The first epoch is reported apart:
it also fills the lower-stack cache.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path


def step_times(log: Path) -> dict:
    records = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    busy = {r["step"] for r in records if "eval" in r or "probe" in r}  # steps followed by an eval
    steps = [r for r in records if "signal" in r and "time" in r]
    first: dict[str, list[float]] = {}
    later: dict[str, list[float]] = {}
    for prev, cur in zip(steps, steps[1:]):
        if cur["step"] != prev["step"] + 1 or prev["step"] in busy or cur["time"] < prev["time"]:
            continue
        (first if cur["epoch"] <= 1.0 else later).setdefault(cur["signal"], []).append(cur["time"] - prev["time"])
    total = max((r["time"] for r in steps), default=0.0)
    rows = []
    for signal in sorted(set(first) | set(later)):
        a, b = later.get(signal, []), first.get(signal, [])
        rows.append({"signal": signal, "steps": len(a),
                     "median_s": statistics.median(a) if a else None,
                     "first_epoch_median_s": statistics.median(b) if b else None})
    last = steps[-1]["step"] if steps else 0
    return {"log": str(log), "steps": last, "train_time_s": total,
            "s_per_step": total / last if last else None, "signals": rows}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a training output directory (holds metrics.jsonl)")
    ap.add_argument("--json", default=None, help="also write the result here")
    args = ap.parse_args(argv)
    log = Path(args.run) / "metrics.jsonl"
    if not log.is_file():
        sys.exit(f"error: {log} does not exist; pass the directory `crossllm train --out` wrote")
    result = step_times(log)
    result["load_avg_1m_now"] = os.getloadavg()[0]
    print(f"{result['steps']} steps in {result['train_time_s']:.0f} s of training: "
          f"{result['s_per_step']:.2f} s/step overall (evaluations, probes and saves included)")
    print(f"{'signal':<16} {'steps':>5} {'median s':>9} {'first epoch':>12}")
    for r in result["signals"]:
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        print(f"{r['signal']:<16} {r['steps']:>5} {fmt(r['median_s']):>9} {fmt(r['first_epoch_median_s']):>12}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
