"""Crossllm checkpoints on the Hugging Face Hub (as peft does for adapters): pushing a
checkpoint directory to a repo, and finding a checkpoint behind a repo id.

A checkpoint holds the trainable weights only, so pushing one uploads a few MB, and loading
it by repo id downloads those and then the base LLM by its own name. The model card the
repo shows is the checkpoint's own (``card.py``), its "Use" section naming the repo id.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import CheckpointError, ModelLoadError
from ..model import loading
from ..model.loading import REPO_ID, is_repo_id
from .card import CARD_NAME, LOAD_PLACEHOLDER, model_card
from .checkpoint import CONFIG_NAME, STATE_TENSORS, is_checkpoint, read_meta, verify

__all__ = ["is_repo_id", "push_to_hub", "checkpoint_from_hub"]


def push_to_hub(directory: str | os.PathLike, repo_id: str, *, token: str | None = None,
                private: bool | None = None, revision: str | None = None,
                commit_message: str = "Upload crossllm checkpoint") -> str:
    """Upload a checkpoint directory to ``repo_id`` (created if needed); the commit's URL.
    The card's "Use" section names the repo id."""
    from huggingface_hub import HfApi

    directory = Path(directory)
    if not is_checkpoint(directory):
        raise CheckpointError(f"{str(directory)!r} is not a crossllm checkpoint (no crossllm_config.json)")
    if not REPO_ID.match(repo_id):
        raise ValueError(f"repo_id must look like 'owner/name', got {repo_id!r}")
    verify(directory)
    if not loading.hub_reachable():
        raise ModelLoadError(f"cannot push to {repo_id!r}: the Hugging Face Hub cannot be reached (offline, "
                             f"or HF_HUB_OFFLINE is set). The checkpoint is at {str(directory)!r}; push it "
                             f"where the hub is reachable.")
    with tempfile.TemporaryDirectory() as tmp:  # a copy whose card names the repo id
        staged = Path(tmp)
        for f in directory.iterdir():
            if f.is_file() and f.name not in (CARD_NAME, STATE_TENSORS):  # the trainer's state stays
                shutil.copy2(f, staged / f.name)
            elif f.is_dir():
                shutil.copytree(f, staged / f.name)
        card = (directory / CARD_NAME).read_text() if (directory / CARD_NAME).is_file() \
            else model_card(read_meta(directory))
        (staged / CARD_NAME).write_text(card.replace(LOAD_PLACEHOLDER, repo_id))
        api = HfApi(token=token)
        api.create_repo(repo_id, private=private, exist_ok=True)
        info = api.upload_folder(repo_id=repo_id, folder_path=str(staged), revision=revision,
                                 commit_message=commit_message)
    return str(getattr(info, "commit_url", info))


def checkpoint_from_hub(repo_id: str, revision: str | None = None) -> Path | None:
    """The local snapshot of a crossllm checkpoint on the Hub, or None where ``repo_id`` is
    not one (a base LLM's id, or not on the Hub at all: the LLM loader then says which).
    Offline, a cached snapshot still loads; an uncached id fails fast in the LLM loader."""
    if not is_repo_id(repo_id):
        return None
    from huggingface_hub import hf_hub_download, snapshot_download
    from huggingface_hub.errors import EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError

    online = loading.hub_reachable()
    try:
        hf_hub_download(repo_id, CONFIG_NAME, revision=revision, local_files_only=not online)
    except (EntryNotFoundError, RepositoryNotFoundError, LocalEntryNotFoundError):
        return None
    except OSError as e:  # a network error after the probe
        raise ModelLoadError(f"could not read {repo_id!r} from the Hugging Face Hub: {e}") from None
    # the trainer's state stays behind: a user loading a model needs the weights only
    return Path(snapshot_download(repo_id, revision=revision, local_files_only=not online,
                                  ignore_patterns=[STATE_TENSORS]))
