"""``cmt-lora``: the CMT plus peft LoRA on the LLM stack above the split."""
from __future__ import annotations

from ..cmt.model import CMTModel
from .mixin import LoRAMixin


class CMTLoRAModel(LoRAMixin, CMTModel):
    """The CMT as in :class:`CMTModel`, plus LoRA on the target modules above the split."""

    def _build_modules(self) -> None:
        super()._build_modules()
        self._attach_lora(self.matching_modules(self.adapter.upper_module_prefixes()))
