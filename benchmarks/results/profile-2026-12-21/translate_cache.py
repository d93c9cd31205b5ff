"""A shipped-config Trainer, lower-stack cache filled with every training text first: translate
steps taken in a row and after describe steps; seconds, minor page faults, system CPU seconds.
    CROSSLLM_DATA=../shared/CLANT python benchmarks/results/profile-2026-12-21/translate_cache.py"""
import sys, time, torch, resource
sys.path.insert(0, "benchmarks")
from crossllm.config import load_config
from crossllm.train import Trainer
from train_throughput import prefill
cfg = load_config("configs/smollm2-135m.yaml", ["train.device=cpu", "out=/tmp/crossllm-il"])
tr = Trainer(cfg, progress=False)
prefill(tr)
orig = tr._next_batch
def forced(signal):
    def nb():
        s, idx = orig()
        return signal, idx
    return nb
def run(signal):
    tr._next_batch = forced(signal)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t = time.perf_counter(); tr.train_step(); dt = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return dt, r1.ru_minflt - r0.ru_minflt, r1.ru_stime - r0.ru_stime
for _ in range(3): run("describe")
print("consecutive translate:", [f"{d:.2f}s/{f}pf/{st:.2f}sys" for d, f, st in (run("translate") for _ in range(4))])
res = []
for _ in range(5):
    for _ in range(4): run("describe")
    res.append(run("translate"))
print("translate after 4 describe:", [f"{d:.2f}s/{f}pf/{st:.2f}sys" for d, f, st in res])
print("describe:", [f"{d:.2f}s/{f}pf" for d, f, st in (run("describe") for _ in range(3))])
print("cache hits/misses", tr.cache.hits, tr.cache.misses)
