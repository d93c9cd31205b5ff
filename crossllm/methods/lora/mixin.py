"""LoRA on the frozen LLM, shared by ``cmt-lora`` and ``lora-early-fusion``. peft
injects its layers into ``self.llm`` in place, so every code path of :class:`CrossModel`
(``upper_logits``, HF generation with the CMT hook, ``act``) runs through the adapted
LLM unchanged. With cmt-lora nothing below the split is adapted, so the lower-stack cache stays valid.

Checkpoints keep every trainable tensor (LoRA included) in ``model.safetensors``, which
is what bit-exact reload and ``--resume`` read; the LoRA part is also written in peft's
own format under ``lora/`` (``adapter_model.safetensors`` + ``adapter_config.json``), so
``peft.PeftModel.from_pretrained(base_llm, ckpt / "lora")`` loads it without crossllm.
"""
from __future__ import annotations

import dataclasses
import json
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from safetensors.torch import load_file, save_file

from ...errors import CheckpointError, ConfigError
from ...model.modeling import count_parameters

LORA_DIR = "lora"
ADAPTER_WEIGHTS = "adapter_model.safetensors"
ADAPTER_CONFIG = "adapter_config.json"


class LoRAMixin:
    """LoRA on named modules of ``self.llm``; mixed in before :class:`CrossModel`."""

    ddp_find_unused_parameters = True  # e.g. LoRA above the split under the translate h-vector loss

    def _attach_lora(self, target_modules: list[str]) -> None:
        from peft import LoraConfig, get_peft_model
        from transformers.pytorch_utils import Conv1D

        if not target_modules:
            raise ConfigError(f"{self.config.method}: no module of {self.config_model_type} matches the LoRA targets "
                              f"{self._target_names()}; set model.lora.target_modules to linear layer names")
        modules = dict(self.llm.named_modules())
        lc = self.config.lora
        config = LoraConfig(r=lc.rank, lora_alpha=lc.alpha, lora_dropout=lc.dropout, target_modules=target_modules,
                            bias="none",
                            # GPT-2's attention is a transposed Conv1D; peft needs to be told
                            fan_in_fan_out=isinstance(modules[target_modules[0]], Conv1D))
        # peft adapts self.llm's modules in place. The PeftModel wrapper is kept outside the
        # module tree: registering it would list every LLM parameter a second time.
        object.__setattr__(self, "_peft", get_peft_model(self.llm, config))
        # record the resolved leaf names, so a checkpoint rebuilds the same adapter
        self.config.lora = dataclasses.replace(self.config.lora, target_modules=list(self._target_names()))
        self.train(self.training)  # the new LoRA dropouts start in training mode; align them

    def _target_names(self) -> tuple[str, ...]:
        """Leaf names to adapt: the config's, else peft's default for the model type (the
        ``q``/``v`` projections), else the adapter's ``lora_target_modules`` (for the model
        types peft does not map, such as mbart)."""
        from peft.utils import TRANSFORMERS_MODELS_TO_LORA_TARGET_MODULES_MAPPING as PEFT_DEFAULTS

        names = (self.config.lora.target_modules or PEFT_DEFAULTS.get(self.config_model_type)
                 or self.adapter.lora_target_modules)
        if not names:
            raise ConfigError(f"no default LoRA targets for {self.config_model_type}; set model.lora.target_modules")
        return tuple(names)

    def matching_modules(self, prefixes: list[str] | None = None) -> list[str]:
        """Qualified names in ``self.llm`` whose leaf is a LoRA target (under ``prefixes`` if given)."""
        leaves = set(self._target_names())
        return [n for n, _ in self.llm.named_modules()
                if n.rsplit(".", 1)[-1] in leaves and (prefixes is None or any(n.startswith(p) for p in prefixes))]

    @property
    def peft_model(self):
        return self._peft

    @contextmanager
    def adapter_disabled(self) -> Iterator[None]:
        """peft's ``disable_adapter``: inside, ``self.llm`` computes exactly the base LLM."""
        with self._peft.disable_adapter():
            yield

    def lora_layers(self) -> list:
        from peft.tuners.lora import LoraLayer

        return [m for m in self.llm.modules() if isinstance(m, LoraLayer)]

    def train(self, mode: bool = True):
        super().train(mode)  # puts the frozen LLM in eval mode (no base-model dropout) ...
        for layer in self.lora_layers():  # ... but LoRA's own dropout follows the mode
            layer.lora_dropout.train(mode)
        return self

    # ------------------------------------------------------------------ checkpoints
    def save_extra_files(self, directory: Path) -> None:
        """Write the LoRA part in peft's format (called by ``save_checkpoint``)."""
        from peft import get_peft_model_state_dict

        out = Path(directory) / LORA_DIR
        out.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in get_peft_model_state_dict(self._peft).items()}
        save_file(state, str(out / ADAPTER_WEIGHTS), metadata={"format": "pt"})
        self._peft.peft_config["default"].save_pretrained(str(out))

    def load_extra_files(self, directory: Path) -> None:
        """Check the stored adapter matches the model built from the checkpoint config and load it
        (``model.safetensors`` then restores the same values with the rest of the weights)."""
        from peft import set_peft_model_state_dict

        folder = Path(directory) / LORA_DIR
        if not (folder / ADAPTER_CONFIG).is_file() or not (folder / ADAPTER_WEIGHTS).is_file():
            raise CheckpointError(f"checkpoint {str(directory)!r} is a {self.config.method} checkpoint without "
                                  f"{LORA_DIR}/{ADAPTER_CONFIG} and {LORA_DIR}/{ADAPTER_WEIGHTS}")
        stored = json.loads((folder / ADAPTER_CONFIG).read_text())
        ours = self._peft.peft_config["default"]
        for key, want in (("r", ours.r), ("lora_alpha", ours.lora_alpha),
                          ("target_modules", sorted(ours.target_modules))):
            got = sorted(stored.get(key) or []) if key == "target_modules" else stored.get(key)
            if got != want:
                raise CheckpointError(f"checkpoint {str(directory)!r}: {LORA_DIR}/{ADAPTER_CONFIG} has "
                                      f"{key}={got!r}, the model config gives {want!r}")
        result = set_peft_model_state_dict(self._peft, load_file(str(folder / ADAPTER_WEIGHTS)))
        if result.unexpected_keys:
            raise CheckpointError(f"checkpoint {str(directory)!r}: unexpected LoRA tensors "
                                  f"{sorted(result.unexpected_keys)[:5]}")

    # ------------------------------------------------------------------ reporting
    def parameter_report(self) -> dict[str, dict[str, int]]:
        """Like CrossModel's, with the LoRA weights (which live inside the LLM) on their own row."""
        groups: dict[str, list] = {"llm": [], "lora": []}
        for name, p in self.llm.named_parameters():
            groups["lora" if ".lora_" in name else "llm"].append(p)
        for name, child in self.named_children():
            if name != "llm":
                groups[name] = list(child.parameters())
        return count_parameters(groups)
