"""The action decoder alone, forward + backward, two setups in turn.

    python benchmarks/decoder_bptt.py --batch 64 --batch 16 --pairs 10                  # A autograd, B the hand-written BPTT
    python benchmarks/decoder_bptt.py --compare by-length --batch 64 --batch 16 --pairs 20   # A every row to the longest, B rows stop at their length

PTAE's decoder at the shipped size (context 512, 30 vision + 10 joints, 2 x 256), an MSE on
its output. ``--compare bptt``: 84 steps for every row, ``ActionDecoder.bptt`` False (A) and
True (B). ``--compare by-length``: each pair draws its rows' lengths from the training
split's actions (CLANT where it is found, else the synthetic set), runs the longest's steps
and masks the loss to each row's own, as training does; ``ActionDecoder.by_length`` False (A)
and True (B), both with the hand-written backward. The setups alternate in one process, so a
drifting machine slows both alike; the ratios are medians of per-pair ratios B/A. Wall and
CPU seconds of the whole forward + backward, and the forward alone.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_data, machine, matmul_rate, write_json  # noqa: E402

from crossllm.configuration.schema import ActionConfig  # noqa: E402

VISION, JOINTS = ActionConfig.vision_dim, ActionConfig.joint_dim  # NICO's per-step features
SETUPS = {"bptt": ("bptt", "autograd through the loop", "the hand-written backward"),
          "by-length": ("by_length", "every row to the longest", "rows stop at their length")}


def one(decoder, attr: str, value: bool, lengths: torch.Tensor) -> tuple[float, float, float]:
    """(wall, CPU, forward wall) seconds of one forward + backward over rows of ``lengths`` steps."""
    setattr(decoder, attr, value)
    batch, steps = len(lengths), int(lengths.max())
    torch.manual_seed(steps)
    context = torch.randn(batch, decoder.init_state.in_features, requires_grad=True)
    first, vision = torch.randn(batch, JOINTS).tanh(), torch.randn(batch, steps + 1, VISION)
    target = torch.randn(batch, steps, JOINTS).tanh()
    mask = (torch.arange(steps)[None] < lengths[:, None]).unsqueeze(-1).float()
    c0, t0 = time.process_time(), time.perf_counter()
    y = decoder(context, first, vision, steps, lengths)
    t1 = time.perf_counter()
    ((y - target).square() * mask).sum().div(mask.sum()).backward()
    return time.perf_counter() - t0, time.process_time() - c0, t1 - t0


def main(argv: list[str] | None = None) -> dict:
    from crossllm.action.lstm import ActionDecoder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", choices=sorted(SETUPS), default="bptt")
    ap.add_argument("--batch", type=int, action="append", default=[], help="rows (repeatable; default 64 and 16)")
    ap.add_argument("--steps", type=int, default=84, help="--compare bptt: every row's steps")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    attr, a_name, b_name = SETUPS[args.compare]
    torch.manual_seed(0)
    decoder = ActionDecoder(512, VISION, JOINTS)
    source = None
    if args.compare == "by-length":
        dataset, source = load_data()
        pool = torch.tensor([len(s.joints) - 1 for s in dataset.split("train")])  # the decoder's steps per row
    rate = matmul_rate()
    print(f"A: {a_name}; B: {b_name}; fp32 matmul rate {rate / 1e9:.1f} GFLOP/s; {machine()}")
    rows = []
    for batch in args.batch or [64, 16]:
        draws = torch.Generator().manual_seed(batch)
        draw = ((lambda: torch.full((batch,), args.steps)) if source is None  # noqa: E731
                else (lambda: pool[torch.randint(len(pool), (batch,), generator=draws)]))
        lengths = draw()
        for value in (False, True):  # warm-up
            one(decoder, attr, value, lengths)
        runs = {False: [], True: []}
        for _ in range(args.pairs):
            lengths = draw()
            for value in (False, True):
                runs[value].append(one(decoder, attr, value, lengths))
        setattr(decoder, attr, True)
        med = {v: [statistics.median(r[i] for r in runs[v]) for i in range(3)] for v in runs}
        ratio = lambda i: statistics.median(n[i] / o[i] for o, n in zip(runs[False], runs[True]))  # noqa: E731
        row = {"batch": batch, "a_s": med[False][0], "b_s": med[True][0], "a_cpu_s": med[False][1],
               "b_cpu_s": med[True][1], "a_forward_s": med[False][2], "b_forward_s": med[True][2],
               "ratio": ratio(0), "cpu_ratio": ratio(1)}
        rows.append(row)
        print(f"batch {batch}: A {row['a_s'] * 1e3:.0f} ms (CPU {row['a_cpu_s'] * 1e3:.0f}, "
              f"forward {row['a_forward_s'] * 1e3:.0f}), B {row['b_s'] * 1e3:.0f} ms "
              f"(CPU {row['b_cpu_s'] * 1e3:.0f}, forward {row['b_forward_s'] * 1e3:.0f}); "
              f"ratio {row['ratio']:.3f}, CPU {row['cpu_ratio']:.3f}")
    report = {"command": " ".join(sys.argv), "machine": machine(), "compare": args.compare, "a": a_name,
              "b": b_name, "lengths_from": source, "steps": args.steps if source is None else None,
              "matmul_flops_per_s_before": rate, "matmul_flops_per_s_after": matmul_rate(), "rows": rows}
    if args.json:
        write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
