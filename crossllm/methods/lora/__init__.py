"""``cmt-lora``: the CMT, plus LoRA on the LLM stack above the split (and the LoRA machinery
that ``lora-early-fusion`` shares)."""
from ...configuration.method_registry import register_method
from .config import CMTLoRAModelConfig, LoRAConfig
from .mixin import LoRAMixin
from .model import CMTLoRAModel

register_method("cmt-lora", CMTLoRAModelConfig, CMTLoRAModel)

__all__ = ["LoRAConfig", "CMTLoRAModelConfig", "LoRAMixin", "CMTLoRAModel"]
