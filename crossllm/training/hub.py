"""Model cards and the Hugging Face Hub, for crossllm checkpoints (as peft does for adapters).

Every checkpoint carries a ``README.md`` in the Hub's model-card form: YAML front matter the
Hub indexes (``library_name``, ``base_model``, tags, data sets), then what a person needs to
know: the base LLM and where it is split, the method, the trainable parameters, how to load
it. ``crossllm eval`` adds its metrics between two markers, so a second evaluation replaces
the first. A checkpoint holds the trainable weights only, so pushing one uploads a few MB,
and loading it by repo id downloads those and then the base LLM by its own name.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

from ..errors import CheckpointError, ModelLoadError

CARD_NAME = "README.md"
EVAL_BEGIN = "<!-- crossllm-eval-begin -->"
EVAL_END = "<!-- crossllm-eval-end -->"
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def _count(meta: dict[str, Any], key: str) -> str:
    n = meta.get("parameters", {}).get(key)
    return "unknown" if n is None else f"{n:,} ({n / 1e6:.2f} M)"


def model_card(meta: dict[str, Any], repo_id: str | None = None) -> str:
    """The card of a checkpoint whose ``crossllm_config.json`` is ``meta``."""
    model, base = meta["model"], meta["base"]
    run = meta.get("run") or {}
    data = run.get("data", {})
    dataset = "CLANT" if data.get("source") in ("clant", "auto", None) else str(data.get("source"))
    task = run.get("task", {})
    method = model.get("method", "cmt")
    action = model.get("action", {})
    tags = ["crossllm", "robotics", "language-conditioned-manipulation", method,
            f"split-{model.get('split')}", task.get("name", "nico")]
    from ..model.loading import ALIAS_HUB_IDS

    hub_base = ALIAS_HUB_IDS.get(base["name"], base["name"])
    front = ["---", "library_name: crossllm"]
    # the Hub links base_model to a model page: a repo id, never a local path
    front += [f"base_model: {hub_base}"] if _REPO_ID.match(hub_base) and not Path(hub_base).exists() else []
    front += ["tags:"]
    front += [f"- {t}" for t in tags]
    front += ["datasets:", f"- {dataset}", "license: other", "---", ""]
    load = repo_id or "path/to/this/checkpoint"
    body = f"""# crossllm {method} on {base['name']}

A frozen `{base['name']}` ({base['fingerprint']['model_type']}, {base['fingerprint']['num_layers']} blocks,
width {base['fingerprint']['hidden_size']}) given robot-action abilities without fine-tuning it: the
LLM is split after block {model.get('split')}, and the trainable parts (the crossmodal transformer
between the two halves, the action encoder and the action decoder) learn the mode signals
translate, describe, execute, repeat action and repeat language.

| | |
|---|---|
| method | `{method}` |
| split | after block {model.get('split')} of {base['fingerprint']['num_layers']} |
| trainable parameters | {_count(meta, 'trainable')} |
| frozen LLM parameters | {_count(meta, 'frozen')} |
| action decoder | `{action.get('decoder', 'lstm')}`, horizon {action.get('horizon')} steps |
| execute protocol | `{task.get('protocol', 'scene')}` |
| training | {meta.get('step', meta.get('trainer', {}).get('step', 'unknown'))} steps, data `{data.get('source', 'unknown')}`, split scheme `{data.get('split', 'published')}` |
| crossllm | {meta.get('crossllm_version')} |

This checkpoint holds the trainable weights only (`model.safetensors`); the base LLM is
loaded by its own name.

## Use

```python
from crossllm import CrossModel

model = CrossModel.from_pretrained("{load}")
observation = {{"joints": first_joints_deg, "vision": first_vision}}  # (10,), (30,): the scene now
trajectory = model.execute(["push the red cube"], [observation])[0]  # (horizon, 10) degrees
```

## Evaluation

{EVAL_BEGIN}
Not evaluated yet: `crossllm eval --checkpoint <this directory>` writes its metrics here.
{EVAL_END}
"""
    return "\n".join(front) + body


def write_card(directory: str | os.PathLike, meta: dict[str, Any]) -> None:
    (Path(directory) / CARD_NAME).write_text(model_card(meta))


def add_evaluation(directory: str | os.PathLike, markdown: str) -> Path:
    """Put ``markdown`` (the metrics table) into the card's evaluation section, replacing an
    earlier one. A checkpoint from before cards gets its card first. The card is not in the
    checkpoint's manifest (documentation may change; the weights may not)."""
    from .checkpoint import read_meta

    directory = Path(directory)
    card = directory / CARD_NAME
    text = card.read_text() if card.is_file() else model_card(read_meta(directory))
    if EVAL_BEGIN not in text or EVAL_END not in text:
        text = text.rstrip() + f"\n\n## Evaluation\n\n{EVAL_BEGIN}\n{EVAL_END}\n"
    head, rest = text.split(EVAL_BEGIN, 1)
    text = f"{head}{EVAL_BEGIN}\n{markdown.strip()}\n{EVAL_END}{rest.split(EVAL_END, 1)[1]}"
    _replace(card, text)
    return card


def _replace(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ---------------------------------------------------------------------------- the Hub
def is_repo_id(name: str) -> bool:
    """``owner/name`` and nothing on disk of that name."""
    return bool(_REPO_ID.match(name)) and not Path(name).exists()


def push_to_hub(directory: str | os.PathLike, repo_id: str, *, token: str | None = None,
                private: bool | None = None, revision: str | None = None,
                commit_message: str = "Upload crossllm checkpoint") -> str:
    """Upload a checkpoint directory to ``repo_id`` (created if needed); the commit's URL.
    The card's "Use" section names the repo id."""
    from huggingface_hub import HfApi

    from .checkpoint import STATE_TENSORS, is_checkpoint, read_meta, verify
    from ..model.loading import _hub_reachable

    directory = Path(directory)
    if not is_checkpoint(directory):
        raise CheckpointError(f"{str(directory)!r} is not a crossllm checkpoint (no crossllm_config.json)")
    if not _REPO_ID.match(repo_id):
        raise ValueError(f"repo_id must look like 'owner/name', got {repo_id!r}")
    verify(directory)
    if not _hub_reachable():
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
        (staged / CARD_NAME).write_text(card.replace("path/to/this/checkpoint", repo_id))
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

    from .checkpoint import CONFIG_NAME
    from ..model.loading import _hub_reachable

    online = _hub_reachable()
    try:
        hf_hub_download(repo_id, CONFIG_NAME, revision=revision, local_files_only=not online)
    except (EntryNotFoundError, RepositoryNotFoundError, LocalEntryNotFoundError):
        return None
    except OSError as e:  # a network error after the probe
        raise ModelLoadError(f"could not read {repo_id!r} from the Hugging Face Hub: {e}") from None
    # the trainer's state stays behind: a user loading a model needs the weights only
    return Path(snapshot_download(repo_id, revision=revision, local_files_only=not online,
                                  ignore_patterns=["training_state.safetensors"]))
