"""The config of ``lora-early-fusion``: LoRA on the whole LLM, plus how many soft prompts
(spelled ``model.lora.soft_prompts``, as before this method had its own config)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ...configuration.schema import ModelConfig, check
from ..lora.config import LoRAConfig


@dataclass
class EarlyFusionLoRAConfig(LoRAConfig):
    soft_prompts: int = 4  # action vectors placed with the language input

    def validate(self) -> None:
        super().validate()
        check(self.soft_prompts >= 1, f"lora.soft_prompts must be >= 1, got {self.soft_prompts}")


@dataclass
class EarlyFusionModelConfig(ModelConfig):
    method: str = "lora-early-fusion"
    lora: EarlyFusionLoRAConfig = field(default_factory=EarlyFusionLoRAConfig)

    def validate(self) -> None:
        super().validate()
        self.lora.validate()
