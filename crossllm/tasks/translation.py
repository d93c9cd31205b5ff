"""``translation``: keep the LLM's own skill. The target of the h-vector loss is the frozen
LLM's hidden state at the split for the same input, so no reference translation is needed."""
from __future__ import annotations

import torch

from .base import SignalBatch, Task, register_task
from .signals import rest_action_for, translate_prompt


@register_task("translation")
class TranslationTask(Task):
    signals = ("translate",)

    def batch(self, signal: str, split: str, indices: list[int], rng: torch.Generator | None,
              variant: int | None = None) -> SignalBatch:
        if signal != "translate":
            raise ValueError(f"task 'translation' has only the signal 'translate', got {signal!r}")
        samples = [self.samples(split)[i] for i in indices]
        prompts = [translate_prompt(self.model, self.cfg.task, s.sentence) for s in samples]
        action, target = rest_action_for(self.model, samples)
        decoder = self.cfg.train.loss == "decoder"
        return SignalBatch("translate", prompts, [s.translation for s in samples] if decoder else None,
                           action, target, "ce" if decoder else "mse", indices, [s.translation for s in samples])
