"""Split adapters, one module per architecture family; importing this package registers them."""
from .base import ADAPTERS, DecoderOnlyAdapter, EncoderDecoderAdapter, SplitAdapter, adapter_for, register_adapter
from . import bart, gemma, gpt2, llama, t5  # noqa: F401  (registration side effect)

__all__ = ["ADAPTERS", "SplitAdapter", "EncoderDecoderAdapter", "DecoderOnlyAdapter", "adapter_for",
           "register_adapter"]
