"""Does the frozen LLM know what an unseen word means? Nearest training word by hidden state.

    python benchmarks/word_geometry.py [--llm smollm2-135m-instruct] [--json results/word-geometry-smollm2.json]

For every word of crossllm/evaluation/unseen_words.yaml (not the made-up controls), the
command is written with it ("execute: push crimson", "execute: nudge forward red") and with
each training word of its kind; at every block, the unseen word's tokens (mean over them) are
compared by cosine, after centring on the training words' mean, with the training words'. The
figure is the share of unseen words whose nearest training word is the one they stand for.
A head that reads the command from a block can only generalise to a word where this geometry
puts it near its meaning: where it is at chance, no reading of that block will.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
VOCABULARY = ROOT / "crossllm" / "evaluation" / "unseen_words.yaml"


def word_states(model, tokenizer, command: str, word: str) -> torch.Tensor:
    """(blocks + 1, hidden): the mean hidden state of ``word``'s tokens at the end of ``command``."""
    start = tokenizer(command[: len(command) - len(word)].rstrip(), return_tensors="pt").input_ids.shape[1]
    enc = tokenizer(command, return_tensors="pt")
    with torch.no_grad():
        hidden = model(**enc, output_hidden_states=True).hidden_states
    return torch.stack([h[0, start:].mean(0) for h in hidden])


def nearest_share(model, tokenizer, kind: str, vocabulary: dict) -> list[float]:
    def command(word: str) -> tuple[str, str]:
        if kind == "colours":
            return f"execute: push {word}", word
        return f"execute: {word} red", f"{word} red"

    known = list(vocabulary[kind])
    unseen = [(w, k) for k, words in vocabulary[kind].items() for w in words]
    train = torch.stack([word_states(model, tokenizer, *command(k.replace("-", " "))) for k in known])
    test = torch.stack([word_states(model, tokenizer, *command(w)) for w, _ in unseen])
    shares = []
    for block in range(train.shape[1]):
        centre = train[:, block].mean(0)
        a = torch.nn.functional.normalize(test[:, block] - centre, dim=-1)
        b = torch.nn.functional.normalize(train[:, block] - centre, dim=-1)
        picked = (a @ b.T).argmax(1).tolist()
        shares.append(sum(known[i] == k for i, (_, k) in zip(picked, unseen)) / len(unseen))
    return shares


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--llm", default="smollm2-135m-instruct")
    ap.add_argument("--json", default=None, help="write the result (a results/ source) here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from crossllm.model.loading import load_llm

    model, tokenizer = load_llm(args.llm)[:2]
    model.eval()
    vocabulary = yaml.safe_load(VOCABULARY.read_text())
    colours = nearest_share(model, tokenizer, "colours", vocabulary)
    verbs = nearest_share(model, tokenizer, "verbs", vocabulary)
    chance = {"colours": 1 / len(vocabulary["colours"]), "verbs": 1 / len(vocabulary["verbs"])}
    rows = [[str(b), f"{100 * c:.0f}", f"{100 * v:.0f}"] for b, (c, v) in enumerate(zip(colours, verbs))]
    result = {"name": "word-geometry", "llm": args.llm,
              "commands": [f"python benchmarks/word_geometry.py --llm {args.llm}"],
              "chance": chance,
              "table": {"columns": ["after block", "unseen colours: nearest is right (%)",
                                    "unseen verbs: nearest is right (%)"], "rows": rows}}
    print(f"chance: colours {100 * chance['colours']:.0f} %, verbs {100 * chance['verbs']:.0f} %")
    for row in rows:
        print(" ".join(f"{c:>6}" for c in row))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main()
