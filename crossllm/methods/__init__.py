"""Methods: how the action modality enters the frozen LLM. ``model.method`` picks one.

| name                | what trains                                              |
|---------------------|----------------------------------------------------------|
| `cmt`               | CMT + action encoder/decoder (CrossT5); the LLM is frozen |
| `cmt-lora`          | the same, plus LoRA on the LLM stack above the split     |
| `lora-early-fusion` | action soft prompts before the input + LoRA on the whole LLM (CrossT5 Fig. 1a) |

Each method is a folder here: its config class (a :class:`~crossllm.configuration.schema.ModelConfig`
subclass with the sections it reads), its model (a :class:`~crossllm.model.modeling.CrossModel`
subclass) and one ``register_method`` call. Importing this package registers them all.
"""
from ..configuration.method_registry import METHODS, MethodSpec, method_names, register_method
from .cmt import CMTModel
from .early_fusion import EarlyFusionModel
from .lora import CMTLoRAModel

__all__ = ["METHODS", "MethodSpec", "method_names", "register_method", "CMTModel", "CMTLoRAModel",
           "EarlyFusionModel"]
