"""The action modality: PTAE's LSTM action encoder / decoder (``lstm.py``) and its hand-written
backward (``bptt.py``), raw robot data to model inputs and back (``io.py``), the scene
protocol's inputs (``scene.py``), the execute policy head (``policy_head.py``) and the
step-wise :class:`ScenePolicy` (``policy.py``).

The names below are imported on first use (PEP 562), as in :mod:`crossllm`: importing one
submodule, e.g. ``crossllm.action.bptt``, does not import the others.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "ActionBatch": "lstm", "ActionEncoder": "lstm", "ActionDecoder": "lstm", "PolicyHead": "policy_head",
    "ScenePolicy": "policy",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'crossllm.action' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
