"""Add a method at run time: ``cmt-gain``, the CMT with one more trainable scalar, a gain on
the action input, trained and evaluated without touching the package.

    python examples/custom_method.py                          # SmolLM2-135M (offline), CLANT or synthetic
    CROSSLLM_EXAMPLE_TINY=1 python examples/custom_method.py  # seconds: tiny random Llama, synthetic data

A method is a config class (the ``ModelConfig`` sections it reads; ``method`` defaults to its
name), a model class (a ``CrossModel`` subclass: build the trainable parts in
``_build_modules``) and one ``register_method`` call. Inside the package the same three
pieces make a folder ``crossllm/methods/<name>/``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import torch
from torch import nn

from crossllm import CrossModel, load_config, register_method
from crossllm.evaluation.runner import evaluate_command
from crossllm.methods.cmt import CMTModel, CMTModelConfig
from crossllm.configuration.schema import check
from crossllm.training.train import train

from _tiny import TINY, tiny_overrides  # the seconds-long smoke-test mode (CROSSLLM_EXAMPLE_TINY=1)


@dataclass
class GainConfig:  # the section model.gain
    init: float = 1.0

    def validate(self) -> None:
        check(self.init > 0, f"gain.init must be > 0, got {self.init}")


@dataclass
class GainCMTConfig(CMTModelConfig):  # keeps the cmt section, adds gain
    method: str = "cmt-gain"
    gain: GainConfig = field(default_factory=GainConfig)

    def validate(self) -> None:
        super().validate()
        self.gain.validate()


class GainCMTModel(CMTModel):
    """The CMT reads the action input times a learned gain (one scalar)."""

    def _build_modules(self) -> None:
        super()._build_modules()
        self.action_gain = nn.Parameter(torch.tensor(float(self.config.gain.init)))

    def action_memory(self, action):
        return super().action_memory(dataclasses.replace(action, features=action.features * self.action_gain))


register_method("cmt-gain", GainCMTConfig, GainCMTModel)


def main() -> None:
    overrides = tiny_overrides("llama", steps=2) if TINY else [
        "model.llm=smollm2-135m-instruct", "model.split=15", "data.source=auto", "train.max_steps=100",
        "out=runs/cmt-gain"]
    cfg = load_config(None, [*overrides, "model.method=cmt-gain", "model.gain.init=0.5"])
    result = train(cfg, progress=not TINY)
    model = CrossModel.from_pretrained(str(result.final_checkpoint))  # the checkpoint rebuilds the method
    print(f"trained {result.step} steps of {model.config.method}: action gain {model.action_gain.item():.4f}, "
          f"{model.parameter_report()['total']['trainable']:,} trainable parameters")
    out = evaluate_command(str(cfg.out), signals=["describe", "execute"], limit=4 if TINY else 120,
                           progress=not TINY)
    print(f"wrote {out / 'report.md'}")


if __name__ == "__main__":
    main()
