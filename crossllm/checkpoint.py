"""Checkpoints: trainable weights in safetensors + a JSON config naming the base LLM.

Written to a temporary directory and renamed, with a manifest of sizes and SHA-256
hashes, so a crash never leaves a half-written checkpoint that looks valid. Nothing is
ever unpickled.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from .config import ModelConfig, from_dict
from .errors import CheckpointError

CONFIG_NAME = "crossllm_config.json"
WEIGHTS_NAME = "model.safetensors"
MANIFEST_NAME = "manifest.json"
FORMAT_VERSION = 1


def is_checkpoint(path: str | os.PathLike) -> bool:
    return (Path(path) / CONFIG_NAME).is_file()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def llm_fingerprint(llm) -> dict[str, Any]:
    """What must match between a checkpoint's base LLM and the one it is loaded onto."""
    c = llm.config
    return {"model_type": c.model_type, "hidden_size": int(getattr(c, "d_model", None) or c.hidden_size),
            "vocab_size": int(c.vocab_size),
            "num_layers": int(getattr(c, "num_layers", None) or getattr(c, "num_hidden_layers", 0)
                              or getattr(c, "encoder_layers", 0) or getattr(c, "n_layer", 0))}


def write_atomic_dir(final: Path, write: callable) -> Path:
    """Call ``write(tmpdir)`` then move tmpdir into place (replacing ``final``)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    try:
        write(tmp)
        files = sorted(p for p in tmp.rglob("*") if p.is_file())
        manifest = {str(p.relative_to(tmp)): {"size": p.stat().st_size, "sha256": _sha256(p)} for p in files}
        (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1))
        for p in [*files, tmp / MANIFEST_NAME]:
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        old = None
        if final.exists():
            old = final.with_name(f".{final.name}.old-{os.getpid()}")
            final.rename(old)
        tmp.rename(final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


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
        if f.stat().st_size != size or _sha256(f) != sha:
            raise CheckpointError(f"checkpoint {str(path)!r}: {name} is truncated or corrupted "
                                  f"(size {f.stat().st_size}, expected {size})")


def load_tensors(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """A safetensors file, or a CheckpointError (a pickle renamed to .safetensors is refused
    by the safetensors parser: nothing is ever unpickled)."""
    from safetensors import SafetensorError

    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{str(path)!r} is not a readable safetensors file ({e}); crossllm loads "
                              f"safetensors only and never unpickles .bin/.pt files") from None


def save_checkpoint(model, directory: str | os.PathLike, extra: dict[str, Any] | None = None,
                    extra_tensors: dict[str, torch.Tensor] | None = None) -> Path:
    from . import __version__
    from .config import to_dict

    r = model.resolved
    meta = {
        "crossllm_version": __version__, "format_version": FORMAT_VERSION,
        "model": to_dict(model.config),
        "base": {"name": model.config.llm, "revision": model.config.revision,
                 "path": r.path if r else None, "gguf_file": r.gguf_file if r else None,
                 "fingerprint": llm_fingerprint(model.llm)},
        "normalizers": model.normalizers.to_dict(),
        **(extra or {}),
    }
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.trainable_state_dict().items()}

    def write(tmp: Path) -> None:
        save_file(tensors, str(tmp / WEIGHTS_NAME), metadata={"format": "pt"})
        if extra_tensors:
            save_file({k: v.detach().cpu().contiguous() for k, v in extra_tensors.items()},
                      str(tmp / "training_state.safetensors"))
        (tmp / CONFIG_NAME).write_text(json.dumps(meta, indent=2))
        if hasattr(model, "save_adapter_files"):
            model.save_adapter_files(tmp)

    return write_atomic_dir(Path(directory), write)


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


def load_checkpoint(path: str | os.PathLike, split: int | None = None, llm: str | None = None, **overrides):
    from .action_io import Normalizers
    from .loading import load_llm

    path = Path(path)
    meta = read_meta(path)  # first: a newer format should say "upgrade", not "corrupted"
    verify(path)
    model_cfg = dict(meta["model"])
    if split is not None and split != model_cfg.get("split"):
        raise CheckpointError(f"checkpoint {str(path)!r} was trained with split={model_cfg.get('split')}; "
                              f"got split={split}")
    for k, v in overrides.items():
        model_cfg[k] = v
    config = from_dict(ModelConfig, model_cfg)
    base = llm or meta["base"]["name"]
    llm_model, tok, resolved = load_llm(base, config.revision, config.dtype)
    fp, want = llm_fingerprint(llm_model), meta["base"]["fingerprint"]
    if fp != want:
        raise CheckpointError(f"checkpoint {str(path)!r} was trained on base LLM {meta['base']['name']!r} "
                              f"({want}); the given base {base!r} differs ({fp})")
    config.llm = base
    from .methods import method_class

    cls = method_class(config.method)  # the class of the method that wrote the checkpoint
    model = cls(llm_model, tok, config, resolved, Normalizers.from_dict(meta["normalizers"]))
    if hasattr(model, "load_adapter_files"):
        model.load_adapter_files(path)
    state = load_tensors(path / WEIGHTS_NAME)
    expected = model.trainable_state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise CheckpointError(f"checkpoint {str(path)!r} does not match the model: missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]}")
    with torch.no_grad():
        for k, v in model.named_parameters():
            if k in state:
                v.copy_(state[k])
        for k, b in model.named_buffers():
            if k in state:
                b.copy_(state[k])
    return model
