"""How fast can the action encoder alone learn what describe needs? (no LLM, minutes on CPU)

Trains PTAE's ActionEncoder (bidirectional LSTM) with a mean-pooled linear head on the two
things a CLANT description names: the verb (from the joints) and the colour of the cube
that is moved (a product of the vision, which shows all three cubes, and the arm's
position). Prints test accuracy of both every 100 steps for each ``data.vision_gain``.
This is the upper bound of what the CMT can read from the encoder in as many steps, since
here every sample of every batch trains the colour directly.

    python benchmarks/vision_gain.py --gain 1 --gain 6 --steps 400
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.rnn import pad_sequence


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gain", type=float, action="append", default=None)
    ap.add_argument("--scaling", default="standard", choices=("minmax", "standard"))
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from crossllm.action.lstm import ActionEncoder
    from crossllm.data import fit_normalizers, load_dataset, resolve_data_root

    dataset = load_dataset(str(resolve_data_root(None)))
    colours = sorted({s.colour for s in dataset.train})
    verbs = sorted({s.verb for s in dataset.train})
    for gain in args.gain or [1.0, 6.0]:
        norms = fit_normalizers(dataset, "train", args.scaling, gain)

        def encode(samples):
            x = [torch.tensor(np.concatenate([norms["vision"].transform(s.vision),
                                              norms["joints"].transform(s.joints)], 1), dtype=torch.float32)
                 for s in samples]
            labels = torch.tensor([[colours.index(s.colour), verbs.index(s.verb)] for s in samples])
            return pad_sequence(x, batch_first=True), torch.tensor([len(s.joints) for s in samples]), labels

        torch.manual_seed(args.seed)
        encoder = ActionEncoder(dataset.train[0].vision.shape[1] + dataset.train[0].joints.shape[1])
        head = nn.Linear(encoder.output_size, len(colours) + len(verbs))
        opt = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=args.lr)

        def logits(x, lengths):
            mask = (torch.arange(x.shape[1])[None] < lengths[:, None]).unsqueeze(-1).float()
            return head((encoder(x, lengths) * mask).sum(1) / mask.sum(1))

        test = encode(dataset.test)
        gen = torch.Generator().manual_seed(args.seed)
        curve, t0 = [], time.time()
        for step in range(1, args.steps + 1):
            x, lengths, y = encode([dataset.train[i] for i in torch.randint(len(dataset.train), (args.batch,), generator=gen)])
            out = logits(x, lengths)
            loss = F.cross_entropy(out[:, :len(colours)], y[:, 0]) + F.cross_entropy(out[:, len(colours):], y[:, 1])
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step % 100 == 0 or step == args.steps:
                with torch.no_grad():
                    out = logits(*test[:2])
                colour = (out[:, :len(colours)].argmax(1) == test[2][:, 0]).float().mean().item()
                verb = (out[:, len(colours):].argmax(1) == test[2][:, 1]).float().mean().item()
                curve.append({"step": step, "colour": round(colour, 3), "verb": round(verb, 3)})
        print(json.dumps({"gain": gain, "scaling": args.scaling, "lr": args.lr, "batch": args.batch,
                          "seed": args.seed, "seconds": round(time.time() - t0, 1), "curve": curve}), flush=True)


if __name__ == "__main__":
    main()
