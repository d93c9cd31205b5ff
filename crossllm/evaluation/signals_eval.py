"""Run one mode signal over a split, batched, and score its language and action outputs.

The inputs and targets come from the task's own ``batch`` (variant 0, the canonical
description), so evaluation sees exactly what training built for that signal.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from crossllm.adapters.budgets import take_budgets
from crossllm.evaluation.common import chunks, pad_trajectories
from crossllm.evaluation.judge import ACTION_CODES, KinematicJudge, SampleContext
from crossllm.evaluation.metrics import (bleu2, empty_share, exact_match, normalize_text, nrmse,
                                         nrmse_padded_variant)

# Extra tokens allowed beyond each row's reference: room to see a model that does not stop.
GENERATION_MARGIN = 8
# Tokens generated where the target is empty: enough to tell an empty output from a non-empty
# one (a first token can decode to nothing, e.g. SentencePiece's lone "▁").
EMPTY_TARGET_TOKENS = 2


@dataclass
class SignalRun:
    """Everything one signal produced on one split (kept for plots and predictions.jsonl).
    Every list is in the order of ``indices``, whatever order the batches ran in."""

    signal: str
    split: str
    indices: list[int]
    prompts: list[str] = field(default_factory=list)
    outputs: list[str] | None = None  # None when language was not generated
    references: list[str] = field(default_factory=list)
    predicted: list[np.ndarray] = field(default_factory=list)  # (T, J) degrees, step 0 = given start
    target: list[np.ndarray] = field(default_factory=list)  # (T, J) degrees
    max_new_tokens: int | list[int] | None = None  # the generation budget(s) used for ``outputs``


def task_batch(task, signal: str, split: str, indices: list[int]):
    """``task.batch`` with the canonical description (variant 0)."""
    return task.batch(signal, split, indices, None, variant=0)


def token_budgets(model, references: Sequence[str], cap: int) -> list[int]:
    """Each row's generation budget: its reference in tokens plus a margin, at most ``cap``.

    Per row, not the longest reference for all: an output that runs on past its reference by
    the margin cannot match it, and whatever it writes after that is no part of what is
    scored; a chat LLM's translation that does not stop ran to the longest one's budget instead
    (143 of SmolLM2's 360 test translations, 2.3 times the tokens; docs/history/benchmarks-2026-12.md)."""
    lengths = [len(ids) for ids in model.tokenizer(list(references), add_special_tokens=False)["input_ids"]] \
        if references else []
    return [max(GENERATION_MARGIN, min(cap, n + GENERATION_MARGIN)) for n in lengths]


def has_empty_target(task, signal: str, references: Sequence[str]) -> bool:
    """The language target is EOS only (execute, repeat action): only emptiness is scored."""
    return signal in task.empty_target_signals or all(normalize_text(r) == "" for r in references)


def stop_kwargs(model) -> dict:
    """Generation kwargs that make HF end the loop once every row has emitted EOS. HF does by
    default when the model's generation config names an EOS token; a model whose config lacks
    one (some converted checkpoints) gets the tokenizer's."""
    gen_cfg = getattr(model.llm, "generation_config", None)
    eos = getattr(model.tokenizer, "eos_token_id", None)
    if gen_cfg is not None and getattr(gen_cfg, "eos_token_id", None) is None and eos is not None:
        return {"eos_token_id": eos}
    return {}


def length_order(model, prompts: Sequence[str], rows: Sequence[int] | None = None) -> list[int]:
    """``rows`` (default: every position of ``prompts``) sorted by tokenised prompt length,
    longest first, ties in their given order: batches of similar length pad less (the frozen
    stack and the KV cache run on padding too)."""
    rows = list(range(len(prompts))) if rows is None else list(rows)
    if not rows:
        return []
    lengths = [len(x) for x in model.tokenizer([prompts[r] for r in rows])["input_ids"]]
    return [rows[k] for k in sorted(range(len(rows)), key=lambda k: -lengths[k])]


def _degrees(model, first, target, lengths) -> list[np.ndarray]:
    """Normalised first frame + (B, T-1, J) target -> per-sample (T, J) arrays in degrees."""
    full = np.concatenate([first[:, None], target], axis=1)
    return [model.normalizers.joints.inverse(row[:n]).astype(np.float64) for row, n in zip(full, lengths)]


def run_signal(model, task, signal: str, split: str, indices: list[int], batch_size: int,
               language: bool = True, max_new_tokens: int | None = None, token_cap: int = 128,
               prompt_fn: Callable[[list, list[str]], list[str]] | None = None,
               progress: bool = True, desc: str | None = None,
               drafts: Callable[[list[str], int], list[list[int]]] | None = None) -> SignalRun:
    """Generate text (``model.generate_text``) and trajectories (``model.act``) batch by batch.

    Batches are formed in order of tokenised prompt length (less padding); the results are
    put back in the order of ``indices``. ``language=False``: no text at all (trajectories
    only). Unset ``max_new_tokens``: each row's reference + a margin (``token_budgets``), or
    ``EMPTY_TARGET_TOKENS`` where the target is empty (only emptiness is scored there).
    ``prompt_fn(samples, prompts)`` may replace the task's prompts (robustness patterns).
    ``drafts(prompts, max_new_tokens)``: guessed output token ids per prompt, which
    ``generate_text`` checks in one pass instead of decoding them (the texts do not change).
    """
    run = SignalRun(signal, split, list(indices))
    n = len(run.indices)
    language = language and signal not in task.trajectory_only_signals()  # no text to score
    full = task_batch(task, signal, split, run.indices)
    prompts = list(full.prompts)
    if prompt_fn is not None:
        samples = task.samples(split)
        prompts = list(prompt_fn([samples[i] for i in run.indices], prompts))
    run.prompts = prompts
    run.references = list(full.references if full.references is not None else [""] * n)
    if language and max_new_tokens is None:
        max_new_tokens = (EMPTY_TARGET_TOKENS if has_empty_target(task, signal, run.references)
                          else token_budgets(model, run.references, token_cap))
    run.max_new_tokens = max_new_tokens if language else None
    outputs: list[str | None] = [None] * n
    predicted: list[np.ndarray | None] = [None] * n
    stop = stop_kwargs(model)
    ranked = length_order(model, prompts)
    with tqdm(total=n * (2 if language else 1), desc=desc or f"{signal}/{split}", disable=not progress,
              leave=False) as bar:
        if language:  # one call: finished rows hand their slots to waiting prompts (greedy.py)
            guess = None if drafts is None else drafts(prompts, max_new_tokens)
            texts = model.generate_text([prompts[r] for r in ranked], actions=full.action.take(ranked),
                                        max_new_tokens=take_budgets(max_new_tokens, ranked), batch_size=batch_size,
                                        on_finish=bar.update,
                                        drafts=None if guess is None else [guess[r] for r in ranked], **stop)
            for r, t in zip(ranked, texts):
                outputs[r] = t
        # trajectories in chunks of similar action length (the LSTMs step through the longest),
        # the same chunks for every prompt variant of the same samples (their encodings are reused)
        by_steps = sorted(range(n), key=lambda r: (-int(full.action.out_lengths[r]), -int(full.action.lengths[r])))
        for rows in chunks(by_steps, batch_size):
            batch_prompts = [prompts[r] for r in rows]
            for r, t in zip(rows, model.act(batch_prompts, actions=full.action.take(rows))):
                predicted[r] = t.astype(np.float64)
            bar.update(len(rows))
    run.predicted = predicted
    run.target = _degrees(model, full.action.first_joints.cpu().numpy(), full.action_target.cpu().numpy(),
                          full.action.out_lengths.tolist())
    run.outputs = outputs if language else None
    return run


# --------------------------------------------------------------------------- scoring

def language_metrics(empty_target: bool, outputs: list[str], references: list[str],
                     variants: list[list[str]] | None = None) -> dict:
    """Empty share where the target is empty; otherwise accuracy and BLEU-2 against the target."""
    result = {"empty_share": empty_share(outputs)}
    if empty_target:
        return {"target": "empty", **result}
    result = {"target": "text", "sentence_accuracy": exact_match(outputs, references),
              "bleu2": bleu2(outputs, references), **result}
    if variants is not None:  # e.g. describe: any of the sample's 4 (synonym) descriptions counts
        hits = [normalize_text(o) in {normalize_text(v) for v in vs} for o, vs in zip(outputs, variants)]
        result["sentence_accuracy_any_variant"] = float(np.mean(hits))
    return result


def action_metrics(predicted: list[np.ndarray], target: list[np.ndarray],
                   value_range: tuple[float, float]) -> dict:
    """NRMSE (%) over steps 1..T-1 (step 0 is given to the decoder, not predicted)."""
    pred, mask = pad_trajectories([p[1:] for p in predicted])
    gold, _ = pad_trajectories([t[1:] for t in target])
    return {"nrmse": nrmse(pred, gold, mask, value_range=value_range),
            "nrmse_padded": nrmse_padded_variant(pred, gold, mask)}


def reference_trajectories(dataset) -> dict[str, np.ndarray]:
    """One demonstrated trajectory per action code, the first sample of each (CLANT repeats
    one identical trajectory per action, so this equals ``references_from_clant``)."""
    refs: dict[str, np.ndarray] = {}
    for s in dataset.samples:
        if s.action in ACTION_CODES:
            refs.setdefault(s.action, np.asarray(s.joints, dtype=np.float64))
    return refs


def make_judge(dataset) -> tuple[KinematicJudge | None, str | None]:
    """The kinematic judge for this data set, or (None, why not)."""
    refs = reference_trajectories(dataset)
    missing = sorted(set(ACTION_CODES) - set(refs))
    if missing:
        return None, f"data set {dataset.name!r} lacks action codes {missing}"
    if any(s.joints.shape[1] != 10 for s in dataset.samples[:1]):
        return None, "the judge needs NICO's 10 joints"
    return KinematicJudge(refs), None


def judge_metrics(judge: KinematicJudge, predicted: list[np.ndarray], samples: list) -> dict:
    """Shares of generated trajectories the judge calls action-correct, successful, perfect."""
    verdicts = [judge.judge(p, SampleContext(s.action)) for p, s in zip(predicted, samples)]
    share = lambda key: float(np.mean([getattr(v, key) for v in verdicts]))  # noqa: E731
    return {"n": len(verdicts), "action_ok": share("action_ok"), "successful": share("successful"),
            "perfect": share("perfect")}


def score_signal(run: SignalRun, task, value_range: tuple[float, float],
                 judge: KinematicJudge | None) -> dict:
    """metrics.json's entry for one signal on one split."""
    samples = [task.samples(run.split)[i] for i in run.indices]
    metrics: dict = {"n": len(run.indices)}
    if run.outputs is not None:
        variants = task.reference_variants(run.signal, samples)
        empty = has_empty_target(task, run.signal, run.references)
        metrics["language"] = language_metrics(empty, run.outputs, run.references, variants)
    metrics["action"] = action_metrics(run.predicted, run.target, value_range)
    if judge is not None and run.signal in task.judged_signals:
        metrics["judge"] = judge_metrics(judge, run.predicted, samples)
    return metrics
