"""Checkpoint I/O, all of it: trainable weights in safetensors, a JSON config naming the base
LLM, a method's extra files, and the trainer's optimizer / sampler / RNG state.

Written to a temporary directory and renamed, with a manifest of sizes and SHA-256
hashes, so a crash never leaves a half-written checkpoint that looks valid; readers verify
that manifest and skip damaged checkpoints. Nothing is ever unpickled (safetensors and
JSON only). Building a model from a checkpoint is :func:`crossllm.model.factory.load_checkpoint`.
"""
from __future__ import annotations

import json
import os
import random
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .. import __version__
from ..adapters import adapter_for
from ..errors import CheckpointError
from ..files import MANIFEST_NAME, sha256_file, write_atomic_dir
from .card import CARD_NAME, model_card, with_evaluation, write_card
from ..configuration.schema import to_dict

CONFIG_NAME = "crossllm_config.json"
WEIGHTS_NAME = "model.safetensors"
STATE_TENSORS = "training_state.safetensors"
FORMAT_VERSION = 1


def is_checkpoint(path: str | os.PathLike) -> bool:
    return (Path(path) / CONFIG_NAME).is_file()


def llm_fingerprint(llm) -> dict[str, Any]:
    """What must match between a checkpoint's base LLM and the one it is loaded onto. The
    family's adapter knows where its config keeps the width and how many blocks ``split``
    indexes (the encoder's for encoder-decoder models)."""
    adapter = adapter_for(llm)
    return {"model_type": llm.config.model_type, "hidden_size": adapter.hidden_size,
            "vocab_size": int(llm.config.vocab_size), "num_layers": adapter.num_blocks}


def verify(path: str | os.PathLike) -> None:
    """Raise CheckpointError if any file listed in the manifest is missing, truncated or altered."""
    path = Path(path)
    mf = path / MANIFEST_NAME
    if not mf.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} has no {MANIFEST_NAME}: incomplete or not written by crossllm")
    try:
        manifest = json.loads(mf.read_text())
        entries = [(str(name), int(meta["size"]), str(meta["sha256"])) for name, meta in manifest.items()]
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError, AttributeError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: {MANIFEST_NAME} is unreadable or malformed "
                              f"({type(e).__name__}: {e}); expected {{file: {{size, sha256}}}}") from None
    for name, size, sha in entries:
        f = path / name
        if not f.is_file():
            raise CheckpointError(f"checkpoint {str(path)!r}: {name} is missing")
        if f.stat().st_size != size or sha256_file(f) != sha:
            raise CheckpointError(f"checkpoint {str(path)!r}: {name} is truncated or corrupted "
                                  f"(size {f.stat().st_size}, expected {size})")


def load_tensors(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """A safetensors file, or a CheckpointError (a pickle renamed to .safetensors is refused
    by the safetensors parser: nothing is ever unpickled)."""
    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{str(path)!r} is not a readable safetensors file ({e}); crossllm loads "
                              f"safetensors only and never unpickles .bin/.pt files") from None


def save_checkpoint(model, directory: str | os.PathLike, extra: dict[str, Any] | None = None,
                    extra_tensors: dict[str, torch.Tensor] | None = None) -> Path:
    """``extra``: more JSON in the config (the run, the trainer's state); ``extra_tensors``: the
    trainer's tensors (:func:`training_state`)."""
    r = model.resolved
    meta = {
        "crossllm_version": __version__, "format_version": FORMAT_VERSION,
        "model": to_dict(model.config),
        "base": {"name": model.config.llm, "revision": model.config.revision,
                 "path": r.path if r else None, "gguf_file": r.gguf_file if r else None,
                 "fingerprint": llm_fingerprint(model.llm)},
        "normalizers": model.normalizers.to_dict(),
        "parameters": {"trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
                       "frozen": sum(p.numel() for p in model.llm.parameters() if not p.requires_grad)},
        **(extra or {}),
    }
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.trainable_state_dict().items()}

    def write(tmp: Path) -> None:
        save_file(tensors, str(tmp / WEIGHTS_NAME), metadata={"format": "pt"})
        if extra_tensors:
            save_file({k: v.detach().cpu().contiguous() for k, v in extra_tensors.items()},
                      str(tmp / STATE_TENSORS))
        (tmp / CONFIG_NAME).write_text(json.dumps(meta, indent=2))
        write_card(tmp, meta)
        model.save_extra_files(tmp)

    # the model card is documentation: crossllm eval rewrites it, the Hub shows it
    return write_atomic_dir(Path(directory), write, unlisted=[CARD_NAME])


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    try:
        meta = json.loads((path / CONFIG_NAME).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: cannot read {CONFIG_NAME}: {e}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("format_version", 0), int):
        raise CheckpointError(f"checkpoint {str(path)!r}: {CONFIG_NAME} is not a crossllm checkpoint config "
                              f"(expected a JSON object with an integer format_version)")
    if meta.get("format_version", 0) > FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {str(path)!r} was written by crossllm {meta.get('crossllm_version')} (format "
            f"{meta['format_version']}); this crossllm reads formats up to {FORMAT_VERSION}: upgrade crossllm")
    return meta


def add_evaluation(directory: str | os.PathLike, markdown: str) -> Path:
    """Put ``markdown`` (the metrics table) into the checkpoint's model card, replacing an
    earlier evaluation; a checkpoint from before cards gets its card first. The card is not in
    the manifest (documentation may change; the weights may not), and it is replaced atomically."""
    directory = Path(directory)
    card = directory / CARD_NAME
    text = card.read_text() if card.is_file() else model_card(read_meta(directory))
    fd, tmp = tempfile.mkstemp(prefix=f".{card.name}.", dir=directory)
    with os.fdopen(fd, "w") as f:
        f.write(with_evaluation(text, markdown))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, card)
    return card


def valid_checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """``run_dir/checkpoints/step-*`` whose files match their manifest, oldest first (a damaged
    one, e.g. cut short by a crash, is skipped with a warning)."""
    found = []
    for path in sorted((Path(run_dir) / "checkpoints").glob("step-*")):
        try:
            verify(path)
            found.append(path)
        except CheckpointError as e:
            warnings.warn(f"skipping damaged checkpoint: {e}", stacklevel=2)
    return found


def load_trainable_state(model, path: str | os.PathLike) -> None:
    """Verify ``path`` and load its trainable weights (and the method's extra files) into ``model``,
    whose frozen LLM stays as it is; the weights must be exactly the model's trainable ones."""
    path = Path(path)
    verify(path)
    model.load_extra_files(path)
    state = load_tensors(path / WEIGHTS_NAME)
    model.prepare_state(state)
    expected = model.trainable_state_dict()
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or unexpected:  # checked first: a mismatched checkpoint changes nothing
        raise CheckpointError(f"checkpoint {str(path)!r} does not match the model: missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]}")
    model.load_state_dict(state, strict=False)  # not strict: the frozen LLM is not in the file


# ----------------------------------------------------------------------------- trainer state

def training_state(optimizer, sampler: torch.Generator, perm: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, JSON) of the optimizer, the sample order and every RNG, for :func:`save_checkpoint`."""
    sd = optimizer.state_dict()
    tensors = {"sampler.perm": perm, "rng.sampler": sampler.get_state(), "rng.torch": torch.get_rng_state()}
    for pid, st in sd["state"].items():
        for name, value in st.items():
            tensors[f"optim.{pid}.{name}"] = value if torch.is_tensor(value) else torch.tensor(value)
    meta = {"optimizer": {"param_groups": sd["param_groups"]}, "rng_python": _jsonable(random.getstate()),
            "rng_numpy": _jsonable(np.random.get_state())}
    return tensors, meta


def restore_training_state(path: str | os.PathLike, meta: dict, optimizer, sampler: torch.Generator) -> torch.Tensor:
    """Load what :func:`training_state` saved (``meta``: the checkpoint's ``trainer`` JSON) into the
    optimizer, the sampler and the global RNGs; returns the sample order."""
    tensors = load_tensors(Path(path) / STATE_TENSORS)
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": meta["optimizer"]["param_groups"]})
    sampler.set_state(tensors["rng.sampler"])
    torch.set_rng_state(tensors["rng.torch"])
    random.setstate(_tuplify(meta["rng_python"]))
    np.random.set_state(tuple(_tuplify(meta["rng_numpy"])))
    return tensors["sampler.perm"]


def _jsonable(obj):
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(x) for x in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _tuplify(obj):
    if isinstance(obj, dict) and "__ndarray__" in obj:
        return np.asarray(obj["__ndarray__"], dtype=obj["dtype"])
    if isinstance(obj, list):
        return tuple(_tuplify(x) for x in obj)
    return obj
