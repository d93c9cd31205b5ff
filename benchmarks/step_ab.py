"""Two training setups, one step of each in turn: their step-time ratio on a noisy machine.

    python benchmarks/step_ab.py --config configs/smollm2-135m.yaml --b train.mixed_precision=bf16
    python benchmarks/step_ab.py --config configs/smollm2-135m.yaml --a model.split=15 --b model.split=22
    python benchmarks/step_ab.py --config configs/smollm2-135m.yaml --a-decoder-autograd   # A: the code before crossllm/action/bptt.py
    python benchmarks/step_ab.py --config configs/smollm2-135m.yaml --a-decoder-full-length   # A: every row to the longest

On a shared 2-core machine the matmul rate drifts by up to 2x within minutes (79 and 141 GFLOP/s
half an hour apart on 2026-12-19), so two benchmark runs one after the other compare the
machine as much as the setups. Here setup A and setup B (the same config with their own
``key=value`` overrides) are built in one process, and each signal's steps alternate
A, B, A, B...: both meet the same drift. The reported ratio per signal is the median of the
per-pair ratios B/A, and the mix line weights the medians by the config's signal shares.

Both trainers start from the same seed and draw the same batches. The lower-stack cache is
filled with every training text first, as in ``train_throughput.py`` (the state after epoch
1); where neither setup overrides ``model.*`` they share one cache (the frozen LLM below the
split is the same, and the cache is computed outside any autocast).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine, matmul_rate, timed_steps, write_json  # noqa: E402
from train_throughput import prefill  # noqa: E402


def build(config: str | None, overrides: list[str], out: str):
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    cfg = load_config(config, ["train.device=cpu", f"out={out}", *overrides])
    return Trainer(cfg, progress=False)


def alternate(trainers, signal: str, steps: int, warmup: int) -> tuple[list[list[float]], list[list[float]]]:
    """Wall and CPU seconds of ``steps`` ``train_step`` calls of each trainer, drawing only
    ``signal``, taken in turn after ``warmup`` untimed calls each. Under steal time (a
    hypervisor running other guests on these cores) the CPU seconds are the steadier reading."""
    for t in trainers:
        timed_steps(t, signal, 0, warmup)
    wall: list[list[float]] = [[] for _ in trainers]
    cpu: list[list[float]] = [[] for _ in trainers]
    for _ in range(steps):
        for t, w, c in zip(trainers, wall, cpu):
            (tw,), (tc,) = timed_steps(t, signal, 1, warmup=0)
            w.append(tw)
            c.append(tc)
    return wall, cpu


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="a config file or shipped name (default: crossllm's default)")
    ap.add_argument("--a", action="append", default=[], help="setup A's override key=value (repeatable)")
    ap.add_argument("--b", action="append", default=[], help="setup B's override key=value (repeatable)")
    ap.add_argument("--signal", action="append", default=[], help="signal(s) to time (default: all of the config's)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--a-decoder-autograd", action="store_true",
                    help="setup A differentiates the action decoder with autograd through its loop "
                         "(ActionDecoder.bptt = False), as the code before crossllm/action/bptt.py did")
    ap.add_argument("--a-decoder-full-length", action="store_true",
                    help="setup A runs every row of the action decoder to the batch's longest "
                         "(ActionDecoder.by_length = False), as the code before rows stopped at their length")
    ap.add_argument("--json", default=None, help="also write the result here")
    args = ap.parse_args(argv)
    a = build(args.config, args.a, "/tmp/crossllm-step-ab/a")
    if args.a_decoder_autograd:
        a.model.action_decoder.bptt = False
    if args.a_decoder_full_length:
        a.model.action_decoder.by_length = False
    b = build(args.config, args.b, "/tmp/crossllm-step-ab/b")
    if a.cache is not None:
        prefill(a)
    if b.cache is not None:
        shared = not any(o.startswith("model.") for o in args.a + args.b) and a.cache is not None
        if shared:
            b.cache = a.cache
        else:
            prefill(b)
    shares = dict(a.probs)  # the config's signal mix (alternate() narrows it to one signal at a time)
    signals = args.signal or list(a.signals)
    unknown = sorted(set(signals) - (set(a.signals) & set(b.signals)))
    if unknown:
        sys.exit(f"error: signal(s) {unknown} are not in this config; valid: {', '.join(a.signals)}")
    rate = matmul_rate()
    a_setup = (args.a + (["ActionDecoder.bptt=False"] if args.a_decoder_autograd else [])
               + (["ActionDecoder.by_length=False"] if args.a_decoder_full_length else []))
    print(f"{a.cfg.model.llm}, batch {a.cfg.train.batch_size}; A: {a_setup or 'the config'}; B: {args.b}; "
          f"fp32 matmul rate {rate / 1e9:.1f} GFLOP/s; {machine()}")
    print(f"{'signal':<16} {'A s/step':>9} {'B s/step':>9} {'B/A':>6} {'A CPU s':>8} {'B CPU s':>8} {'B/A CPU':>8}")
    rows = []
    pair_ratio = lambda xs, ys: statistics.median(y / x for x, y in zip(xs, ys))  # noqa: E731
    for signal in signals:
        (ta, tb), (ca, cb) = alternate([a, b], signal, args.steps, args.warmup)
        rows.append({"signal": signal, "a_s_per_step": statistics.median(ta), "b_s_per_step": statistics.median(tb),
                     "ratio": pair_ratio(ta, tb), "a_times": ta, "b_times": tb,
                     "a_cpu_s_per_step": statistics.median(ca), "b_cpu_s_per_step": statistics.median(cb),
                     "cpu_ratio": pair_ratio(ca, cb), "a_cpu_times": ca, "b_cpu_times": cb})
        r = rows[-1]
        print(f"{signal:<16} {r['a_s_per_step']:>9.3f} {r['b_s_per_step']:>9.3f} {r['ratio']:>6.3f} "
              f"{r['a_cpu_s_per_step']:>8.3f} {r['b_cpu_s_per_step']:>8.3f} {r['cpu_ratio']:>8.3f}")
    share = {s: float(p) for s, p in shares.items() if s in signals}
    total = sum(share.values()) or 1.0
    keys = ("a_s_per_step", "b_s_per_step", "a_cpu_s_per_step", "b_cpu_s_per_step")
    mix = {k: sum(share[r["signal"]] * r[k] for r in rows) / total for k in keys}
    print(f"{'mix':<16} {mix['a_s_per_step']:>9.3f} {mix['b_s_per_step']:>9.3f} "
          f"{mix['b_s_per_step'] / mix['a_s_per_step']:>6.3f} {mix['a_cpu_s_per_step']:>8.3f} "
          f"{mix['b_cpu_s_per_step']:>8.3f} {mix['b_cpu_s_per_step'] / mix['a_cpu_s_per_step']:>8.3f}")
    print(f"fp32 matmul rate after the steps {matmul_rate() / 1e9:.1f} GFLOP/s")
    report = {"command": " ".join(sys.argv), "machine": machine(), "matmul_flops_per_s_before": rate,
              "llm": a.cfg.model.llm, "batch": a.cfg.train.batch_size, "a": a_setup, "b": args.b,
              "signals": rows, "mix": mix}
    if args.json:
        write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
