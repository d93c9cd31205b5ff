"""A custom task plugin: teach the robot rephrased commands, then measure it on the paper's nine.

    python examples/custom_task.py                          # SmolLM2-135M (offline), CLANT or synthetic
    CROSSLLM_EXAMPLE_TINY=1 python examples/custom_task.py  # seconds: tiny random T5, synthetic data

A task is one class registered by name (crossllm.tasks.register_task). This one extends the
built-in "nico" task: during training, half of the execute commands are rephrased with
patterns of its own (none of them is one of the evaluation's nine). Evaluation passes
``rng=None``, which keeps the canonical command, so the robustness patterns stay unseen.
"""
from __future__ import annotations

import json

import torch

from crossllm import load_config
from crossllm.evaluation.robustness import render
from crossllm.evaluation.runner import evaluate_command
from crossllm.tasks import register_task
from crossllm.tasks.nico import NicoTask
from crossllm.tasks.signals import SIGNAL_PROMPTS
from crossllm.training.train import train

from _tiny import TINY, tiny_overrides  # the seconds-long smoke-test mode (CROSSLLM_EXAMPLE_TINY=1)

# Training phrasings; placeholders as in robustness pattern files ({verb}, {Colour}, {alt}, ...).
TRAIN_PATTERNS = ("Could you {verb} {colour}", "{Verb} {colour}, robot", "I want you to {verb} the {colour} one",
                  "{Colour}: {verb} it")


@register_task("nico-paraphrase")
class ParaphraseTask(NicoTask):
    def batch(self, signal, split, indices, rng, variant=None):
        batch = super().batch(signal, split, indices, rng, variant)
        if signal != "execute" or rng is None:
            return batch
        samples = [self.samples(split)[i] for i in indices]
        replace = self.cfg.data.replace_hyphens
        for k, s in enumerate(samples):
            if torch.rand((), generator=rng) < 0.5:  # keep the CLANT wording for the other half
                pattern = TRAIN_PATTERNS[int(torch.randint(len(TRAIN_PATTERNS), (), generator=rng))]
                command = render(pattern, s.verb, s.colour, replace)
                batch.prompts[k] = SIGNAL_PROMPTS["execute"].format(description=command)
        return batch


def main() -> None:
    if TINY:
        base = tiny_overrides("t5") + ["model.split=null"]
    else:
        base = ["model.llm=smollm2-135m-instruct", "model.split=15", "data.source=auto", "train.max_steps=300",
                "train.lr=1e-3", "out=runs/custom-task"]
    cfg = load_config(None, base + ["task.name=nico-paraphrase"])
    train(cfg, progress=not TINY)
    # The evaluator builds the task named in the checkpoint's run config: it must be registered in
    # this process (importing this file does it), which is why this script evaluates in-process.
    out = evaluate_command(str(cfg.out), robustness=True, limit=4 if TINY else 120, progress=not TINY)
    rob = json.loads((out / "metrics.json").read_text())["robustness"]["test"]
    print(f"baseline '{rob['baseline']['example']}': NRMSE {rob['baseline']['nrmse']:.2f} %")
    for r in rob["patterns"].values():
        print(f"  {r['example']:<36} NRMSE {r['nrmse']:6.2f} %  successful {100 * r['successful']:5.1f} %")


if __name__ == "__main__":
    main()
