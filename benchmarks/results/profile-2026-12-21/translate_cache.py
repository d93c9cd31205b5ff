"""Translate steps of a shipped-config Trainer with and without the lower-stack cache.

First on fresh samples with the cache empty, as in a 600-step run (a translate sentence is
drawn 0.44 times on average there); then, with every training text cached first (what
step_profile.py measures), in a row and each after 4 describe steps. Seconds per step, rows
that missed the cache, minor page faults and system CPU seconds.
    CROSSLLM_DATA=../shared/CLANT python benchmarks/results/profile-2026-12-21/translate_cache.py
"""
import resource
import sys
import time

sys.path.insert(0, "benchmarks")
from train_throughput import prefill  # noqa: E402

from crossllm.configuration.config import load_config  # noqa: E402
from crossllm.training.train import Trainer  # noqa: E402

trainer = Trainer(load_config("configs/smollm2-135m.yaml", ["train.device=cpu", "out=/tmp/crossllm-translate-cache"]),
                  progress=False)
draw = trainer._next_batch
forced = {"signal": None}
trainer._next_batch = lambda: (forced["signal"], draw()[1])  # the next samples, with this signal


def run(signal: str) -> str:
    forced["signal"] = signal
    misses, r0, t0 = trainer.cache.misses, resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    trainer.train_step()
    dt, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    return (f"{dt:.2f} s, {trainer.cache.misses - misses} rows missed, {r1.ru_minflt - r0.ru_minflt} page faults, "
            f"{r1.ru_stime - r0.ru_stime:.2f} s system")


print("fresh samples, cache empty:", *(run("translate") for _ in range(7)), sep="\n  ")
prefill(trainer)
for _ in range(3):
    run("describe")
print("cached, in a row:", *(run("translate") for _ in range(4)), sep="\n  ")
after = []
for _ in range(5):
    for _ in range(4):
        run("describe")
    after.append(run("translate"))
print("cached, each after 4 describe steps:", *after, sep="\n  ")
