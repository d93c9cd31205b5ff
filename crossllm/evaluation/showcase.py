"""What a just-trained model does, in seconds: a few test samples per signal as a table.

Printed by ``crossllm train`` at the end (and by examples/quickstart.py). Not a measurement of
record (two or three samples per signal); it ends with the ``crossllm eval`` command for that.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from crossllm.evaluation.common import joint_range, select_indices
from crossllm.evaluation.judge import SampleContext
from crossllm.evaluation.metrics import normalize_text
from crossllm.evaluation.retention import generate_unsplit
from crossllm.evaluation.signals_eval import make_judge, run_signal


def _short(text: str, width: int = 48) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= width else text[: width - 1] + "…"


def _nrmse(pred: np.ndarray, gold: np.ndarray, span: float) -> float:
    n = min(len(pred), len(gold))
    return float(100 * np.sqrt(np.mean((pred[1:n] - gold[1:n]) ** 2)) / span)


def _draw_hand_paths(run, samples, judge, out_dir: Path) -> Path:
    """The picture, with matplotlib's font cache under ``out_dir`` while it is drawn: unless
    told otherwise matplotlib keeps it in ~/.config/matplotlib, and training writes nothing
    outside its --out and cache (tests/test_security.py). The variable is set only for the
    call, so later subprocesses do not inherit it."""
    own = "MPLCONFIGDIR" not in os.environ
    if own:
        os.environ["MPLCONFIGDIR"] = str(out_dir / ".matplotlib")
    try:
        from crossllm.evaluation.plots import plot_hand_paths

        return plot_hand_paths(run, samples, judge, out_dir / "showcase_hand_paths.png")
    finally:
        if own:
            os.environ.pop("MPLCONFIGDIR", None)


# What each row's output is compared with: the frozen LLM's translation is the target to keep
# (translate is right when it is the same text, not when it is a good translation); a
# trajectory is compared with the recorded one (by the FK judge, and its NRMSE)
COMPARED_WITH = {"translate": "the frozen LLM's own output", "describe": "the reference descriptions (any wording)",
                 "repeat_language": "the description to repeat"}
TEXT_REFERENCE = "the reference text"
TRAJECTORY_REFERENCE = "the recorded trajectory"
HEADER = ("| signal | prompt | output | compared with | reference | same text? | FK judge | NRMSE % |",
          "|---|---|---|---|---|---|---|---:|")
# the tally line's wording where it differs from COMPARED_WITH ("N of M the same text as ...")
_SAME_AS = {"describe": "one of the reference descriptions"}


def showcase(model, task, per_signal: int = 2, split: str = "test", checkpoint: str | None = None,
             out_dir: str | Path | None = None) -> str:
    """A Markdown table, a row per sample and signal: the prompt, the output, what the output is
    compared with and that reference, then the verdict that applies. A text row says whether
    the output is the same text as its reference (translate's is the frozen LLM's own
    translation, so "yes" means unchanged, not a correct translation; describe counts any of
    the sample's wordings). A trajectory row is shown as the FK judge sees it (the action it is
    nearest to and how close the hand came to the recorded path), with the judge's verdict and
    the NRMSE % against the recorded trajectory. A cell that does not apply is empty. Then one
    line per signal of how many counted. With ``out_dir``: the table as ``showcase.md`` and the
    hand over the table for one execute sample per action as ``showcase_hand_paths.png``."""
    was_training = model.training
    model.eval()  # what the model does when used, not with training's dropout
    try:
        return _showcase(model, task, per_signal, split, checkpoint, out_dir)
    finally:
        model.train(was_training)


def _row(*cells: str) -> str:
    return "| " + " | ".join(cells) + " |"


def _showcase(model, task, per_signal: int, split: str, checkpoint: str | None, out_dir) -> str:
    samples = task.samples(split) or task.samples("train")
    split = split if task.samples(split) else "train"
    idx = select_indices(len(samples), per_signal)
    lo, hi = joint_range(samples)
    judge = make_judge(task.dataset)[0] if getattr(task, "dataset", None) is not None else None
    rows = list(HEADER)
    tally: dict[str, list[bool]] = {}
    for signal in task.signals:
        language = signal not in task.empty_target_signals
        trajectory = signal in task.judged_signals and judge is not None
        if not (trajectory or language):
            continue
        run = run_signal(model, task, signal, split, idx, per_signal, language=language,
                         max_new_tokens=48 if signal == "translate" else 12, progress=False)
        outputs = run.outputs if run.outputs is not None else [""] * len(idx)
        chosen = [samples[i] for i in idx]
        if trajectory:
            variants = None
        elif signal == "translate":  # the target to keep is the frozen LLM's own translation
            variants = [[t] for t in generate_unsplit(model, run.prompts, 48)]
        else:
            variants = task.reference_variants(signal, chosen) or [[r] for r in run.references]
        for k, sample in enumerate(chosen):
            prompt = run.prompts[k].split("user\n")[-1].split("<|im_end|>")[0] if signal == "translate" else run.prompts[k]
            if trajectory:  # what the judge says, and the error against the recorded trajectory
                verdict = judge.judge(run.predicted[k], SampleContext(sample.action))
                output = f"{verdict.predicted_action}, hand within {100 * verdict.max_dev_m:.1f} cm of the path"
                ok = verdict.successful
                judged = "successful" if ok else ("right action, off the path" if verdict.action_ok else "wrong action")
                err = _nrmse(run.predicted[k], run.target[k], hi - lo)
                rows.append(_row(signal, _short(prompt), _short(output), TRAJECTORY_REFERENCE,
                                 f"{sample.action} (recorded)", "", judged, f"{err:.2f}"))
            else:
                ok = normalize_text(outputs[k]) in {normalize_text(v) for v in variants[k]}
                rows.append(_row(signal, _short(prompt), _short(outputs[k] or "(nothing)"),
                                 COMPARED_WITH.get(signal, TEXT_REFERENCE), _short(variants[k][0]),
                                 "yes" if ok else "no", "", ""))
            tally.setdefault(signal, []).append(ok)
    lines = ["", *rows, ""]
    for signal, v in tally.items():
        counts_as = ("successful by the FK judge (against the recorded trajectory)"
                     if signal in task.judged_signals and judge is not None
                     else "the same text as " + _SAME_AS.get(signal, COMPARED_WITH.get(signal, TEXT_REFERENCE)))
        lines.append(f"{signal}: {sum(v)} of {len(v)} {counts_as}")
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "showcase.md").write_text("\n".join(rows) + "\n")
        lines.append(f"table: {out_dir / 'showcase.md'}")
        if judge is not None and "execute" in task.signals:
            per_action: dict[str, int] = {}
            for i, sample in enumerate(samples):
                per_action.setdefault(sample.action, i)
            run = run_signal(model, task, "execute", split, sorted(per_action.values()), 16, language=False,
                             progress=False)
            picture = _draw_hand_paths(run, samples, judge, out_dir)
            lines.append(f"picture (the hand over the table, one execute sample per action): {picture}")
    where = checkpoint or "RUN_DIR/final"
    lines.append(f"full report: crossllm eval --checkpoint {where} --robustness")
    return "\n".join(lines)
