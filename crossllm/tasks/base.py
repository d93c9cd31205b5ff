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
from ..configuration.registry import Registry
from ..model.text import IGNORE

TASKS: Registry[type["Task"]] = Registry(
    "task", "To add one, subclass crossllm.tasks.Task and decorate it with @register_task('<name>').")


def register_task(name: str):
    def deco(cls):
        cls.name = name
        return TASKS.register(name)(cls)

    return deco


# the chunk decoder's readout parts: what supervises each, and the config key that sizes it
_READOUT = {"pointer": ("pointer_target", "chunk_slots", "a sample manipulates scene position"),
            "scene": ("scene_target", "chunk_colours", "a scene shows colour"),
            "verb": ("verb_target", "chunk_verbs", "a command names motion"),
            "moved": ("moved_target", "chunk_slots", "an observed action moves scene position")}


def readout_losses(readout, batch: "SignalBatch") -> list[tuple[str, Tensor]]:
    """Cross-entropy of each part of the chunk decoder's readout that the batch supervises."""
    out = []
    for name, (field_name, key, what) in _READOUT.items():
        logits, target = getattr(readout, name, None), getattr(batch, field_name, None)
        if logits is None or target is None:
            continue
        target = target.to(logits.device)
        if int(target.max()) >= logits.shape[-1]:
            raise ValueError(f"{what} {int(target.max())} (counting from 0), but model.action.{key} is "
                             f"{logits.shape[-1]}: raise it to the data set's count")
        out.append((name, F.cross_entropy(logits.flatten(0, -2).float(), target.flatten())))
    return out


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
    pointer_target: Tensor | None = None  # (B,) the scene position the action manipulates
    scene_target: Tensor | None = None  # (B, slots) the colour index at each scene position
    verb_target: Tensor | None = None  # (B,) which motion the command names
    moved_target: Tensor | None = None  # (B,) the position the observed (input) action moved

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
        lower = lower_fn(text) if lower_fn is not None else None
        forward = forward or model
        want = "labelled" if batch.language_loss == "ce" else False
        extra = {}
        if tc.teacher_readout and (batch.pointer_target is not None or batch.verb_target is not None):
            extra["teacher"] = tuple(None if t is None else t.to(model.device)
                                     for t in (batch.pointer_target, batch.verb_target))
        out = forward(text, batch.action.to(model.device), lower=lower, logits=want, **extra)
        if batch.language_loss == "ce":
            l_lang = language_ce(out.logits, text.labels, model.is_encoder_decoder, out.logit_labels)
        elif batch.language_loss == "mse":
            m = text.attention_mask.unsqueeze(-1).to(out.hidden.dtype)
            diff = (out.hidden - out.lower.detach()) ** 2 * m
            l_lang = diff.sum() / (m.sum() * out.hidden.shape[-1]).clamp(min=1)
        elif batch.language_loss == "mse_text":
            l_lang = self._hidden_text_mse(out.hidden, text.attention_mask, batch.hidden_targets, lower_fn)
        else:
            l_lang = out.hidden.new_zeros(())
        l_act = masked_mse(out.joints, batch.action_target.to(out.joints.device), batch.action_mask.to(out.joints.device))
        total = tc.alpha * l_lang + tc.beta * l_act
        logs = {"language": float(l_lang.detach()), "action": float(l_act.detach())}
        supervised = set()
        for name, l_part in readout_losses(out.readout, batch):
            total = total + getattr(tc, f"{'pointer' if name == 'moved' else name}_weight") * l_part
            logs[name] = float(l_part.detach())
            supervised.add(name)
        for name in set(_READOUT) - supervised:  # DDP waits for a gradient of every output it can
            part = getattr(out.readout, name, None)  # reach; a step that supervises no part sends zeros
            if part is not None and part.requires_grad:
                total = total + 0.0 * part.float().sum()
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
