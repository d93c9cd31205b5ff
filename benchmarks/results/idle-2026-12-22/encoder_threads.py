"""The action encoder (SmolLM2 shipped size: 20 rows of CLANT lengths) on 2 threads and on 1: does it use both cores?
    python benchmarks/results/idle-2026-12-22/encoder_threads.py"""
import time, torch, sys
import crossllm.action.lstm as A
torch.manual_seed(0)
enc = A.ActionEncoder(40, 256, 2)
lengths = torch.tensor([85, 85, 85, 60, 60, 60, 60, 60, 50, 40, 40, 40, 40, 40, 40, 40, 85, 60, 50, 40])
x = torch.randn(len(lengths), 85, 40)
def median_ms(f, n=10):
    f(); ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return sorted(ts)[n // 2] * 1e3
enc_step = lambda: enc(x, lengths).sum().backward()
enc_fwd = lambda: enc(x, lengths)
# one direction alone
def one_dir():
    with torch.no_grad():
        enc._direction(x, 0, "")
for rep in range(2):
    for nt in (2, 1):
        torch.set_num_threads(nt)
        print(f"threads {nt}: enc fwd+bwd {median_ms(enc_step):.1f} ms, fwd {median_ms(enc_fwd):.1f}, one layer0 dir nograd {median_ms(one_dir):.2f}", flush=True)
