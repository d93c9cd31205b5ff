"""Random numbers for dropout on CPU: bernoulli_ against cheaper generators, 2 M elements, median ms.
    python benchmarks/results/idle-2026-12-22/dropout_rng.py"""
import torch, time
n = 2_000_000
x = torch.randn(n)
def t(f, k=20):
    f(); ts=[]
    for _ in range(k):
        s=time.perf_counter(); f(); ts.append(time.perf_counter()-s)
    return sorted(ts)[k//2]*1e3
print("bernoulli_ float", t(lambda: torch.empty_like(x).bernoulli_(0.75)))
print("F.dropout", t(lambda: torch.nn.functional.dropout(x, 0.25, True)))
print("native_dropout", t(lambda: torch.native_dropout(x, 0.25, True)))
print("rand<p", t(lambda: torch.rand(n) < 0.75))
print("uint8 random_", t(lambda: torch.empty(n, dtype=torch.uint8).random_()))
print("int32 random_", t(lambda: torch.empty(n//4, dtype=torch.int32).random_()))
print("int64 random_", t(lambda: torch.empty(n//8, dtype=torch.int64).random_()))
print("randint uint8", t(lambda: torch.randint(0, 256, (n,), dtype=torch.uint8)))
print("bernoulli_ bool", t(lambda: torch.empty(n, dtype=torch.bool).bernoulli_(0.75)))
print("bernoulli_ uint8", t(lambda: torch.empty(n, dtype=torch.uint8).bernoulli_(0.75)))
print("mul mask", t(lambda: x * (x > 0)))
print("num threads", torch.get_num_threads(), torch.__config__.parallel_info().splitlines()[:6])
