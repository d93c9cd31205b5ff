"""Training-time health checks of the action pathway, cheap enough to run every few epochs.

A recipe can lower every loss while the CMT learns a constant offset that ignores the
action (a soft prompt): describe then says the most frequent description whatever the
robot did. Two numbers on a fixed probe batch show it while training runs:

- ``sensitivity``: for the task's signals that read an action (``text_sensitivity_signals``;
  nico: describe, repeat action), the share of probe samples whose teacher-forced greedy
  tokens change when the sample gets another sample's action (a partner with another
  description), and the mean absolute change of the labelled logits. 0 means the language output ignores the action.
- ``residual_ratio``: per signal, the mean over valid tokens of |W·x| / |h|, how strongly
  the CMT rewrites the LLM's states at the split (translate should stay near 0).
"""
from __future__ import annotations

import numpy as np
import torch

from .common import select_indices
from .sensitivity import partners
from .signals_eval import task_batch


def residual_ratio(hidden: torch.Tensor, lower: torch.Tensor, mask: torch.Tensor) -> float:
    ratio = (hidden - lower).float().norm(dim=-1) / lower.float().norm(dim=-1).clamp(min=1e-6)
    m = mask.bool()
    return float(ratio[m].mean()) if m.any() else 0.0


class ActionProbe:
    """A fixed batch of ``size`` samples of ``split``; :meth:`__call__` measures the model on it."""

    def __init__(self, task, split: str = "test", size: int = 16):
        self.task, self.split = task, split
        n = len(task.samples(split))
        if n == 0:
            split, n = "train", len(task.samples("train"))
            self.split = split
        self.indices = select_indices(n, size)
        samples = task.samples(self.split)
        keys = [task.sensitivity_key(samples[i]) for i in self.indices]
        self.partner = [self.indices[q] for q in partners(keys, list(range(len(self.indices))))]

    @torch.no_grad()
    def __call__(self, model, signals) -> dict:
        was_training = model.training
        model.eval()
        result: dict = {"residual_ratio": {}, "sensitivity": {}}
        for signal in signals:
            b = task_batch(self.task, signal, self.split, self.indices)
            text = model.tokenize(b.prompts, b.targets, max_len=self.task.cfg.data.max_language_tokens)
            reads = signal in self.task.text_sensitivity_signals and b.targets is not None and text.labels is not None
            out = model(text, b.action.to(model.device), logits=reads, joints=False)
            result["residual_ratio"][signal] = residual_ratio(out.hidden, out.lower, text.attention_mask)
            if reads:
                other = task_batch(self.task, signal, self.split, self.partner).action.to(model.device)
                swapped = model(text, other, lower=out.lower, logits=True, joints=False)
                result["sensitivity"][signal] = _token_change(out.logits, swapped.logits, text.labels,
                                                              model.is_encoder_decoder)
        model.train(was_training)
        return result


def _token_change(a: torch.Tensor, b: torch.Tensor, labels: torch.Tensor, encoder_decoder: bool) -> dict:
    if not encoder_decoder:  # position t predicts token t+1
        a, b, labels = a[:, :-1], b[:, :-1], labels[:, 1:]
    m = labels != -100
    changed = ((a.argmax(-1) != b.argmax(-1)) & m).any(1)
    delta = (a - b).abs().amax(-1)[m]
    return {"changed_share": float(changed.float().mean()), "max_logit_change": float(np.mean(delta.tolist()))}
