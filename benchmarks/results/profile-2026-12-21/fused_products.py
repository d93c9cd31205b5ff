"""SmolLM2's block products at training's token rows: gate and up (and q, k, v) as separate
products or one fused product, forward and the input gradient. Fastest of 5 means of 200 calls, µs.
    python benchmarks/results/profile-2026-12-21/fused_products.py"""
import time

import torch
import torch.nn.functional as F


def us(f, n=200):
    for _ in range(20):
        f()
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            f()
        ts.append((time.perf_counter() - t) / n)
    return min(ts) * 1e6


torch.manual_seed(0)
for m in (64, 144, 1024):
    x = torch.randn(m, 576)
    g, u = torch.randn(1536, 576), torch.randn(1536, 576)
    gu = torch.cat([g, u])
    dy, dy2 = torch.randn(m, 1536), torch.randn(m, 3072)
    q, k, v = torch.randn(576, 576), torch.randn(192, 576), torch.randn(192, 576)
    qkv = torch.cat([q, k, v])
    print(f"{m} rows: gate+up separate {us(lambda: (F.linear(x, g), F.linear(x, u))):.0f}, "
          f"fused {us(lambda: F.linear(x, gu)):.0f} | input gradient separate {us(lambda: dy @ g + dy @ u):.0f}, "
          f"fused {us(lambda: dy2 @ gu):.0f} | q, k, v separate "
          f"{us(lambda: (F.linear(x, q), F.linear(x, k), F.linear(x, v))):.0f}, fused {us(lambda: F.linear(x, qkv)):.0f}")
