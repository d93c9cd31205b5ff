"""How precise can the action decoder alone get on execute, in how many steps? (no LLM)

Trains PTAE's ActionDecoder on CLANT's execute inputs (first joints, recorded vision at
every step, the shipped recipe's z-scored vision with gain 6) for ``--steps`` steps of batch
16 (AdamW, warm-up 50, cosine), then judges its 360 test trajectories with the
KinematicJudge. The context (the CMT's pooled output in the real model) is either zeros
(``none``) or the one-hot action code (``oracle``: the decoder told which of the 12 actions
to do). Each step here is one whole-trajectory update, so this bounds what a recipe gets
from as many execute / repeat-action steps. Minutes on 2 cores.

    python benchmarks/decoder_alone.py --context none --steps 180 --steps 300 --steps 600
    python benchmarks/decoder_alone.py --context oracle --steps 180
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_data, machine  # noqa: E402


def run(dataset, context: str, steps: int, lr: float, seed: int = 0) -> dict:
    from crossllm.action.lstm import ActionDecoder
    from crossllm.data.normalize import fit_normalizers
    from crossllm.evaluation.judge import ACTION_CODES, SampleContext
    from crossllm.evaluation.signals_eval import make_judge
    from crossllm.tasks.base import masked_mse
    from crossllm.tasks.signals import signal_action

    torch.manual_seed(seed)
    norms = fit_normalizers(dataset, vision_scaling="standard", vision_gain=6.0)
    # signal_action reads only the model's normalizers
    model = SimpleNamespace(normalizers=SimpleNamespace(joints=norms["joints"], vision=norms["vision"]))
    train, test = dataset.split("train"), dataset.split("test")
    code = {c: i for i, c in enumerate(ACTION_CODES)}

    def contexts(samples) -> torch.Tensor:
        c = torch.zeros(len(samples), len(ACTION_CODES))
        if context == "oracle":
            c[torch.arange(len(samples)), torch.tensor([code[s.action] for s in samples])] = 1
        return c

    decoder = ActionDecoder(len(ACTION_CODES), 30, 10)
    opt = torch.optim.AdamW(decoder.parameters(), lr=lr, weight_decay=0.0)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1, (s + 1) / 50) * 0.5 * (1 + math.cos(math.pi * min(s, steps) / steps)))
    rng = np.random.default_rng(seed)
    t0 = time.time()
    for _ in range(steps):
        batch = [train[i] for i in rng.choice(len(train), 16, replace=False)]
        action, target = signal_action(model, "execute", batch)
        pred = decoder(contexts(batch), action.first_joints, action.decoder_vision, action.features.shape[1] - 1)
        mask = torch.arange(target.shape[1])[None] < (action.lengths[:, None] - 1)
        loss = masked_mse(pred, target, mask)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(decoder.parameters(), 1.0)
        opt.step()
        sched.step()
    train_s = time.time() - t0
    judge, why = make_judge(dataset)
    if judge is None:
        raise SystemExit(f"no judge for this data set: {why}")
    decoder.eval()
    perfect = successful = 0
    devs = []
    with torch.no_grad():
        for i in range(0, len(test), 64):
            batch = test[i:i + 64]
            action, _ = signal_action(model, "execute", batch)
            pred = decoder(contexts(batch), action.first_joints, action.decoder_vision, action.features.shape[1] - 1)
            traj = torch.cat([action.first_joints[:, None], pred], 1).numpy()
            for row, n, s in zip(traj, action.lengths.tolist(), batch):
                v = judge.judge(norms["joints"].inverse(row[:n]), SampleContext(s.action))
                perfect += v.perfect
                successful += v.successful
                devs.append(v.max_dev_m)
    return {"context": context, "steps": steps, "lr": lr, "seed": seed, "n": len(test),
            "perfect": perfect / len(test), "successful": successful / len(test),
            "median_max_dev_cm": float(np.median(devs) * 100), "final_loss": loss.item(), "train_s": train_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--context", choices=("none", "oracle"), default="none")
    ap.add_argument("--steps", type=int, action="append", default=None)
    ap.add_argument("--lr", type=float, default=3e-3, help="the recipe's 3e-4 x its decoder lr_scale 10")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="append one JSON line per run here")
    args = ap.parse_args()
    dataset, root = load_data()
    for steps in args.steps or [600]:
        row = {**run(dataset, args.context, steps, args.lr, args.seed), "data": root, "machine": machine()}
        print(f"context {row['context']:6s} steps {steps:4d} lr {args.lr:g}: perfect {row['perfect']:.3f} "
              f"successful {row['successful']:.3f} median max deviation {row['median_max_dev_cm']:.2f} cm "
              f"({row['train_s']:.0f} s)", flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
