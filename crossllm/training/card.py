"""Model cards of crossllm checkpoints (as peft writes them for adapters).

Every checkpoint carries a ``README.md`` in the Hugging Face Hub's model-card form: YAML
front matter the Hub indexes (``library_name``, ``base_model``, tags, data sets), then what a
person needs to know: the base LLM and where it is split, the method, the trainable
parameters, how to load it. ``crossllm eval`` adds its metrics between two markers
(:func:`with_evaluation`, written by :func:`crossllm.training.checkpoint.add_evaluation`), so
a second evaluation replaces the first. Pushing to and loading from the Hub: ``hub.py``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..model.loading import ALIAS_HUB_IDS, is_repo_id

CARD_NAME = "README.md"
EVAL_BEGIN = "<!-- crossllm-eval-begin -->"
EVAL_END = "<!-- crossllm-eval-end -->"
# the data sets a card's ``datasets:`` names, by crossllm's name for them (a re-split one is
# "<name>-compositional"); a generated set (synthetic, shaped-synthetic) or an unknown one is
# no published data set and is not listed
HUB_DATASETS = {"clant": "CLANT"}
LOAD_PLACEHOLDER = "path/to/this/checkpoint"  # the "Use" section's name; push_to_hub puts the repo id


def dataset_name(meta: dict[str, Any]) -> str | None:
    """The name of the data set a checkpoint was trained on ("clant", "synthetic", ...), or None
    where it is not known. The trainer records the loaded data set's name; an older checkpoint
    has only the ``data.source`` it was given, which names CLANT for "clant" and for no source
    (CLANT looked up in $CROSSLLM_DATA and the cache), and nothing for "auto" (CLANT or the
    synthetic set, whichever was found) or a folder (any data, CLANT-shaped or not)."""
    recorded = meta.get("dataset")
    if isinstance(recorded, dict):
        return recorded.get("name")
    run = meta.get("run")
    if not run:
        return None  # save_pretrained outside a training run: the data is not known
    source = run.get("data", {}).get("source")
    if source is None or str(source).lower() == "clant":
        return "clant"
    return "synthetic" if source == "synthetic" else None


def _count(meta: dict[str, Any], key: str) -> str:
    n = meta.get("parameters", {}).get(key)
    return "unknown" if n is None else f"{n:,} ({n / 1e6:.2f} M)"


def model_card(meta: dict[str, Any], repo_id: str | None = None) -> str:
    """The card of a checkpoint whose ``crossllm_config.json`` is ``meta``."""
    model, base = meta["model"], meta["base"]
    run = meta.get("run") or {}
    data = run.get("data", {})
    dataset = dataset_name(meta)
    task = run.get("task", {})
    method = model.get("method", "cmt")
    action = model.get("action", {})
    tags = ["crossllm", "robotics", "language-conditioned-manipulation", method,
            f"split-{model.get('split')}", task.get("name", "nico")]
    hub_base = ALIAS_HUB_IDS.get(base["name"], base["name"])
    front = ["---", "library_name: crossllm"]
    # the Hub links base_model to a model page: a repo id, never a local path
    front += [f"base_model: {hub_base}"] if is_repo_id(hub_base) else []
    front += ["tags:"]
    front += [f"- {t}" for t in tags]
    # the Hub reads each entry as a dataset id: a data set's name, never a local folder
    published = HUB_DATASETS.get((dataset or "").removesuffix("-compositional"))
    front += ["datasets:", f"- {published}"] if published else []
    front += ["license: other", "---", ""]
    load = repo_id or LOAD_PLACEHOLDER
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
| training | {meta.get('step', meta.get('trainer', {}).get('step', 'unknown'))} steps, data `{dataset or data.get('source') or 'unknown'}`, split scheme `{data.get('split', 'published')}` |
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


def with_evaluation(card: str, markdown: str) -> str:
    """``card`` with ``markdown`` (the metrics table) in its evaluation section, replacing an
    earlier one; a card without the section gets one at its end."""
    if EVAL_BEGIN not in card or EVAL_END not in card:
        card = card.rstrip() + f"\n\n## Evaluation\n\n{EVAL_BEGIN}\n{EVAL_END}\n"
    head, rest = card.split(EVAL_BEGIN, 1)
    return f"{head}{EVAL_BEGIN}\n{markdown.strip()}\n{EVAL_END}{rest.split(EVAL_END, 1)[1]}"
