"""The action decoder alone: forward + backward with the hand-written BPTT against autograd.

    python benchmarks/decoder_bptt.py --batch 64 --batch 16 --pairs 10

PTAE's decoder at the shipped size (context 512, 30 vision + 10 joints, 2 x 256), 84 steps,
an MSE on its output. The two setups alternate in one process (``ActionDecoder.bptt`` True
and False), so a drifting machine slows both alike; the ratios are medians of per-pair
ratios. Wall and CPU seconds of the whole forward + backward, and the forward alone.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, matmul_rate, write_json  # noqa: E402

from crossllm.schema import ActionConfig  # noqa: E402

VISION, JOINTS = ActionConfig.vision_dim, ActionConfig.joint_dim  # NICO's per-step features


def one(decoder, bptt: bool, batch: int, steps: int) -> tuple[float, float, float]:
    """(wall, CPU, forward wall) seconds of one forward + backward."""
    decoder.bptt = bptt
    context = torch.randn(batch, decoder.init_state.in_features, requires_grad=True)
    first, vision = torch.randn(batch, JOINTS).tanh(), torch.randn(batch, steps + 1, VISION)
    target = torch.randn(batch, steps, JOINTS).tanh()
    c0, t0 = time.process_time(), time.perf_counter()
    y = decoder(context, first, vision, steps)
    t1 = time.perf_counter()
    torch.nn.functional.mse_loss(y, target).backward()
    return time.perf_counter() - t0, time.process_time() - c0, t1 - t0


def main(argv: list[str] | None = None) -> dict:
    from crossllm.action import ActionDecoder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, action="append", default=[], help="rows (repeatable; default 64 and 16)")
    ap.add_argument("--steps", type=int, default=84)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    decoder = ActionDecoder(512, VISION, JOINTS)
    rate = matmul_rate()
    print(f"fp32 matmul rate {rate / 1e9:.1f} GFLOP/s; {machine()}")
    rows = []
    for batch in args.batch or [64, 16]:
        for bptt in (False, True):  # warm-up
            one(decoder, bptt, batch, args.steps)
        runs = {False: [], True: []}
        for _ in range(args.pairs):
            for bptt in (False, True):
                runs[bptt].append(one(decoder, bptt, batch, args.steps))
        med = {b: [statistics.median(r[i] for r in runs[b]) for i in range(3)] for b in runs}
        ratio = lambda i: statistics.median(n[i] / o[i] for o, n in zip(runs[False], runs[True]))  # noqa: E731
        row = {"batch": batch, "steps": args.steps, "autograd_s": med[False][0], "bptt_s": med[True][0],
               "autograd_cpu_s": med[False][1], "bptt_cpu_s": med[True][1],
               "autograd_forward_s": med[False][2], "bptt_forward_s": med[True][2],
               "ratio": ratio(0), "cpu_ratio": ratio(1)}
        rows.append(row)
        print(f"batch {batch}: autograd {row['autograd_s'] * 1e3:.0f} ms (CPU {row['autograd_cpu_s'] * 1e3:.0f}, "
              f"forward {row['autograd_forward_s'] * 1e3:.0f}), BPTT {row['bptt_s'] * 1e3:.0f} ms "
              f"(CPU {row['bptt_cpu_s'] * 1e3:.0f}, forward {row['bptt_forward_s'] * 1e3:.0f}); "
              f"ratio {row['ratio']:.3f}, CPU {row['cpu_ratio']:.3f}")
    report = {"command": " ".join(sys.argv), "machine": machine(), "matmul_flops_per_s_before": rate,
              "matmul_flops_per_s_after": matmul_rate(), "rows": rows}
    if args.json:
        write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
