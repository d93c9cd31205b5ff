"""The CMT alone at a t5-small translate shape (batch 64, 1,988 tokens, 50 action steps), training mode:
forward + backward median, then the top ops by self CPU time (dropout is aten::bernoulli_).
    python benchmarks/results/idle-2026-12-22/cmt_ops.py"""
import torch, time
from torch.profiler import profile, ProfilerActivity
from crossllm.model.cmt import CrossmodalTransformer
torch.manual_seed(0)
B, L, T = 64, 45, 50
cmt = CrossmodalTransformer(512, 512, 512, 1, 4, 1024, 0.25, "random")
cmt.train()
lengths = torch.randint(14, 46, (B,))
mask = torch.arange(L)[None] < lengths[:, None]
hidden = torch.randn(B, L, 512)
pos = torch.arange(L).expand(B, L)
act = torch.randn(B, T, 512, requires_grad=True)
amask = torch.ones(B, T, dtype=torch.bool)
def step():
    mem = cmt.memory(act, amask)
    out, h = cmt(hidden, pos, mem, mask)
    (out.sum() + h.sum()).backward()
for _ in range(3): step()
ts=[]
for _ in range(8):
    t=time.perf_counter(); step(); ts.append(time.perf_counter()-t)
print("tokens", int(mask.sum()), "median ms", sorted(ts)[4]*1e3)
with profile(activities=[ProfilerActivity.CPU]) as p:
    for _ in range(4): step()
print(p.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))
