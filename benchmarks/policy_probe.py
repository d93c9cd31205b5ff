"""The execute policy head alone on the frozen LLM's states: which block, which phrasings, labels on/off.

No CMT and no upper stack run for execute from the scene: the head (``crossllm/action/policy_head.py``)
reads the execute prompt's token states after a low frozen block and the first frame. This script
trains the head alone, as the full model trains it on execute steps (the states are computed
once per distinct prompt), then judges all test trajectories: the canonical command, the
paper's 9 phrasings and the unseen words. Minutes instead of a full run, for choosing a block,
a width or a phrasing mix.

    python benchmarks/policy_probe.py --layer 2 --steps 1500
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, machine  # noqa: E402

from crossllm import load_config  # noqa: E402
from crossllm.action.policy_head import PolicyHead, auxiliary_loss  # noqa: E402
from crossllm.model.command_states import CommandStates  # noqa: E402
from crossllm.evaluation.judge import SampleContext  # noqa: E402
from crossllm.evaluation.robustness import DEFAULT_PATTERNS, render  # noqa: E402
from crossllm.evaluation.runner import load_eval_dataset  # noqa: E402
from crossllm.evaluation.signals_eval import make_judge  # noqa: E402
from crossllm.tasks.base import masked_mse  # noqa: E402
from crossllm.tasks.phrasing import read_paraphrases, read_phrasings, rephrase  # noqa: E402
from crossllm.tasks.signals import SIGNAL_PROMPTS, signal_action  # noqa: E402
from crossllm.training.train import build  # noqa: E402


class States:
    """Token states after ``layer`` of each distinct execute prompt, computed once."""

    def __init__(self, model, layer: int):
        self.model = model
        self.kept = CommandStates(lambda ids, mask: model.adapter.states_at(ids, mask, layer))

    def __call__(self, commands: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        text = self.model.tokenize([SIGNAL_PROMPTS["execute"].format(description=c) for c in commands])
        return self.kept(text.input_ids, text.prompt_mask)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/smollm2-135m.yaml")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--layer", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--phrasing-share", type=float, default=0.5)
    ap.add_argument("--paraphrase-share", type=float, default=0.0)
    ap.add_argument("--labels", action="store_true", help="auxiliary losses on the task's labels")
    ap.add_argument("--aux-weight", type=float, default=0.1, help="the weight of each auxiliary loss")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    cfg = load_config(args.config, args.set)
    dataset = load_eval_dataset(cfg, None)
    _, model, _ = build(cfg, dataset=dataset)
    model.eval()
    horizon = model.config.action.output_horizon()
    states = States(model, args.layer)
    train, test = dataset.split("train"), dataset.split("test")
    shown = (lambda t: t.replace("-", " ")) if cfg.data.replace_hyphens else (lambda t: t)
    phrasings = read_phrasings()
    paraphrases = read_paraphrases()
    verbs = sorted({s.verb for s in dataset.samples})
    palette = sorted({c for s in dataset.samples for c in s.arrangement})
    head = PolicyHead(model.adapter.hidden_size, model.config.action.vision_dim, model.config.action.joint_dim,
                      horizon, width=args.width)
    every = [shown(d) for s in train for d in s.descriptions]
    x, m = states(sorted(set(every)) + [rephrase(p, d) for p in phrasings for d in sorted(set(every))])
    head.fit_command_statistics(x, m)
    if args.labels:
        head.add_auxiliary("verb", (), len(verbs))
        head.add_auxiliary("moved", (), 3)
        head.add_auxiliary("arrangement", (3,), len(palette))
    opt = torch.optim.AdamW(head.parameters(), lr=args.lr, weight_decay=0.0)
    warm = 50
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1, (s + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(s, args.steps) / args.steps)))
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    for step in range(args.steps):
        batch = [train[i] for i in rng.choice(len(train), 16, replace=False)]
        commands = []
        for s in batch:
            d = shown(s.descriptions[rng.integers(len(s.descriptions))])
            if rng.random() < args.paraphrase_share and paraphrases.get(s.verb):
                opts = paraphrases[s.verb]
                d = f"{opts[rng.integers(len(opts))]} {d.rpartition(' ')[2]}"
            if rng.random() < args.phrasing_share:
                d = rephrase(phrasings[rng.integers(len(phrasings))], d)
            commands.append(d)
        c, cm = states(commands)
        action, target = signal_action(model, "execute", batch, protocol="scene")
        pred, aux = head(c, cm, action.first_joints, action.decoder_vision[:, 0], horizon - 1, return_auxiliary=True)
        loss = masked_mse(pred, target, action.output_mask[:, 1:])
        if args.labels:
            labels = {"verb": torch.tensor([verbs.index(s.verb) for s in batch]),
                      "moved": torch.tensor([s.position_index for s in batch]),
                      "arrangement": torch.tensor([[palette.index(k) for k in s.arrangement] for s in batch])}
            for part in auxiliary_loss(aux, labels).values():
                loss = loss + args.aux_weight * part
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(head.parameters(), 1.0)
        opt.step()
        sched.step()
        if step % 250 == 0:
            print(f"step {step} loss {float(loss):.4f} ({time.time() - t0:.0f} s)", flush=True)
    train_s = time.time() - t0
    judge, _ = make_judge(dataset)
    head.eval()
    words = yaml.safe_load((ROOT / "crossllm" / "evaluation" / "unseen_words.yaml").read_text())

    @torch.no_grad()
    def judged(commands: list[str], samples: list) -> dict:
        ok = succ = 0
        for i in range(0, len(samples), 64):
            b, cmd = samples[i:i + 64], commands[i:i + 64]
            c, cm = states(cmd)
            action, _ = signal_action(model, "execute", b, protocol="scene")
            pred = head(c, cm, action.first_joints, action.decoder_vision[:, 0], horizon - 1)
            traj = torch.cat([action.first_joints[:, None], pred], 1).numpy()
            for row, s in zip(traj, b):
                v = judge.judge(model.normalizers.joints.inverse(row), SampleContext(s.action))
                ok, succ = ok + v.action_ok, succ + v.successful
        return {"action_ok": ok / len(samples), "successful": succ / len(samples)}

    rows = {"canonical": judged([shown(s.descriptions[0]) for s in test], test)}
    for p in DEFAULT_PATTERNS:
        rows[p] = judged([render(p, s.verb, s.colour, cfg.data.replace_hyphens) for s in test], test)
    for kind, table in (("unseen verbs", words["verbs"]), ("unseen colours", words["colours"])):
        cmds, smp = [], []
        for s in test:
            for w in table.get(s.verb if kind == "unseen verbs" else s.colour, []):
                cmds.append(f"{w} {s.colour}" if kind == "unseen verbs" else f"{shown(s.verb)} {w}")
                smp.append(s)
        rows[kind] = judged(cmds, smp)
    for k, v in rows.items():
        print(f"{k:40s} action ok {100 * v['action_ok']:5.1f}  successful {100 * v['successful']:5.1f}")
    nine = [rows[p]["successful"] for p in DEFAULT_PATTERNS]
    print(f"9 phrasings: mean {100 * np.mean(nine):.1f}, worst loss {100 * (rows['canonical']['successful'] - min(nine)):.1f}"
          f"; train {train_s:.0f} s")
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps({**vars(args), "rows": rows, "train_s": train_s, "machine": machine()}) + "\n")


if __name__ == "__main__":
    main()
