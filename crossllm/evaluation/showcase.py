"""What a just-trained model does, in seconds: a few test samples per signal as a table.

Printed by ``crossllm train`` at the end (and by examples/quickstart.py). Not a measurement of
record (two or three samples per signal); it ends with the ``crossllm eval`` command for that.
"""
from __future__ import annotations

import numpy as np

from crossllm.evaluation.common import joint_range, select_indices
from crossllm.evaluation.metrics import normalize_text
from crossllm.evaluation.retention import generate_unsplit
from crossllm.evaluation.signals_eval import run_signal


def _short(text: str, width: int = 48) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= width else text[: width - 1] + "…"


def _nrmse(pred: np.ndarray, gold: np.ndarray, span: float) -> float:
    n = min(len(pred), len(gold))
    return float(100 * np.sqrt(np.mean((pred[1:n] - gold[1:n]) ** 2)) / span)


def showcase(model, task, per_signal: int = 2, split: str = "test", checkpoint: str | None = None) -> str:
    """A Markdown table: signal, prompt, output, target, NRMSE (%) of the trajectory."""
    samples = task.samples(split) or task.samples("train")
    split = split if task.samples(split) else "train"
    idx = select_indices(len(samples), per_signal)
    lo, hi = joint_range(samples)
    rows = ["| signal | prompt | output | target | NRMSE % |", "|---|---|---|---|---:|"]
    retention = None
    for signal in task.signals:
        language = signal not in task.empty_target_signals
        run = run_signal(model, task, signal, split, idx, per_signal, language=language,
                         max_new_tokens=48 if signal == "translate" else 12, progress=False)
        outputs = run.outputs if run.outputs is not None else ["(trajectory only)"] * len(idx)
        targets = run.references
        if signal == "translate":  # the target to keep is the frozen LLM's own translation
            targets = generate_unsplit(model, run.prompts, 48)
            retention = sum(normalize_text(a) == normalize_text(b) for a, b in zip(run.outputs, targets))
        for k in range(len(idx)):
            err = _nrmse(run.predicted[k], run.target[k], hi - lo)
            prompt = run.prompts[k].split("user\n")[-1].split("<|im_end|>")[0] if signal == "translate" else run.prompts[k]
            rows.append(f"| {signal} | {_short(prompt)} | {_short(outputs[k])} | {_short(targets[k] or '(empty)')} "
                        f"| {err:.2f} |")
    lines = ["", *rows]
    if retention is not None:
        lines.append(f"\ntranslate: {retention} of {len(idx)} outputs identical to the frozen LLM's own "
                     f"(the target column there)")
    where = checkpoint or "RUN_DIR/final"
    lines.append(f"full report: crossllm eval --checkpoint {where} --robustness")
    return "\n".join(lines)
