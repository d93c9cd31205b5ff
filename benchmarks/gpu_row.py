"""Issue #13's GPU row in one prepared run, for a session that is lent a GPU for minutes.

    bash benchmarks/gpu_row.sh pack                         # here: .gpu/ (CLANT as xz, the missing wheels)
    bash benchmarks/gpu_row.sh run                          # there (device tool, carry .gpu): installs, runs this
    python benchmarks/gpu_row.py --device cpu --quick      # the same code paths on a CPU, in a minute

What it measures, each part on its own (a failing part is recorded with its error and the
rest still run):
1. **Epochs** of the t5-small architecture (random weights, ``common.t5_small_dir``), batch 64,
   the paper's signal mix as the trainer draws it: fp32, bf16 autocast
   (``train.mixed_precision=bf16``) and bf16 with ``torch.compile`` on the CMT's layers (the
   parts without data-dependent shapes). After the lower-stack cache is filled and a few
   warm-up steps, ``--epochs`` epochs of ``Trainer.steps_per_epoch`` steps are timed (synced);
   the median is reported against #13's target of 0.5 s.
2. The two benchmark scripts, ``train_throughput.py`` and ``eval_throughput.py``, with
   ``--device`` (subprocesses, their JSON beside this one's).
3. **FSDP and DeepSpeed ZeRO-2 smoke runs**: ``accelerate launch`` with the shipped
   ``configs/accelerate/fsdp.yaml`` and ``deepspeed-zero2.yaml`` on one process (one GPU still
   exercises the wrapping), the quickstart on a tiny Llama and synthetic data for a few steps;
   passed = exit 0, a final checkpoint that loads and finite logged losses.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from common import ROOT, load_data, machine, model_dirs, peak_memory, sync, write_json  # noqa: E402
from train_throughput import prefill  # noqa: E402

TARGET_EPOCH_S = 0.5  # issue #13: 4x the paper's RTX 3080 Ti
VARIANTS = {"fp32": ("no", False), "bf16": ("bf16", False), "bf16 + compile": ("bf16", True)}


def time_epochs(path: str, dataset, source: str, device: str, precision: str, compiled: bool, args) -> dict:
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    with tempfile.TemporaryDirectory() as out:
        cfg = load_config(None, [f"model.llm={path}", f"train.batch_size={args.batch}", f"train.device={device}",
                                 f"train.mixed_precision={precision}", "task.preset=paper", f"out={out}",
                                 f"data.source={source}"])
        trainer = Trainer(cfg, dataset=dataset, progress=False)
        if compiled:  # nn.Module.compile keeps parameter names; the layers see packed tokens of varying count
            for layer in trainer.model.cmt.layers:
                layer.compile(dynamic=True)
        fill_s = prefill(trainer)
        steps = args.steps_per_epoch or trainer.steps_per_epoch
        t0 = time.perf_counter()
        for _ in range(args.warmup):
            trainer.train_step()
        sync()
        warm_s = time.perf_counter() - t0
        epochs, losses = [], []
        for _ in range(args.epochs):
            sync()
            t0 = time.perf_counter()
            for _ in range(steps):
                losses.append(trainer.train_step()["loss"])
            sync()
            epochs.append(time.perf_counter() - t0)
        epoch_s = statistics.median(epochs)
        return {"steps_per_epoch": steps, "epoch_s": epoch_s, "epochs_s": epochs, "s_per_step": epoch_s / steps,
                "prefill_s": fill_s, "warmup_s": warm_s, "losses_finite": all(math.isfinite(v) for v in losses),
                "target_epoch_s": TARGET_EPOCH_S, "met": epoch_s < TARGET_EPOCH_S, **peak_memory()}


def run_script(name: str, argv: list[str], out: Path, timeout: int) -> dict:
    json_path = out / f"{name}.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / f"{name}.py"), *argv, "--json", str(json_path)]
    res, _ = _run(cmd, timeout)
    if res["returncode"] == 0:
        res["result"] = json.loads(json_path.read_text())
    return res


def smoke(config: str, wanted: str, llm: str, out: Path, device: str, steps: int, timeout: int) -> dict:
    """``accelerate launch`` of the quickstart with a shipped accelerate config, one process.
    Passed: exit 0, every step logged with a finite loss, a final checkpoint that loads, and (on
    a GPU) the run under the config's distributed type ``wanted``, as ``crossllm train`` reports it. On a
    CPU accelerate's ``--cpu`` runs it undistributed: a dry run of this code, not of the wrapping."""
    from crossllm import CrossModel

    run_dir = out / f"smoke-{Path(config).stem}"
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--config_file", config, "--num_processes", "1",
           *(["--cpu"] if device == "cpu" else []), "-m", "crossllm", "train", "--config", "quickstart",
           "--llm", llm, "--split", "2", "--data", "synthetic", "--max-steps", str(steps), "--batch-size", "4",
           "--out", str(run_dir), "--quiet", "--no-show", "--set", "model.action.hidden=32", "--set", "model.cmt.ff=64",
           "--set", f"train.device={device}", "--set", "train.cache_lower=false"]
    res, stdout = _run(cmd, timeout)
    res["passed"] = False
    if res["returncode"] == 0:
        logged = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
        losses = [r["loss"] for r in logged if "loss" in r]
        CrossModel.from_pretrained(str(run_dir / "final"))  # raises if the checkpoint does not load
        ran = [line.split(",")[0].split(": ")[1] for line in stdout.splitlines() if line.startswith("accelerate: ")]
        finite = all(math.isfinite(v) for v in losses)
        res.update(steps_logged=len(losses), losses_finite=finite, distributed_type=ran[0] if ran else "NO",
                   passed=len(losses) == steps and finite and (device == "cpu" or ran == [wanted]))
    return res


def _run(cmd: list[str], timeout: int) -> tuple[dict, str]:
    """The command's record (exit code, seconds, output tail) and its whole stdout."""
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
        code, stdout, tail = p.returncode, p.stdout, (p.stdout + p.stderr)[-3000:]
    except subprocess.TimeoutExpired as e:
        code, stdout, tail = "timeout", "", str(e)[-3000:]
    return {"command": " ".join(cmd), "returncode": code, "seconds": time.perf_counter() - t0,
            "output_tail": tail}, stdout


def guarded(fn, *a, **kw) -> dict:
    """``fn``'s result, or its error: one broken part must not cost the others their minutes."""
    try:
        return fn(*a, **kw)
    except Exception as e:  # recorded, not raised: the row says what failed and why
        return {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-3000:]}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda", choices=["cuda", "cpu"])
    ap.add_argument("--quick", action="store_true",
                    help="a dry run of every path: tiny-t5, 2 steps an epoch, one epoch, short scripts")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=8, help="untimed steps first (compilation, cuDNN plans)")
    ap.add_argument("--steps-per-epoch", type=int, default=None, help="default: the trainer's (17 for CLANT)")
    ap.add_argument("--parts", default="epochs,scripts,fsdp,deepspeed", help="comma-separated subset")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"epoch variants, a subset of {', '.join(VARIANTS)}")
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "crossllm-bench"))
    ap.add_argument("--out", default=os.environ.get("OUT") or "benchmarks/results/gpu-row")
    args = ap.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("no CUDA device here: run with --device cpu for a dry run")
    if args.quick:
        args.epochs, args.warmup, args.steps_per_epoch, args.batch = 1, 1, 2, 8
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    dataset, source = load_data()
    model = "tiny-t5" if args.quick else "t5-small"
    path = model_dirs([model], dataset, Path(args.work))[model]
    report = {"command": " ".join(sys.argv), "machine": machine(), "data": source, "model": model,
              "batch": args.batch, "epochs": {}}
    print(f"{machine()}; data {source}; {model}")
    if "epochs" in parts:
        for name in args.variants.split(","):
            if name not in VARIANTS:
                raise SystemExit(f"unknown variant {name!r}; valid: {', '.join(VARIANTS)}")
            precision, compiled = VARIANTS[name]
            report["epochs"][name] = row = guarded(time_epochs, path, dataset, source, args.device, precision,
                                                   compiled, args)
            print(name, {k: row.get(k) for k in ("epoch_s", "s_per_step", "met", "losses_finite", "error")},
                  flush=True)
    if "scripts" in parts:
        quick = ["--steps", "1"] if args.quick else ["--steps", "5"]
        report["train_throughput"] = guarded(run_script, "train_throughput",
                                             ["--models", model, "--device", args.device, "--batch", str(args.batch),
                                              *quick], out, 600)
        report["eval_throughput"] = guarded(run_script, "eval_throughput",
                                            ["--models", model, "--device", args.device,
                                             *(["--samples", "8", "--slow-samples", "2", "--tokens", "8"]
                                               if args.quick else ["--samples", "64", "--slow-samples", "8"])],
                                            out, 600)
        for name in ("train_throughput", "eval_throughput"):
            print(name, "returncode", report[name].get("returncode"), report[name].get("error", ""), flush=True)
    tiny = model_dirs(["tiny-llama"], dataset, Path(args.work))["tiny-llama"] if parts & {"fsdp", "deepspeed"} else None
    for part, config, wanted in (("fsdp", "fsdp.yaml", "FSDP"), ("deepspeed", "deepspeed-zero2.yaml", "DEEPSPEED")):
        if part in parts:
            report[part] = guarded(smoke, str(ROOT / "configs" / "accelerate" / config), wanted, tiny, out,
                                   args.device, 3 if args.quick else 6, 600)
            print(part, "passed", report[part].get("passed"), report[part].get("error", ""), flush=True)
    write_json(out / "gpu_row.json", report)
    return report


if __name__ == "__main__":
    main()
