"""The action encoder alone, forward + backward, 20 rows of CLANT's lengths (16 + the null
baseline's at-rest rows): oneDNN's fused LSTM on and off, and more length groups (MIN_GROUP).
Medians of 12 calls, in ms.   python benchmarks/results/profile-2026-12-21/encoder_variants.py"""
import time

import torch

import crossllm.action.lstm as A

torch.manual_seed(0)
enc = A.ActionEncoder(40, 256, 2)
lengths = torch.tensor([85, 85, 85, 60, 60, 60, 60, 60, 50, 40, 40, 40, 40, 40, 40, 40, 85, 60, 50, 40])
x = torch.randn(len(lengths), 85, 40)


def step():
    enc(x, lengths).sum().backward()


def median_ms(n=12):
    step()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t)
    return sorted(ts)[n // 2] * 1e3


for _ in range(3):
    on = median_ms()
    with torch.backends.mkldnn.flags(enabled=False):
        off = median_ms()
    print(f"oneDNN on {on:.1f} ms, off {off:.1f} ms")
for _ in range(2):
    for group in (16, 6, 3):
        A.MIN_GROUP = group
        print(f"MIN_GROUP {group}: {len(A._length_groups(lengths.tolist()))} groups, {median_ms():.1f} ms")
