"""Which action decoder can learn execute from the scene alone? (no LLM; seconds to a minute)

The scene protocol's execute inputs (``crossllm/action/scene.py``: the first frame only, an 85-step
horizon, targets held at their final pose), CLANT's training split, batch 16, AdamW with
warm-up 50 and a cosine decay; then the FK judge on all 360 test trajectories. The decoder's
context stands in for the CMT's pooled output:

- ``oracle``: the one-hot action code (which of the 12 motions; the upper bound);
- ``command``: one-hot verb and colour, what the command says. Which cube that is, the
  decoder must read from the first frame's vision (the conjunction execute needs).

Decoders: ``lstm`` (PTAE's, ``crossllm.action.lstm.ActionDecoder``, each step reading the first
frame's vision), ``mlp`` (the whole chunk from ``[context, scene]``) and ``chunk``
(``crossllm.action.chunk.ChunkDecoder``: the same with the command ⊙ scene product).

    python benchmarks/scene_decoder.py --decoder lstm --context oracle
    python benchmarks/scene_decoder.py --decoder chunk --context command --steps 300 --steps 600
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
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_data, machine  # noqa: E402

HORIZON = 85


class _MLPChunk(nn.Module):
    """The ablation: the chunk from ``[context, first frame]`` with no product term."""

    def __init__(self, context_size: int, hidden: int = 512):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(context_size + 40, hidden), nn.GELU(), nn.Linear(hidden, hidden),
                                 nn.GELU(), nn.Linear(hidden, (HORIZON - 1) * 10))

    def forward(self, context, first_joints, vision, steps, lengths=None):
        delta = self.net(torch.cat([context, first_joints, vision[:, 0]], -1)).view(-1, HORIZON - 1, 10)
        return torch.tanh(torch.atanh(first_joints.clamp(-0.999, 0.999))[:, None] + delta[:, :steps])


def run(dataset, decoder_name: str, context: str, steps: int, lr: float, seed: int, slots: int = 0,
        pointer_weight: float = 0.1, reader: bool = False, verb_bottleneck: bool = False) -> dict:
    from crossllm.action.lstm import ActionDecoder
    from crossllm.action.chunk import ChunkDecoder
    from crossllm.data.normalize import fit_normalizers
    from crossllm.evaluation.judge import ACTION_CODES, SampleContext
    from crossllm.evaluation.signals_eval import make_judge
    from crossllm.tasks.base import masked_mse, readout_losses
    from crossllm.tasks.signals import signal_action

    torch.manual_seed(seed)
    norms = fit_normalizers(dataset, vision_scaling="standard", vision_gain=6.0)  # the shipped recipe's
    # signal_action reads only the normalisers and the horizon
    model = SimpleNamespace(normalizers=SimpleNamespace(joints=norms["joints"], vision=norms["vision"]),
                            config=SimpleNamespace(action=SimpleNamespace(output_horizon=lambda: HORIZON)))
    train, test = dataset.split("train"), dataset.split("test")
    verbs = sorted({s.verb for s in dataset.samples})
    colours = sorted({s.colour for s in dataset.samples})
    width = len(ACTION_CODES) if context == "oracle" else len(verbs) + len(colours)
    palette = sorted({c for s in dataset.samples for c in s.arrangement})

    def contexts(samples) -> torch.Tensor:
        c = torch.zeros(len(samples), width)
        for i, s in enumerate(samples):
            if context == "oracle":
                c[i, ACTION_CODES.index(s.action)] = 1
            else:
                c[i, verbs.index(s.verb)] = c[i, len(verbs) + colours.index(s.colour)] = 1
        return c

    decoder = {"lstm": lambda: ActionDecoder(width, 30, 10), "mlp": lambda: _MLPChunk(width),
               "chunk": lambda: ChunkDecoder(width, 30, 10, HORIZON, slots=slots,
                                             colours=len(palette) if reader else 0,
                                             verbs=len(verbs) if verb_bottleneck else 0)}[decoder_name]()
    opt = torch.optim.AdamW(decoder.parameters(), lr=lr, weight_decay=0.0)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1, (s + 1) / 50) * 0.5 * (1 + math.cos(math.pi * min(s, steps) / steps)))
    rng = np.random.default_rng(seed)
    t0 = time.time()
    for _ in range(steps):
        batch = [train[i] for i in rng.choice(len(train), 16, replace=False)]
        action, target = signal_action(model, "execute", batch, protocol="scene")
        args = (contexts(batch), action.first_joints, action.decoder_vision, action.output_steps,
                action.out_lengths - 1)
        if slots:  # the pointer learns which cube position the demonstration moved
            pred, readout = decoder(*args, return_readout=True)
            supervised = SimpleNamespace(  # the targets NicoTask.batch gives the real model
                pointer_target=torch.tensor([s.position_index for s in batch]),
                scene_target=torch.tensor([[palette.index(c) for c in s.arrangement] for s in batch]),
                verb_target=torch.tensor([verbs.index(s.verb) for s in batch]))
            loss = masked_mse(pred, target, action.output_mask[:, 1:])
            for _, part in readout_losses(readout, supervised):
                loss = loss + pointer_weight * part
        else:
            loss = masked_mse(decoder(*args), target, action.output_mask[:, 1:])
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
    verdicts = []
    with torch.no_grad():
        for i in range(0, len(test), 64):
            batch = test[i:i + 64]
            action, _ = signal_action(model, "execute", batch, protocol="scene")
            pred = decoder(contexts(batch), action.first_joints, action.decoder_vision, action.output_steps)
            traj = torch.cat([action.first_joints[:, None], pred], 1).numpy()
            verdicts += [judge.judge(norms["joints"].inverse(row), SampleContext(s.action)) for row, s in zip(traj, batch)]
    share = lambda k: float(np.mean([getattr(v, k) for v in verdicts]))  # noqa: E731
    return {"decoder": decoder_name, "slots": slots, "reader": reader, "verbs": verb_bottleneck, "split": dataset.meta.get("split_scheme"), "pointer_weight": pointer_weight if slots else None, "context": context, "steps": steps, "lr": lr, "seed": seed, "n": len(test),
            "action_ok": share("action_ok"), "successful": share("successful"), "perfect": share("perfect"),
            "final_loss": float(loss.detach()), "train_s": round(train_s, 1),
            "successful_by_action": {code: round(float(np.mean([v.successful for v, s in zip(verdicts, test)
                                                               if s.action == code])), 3)
                                     for code in sorted({s.action for s in test})}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decoder", choices=("lstm", "mlp", "chunk"), action="append", default=None)
    ap.add_argument("--context", choices=("oracle", "command"), action="append", default=None)
    ap.add_argument("--steps", type=int, action="append", default=None)
    ap.add_argument("--lr", type=float, default=3e-3, help="the recipe's 3e-4 x its decoder lr_scale 10")
    ap.add_argument("--slots", type=int, default=0, help="chunk decoder: point at one of this many scene slots (0: none)")
    ap.add_argument("--pointer-weight", type=float, default=0.1, help="the weight of each readout cross-entropy (pointer, reader, verb)")
    ap.add_argument("--reader", action="store_true",
                    help="chunk decoder with --slots: point by the colour read at each slot (the arrangement supervises it)")
    ap.add_argument("--verbs", action="store_true",
                    help="chunk decoder: read the command only as one of the verbs (the verb supervises it)")
    ap.add_argument("--split", choices=("published", "compositional"), default="published")
    ap.add_argument("--seed", type=int, action="append", default=None)
    ap.add_argument("--json", default="benchmarks/results/scene_decoder.jsonl", help="append one JSON line per run")
    args = ap.parse_args()
    dataset, root = load_data()
    if args.split != "published":
        from crossllm.data.splits import apply_split_scheme
        dataset = apply_split_scheme(dataset, args.split, None)
    for name in args.decoder or ["chunk"]:
        for context in args.context or ["command"]:
            for steps in args.steps or [300]:
                for seed in args.seed or [0]:
                    row = {**run(dataset, name, context, steps, args.lr, seed, args.slots, args.pointer_weight, args.reader, args.verbs), "data": root, "machine": machine()}
                    print(f"{name:5s} {context:7s} steps {steps:4d} seed {seed}: action ok {row['action_ok']:.3f} "
                          f"successful {row['successful']:.3f} perfect {row['perfect']:.3f} "
                          f"loss {row['final_loss']:.4f} ({row['train_s']:.0f} s)", flush=True)
                    print("  successful by action:", row["successful_by_action"])
                    if args.json:
                        with open(args.json, "a") as f:
                            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
