"""Scaling out: a 2-process DDP run (CPU, gloo) reproduces one process; gradient
checkpointing of the frozen upper stack changes memory, not results; the accelerate
config examples parse.

The DDP run uses a data set whose batches have equal loss denominators on every rank
(one trajectory length; the execute / repeat_action targets are EOS only), because each
rank takes the masked mean over its own share and DDP averages those means: on batches
whose ranks hold different numbers of valid tokens or time steps the averaged gradient is
weighted slightly differently from one process's global mean (docs/scaling.md). CMT
dropout is 0 because each rank draws its own dropout masks.
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from crossllm.training.checkpoint import MANIFEST_NAME, verify

REPO = Path(__file__).resolve().parents[1]
# Float summation order differs (all-reduce of two half-batch gradients, per-rank padding
# of the prompts). Measured (this test, -s prints it): losses differ by ~1e-6, weights by
# 5.0e-5 after 8 steps, the gradient norms by 2.2e-7 (relative). Adam moves every weight by up
# to ~lr (3e-3) a step whatever the gradient's size, so rounding noise in a near-zero gradient
# component shows up as a fraction of lr in the weights. Another CPU of this machine kind gave
# 1.3e-4 (one element of a 32-element tensor, 2026-12-17): WEIGHT_TOL is a tenth of one step's lr.
#
# Weights alone cannot catch a sum-instead-of-mean gradient bug: measured with the DDP loss
# multiplied by the world size, the weights differ by only 3.8e-5 (every step's norm, 3-4, is
# clipped to train.grad_clip=1, and Adam is invariant to the gradient's scale), less than the
# rounding noise. The gradient norm before clipping (what clip_grad_norm_ returns) doubles
# under that bug (7.2 vs 3.6 at step 1); GRAD_NORM_TOL, relative, fails it and passes the
# 2.2e-7 the correct run shows.
LOSS_TOL = 1e-5
WEIGHT_TOL = 3e-4
GRAD_NORM_TOL = 1e-5

WORKER = r'''
import json, os, sys
import torch
import crossllm.training.train as T
from crossllm.configuration.config import load_config
from crossllm.data import make_synthetic
from crossllm.data.types import ActionDataset

model_dir, out, logs = sys.argv[1:4]
rank = int(os.environ.get("RANK", "0"))
real_save = T.save_checkpoint
def save(model, path, **kw):  # record who writes checkpoints
    with open(os.path.join(logs, f"saves-rank{rank}.txt"), "a") as f:
        f.write(str(path) + "\n")
    return real_save(model, path, **kw)
T.save_checkpoint = save
full = make_synthetic()
ds = ActionDataset([s for s in full.train if len(s.joints) == 40], [s for s in full.test if len(s.joints) == 40],
                   "synthetic-T40")
cfg = load_config(None, [f"model.llm={model_dir}", f"out={out}", "train.device=cpu", "train.max_steps=8",
                         "train.batch_size=8", "train.lr=3e-3", "train.save_every=0.04", "train.keep_last=2",
                         "model.action.hidden=32", "model.cmt.ff=64", "model.cmt.dropout=0",
                         "task.signals={execute: 0.5, repeat_action: 0.5}"])
trainer = T.Trainer(cfg, dataset=ds, progress=False)
norms = []
clip = trainer.accelerator.clip_grad_norm_
def record_norm(params, max_norm):  # the global gradient norm before clipping, each step
    norm = clip(params, max_norm)
    norms.append(float(norm))
    return norm
trainer.accelerator.clip_grad_norm_ = record_norm
result = trainer.fit()
with open(os.path.join(logs, f"history-rank{rank}.json"), "w") as f:
    json.dump(result.history, f)
with open(os.path.join(logs, f"grad-norms-rank{rank}.json"), "w") as f:
    json.dump(norms, f)
'''


SCENE_WORKER = r'''
import json, os, sys
import crossllm.training.train as T
from crossllm.configuration.config import load_config
from crossllm.data import make_synthetic
model_dir, out = sys.argv[1:3]
cfg = load_config(None, [f"model.llm={model_dir}", f"out={out}", "train.device=cpu", "train.max_steps=6",
    "train.batch_size=4", "task.describe_action=trajectory",
    "task.signals={translate: 0.3, execute: 0.4, describe: 0.3}"])
result = T.Trainer(cfg, dataset=make_synthetic(n_arrangements=4), progress=False).fit()
with open(os.path.join(out + "-logs", f"signals-rank{os.environ.get('RANK', '0')}.json"), "w") as f:
    json.dump([h["signal"] for h in result.history], f)
'''


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    # one thread per process: 2 ranks on 2 cores; also makes both runs' kernels alike
    return {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false"}


def _run(cmd: list[str], cwd: Path) -> str:
    r = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-4000:]
    return r.stdout


@pytest.mark.slow
def test_two_process_ddp_reproduces_one_process(tiny_dir, tmp_path):
    model = tiny_dir("t5")
    worker = tmp_path / "worker.py"
    worker.write_text(WORKER)
    runs = {}
    for name, launch in {
        "single": [sys.executable],
        "ddp": [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                "--master_addr", "127.0.0.1", "--master_port", str(_free_port())],
    }.items():
        logs = tmp_path / f"{name}-logs"
        logs.mkdir()
        _run([*launch, str(worker), str(model), str(tmp_path / name), str(logs)], tmp_path)
        runs[name] = logs

    single = json.loads((runs["single"] / "history-rank0.json").read_text())
    ddp = [[{k: v for k, v in h.items() if k != "time"} for h in json.loads(
        (runs["ddp"] / f"history-rank{r}.json").read_text())] for r in (0, 1)]
    assert ddp[0] == ddp[1]  # every rank logs the all-reduced mean, not its own half
    assert [h["signal"] for h in ddp[0]] == [h["signal"] for h in single]  # same sampling
    for a, b in zip(single, ddp[0]):
        for k in ("loss", "language", "action"):
            assert abs(a[k] - b[k]) <= LOSS_TOL * max(1.0, abs(a[k])), (a, b)

    # DDP averages the ranks' gradients: the global norm is one process's, not twice it
    norms = [json.loads((runs[n] / f"grad-norms-rank{r}.json").read_text()) for n, r in
             (("single", 0), ("ddp", 0), ("ddp", 1))]
    assert len(norms[0]) == 8 and norms[1] == norms[2] and sum(n > 1.0 for n in norms[0]) >= 6  # > grad_clip: clipped
    worst_norm = max(abs(a - b) / a for a, b in zip(norms[0], norms[1]))
    assert worst_norm <= GRAD_NORM_TOL, (norms[0], norms[1])

    wa = load_file(str(tmp_path / "single" / "final" / "model.safetensors"))
    wb = load_file(str(tmp_path / "ddp" / "final" / "model.safetensors"))
    assert wa.keys() == wb.keys()
    worst = max(float((wa[k] - wb[k]).abs().max()) for k in wa)
    print(f"largest weight difference after 8 steps: {worst:.2e}; gradient norms (relative): "
          f"{worst_norm:.2e}; losses:", max(abs(a["loss"] - b["loss"]) for a, b in zip(single, ddp[0])))
    for k in wa:
        torch.testing.assert_close(wb[k], wa[k], atol=WEIGHT_TOL, rtol=0)

    # only rank 0 writes: 4 checkpoints (every 2 steps) + final, no duplicates or leftovers
    saves = (runs["ddp"] / "saves-rank0.txt").read_text().split()
    assert not (runs["ddp"] / "saves-rank1.txt").exists()
    assert len(saves) == len(set(saves)) == 5
    ckpts = tmp_path / "ddp" / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["step-0000006", "step-0000008"]  # keep_last=2
    for ck in [*ckpts.iterdir(), tmp_path / "ddp" / "final"]:
        verify(ck)
        listed = set(json.loads((ck / MANIFEST_NAME).read_text())) | {MANIFEST_NAME}
        assert {p.name for p in ck.iterdir()} == listed | {"README.md"}  # the card is not in the manifest
    lines = (tmp_path / "ddp" / "metrics.jsonl").read_text().splitlines()
    assert sum("signal" in json.loads(x) for x in lines) == 8  # one writer


def _upper_linears(model) -> list[torch.nn.Module]:
    """One Linear inside each frozen block above the split (its calls count block runs,
    including the recomputation in backward, which bypasses the block's own hooks)."""
    prefixes = tuple(model.adapter.upper_module_prefixes())
    from transformers.modeling_layers import GradientCheckpointingLayer

    blocks = [m for n, m in model.llm.named_modules()
              if isinstance(m, GradientCheckpointingLayer) and f"{n}.".startswith(prefixes)]
    return [next(x for x in b.modules() if isinstance(x, torch.nn.Linear)) for b in blocks]


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_gradient_checkpointing_recomputes_upper_blocks_with_identical_results(family, tiny_dir, tmp_path):
    from crossllm.configuration.config import load_config
    from crossllm.data import make_synthetic
    from crossllm.training.train import Trainer

    ds = make_synthetic()
    seen = {}
    for gc in (False, True):
        cfg = load_config(None, [f"model.llm={tiny_dir(family)}", f"out={tmp_path / str(gc)}", "train.device=cpu",
                                 "train.batch_size=4", "train.lr=3e-3", "model.action.hidden=16", "model.cmt.ff=32",
                                 f"train.gradient_checkpointing={str(gc).lower()}",
                                 "task.signals={describe: 1.0}"])  # a language loss through the upper stack
        t = Trainer(cfg, dataset=ds, progress=False)
        linears = _upper_linears(t.model)
        assert linears, "no frozen blocks above the split found"
        calls = [0]
        for lin in linears:
            lin.register_forward_hook(lambda *_: calls.__setitem__(0, calls[0] + 1))
        rec = t.train_step()
        seen[gc] = (rec["loss"], calls[0], {k: v.clone() for k, v in t.model.trainable_state_dict().items()})
        with torch.no_grad():  # evaluation and generation run the blocks once, unwrapped
            calls[0] = 0
            t.evaluate_losses(max_samples=4)
            assert calls[0] == len(linears)
    (loss0, n0, w0), (loss1, n1, w1) = seen[False], seen[True]
    assert n0 == len(_upper_linears(t.model)) and n1 == 2 * n0  # each upper block ran again in backward
    assert loss0 == loss1
    for k in w0:
        assert torch.equal(w0[k], w1[k]), k


@pytest.mark.parametrize("name, kind", [("ddp", "MULTI_GPU"), ("fsdp", "FSDP"), ("deepspeed-zero2", "DEEPSPEED"),
                                        ("deepspeed-zero3", "DEEPSPEED")])
def test_accelerate_config_examples_parse(name, kind):
    """The examples are valid accelerate configs (they cannot run here: no GPU)."""
    from accelerate.commands.config.config_args import ClusterConfig
    from transformers.models.llama import modeling_llama

    cfg = ClusterConfig.from_yaml_file(str(REPO / "configs" / "accelerate" / f"{name}.yaml"))
    assert cfg.distributed_type.value == kind and cfg.num_processes >= 2
    if kind == "FSDP":  # the block class it wraps exists (SmolLM2 is a Llama)
        assert hasattr(modeling_llama, cfg.fsdp_config["fsdp_transformer_layer_cls_to_wrap"])


@pytest.mark.slow
def test_ddp_trains_lora_when_a_signal_leaves_the_upper_stack_unused(tiny_dir, tmp_path):
    """cmt-lora's LoRA sits above the split; the translate h-vector loss stops at the split,
    so those parameters get no gradient that step (DDP fails unless told to expect it)."""
    config = tmp_path / "lora.yaml"
    config.write_text(json.dumps({  # JSON is YAML
        "model": {"llm": str(tiny_dir("t5")), "method": "cmt-lora", "action": {"hidden": 16}, "cmt": {"ff": 32}},
        "data": {"source": "synthetic"}, "task": {"signals": {"translate": 0.5, "describe": 0.5}},
        "train": {"max_steps": 4, "batch_size": 4, "device": "cpu", "seed": 1}}))
    stdout = _run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
                   "--master_port", str(_free_port()), "-m", "crossllm", "train", "-c", str(config), "--quiet",
                   "--out", str(tmp_path / "run")], tmp_path)
    # each rank says what the launch became (the GPU row's smoke runs read this line)
    assert stdout.count("accelerate: MULTI_CPU, 2 process(es), mixed precision no") == 2, stdout
    signals = [json.loads(x)["signal"] for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
               if "signal" in json.loads(x)]
    # DDP fails in the step after one with unused parameters: a translate step must not be last
    assert "translate" in signals[:-1] and "describe" in signals, signals
    verify(tmp_path / "run" / "final")


@pytest.mark.parametrize("family, dtype", [("t5", "bfloat16"), ("llama", "float16")])
def test_frozen_llm_in_half_precision_trains_and_reloads(family, dtype, tiny_dir, tmp_path):
    from crossllm import CrossModel
    from crossllm.configuration.config import load_config
    from crossllm.data import make_synthetic
    from crossllm.training.train import Trainer

    cfg = load_config(None, [f"model.llm={tiny_dir(family)}", f"out={tmp_path}", "train.device=cpu",
                             "train.max_steps=3", "train.batch_size=4", "model.action.hidden=16", "model.cmt.ff=32",
                             f"model.dtype={dtype}", "task.preset=original-code"])
    t = Trainer(cfg, dataset=make_synthetic(), progress=False)
    result = t.fit()
    assert all(p.dtype == getattr(torch, dtype) for p in t.model.llm.parameters())  # the frozen half
    assert all(v.dtype == torch.float32 for v in t.model.trainable_state_dict().values()
               if v.is_floating_point())  # what trains
    assert all(torch.isfinite(torch.tensor(h["loss"])) for h in result.history)
    m = CrossModel.from_pretrained(str(result.final_checkpoint))
    assert next(m.llm.parameters()).dtype == getattr(torch, dtype)
    for k, v in t.model.trainable_state_dict().items():
        assert torch.equal(m.trainable_state_dict()[k], v), k


@pytest.mark.slow
def test_ddp_trains_the_policy_head_and_its_auxiliary_heads(tiny_dir, tmp_path):
    """An execute step of the policy head leaves the CMT without a gradient, and the auxiliary
    heads learn from their own losses, which a translate step does not have: DDP must still
    finish every step's gradient reduction."""
    worker = tmp_path / "scene_worker.py"
    worker.write_text(SCENE_WORKER)
    (tmp_path / "run-logs").mkdir()
    _run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
          "--master_port", str(_free_port()), str(worker), str(tiny_dir("llama")), str(tmp_path / "run")], tmp_path)
    signals = [json.loads((tmp_path / "run-logs" / f"signals-rank{r}.json").read_text()) for r in (0, 1)]
    assert len(signals[0]) == 6 and signals[0] == signals[1] and "translate" in signals[0]
