"""Action sensitivity: does the output depend on the input it is meant to read?

A model whose action pathway has collapsed into a constant soft prompt still gets low
losses on execute (the action decoder sees the recorded vision at every step) and a
plausible describe BLEU (it says the most frequent description). Only swapping inputs
between samples shows it:

- describe / repeat action: each sample's action is replaced by the action of a *partner*
  sample with another canonical description; the share of samples whose generated text
  changes is ``action_sensitivity`` (1.0: every output reads the action; 0.0: collapsed),
  and ``distinct_outputs`` counts the different texts over the samples' own actions.
- execute: the command is replaced by the partner's command with the sample's own first
  frame (its scene). The partner names another cube or verb *in the sample's own scene*:
  its colour is one of the sample's three cubes and the action it commands there
  (``expected_action``) is another action code. ``command_following`` is the share of
  predicted trajectories closer to the demonstrated trajectory of that commanded action than
  to the sample's own; ``trajectory_change`` the mean NRMSE (%) between the predictions with
  the sample's own and the partner's command. Tasks whose samples carry no verb, colour and
  arrangement fall back to a partner with another action code and its own demonstration.

Partners are chosen deterministically (the nearest later sample, cyclically, that qualifies),
so two evaluations of one checkpoint agree. A sample without a partner is left out (``n``
counts those with one); with none at all the shares are None, not 0 (nothing was measured).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from crossllm.adapters.budgets import take_budgets
from crossllm.evaluation.common import chunks
from crossllm.evaluation.judge import SampleContext, expected_action
from crossllm.evaluation.metrics import normalize_text
from crossllm.evaluation.signals_eval import (length_order, reference_trajectories, stop_kwargs,
                                              task_batch)


def partners_where(n: int, ok: Callable[[int, int], bool]) -> list[int]:
    """For each position p < n, the nearest later position q (cyclically) with ``ok(p, q)``;
    p itself when there is none."""
    return [next(((p + k) % n for k in range(1, n) if ok(p, (p + k) % n)), p) for p in range(n)]


def partners(keys: Sequence, indices: Sequence[int]) -> list[int]:
    """For each position p of ``indices``, the nearest later position (cyclically) whose key
    differs; itself when every key is the same (then nothing can be swapped)."""
    return partners_where(len(indices), lambda p, q: keys[indices[q]] != keys[indices[p]])


@torch.no_grad()
def text_sensitivity(model, task, signal: str, split: str, indices: list[int], batch_size: int,
                     outputs: list[str] | None = None, max_new_tokens: int | Sequence[int] = 16,
                     batch_fn: Callable | None = None) -> dict:
    """Share of ``signal`` outputs that change when each sample gets its partner's action.

    ``outputs``: the texts already generated with the samples' own actions (same order as
    ``indices``, same ``max_new_tokens``: one budget, or one per position of ``indices``, which
    a sample keeps under its partner's action): then only the swapped pass runs, and only on
    the samples that have a partner."""

    batch_fn = batch_fn or task_batch
    n = len(indices)
    samples = task.samples(split)
    keys = [task.sensitivity_key(samples[i]) for i in indices]
    pos = partners(keys, list(range(n)))
    valid = [p for p in range(n) if pos[p] != p]
    own = batch_fn(task, signal, split, list(indices))
    prompts = list(own.prompts)
    stop = stop_kwargs(model)

    def generate(rows: list[int], action) -> dict[int, str]:
        return dict(zip(rows, model.generate_text([prompts[r] for r in rows], actions=action.take(rows),
                                                  max_new_tokens=take_budgets(max_new_tokens, rows),
                                                  batch_size=batch_size, **stop)))

    if outputs is None:
        own_texts = generate(length_order(model, prompts), own.action)
        outputs = [own_texts[r] for r in range(n)]
    elif len(outputs) != n:
        raise ValueError(f"outputs has {len(outputs)} texts for {n} samples")
    swapped: dict[int, str] = {}
    if valid:
        # row p of this batch is sample pos[p]'s action, so row p pairs p's prompt with its partner's action
        partner = batch_fn(task, signal, split, [indices[q] for q in pos])
        swapped = generate(length_order(model, prompts, valid), partner.action)
    changed = [normalize_text(outputs[p]) != normalize_text(swapped[p]) for p in valid]
    return {"n": len(valid), "action_sensitivity": float(np.mean(changed)) if valid else None,
            "distinct_outputs": len({normalize_text(o) for o in outputs})}


def command_partners(task, samples: Sequence, indices: Sequence[int], with_codes: bool = False) -> tuple:
    """(partner position per position, the trajectory the partner's command asks for in the
    sample's scene, or None where there is no partner); ``with_codes``: and that action's
    code (None where the data set has none)."""

    rows = [samples[i] for i in indices]
    n = len(rows)
    scene_aware = all(hasattr(s, a) for s in rows for a in ("verb", "colour", "arrangement", "action"))
    if not scene_aware:
        pos = partners_where(n, lambda p, q: str(getattr(rows[q], "action", q)) != str(getattr(rows[p], "action", p)))
        wanted = [None if q == p else np.asarray(rows[q].joints, dtype=np.float64) for p, q in enumerate(pos)]
        return (pos, wanted, [None] * n) if with_codes else (pos, wanted)
    refs = reference_trajectories(task.dataset)
    keys = [task.sensitivity_key(s) for s in rows]

    def commanded(p: int, q: int) -> str | None:
        """The action code q's command names in p's scene (None: not in it, or p's own)."""
        if keys[q] == keys[p]:
            return None
        try:
            code = expected_action(rows[q].verb, rows[q].colour, rows[p].arrangement)
        except ValueError:  # q's colour is not one of p's cubes
            return None
        return code if code != rows[p].action and code in refs else None

    pos = partners_where(n, lambda p, q: commanded(p, q) is not None)
    codes = [None if q == p else commanded(p, q) for p, q in enumerate(pos)]
    wanted = [None if c is None else refs[c] for c in codes]
    return (pos, wanted, codes) if with_codes else (pos, wanted)


@torch.no_grad()
def command_sensitivity(model, task, split: str, indices: list[int], batch_size: int,
                        value_range: tuple[float, float], batch_fn: Callable | None = None,
                        predicted: list[np.ndarray] | None = None, judge=None) -> dict:
    """execute with the partner's command: does the trajectory follow the new command?

    Each sample keeps its own scene and gets a command that names another of its cubes (or
    another verb). With a ``judge`` (the FK judge) it follows when the judge's nearest
    reference is the action that command asks for in this scene; without one, when it is
    nearer (RMSE) to that action's trajectory than to the sample's own.
    ``predicted``: the execute trajectories already computed with the samples' own commands
    (degrees, same order as ``indices``): then only the swapped pass runs."""

    batch_fn = batch_fn or task_batch
    samples = task.samples(split)
    n = len(indices)
    pos, wanted, codes = command_partners(task, samples, indices, with_codes=True)
    valid = [p for p in range(n) if pos[p] != p]
    span = float(value_range[1] - value_range[0])
    follows, change = [], []
    if valid:
        own = batch_fn(task, "execute", split, list(indices))
        partner = batch_fn(task, "execute", split, [indices[q] for q in pos])
        swap_prompts = list(partner.prompts)  # row p: p's partner's command
        own_prompts = list(own.prompts)
        for rows in chunks(length_order(model, swap_prompts, valid), batch_size):
            action = own.action.take(rows)  # the sample's own first frame
            pred_swap = model.act([swap_prompts[r] for r in rows], actions=action)
            pred_own = ([predicted[r] for r in rows] if predicted is not None
                        else model.act([own_prompts[r] for r in rows], actions=action))
            for k, p in enumerate(rows):
                if judge is not None and codes[p] is not None:
                    follows.append(bool(judge.judge(pred_swap[k], SampleContext(codes[p])).action_ok))
                else:
                    own_t = np.asarray(samples[indices[p]].joints, dtype=np.float64)
                    m = min(len(pred_swap[k]), len(own_t), len(wanted[p]))
                    follows.append(_rmse(pred_swap[k][1:m], wanted[p][1:m]) < _rmse(pred_swap[k][1:m], own_t[1:m]))
                m = min(len(pred_own[k]), len(pred_swap[k]))
                change.append(100.0 * _rmse(pred_own[k][1:m], pred_swap[k][1:m]) / span)
    return {"n": len(follows), "command_following": float(np.mean(follows)) if follows else None,
            "trajectory_change": float(np.mean(change)) if change else None}


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) ** 2)))
