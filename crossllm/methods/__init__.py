"""Methods: how the action modality enters the frozen LLM. ``model.method`` picks one.

| name                | what trains                                              |
|---------------------|----------------------------------------------------------|
| `cmt`               | CMT + action encoder/decoder (CrossT5); the LLM is frozen |
| `cmt-lora`          | the same, plus LoRA on the LLM stack above the split     |
| `lora-early-fusion` | action soft prompts before the input + LoRA on the whole LLM (CrossT5 Fig. 1a) |

Every method is a :class:`~crossllm.modeling.CrossModel` subclass, so training, tasks,
checkpoints and evaluation use one API.
"""
from __future__ import annotations

from ..modeling import CrossModel
from ..registry import Registry

METHODS: Registry[type[CrossModel]] = Registry(
    "method", "To add one, subclass CrossModel in crossllm/methods/<name>.py and register it in "
              "crossllm/methods/__init__.py (and in crossllm.config.METHODS).")


from .early_fusion import EarlyFusionModel  # noqa: E402
from .lora import CMTLoRAModel  # noqa: E402

METHODS.register("cmt")(CrossModel)
METHODS.register(CMTLoRAModel.method)(CMTLoRAModel)
METHODS.register(EarlyFusionModel.method)(EarlyFusionModel)


def method_class(name: str) -> type[CrossModel]:
    return METHODS.get(name)


__all__ = ["METHODS", "method_class", "CrossModel", "CMTLoRAModel", "EarlyFusionModel"]
