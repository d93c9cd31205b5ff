"""The task contract: data -> batches tagged with a mode signal, and the loss for each.

A task plugin is one class registered with ``@register_task("name")``. It receives the
run config and data set, and implements :meth:`Task.batch` (which builds a
:class:`SignalBatch` for a signal from a list of sample indices). The shared
:meth:`Task.loss` covers the usual case: language cross-entropy through the frozen upper
stack or an MSE on the hidden states (the "h-vector"), plus a masked joint MSE.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor

from ..action.lstm import ActionBatch
from ..action.policy_head import auxiliary_loss
from ..configuration.registry import Registry
from ..model.text import IGNORE

TASKS: Registry[type["Task"]] = Registry(
    "task", "To add one, subclass crossllm.tasks.Task and decorate it with @register_task('<name>').")


# the weight of each auxiliary label's cross-entropy beside the joint MSE (docs/recipe.md)
AUXILIARY_WEIGHT = 0.1


def register_task(name: str):
    def deco(cls):
        cls.name = name
        return TASKS.register(name)(cls)

    return deco


@dataclass
class SignalBatch:
    """Everything one training/evaluation step needs for one mode signal."""

    signal: str
    prompts: list[str]
    targets: list[str] | None  # language targets (None: no decoder loss, e.g. h-vector translate)
    action: ActionBatch
    action_target: Tensor  # (B, T-1, J), normalised
    language_loss: str  # "ce" | "mse" (vs. its own frozen states) | "mse_text" (vs. hidden_targets') | "none"
    indices: list[int] = field(default_factory=list)
    references: list[str] | None = None  # e.g. reference translations, for evaluation only
    hidden_targets: list[str] | None = None  # "mse_text": texts whose frozen states are the target
    # labels the task has for the auxiliary heads of the policy head, {name: (B, *shape) class
    # indices} (Task.auxiliary_labels names them; task.auxiliary_labels: false, none)
    labels: dict[str, Tensor] | None = None

    @property
    def action_mask(self) -> Tensor:
        return self.action.output_mask[:, 1:]


class Task(ABC):
    name: ClassVar[str]
    signals: ClassVar[tuple[str, ...]]
    # What evaluation needs to know of a signal, so it never tests a task by name:
    empty_target_signals: ClassVar[tuple[str, ...]] = ()  # language target is EOS only: emptiness is scored
    judged_signals: ClassVar[tuple[str, ...]] = ()  # action target is a whole demonstration: judged
    # the text should read the action: does it change with another sample's action?
    text_sensitivity_signals: ClassVar[tuple[str, ...]] = ()
    # the trajectory should follow the command: does it follow another sample's command?
    command_sensitivity_signals: ClassVar[tuple[str, ...]] = ()

    def __init__(self, run_config, dataset, model):
        self.cfg = run_config
        self.dataset = dataset
        self.model = model

    def samples(self, split: str) -> list:
        return self.dataset.split(split)

    def trajectory_only_signals(self) -> tuple[str, ...]:
        """Signals whose only output is the trajectory under this run's config: trained and
        evaluated without text (and without running the split where the inputs allow)."""
        return ()

    def auxiliary_labels(self) -> dict[str, tuple[tuple[int, ...], int]]:
        """``{name: (shape, classes)}`` of the labels :meth:`batch` gives (``SignalBatch.labels``)
        for the policy head's auxiliary losses; none by default. Inference never reads them."""
        return {}

    @abstractmethod
    def batch(self, signal: str, split: str, indices: list[int], rng: torch.Generator | None,
              variant: int | None = None) -> SignalBatch:
        """The batch of ``signal`` for ``indices`` of ``split``. ``variant``: which of a sample's
        descriptions to use (0: the canonical one, as evaluation asks; None: drawn with ``rng``);
        a task whose samples have one description ignores it."""

    def variant_count(self, split: str) -> int:
        """How many values ``variant`` takes in :meth:`batch` on ``split`` (0..n-1)."""
        return 1

    def reference_variants(self, signal: str, samples: list) -> list[list[str]] | None:
        """Per sample, every language output that counts as right for ``signal`` (evaluation
        scores it as ``sentence_accuracy_any_variant``); None: the reference alone counts."""
        return None

    def sensitivity_key(self, sample) -> str:
        """What a sensitivity partner must differ in from ``sample``: by default its action code."""
        return str(getattr(sample, "action", ""))

    def loss(self, batch: SignalBatch, lower_fn=None, forward=None) -> tuple[Tensor, dict[str, float]]:
        """``alpha·L_lang + beta·L_act``; ``lower_fn(text)`` supplies (cached) lower states and
        ``forward`` the (possibly DDP-wrapped) model call."""
        model, tc = self.model, self.cfg.train
        text = model.tokenize(batch.prompts, batch.targets, max_len=self.cfg.data.max_language_tokens)
        split_unused = batch.language_loss == "none" and model.command_only(batch.action)
        lower = lower_fn(text) if lower_fn is not None and not split_unused else None
        forward = forward or model
        want = "labelled" if batch.language_loss == "ce" else False
        out = forward(text, batch.action.to(model.device), lower=lower, logits=want,
                      hidden=batch.language_loss != "none")
        if batch.language_loss == "ce":
            l_lang = language_ce(out.logits, text.labels, model.is_encoder_decoder, out.logit_labels)
        elif batch.language_loss == "mse":
            m = text.attention_mask.unsqueeze(-1).to(out.hidden.dtype)
            diff = (out.hidden - out.lower.detach()) ** 2 * m
            l_lang = diff.sum() / (m.sum() * out.hidden.shape[-1]).clamp(min=1)
        elif batch.language_loss == "mse_text":
            l_lang = self._hidden_text_mse(out.hidden, text.attention_mask, batch.hidden_targets, lower_fn)
        else:
            l_lang = out.joints.new_zeros(())
        l_act = masked_mse(out.joints, batch.action_target.to(out.joints.device), batch.action_mask.to(out.joints.device))
        total = tc.alpha * l_lang + tc.beta * l_act
        logs = {"language": float(l_lang.detach()), "action": float(l_act.detach())}
        for name, l_part in auxiliary_loss(out.auxiliary or {}, batch.labels or {}).items():
            total = total + AUXILIARY_WEIGHT * l_part
            logs[name] = float(l_part.detach())
        for name, logits in (out.auxiliary or {}).items():  # DDP waits for a gradient of every output
            if name not in (batch.labels or {}) and logits.requires_grad:  # it can reach: zeros, then
                total = total + 0.0 * logits.float().sum()
        return total, {"loss": float(total.detach()), **logs}

    def _hidden_text_mse(self, hidden: Tensor, mask: Tensor, texts: list[str], lower_fn) -> Tensor:
        """The paper's h-vector ablation: match the frozen states of another text (zero-padded
        to a common length, compared where the target is valid), as the released code did."""
        model = self.model
        tt = model.tokenize(texts, max_len=self.cfg.data.max_language_tokens)
        target = lower_fn(tt) if lower_fn is not None else model.lower(tt.input_ids, tt.attention_mask)
        n = max(hidden.shape[1], target.shape[1])
        pad = lambda x: F.pad(x, (0, 0, 0, n - x.shape[1]))  # noqa: E731
        h = pad(hidden * mask.unsqueeze(-1).to(hidden.dtype))
        m = F.pad(tt.attention_mask, (0, n - tt.attention_mask.shape[1])).unsqueeze(-1).to(h.dtype)
        return ((h - pad(target)) ** 2 * m).sum() / (m.sum() * h.shape[-1]).clamp(min=1)


def language_ce(logits: Tensor, labels: Tensor, encoder_decoder: bool, row_labels: Tensor | None = None) -> Tensor:
    """Mean cross-entropy over labelled tokens only (padding is IGNORE, never counted).
    ``row_labels``: ``logits`` are already the (N, V) labelled rows, with these labels."""
    if row_labels is not None:
        return F.cross_entropy(logits.float(), row_labels)
    if not encoder_decoder:  # causal LM: position t predicts token t+1
        logits, labels = logits[:, :-1], labels[:, 1:]
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]).float(), labels.reshape(-1), ignore_index=IGNORE)


def masked_mse(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    m = mask.unsqueeze(-1).to(pred.dtype)
    return ((pred - target) ** 2 * m).sum() / (m.sum() * pred.shape[-1]).clamp(min=1)
