"""Quick recipe probe: train a config for N steps, then a small, fast evaluation.

Not the evaluation of record (that is ``crossllm eval`` on the full test split): this is the
loop used to compare recipe variants in minutes. Each ``--variant`` is a list of ``--set``
overrides; the LLM is loaded once and shared by every variant.

    python benchmarks/recipe_probe.py --config configs/smollm2-135m.yaml --steps 600 \
        --variant "" --variant "train.lr=3e-4"
"""
from __future__ import annotations

import argparse
import json
import shlex
import shutil
import time

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/smollm2-135m.yaml")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--variant", action="append", default=None, help="space-separated key=value overrides")
    ap.add_argument("--describe", type=int, default=72, help="test samples for describe / execute")
    ap.add_argument("--translate", type=int, default=24, help="test sentences for retention")
    ap.add_argument("--out", default="runs/probe")
    ap.add_argument("--jsonl", default="benchmarks/results/recipe_probe.jsonl")
    args = ap.parse_args()

    from crossllm import load_config
    from crossllm.action.io import Normalizers
    from crossllm.data import fit_normalizers
    from crossllm.evaluation.common import joint_range, select_indices
    from crossllm.evaluation.metrics import bleu2, exact_match, normalize_text
    from crossllm.evaluation.retention import generate_unsplit
    from crossllm.evaluation.sensitivity import command_sensitivity, text_sensitivity
    from crossllm.evaluation.signals_eval import action_metrics, run_signal
    from crossllm.model.loading import load_llm
    from crossllm.model.factory import build_model
    from crossllm.data import load_dataset, resolve_data_root
    from crossllm.training.train import Trainer

    variants = args.variant or [""]
    base_cfg = load_config(args.config)
    llm, tok, resolved = load_llm(base_cfg.model.llm, base_cfg.model.revision, base_cfg.model.dtype)
    unsplit_cache: dict[str, list[str]] = {}
    for v in variants:
        overrides = [f"train.max_steps={args.steps}", f"out={args.out}", "train.eval_every=0",
                     "train.save_every=0"] + shlex.split(v)
        cfg = load_config(args.config, overrides)
        shutil.rmtree(cfg.out, ignore_errors=True)  # metrics.jsonl of this variant only
        dataset = load_dataset(str(resolve_data_root(None)), split_scheme=cfg.data.split_scheme)
        norms = Normalizers.from_fitted(fit_normalizers(dataset, cfg.data.normalization, cfg.data.vision_scaling,
                                                          cfg.data.vision_gain), cfg.data.normalization)
        torch.manual_seed(cfg.train.seed)
        model = build_model(cfg.model, llm, tok, resolved, norms)
        t0 = time.time()
        trainer = Trainer(cfg, dataset=dataset, model=model, progress=False)
        trainer.fit()
        train_s = time.time() - t0
        model.eval()
        task = trainer.task
        t1 = time.time()
        idx = select_indices(len(dataset.test), args.describe)
        rng = joint_range(dataset.test)
        run = run_signal(model, task, "describe", "test", idx, 36, max_new_tokens=8, progress=False)
        samples = [dataset.test[i] for i in idx]
        variants_ok = [normalize_text(o) in {normalize_text(v) for v in vs}
                       for o, vs in zip(run.outputs, task.reference_variants("describe", samples))]
        sens = text_sensitivity(model, task, "describe", "test", idx, 36, outputs=run.outputs, max_new_tokens=8)
        ex = run_signal(model, task, "execute", "test", idx, 36, language=False, progress=False)
        cmd = command_sensitivity(model, task, "test", idx, 36, rng)
        tidx = select_indices(len(dataset.test), args.translate)
        tr = run_signal(model, task, "translate", "test", tidx, 24, max_new_tokens=40, progress=False)
        key = "\n".join(tr.prompts)
        if key not in unsplit_cache:
            unsplit_cache[key] = generate_unsplit(model, tr.prompts, 40)
        ref = unsplit_cache[key]
        res = {"variant": v, "steps": args.steps, "train_s": round(train_s, 1), "eval_s": round(time.time() - t1, 1),
               "describe_any": float(np.mean(variants_ok)), "describe_exact": float(np.mean(
                   [normalize_text(o) == normalize_text(r) for o, r in zip(run.outputs, run.references)])),
               **{f"describe_{k}": x for k, x in sens.items()},
               "execute_nrmse": action_metrics(ex.predicted, ex.target, rng)["nrmse"], **cmd,
               "translate_identical": exact_match(tr.outputs, ref), "translate_bleu2": bleu2(tr.outputs, ref)["corpus"],
               "examples": list(zip(run.outputs[:6], run.references[:6])), "tr_example": [tr.outputs[0], ref[0]],
               "probe_curve": _probe_curve(cfg.out),
               "load": open("/proc/loadavg").read().split()[:3]}
        print(json.dumps(res), flush=True)
        with open(args.jsonl, "a") as f:
            f.write(json.dumps(res) + "\n")


def _probe_curve(out: str) -> list:
    """(step, describe changed share, describe |W.x|/|h|, translate |W.x|/|h|) per probe."""
    from pathlib import Path

    rows = []
    for line in (Path(out) / "metrics.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if "probe" in rec:
            p = rec["probe"]
            rows.append((rec["step"], round(p["sensitivity"].get("describe", {}).get("changed_share", -1), 3),
                         round(p["residual_ratio"].get("describe", -1), 4),
                         round(p["residual_ratio"].get("translate", -1), 4)))
    return rows


if __name__ == "__main__":
    main()
