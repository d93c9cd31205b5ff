"""Building the inputs and targets of each PTAE mode signal (paper section 3.3)."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from ..action.lstm import ActionBatch
from ..action.io import pad_sequences
from ..action.scene import EXECUTE_PROMPT, held_to, scene_batch

# The default translate prompt is a family fact: ``SplitAdapter.translate_prompt``.

# An instruct model asked through its chat template answers with one sentence and ends it;
# asked with a raw prompt it rambles on to the token limit, and retention would be measured
# on that tail.
CHAT_TRANSLATE_PROMPT = "Translate English to German: {sentence}"

SIGNAL_PROMPTS = {
    "describe": "describe:",
    "execute": EXECUTE_PROMPT.replace("{command}", "{description}"),
    "repeat_action": "repeat action:",
    "repeat_language": "repeat language: {description}",
}


def uses_chat_template(model, task_cfg) -> bool:
    return bool(task_cfg.chat_template and not model.is_encoder_decoder
                and getattr(model.tokenizer, "chat_template", None))


def translate_prompt(model, task_cfg, sentence: str) -> str:
    chat = uses_chat_template(model, task_cfg)
    template = task_cfg.translate_prefix
    if template is None:
        template = CHAT_TRANSLATE_PROMPT if chat else model.adapter.translate_prompt
    elif "{sentence}" not in template:
        template = template + "{sentence}"
    text = template.format(sentence=sentence)
    if chat:
        text = model.tokenizer.apply_chat_template([{"role": "user", "content": text}], tokenize=False,
                                                   add_generation_prompt=True)
    return text


def _normalised(model, samples) -> tuple[list[np.ndarray], list[np.ndarray]]:
    n = model.normalizers
    return ([n.joints.transform(s.joints.astype(np.float32)) for s in samples],
            [n.vision.transform(s.vision.astype(np.float32)) for s in samples])


def _repeat(rows: Sequence[np.ndarray], frame: int) -> list[np.ndarray]:
    return [np.repeat(r[frame:frame + 1] if frame >= 0 else r[-1:], len(r), axis=0) for r in rows]


def _batch(enc_j, enc_v, dec_v, first: list[np.ndarray], target: list[np.ndarray]) -> tuple[ActionBatch, Tensor]:
    j, lengths = pad_sequences(enc_j)
    v, _ = pad_sequences(enc_v)
    dv, _ = pad_sequences(dec_v)
    t, _ = pad_sequences(target)
    first_t = torch.as_tensor(np.stack(first), dtype=torch.float32)
    return ActionBatch(torch.cat([v, j], -1), lengths, dv, first_t), t[:, 1:]


def rest_action_for(model, samples) -> tuple[ActionBatch, Tensor]:
    """translate: initial joints repeated, zero vision; target: initial joints at every step."""
    joints, vision = _normalised(model, samples)
    rest = _repeat(joints, 0)
    zeros = [np.zeros_like(v) for v in vision]
    return _batch(rest, zeros, zeros, [r[0] for r in rest], rest)


def signal_action(model, signal: str, samples, describe_action: str = "hold",
                  protocol: str = "recorded") -> tuple[ActionBatch, Tensor]:
    """The action input, the decoder's vision stream, its first joints and the joint target.
    ``describe_action`` (``task.describe_action``): describe's target, the final pose held
    ("hold") or the whole trajectory, as repeat action's ("trajectory"). ``protocol``
    (``task.protocol``): "recorded" (PTAE) or "scene" (:func:`scene_action`)."""
    if signal not in ("translate", "describe", "execute", "repeat_action", "repeat_language"):
        raise ValueError(f"unknown signal {signal!r}")
    if protocol == "scene":
        return scene_action(model, signal, samples, describe_action)
    joints, vision = _normalised(model, samples)
    if signal == "translate":
        return rest_action_for(model, samples)
    first_j, first_v = _repeat(joints, 0), _repeat(vision, 0)
    if signal == "repeat_action" or (signal == "describe" and describe_action == "trajectory"):
        return _batch(joints, vision, vision, [r[0] for r in joints], joints)
    if signal == "describe":  # sees the whole action; target: the final configuration held
        last_j, last_v = _repeat(joints, -1), _repeat(vision, -1)
        return _batch(joints, vision, last_v, [r[-1] for r in joints], last_j)
    if signal == "execute":  # sees only the first step; target: the whole trajectory
        return _batch(first_j, first_v, vision, [r[0] for r in joints], joints)
    if signal == "repeat_language":  # sees the first step; target: initial joints held
        return _batch(first_j, first_v, first_v, [r[0] for r in joints], first_j)
    raise ValueError(f"unknown signal {signal!r}")


def scene_action(model, signal: str, samples, describe_action: str = "hold") -> tuple[ActionBatch, Tensor]:
    """The scene protocol (``crossllm/action/scene.py``): every decoder starts at the first frame and
    reads that frame's vision (translate: none) for ``model.action.horizon`` steps; targets
    are held at their last pose to the horizon. Execute's and repeat language's encoders see
    the first frame alone; describe's and repeat action's the observed action, as before."""
    joints, vision = _normalised(model, samples)
    horizon = model.config.action.output_horizon()
    first_j, first_v = [j[0] for j in joints], [v[0] for v in vision]
    if signal in ("translate", "execute", "repeat_language"):
        # translate: at rest, no scene (zero vision, as PTAE's): the decoder learns to hold still
        seen = [np.zeros_like(v) for v in first_v] if signal == "translate" else first_v
        action = scene_batch(first_j, seen, horizon)
        target = joints if signal == "execute" else [j[:1] for j in joints]  # the others hold still
        return action, torch.as_tensor(held_to(target, horizon))[:, 1:]
    if signal == "describe" and describe_action == "hold":  # the final pose held, from the last frame
        action = scene_batch([j[-1] for j in joints], [v[-1] for v in vision], horizon, joints, vision)
        return action, torch.as_tensor(held_to([j[-1:] for j in joints], horizon))[:, 1:]
    action = scene_batch(first_j, first_v, horizon, joints, vision)  # repeat action, describe's trajectory
    return action, torch.as_tensor(held_to(joints, horizon))[:, 1:]
