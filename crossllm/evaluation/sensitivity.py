"""Action sensitivity: does the output depend on the input it is meant to read?

A model whose action pathway has collapsed into a constant soft prompt still gets low
losses on execute (the action decoder sees the recorded vision at every step) and a
plausible describe BLEU (it says the most frequent description). Only swapping inputs
between samples shows it:

- describe / repeat action: each sample's action is replaced by the action of a *partner*
  sample with another canonical description; the share of samples whose generated text
  changes is ``action_sensitivity`` (1.0: every output reads the action; 0.0: collapsed).
- execute: the command is replaced by the partner's command (another action code) with the
  sample's own first frame; ``command_following`` is the share of predicted trajectories that
  end up closer to the partner's demonstrated trajectory than to the sample's own, and
  ``trajectory_change`` the mean NRMSE (%) between the two predictions.

Partners are chosen deterministically (the nearest later sample, cyclically, that differs),
so two evaluations of one checkpoint agree.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from crossllm.evaluation.common import chunks
from crossllm.evaluation.metrics import normalize_text

TEXT_SIGNALS = ("describe", "repeat_action")
COMMAND_SIGNALS = ("execute",)


def partners(keys: Sequence, indices: Sequence[int]) -> list[int]:
    """For each position p of ``indices``, the nearest later position (cyclically) whose key
    differs; itself when every key is the same (then nothing can be swapped)."""
    n = len(indices)
    out = []
    for p in range(n):
        out.append(next(((p + k) % n for k in range(1, n) if keys[indices[(p + k) % n]] != keys[indices[p]]), p))
    return out


@torch.no_grad()
def text_sensitivity(model, task, signal: str, split: str, indices: list[int], batch_size: int,
                     outputs: list[str] | None = None, max_new_tokens: int = 16,
                     batch_fn: Callable | None = None) -> dict:
    """Share of ``signal`` outputs that change when each sample gets its partner's action.

    ``outputs``: the texts already generated with the samples' own actions (same order as
    ``indices``), to save one generation pass."""
    from crossllm.evaluation.signals_eval import task_batch

    batch_fn = batch_fn or task_batch
    samples = task.samples(split)
    keys = [task_description_key(task, samples[i]) for i in indices]
    pos = partners(keys, list(range(len(indices))))
    swapped_idx = [indices[q] for q in pos]
    own, swapped = [], []
    for own_rows, swap_rows in zip(chunks(indices, batch_size), chunks(swapped_idx, batch_size)):
        b = batch_fn(task, signal, split, own_rows)
        partner = batch_fn(task, signal, split, swap_rows)
        if outputs is None:
            own += model.generate_text(b.prompts, actions=b.action, max_new_tokens=max_new_tokens)
        swapped += model.generate_text(b.prompts, actions=partner.action, max_new_tokens=max_new_tokens)
    own = outputs if outputs is not None else own
    valid = [i for i, q in enumerate(pos) if q != i]
    changed = [normalize_text(own[i]) != normalize_text(swapped[i]) for i in valid]
    return {"n": len(valid), "action_sensitivity": float(np.mean(changed)) if valid else 0.0,
            "distinct_outputs": len({normalize_text(o) for o in own})}


@torch.no_grad()
def command_sensitivity(model, task, split: str, indices: list[int], batch_size: int,
                        value_range: tuple[float, float], batch_fn: Callable | None = None) -> dict:
    """execute with the partner's command: does the trajectory follow the new command?"""
    from crossllm.evaluation.signals_eval import task_batch

    batch_fn = batch_fn or task_batch
    samples = task.samples(split)
    pos = partners([samples[i].action for i in indices], list(range(len(indices))))
    span = float(value_range[1] - value_range[0])
    follows, change = [], []
    for rows in chunks(list(range(len(indices))), batch_size):
        own_idx = [indices[p] for p in rows]
        partner_idx = [indices[pos[p]] for p in rows]
        b = batch_fn(task, "execute", split, own_idx)
        partner = batch_fn(task, "execute", split, partner_idx)
        pred_own = model.act(b.prompts, actions=b.action)
        pred_swap = model.act(partner.prompts, actions=b.action)  # partner's words, own first frame
        for k, p in enumerate(rows):
            if pos[p] == p:
                continue
            own_t = np.asarray(samples[own_idx[k]].joints, dtype=np.float64)
            other_t = np.asarray(samples[partner_idx[k]].joints, dtype=np.float64)
            n = min(len(pred_swap[k]), len(own_t), len(other_t))
            d_own = _rmse(pred_swap[k][1:n], own_t[1:n])
            d_other = _rmse(pred_swap[k][1:n], other_t[1:n])
            follows.append(d_other < d_own)
            m = min(len(pred_own[k]), len(pred_swap[k]))
            change.append(100.0 * _rmse(pred_own[k][1:m], pred_swap[k][1:m]) / span)
    return {"n": len(follows), "command_following": float(np.mean(follows)) if follows else 0.0,
            "trajectory_change": float(np.mean(change)) if change else 0.0}


def task_description_key(task, sample) -> str:
    """The canonical description (what describe should say), or the action code."""
    if hasattr(task, "description"):
        return task.description(sample, None, 0)
    return str(getattr(sample, "action", ""))


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) ** 2)))
