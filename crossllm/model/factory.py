"""Building a method's model: from a config, from a base LLM name, or from a checkpoint.

``CrossModel.from_pretrained`` calls in here, so this module imports neither the model base
class nor a method: the method registry imports the built-in methods on its first lookup.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..action.io import Normalizers
from ..training.checkpoint import is_checkpoint, llm_fingerprint, load_trainable_state, read_meta, verify
from ..errors import CheckpointError
from ..training.hub import checkpoint_from_hub
from .loading import ResolvedLLM, load_llm
from ..configuration.method_registry import METHODS, spec_of_model
from ..configuration.schema import ModelConfig, from_dict

if TYPE_CHECKING:
    from .modeling import CrossModel


def build_model(config: ModelConfig, llm=None, tokenizer=None, resolved: ResolvedLLM | None = None,
                normalizers: Normalizers | None = None, seed: int | None = 0) -> CrossModel:
    """The model of ``config.method`` on ``llm`` (loaded from ``config.llm`` when not given)."""
    config.validate()
    if llm is None:
        llm, tokenizer, resolved = load_llm(config.llm, config.revision, config.dtype)
    return METHODS.get(config.method).model_cls(llm, tokenizer, config, resolved, normalizers, seed=seed)


def from_pretrained(name_or_path: str, split: int | None = None, model_cls: type | None = None,
                    **overrides: Any) -> CrossModel:
    """See :meth:`CrossModel.from_pretrained`; ``model_cls``: build that method (None: ``method``)."""
    if is_checkpoint(name_or_path):
        return load_checkpoint(name_or_path, split=split, **overrides)
    pushed = checkpoint_from_hub(name_or_path, overrides.get("revision"))
    if pushed is not None:  # a checkpoint's repo id (push_to_hub)
        return load_checkpoint(pushed, split=split, **{k: v for k, v in overrides.items() if k != "revision"})
    data = {k: v for k, v in overrides.items() if k not in ("normalizers", "seed")}
    data = {k: (dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v) for k, v in data.items()}
    if model_cls is not None:
        data["method"] = spec_of_model(model_cls).name
    config = from_dict(ModelConfig, {**data, "llm": name_or_path, "split": split})
    return build_model(config, normalizers=overrides.get("normalizers"), seed=overrides.get("seed", 0))


def load_checkpoint(path: str | os.PathLike, split: int | None = None, llm: str | None = None,
                    **overrides) -> CrossModel:
    """The model a checkpoint was saved from, rebuilt on its base LLM (or on ``llm``, which must
    have the same shape)."""
    path = Path(path)
    meta = read_meta(path)  # first: a newer format should say "upgrade", not "corrupted"
    verify(path)
    model_cfg = dict(meta["model"])
    if split is not None and split != model_cfg.get("split"):
        raise CheckpointError(f"checkpoint {str(path)!r} was trained with split={model_cfg.get('split')}; "
                              f"got split={split}")
    config = from_dict(ModelConfig, {**model_cfg, **overrides})  # the method that wrote the checkpoint
    base = llm or meta["base"]["name"]
    llm_model, tok, resolved = load_llm(base, config.revision, config.dtype)
    fp, want = llm_fingerprint(llm_model), meta["base"]["fingerprint"]
    if fp != want:
        raise CheckpointError(f"checkpoint {str(path)!r} was trained on base LLM {meta['base']['name']!r} "
                              f"({want}); the given base {base!r} differs ({fp})")
    config.llm = base
    model = build_model(config, llm_model, tok, resolved, Normalizers.from_dict(meta["normalizers"]))
    load_trainable_state(model, path)
    return model
