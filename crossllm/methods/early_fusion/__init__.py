"""``lora-early-fusion``: action soft prompts before the input + LoRA on the whole LLM (CrossT5 Fig. 1a)."""
from ...configuration.method_registry import register_method
from .config import EarlyFusionLoRAConfig, EarlyFusionModelConfig
from .model import EarlyFusionModel

register_method("lora-early-fusion", EarlyFusionModelConfig, EarlyFusionModel)

__all__ = ["EarlyFusionLoRAConfig", "EarlyFusionModelConfig", "EarlyFusionModel"]
