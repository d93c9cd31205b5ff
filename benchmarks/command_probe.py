"""Which frozen block of the LLM says the verb and the colour of a command that training never
phrased that way: a linear probe per block (no CMT, no training of the LLM).

    python benchmarks/command_probe.py --config configs/smollm2-135m.yaml --layers 2,4,8,15

For each block, the execute prompts' states after it are averaged over the prompt's tokens
(``model.action.command_pool: mean`` at ``model.action.command_layer``), standardised, and a
linear reader of the verb and one of the colour are fit on the training commands: the data
set's descriptions and their training phrasings (``crossllm/tasks/phrasings.txt``). They are
then asked about the test samples' commands in the paper's 9 phrasings, in
``configs/patterns/extra.txt`` and with the unseen words of ``crossllm eval --unseen-words``.
Each figure is the mean over ``--seeds`` fits. Two minutes on 2 cores for SmolLM2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, machine, write_json  # noqa: E402

from crossllm import load_config  # noqa: E402
from crossllm.evaluation.robustness import DEFAULT_PATTERNS, load_patterns, render  # noqa: E402
from crossllm.evaluation.runner import load_eval_dataset  # noqa: E402
from crossllm.tasks.phrasing import read_phrasings, rephrase  # noqa: E402
from crossllm.tasks.signals import SIGNAL_PROMPTS  # noqa: E402
from crossllm.training.train import build  # noqa: E402


def command_sets(cfg, dataset) -> tuple[dict, dict, list, list]:
    """Training commands -> (verb, colour) labels, and the test sets by name."""
    import yaml

    train_samples, test_samples = dataset.split("train"), dataset.split("test")
    verbs = sorted({s.verb for s in train_samples})
    colours = sorted({s.colour for s in train_samples})
    shown = (lambda t: t.replace("-", " ")) if cfg.data.replace_hyphens else (lambda t: t)

    def label(s):
        return verbs.index(s.verb), colours.index(s.colour)

    train = {}
    for s in train_samples:
        for d in map(shown, s.descriptions):
            train[d] = label(s)
            for pattern in read_phrasings():
                train[rephrase(pattern, d)] = label(s)
    extra = load_patterns(ROOT / "configs" / "patterns" / "extra.txt")
    sets: dict[str, dict] = {p: {} for p in ["{verb} {colour}", *DEFAULT_PATTERNS, *extra]}
    words = yaml.safe_load((ROOT / "crossllm" / "evaluation" / "unseen_words.yaml").read_text())
    sets["unseen verbs"], sets["unseen colours"] = {}, {}
    for s in test_samples:
        for p in sets:
            if "{" in p:
                sets[p][render(p, s.verb, s.colour, cfg.data.replace_hyphens)] = label(s)
        for v in words["verbs"].get(s.verb, []):
            sets["unseen verbs"][f"{v} {s.colour}"] = label(s)
        for c in words["colours"].get(s.colour, []):
            sets["unseen colours"][f"{shown(s.verb)} {c}"] = label(s)
    return train, sets, extra, [verbs, colours]


@torch.no_grad()
def pooled_states(model, commands: list[str], layers: list[int]) -> dict[int, torch.Tensor]:
    """{layer: (N, H)} the mean over each execute prompt's tokens of the states after that block."""
    out: dict[int, list] = {k: [] for k in layers}
    for start in range(0, len(commands), 64):
        prompts = [SIGNAL_PROMPTS["execute"].format(description=c) for c in commands[start:start + 64]]
        text = model.tokenize(prompts)
        m = text.prompt_mask.unsqueeze(-1).float()
        for k in layers:
            h = model.adapter.states_at(text.input_ids, text.attention_mask, k).float()
            out[k].append((h * m).sum(1) / m.sum(1))
    return {k: torch.cat(v) for k, v in out.items()}


def fit_and_ask(x: torch.Tensor, y: torch.Tensor, asked: dict[str, tuple[torch.Tensor, torch.Tensor]],
                classes: int, seed: int) -> dict[str, float]:
    torch.manual_seed(seed)
    mean, std = x.mean(0), x.std(0).clamp(min=1e-4)
    reader = torch.nn.Linear(x.shape[1], classes)
    opt = torch.optim.Adam(reader.parameters(), 1e-2, weight_decay=1e-3)
    for _ in range(300):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(reader((x - mean) / std), y).backward()
        opt.step()
    with torch.no_grad():
        return {name: float((reader((a - mean) / std).argmax(-1) == b).float().mean()) for name, (a, b) in asked.items()}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="a linear probe of verb and colour per frozen block of the LLM")
    parser.add_argument("--config", default="configs/smollm2-135m.yaml")
    parser.add_argument("--layers", default="2,4,8,15", help="comma-separated block numbers")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    layers = [int(x) for x in args.layers.split(",")]
    cfg = load_config(args.config)
    dataset = load_eval_dataset(cfg, None)
    _, model, _ = build(cfg, dataset=dataset)
    model.eval()
    train, sets, extra, (verbs, colours) = command_sets(cfg, dataset)
    commands = list(train)
    x_train = pooled_states(model, commands, layers)
    y_train = torch.tensor([train[c] for c in commands])
    x_sets = {name: pooled_states(model, list(s), layers) for name, s in sets.items()}
    y_sets = {name: torch.tensor(list(s.values())) for name, s in sets.items()}
    groups = {"9 phrasings": list(DEFAULT_PATTERNS), "extra.txt": extra}
    rows = []
    print(f"{len(commands)} training commands; {len(dataset.split('test'))} test samples\n")
    print("| block | 9 phrasings: verb, mean (worst) | colour, mean (worst) | extra.txt: verb / colour, mean | "
          "unseen verbs: verb | unseen colours: colour |\n| ---: | ---: | ---: | ---: | ---: | ---: |")
    for k in layers:
        right = {}
        for part, classes in ((0, len(verbs)), (1, len(colours))):
            asked = {name: (x_sets[name][k], y_sets[name][:, part]) for name in sets}
            runs = [fit_and_ask(x_train[k], y_train[:, part], asked, classes, seed) for seed in range(args.seeds)]
            right[part] = {name: sum(r[name] for r in runs) / len(runs) for name in sets}

        def mean(part, names):
            return 100 * sum(right[part][n] for n in names) / len(names)

        def worst(part, names):
            return 100 * min(right[part][n] for n in names)

        nine = groups["9 phrasings"]
        row = {"block": k, "verb": right[0], "colour": right[1]}
        rows.append(row)
        print(f"| {k} | {mean(0, nine):.1f} ({worst(0, nine):.1f}) | {mean(1, nine):.1f} ({worst(1, nine):.1f}) "
              f"| {mean(0, extra):.1f} / {mean(1, extra):.1f} | {100 * right[0]['unseen verbs']:.1f} "
              f"| {100 * right[1]['unseen colours']:.1f} |", flush=True)
    result = {"config": args.config, "seeds": args.seeds, "machine": machine(), "rows": rows}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
