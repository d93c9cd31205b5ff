"""``cmt``: the CMT + action encoder/decoder (CrossT5); the LLM is frozen."""
from ...configuration.method_registry import register_method
from .config import CMTConfig, CMTModelConfig
from .model import CMTModel

register_method("cmt", CMTModelConfig, CMTModel)

__all__ = ["CMTConfig", "CMTModelConfig", "CMTModel"]
