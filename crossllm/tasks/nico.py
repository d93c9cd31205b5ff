"""``nico``: the PTAE mode signals on CLANT-structured data (paper section 3.3).

| signal          | language input                  | action input          | language target | action target            |
|-----------------|---------------------------------|-----------------------|-----------------|--------------------------|
| translate       | prefix + English sentence       | initial joints, 0 vis | (h-vector)      | initial joints repeated  |
| describe        | "describe:"                     | full sequence         | description     | final joints repeated    |
| execute         | "execute: " + description       | first step repeated   | "" (EOS only)   | full joint sequence      |
| repeat_action   | "repeat action:"                | full sequence         | ""              | full joint sequence      |
| repeat_language | "repeat language: " + descr.    | first step repeated   | description     | initial joints repeated  |

One of the 4 description variants (synonyms) is drawn per use. With
``task.describe_action=trajectory`` describe's decoder gets repeat action's vision and target
(the whole trajectory) instead of the final pose held.
"""
from __future__ import annotations

import torch

from ..action.object_token import MOVED
from ..action.policy_head import TARGET
from .base import SignalBatch, Task, register_task
from .phrasing import read_paraphrases, read_phrasings, rephrase
from .signals import SIGNAL_PROMPTS, signal_action, translate_prompt


@register_task("nico")
class NicoTask(Task):
    signals = ("translate", "describe", "execute", "repeat_action", "repeat_language")
    empty_target_signals = ("execute", "repeat_action")
    judged_signals = ("execute", "repeat_action")
    text_sensitivity_signals = ("describe", "repeat_action")
    command_sensitivity_signals = ("execute",)

    def trajectory_only_signals(self) -> tuple[str, ...]:
        """Execute from the scene with the policy head trains and is judged on its trajectory
        alone: neither the CMT nor the upper stack runs for it, so it has no text."""
        scene_policy = self.model.config.action.decoder == "policy" and self.cfg.task.protocol == "scene"
        return ("execute",) if scene_policy else ()

    def description(self, sample, rng: torch.Generator | None, variant: int | None = None) -> str:
        if variant is None:
            variant = int(torch.randint(len(sample.descriptions), (1,), generator=rng)) if rng is not None else 0
        text = sample.descriptions[variant]
        return text.replace("-", " ") if self.cfg.data.replace_hyphens else text

    def variant_count(self, split: str) -> int:
        return max((len(s.descriptions) for s in self.samples(split)), default=1)

    def reference_variants(self, signal: str, samples: list) -> list[list[str]] | None:
        """describe: any of a sample's descriptions (synonyms) is right."""
        if signal != "describe":
            return None
        return [[self.description(s, None, v) for v in range(len(s.descriptions))] for s in samples]

    def sensitivity_key(self, sample) -> str:
        """The canonical description: what describe should say."""
        return self.description(sample, None, 0)

    def batch(self, signal: str, split: str, indices: list[int], rng: torch.Generator | None,
              variant: int | None = None) -> SignalBatch:
        batch = self._batch(signal, split, indices, rng, variant)
        whole = ("execute", "repeat_action") + (("describe",) if self.cfg.task.describe_action == "trajectory" else ())
        if not self.cfg.task.auxiliary_labels or signal not in whole + ("describe",):
            return batch
        samples = [self.samples(split)[i] for i in indices]
        target = torch.tensor([s.position_index for s in samples])
        batch.labels = {}
        if signal in whole:  # what the drawn demonstration did, and where
            palette, verbs = self._vocabulary()
            batch.labels = {"verb": torch.tensor([verbs.index(s.verb) for s in samples]), TARGET: target,
                            "arrangement": torch.tensor([[palette.index(c) for c in s.arrangement] for s in samples])}
        if signal != "execute":  # an observed motion: which cube it moved (crossllm/action/object_token.py)
            batch.labels[MOVED] = target
        return batch

    def auxiliary_labels(self) -> dict[str, tuple[tuple[int, ...], int]]:
        """CLANT's symbolic labels, sized by the data set: the verb, the position of the cube the
        action is done to (the policy head's ``target``), the colour at each position.
        ``task.auxiliary_labels: false`` turns them off."""
        if not self.cfg.task.auxiliary_labels:
            return {}
        palette, verbs = self._vocabulary()
        every = [s for split in ("train", "test") for s in self.samples(split)]
        slots = max(len(s.arrangement) for s in every)
        return {"verb": ((), len(verbs)), TARGET: ((), slots), "arrangement": ((slots,), len(palette))}

    def _vocabulary(self) -> tuple[list[str], list[str]]:
        """The data set's colours and verbs, sorted: the class indices of the auxiliary labels."""
        if not hasattr(self, "_words"):
            every = [s for split in ("train", "test") for s in self.samples(split)]
            self._words = (sorted({c for s in every for c in s.arrangement}), sorted({s.verb for s in every}))
        return self._words

    def _rephrased(self, description: str, rng: torch.Generator) -> str:
        """``description`` in a random training phrasing, for ``task.phrasing_share`` of prompts."""
        if float(torch.rand((), generator=rng)) >= self.cfg.task.phrasing_share:
            return description
        if not hasattr(self, "_phrasings"):
            self._phrasings = read_phrasings(self.cfg.task.phrasings)
        return rephrase(self._phrasings[int(torch.randint(len(self._phrasings), (1,), generator=rng))], description)

    def _paraphrased(self, sample, description: str, rng: torch.Generator) -> str:
        """``description`` with its verb replaced by a paraphrase of the sample's verb, for
        ``task.paraphrase_share`` of execute's training commands (none for an unknown verb)."""
        if float(torch.rand((), generator=rng)) >= self.cfg.task.paraphrase_share:
            return description
        if not hasattr(self, "_paraphrases"):
            self._paraphrases = read_paraphrases(self.cfg.task.paraphrases)
        options = self._paraphrases.get(sample.verb)
        if not options:
            return description
        return f"{options[int(torch.randint(len(options), (1,), generator=rng))]} {description.rpartition(' ')[2]}"

    def _batch(self, signal: str, split: str, indices: list[int], rng: torch.Generator | None,
               variant: int | None = None) -> SignalBatch:
        if signal not in self.signals:
            raise ValueError(f"unknown signal {signal!r}; valid: {', '.join(self.signals)}")
        samples = [self.samples(split)[i] for i in indices]
        action, target = signal_action(self.model, signal, samples, self.cfg.task.describe_action,
                                       self.cfg.task.protocol)
        if signal == "translate":
            prompts = [translate_prompt(self.model, self.cfg.task, s.sentence) for s in samples]
            decoder = self.cfg.train.loss == "decoder"
            refs = [s.translation for s in samples]
            continuation = self.cfg.task.retention_continuation and not self.model.is_encoder_decoder
            return SignalBatch(signal, prompts, refs if (decoder or continuation) else None, action, target,
                               "ce" if decoder else "mse", indices, refs)
        descriptions = [self.description(s, rng, variant) for s in samples]
        template = SIGNAL_PROMPTS[signal]
        commands = descriptions
        if signal == "execute" and rng is not None and self.cfg.task.paraphrase_share > 0:
            commands = [self._paraphrased(s, d, rng) for s, d in zip(samples, commands)]
        if signal == "execute" and rng is not None and self.cfg.task.phrasing_share > 0:
            commands = [self._rephrased(d, rng) for d in commands]
        prompts = [template.format(description=d) for d in commands]
        targets = descriptions if signal in ("describe", "repeat_language") else ["" for _ in samples]
        if self.cfg.train.loss == "h_vector":
            # the frozen states of a prompt that makes the LLM say the target (T5 echoes)
            echo = self.model.adapter.echo_prompt
            return SignalBatch(signal, prompts, None, action, target, "mse_text", indices, targets,
                               [echo.format(text=t) for t in targets])
        if signal in self.trajectory_only_signals():  # the policy head: no text, nothing at the split
            return SignalBatch(signal, prompts, None, action, target, "none", indices, targets)
        share = self.cfg.task.execute_text_share
        if signal == "execute" and rng is not None and share < 1.0 and float(torch.rand((), generator=rng)) >= share:
            return SignalBatch(signal, prompts, None, action, target, "none", indices, targets)  # joints only
        return SignalBatch(signal, prompts, targets, action, target, "ce", indices, targets)
