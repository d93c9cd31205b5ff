"""Training throughput per mode signal: s/step, samples/s, FLOPs per step and the FLOP floor.

    python benchmarks/train_throughput.py --models t5-small,tiny-t5,smollm2 --batch 64 --steps 5

For each model a real ``Trainer`` runs ``train_step`` on one signal at a time (the batch
and its content come from the trainer's own sampler). Timings are steady state: the lower
stack cache is first filled with every training text (what the first epoch does; its
one-off cost is reported as ``prefill_s``), then ``--steps`` steps per signal are timed
after one warm-up step and the median is taken. One more step per signal runs under
``torch.utils.flop_counter.FlopCounterMode``; the FLOP floor is those FLOPs at this
machine's measured fp32 matmul rate, ``ratio`` = median step time / floor and
``ratio_best`` = fastest step / floor (on a shared machine the fastest step is the one
least slowed by other processes). The rate is measured before and after the steps and the
higher reading is used: a low reading (one taken as the data set's loading winds down read
112 GFLOP/s where the same machine reads 155–174) would make every ratio look better. The
paper's signal mix (3/4 translate) gives the mix line: sum over signals of p · s/step.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from common import (FlopCount, load_data, machine, matmul_rate, median, model_dirs, peak_memory,  # noqa: E402
                    print_table, timed_steps, write_json)


def prefill(trainer) -> float:
    """Run every training text of every signal (all description variants) through the cache."""
    task, b = trainer.task, trainer.cfg.train.batch_size
    n = len(task.samples("train"))
    t0 = time.perf_counter()
    for signal in trainer.signals:
        for variant in range(task.variant_count("train")):
            for start in range(0, n, b):
                idx = list(range(start, min(n, start + b)))
                batch = task.batch(signal, "train", idx, None, variant=variant)
                trainer.cache(trainer.model.tokenize(batch.prompts, batch.targets,
                                                     max_len=trainer.cfg.data.max_language_tokens))
                if batch.hidden_targets is not None:
                    trainer.cache(trainer.model.tokenize(batch.hidden_targets,
                                                         max_len=trainer.cfg.data.max_language_tokens))
    return time.perf_counter() - t0


def time_signal(trainer, signal: str, steps: int) -> dict:
    wall, cpu = timed_steps(trainer, signal, steps)
    with FlopCount() as fc:
        trainer.train_step()
    return {"s_per_step": median(wall), "s_per_step_min": min(wall), "cpu_s_per_step": median(cpu),
            "flops": fc.total, "steps": steps}


def bench_model(name: str, path: str, dataset, source: str, args, rate: float) -> dict:
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    with tempfile.TemporaryDirectory() as out:
        overrides = [f"model.llm={path}", f"train.batch_size={args.batch}", f"train.device={args.device}", f"out={out}",
                     f"data.source={source}"] + args.set
        cfg = load_config(None, overrides)
        t0 = time.perf_counter()
        trainer = Trainer(cfg, dataset=dataset, progress=False)
        load_s = time.perf_counter() - t0
        fill_s = prefill(trainer) if trainer.cache is not None else 0.0
        mix = cfg.task.probabilities()
        rows = []
        for signal in trainer.signals:
            r = time_signal(trainer, signal, args.steps)
            rows.append(with_floor({"model": name, "signal": signal, **r,
                                    "samples_per_s": args.batch / r["s_per_step"], "gflop": r["flops"] / 1e9}, rate))
            print_table([rows[-1]], COLUMNS)
        mixed = lambda key: sum(mix[r["signal"]] * r[key] for r in rows)  # noqa: E731
        step, flops = mixed("s_per_step"), mixed("flops")
        rows.append(with_floor({"model": name, "signal": "paper mix", "s_per_step": step,
                                "s_per_step_min": mixed("s_per_step_min"), "cpu_s_per_step": mixed("cpu_s_per_step"),
                                "samples_per_s": args.batch / step, "flops": flops, "gflop": flops / 1e9}, rate))
        return {"model": name, "path": path, "load_s": load_s, "prefill_s": fill_s,
                "cache_entries": len(trainer.cache.entries) if trainer.cache is not None else 0, "rows": rows}


def with_floor(row: dict, rate: float) -> dict:
    """``row`` with its FLOP floor at ``rate`` and the step times against it."""
    floor = row["flops"] / rate
    return {**row, "floor_s": floor, "ratio": row["s_per_step"] / floor, "ratio_best": row["s_per_step_min"] / floor}


COLUMNS = ["model", "signal", "s_per_step", "s_per_step_min", "cpu_s_per_step", "samples_per_s", "gflop", "floor_s",
           "ratio", "ratio_best"]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="t5-small,tiny-t5,smollm2", help="comma-separated: t5-small, tiny-t5, smollm2")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=5, help="timed steps per signal (median reported)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"],
                    help="train.device; on cuda the matmul rate is the GPU's fp32 one and the fused LSTM is not counted")
    ap.add_argument("--set", action="append", default=[], help="extra config override key=value (repeatable)")
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "crossllm-bench"),
                    help="where the random-weight t5-small model is written (reused)")
    ap.add_argument("--json", default="benchmarks/results/train_throughput.json")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    dataset, source = load_data()
    rate = matmul_rate(device=args.device)
    print(f"data: {source}; fp32 matmul rate {rate / 1e9:.1f} GFLOP/s; {machine()}")
    results = []
    for name, path in model_dirs(args.models.split(","), dataset, Path(args.work)).items():
        results.append(bench_model(name, path, dataset, source, args, rate))
    readings = [rate, matmul_rate(device=args.device)]
    rate = max(readings)
    print(f"fp32 matmul rate after the steps {readings[1] / 1e9:.1f} GFLOP/s; the floors use {rate / 1e9:.1f}")
    for m in results:
        m["rows"] = [with_floor(r, rate) for r in m["rows"]]
    print()
    print_table([r for m in results for r in m["rows"]], COLUMNS)
    report = {"command": " ".join(sys.argv), "machine": machine(), "matmul_flops_per_s": rate,
              "matmul_flops_per_s_readings": readings,
              "batch": args.batch, "data": source, "models": results, **peak_memory()}
    write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
