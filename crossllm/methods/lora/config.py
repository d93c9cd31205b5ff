"""The ``model.lora`` section, and the config of the ``cmt-lora`` method (CMT + LoRA)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from ...configuration.schema import check
from ..cmt.config import CMTModelConfig


@dataclass
class LoRAConfig:
    rank: int = 8
    alpha: float = 16.0
    dropout: float = 0.05
    target_modules: Optional[list[str]] = None  # None: the family's default

    def validate(self) -> None:
        check(self.rank >= 1 and self.alpha > 0 and 0 <= self.dropout < 1,
              "lora: rank >= 1, alpha > 0, 0 <= dropout < 1")


@dataclass
class CMTLoRAModelConfig(CMTModelConfig):
    method: str = "cmt-lora"
    lora: LoRAConfig = field(default_factory=LoRAConfig)

    def validate(self) -> None:
        super().validate()
        self.lora.validate()
