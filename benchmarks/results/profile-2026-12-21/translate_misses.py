"""A shipped-config Trainer with an empty lower-stack cache: translate steps on fresh samples,
as in a 600-step run, where a translate text is drawn 0.44 times on average.
    CROSSLLM_DATA=../shared/CLANT python benchmarks/results/profile-2026-12-21/translate_misses.py"""
import sys, time
sys.path.insert(0, "benchmarks")
from crossllm.config import load_config
from crossllm.train import Trainer
cfg = load_config("configs/smollm2-135m.yaml", ["train.device=cpu", "out=/tmp/crossllm-miss"])
tr = Trainer(cfg, progress=False)
orig = tr._next_batch
def nb():
    s, idx = orig(); return "translate", idx
tr._next_batch = nb
for i in range(7):
    h, m = tr.cache.hits, tr.cache.misses
    t = time.perf_counter(); tr.train_step(); dt = time.perf_counter() - t
    print(f"translate step {i}: {dt:.2f} s, rows missed {tr.cache.misses - m}, hit {tr.cache.hits - h}")
