"""crossllm: give a frozen pretrained LLM robot-action abilities through a crossmodal transformer.

The names below are imported on first use (PEP 562), so that importing one submodule, e.g.
``crossllm.model.modeling``, does not import the rest (the config imports every method).
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "CrossModel": "model.modeling", "CrossmodalTransformer": "model.cmt", "ActionEncoder": "action.lstm",
    "ActionDecoder": "action.lstm", "PolicyHead": "action.policy_head", "ScenePolicy": "action.policy",
    "ActionBatch": "action.lstm", "SplitAdapter": "adapters", "ADAPTERS": "adapters", "adapter_for": "adapters",
    "register_adapter": "adapters", "ModelConfig": "configuration.config", "CMTConfig": "configuration.config",
    "ActionConfig": "configuration.config", "RunConfig": "configuration.config", "load_config": "configuration.config",
    "register_method": "configuration.method_registry",
    "CrossLLMError": "errors", "ConfigError": "errors", "ModelLoadError": "errors", "CheckpointError": "errors",
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'crossllm' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
