"""Words the training never showed: does execute still do the commanded action?

Each entry of a vocabulary file (``crossllm/evaluation/unseen_words.yaml``) replaces one word of the
canonical command: a colour ("push crimson") or the verb ("nudge forward red"), the other word
kept. The trajectory is judged against the sample's own action, so a model that understands
"crimson" as red picks the red cube. The file's ``control`` words are made up: no LLM knows
them, and what a model does with them (it must guess) is the floor the real words are read
against. Only trajectories are computed, as in the robustness patterns.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from crossllm.evaluation.common import EvaluationError
from crossllm.evaluation.signals_eval import judge_metrics, run_signal
from crossllm.tasks.signals import SIGNAL_PROMPTS

DEFAULT_VOCABULARY = Path(__file__).with_name("unseen_words.yaml")


def load_vocabulary(path: str | Path | None = None) -> dict:
    """``{"colours": {canonical: [words]}, "verbs": {...}, "control": {"colours": [...], "verbs": [...]}}``."""
    p = Path(path) if path is not None else DEFAULT_VOCABULARY
    if not p.is_file():
        raise EvaluationError(f"--unseen-words file {str(p)!r} does not exist")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise EvaluationError(f"--unseen-words file {str(p)!r} is not valid YAML: {e}") from None
    for kind in ("colours", "verbs"):
        table = data.get(kind)
        if not isinstance(table, dict) or not all(isinstance(v, list) and v for v in table.values()):
            raise EvaluationError(f"{p}: '{kind}' must map each canonical {kind[:-1]} to a list of words, "
                                  f"e.g. {{red: [crimson]}}")
    control = data.get("control") or {}
    data["control"] = {k: list(control.get(k) or []) for k in ("colours", "verbs")}
    return data


def evaluate_unseen_words(model, task, split: str, indices: list[int], vocabulary: dict, judge,
                          batch_size: int, progress: bool = True) -> dict:
    """Per word: the samples whose canonical command has the word it replaces, their shares
    of right actions and of successful trajectories; and a summary per kind of word."""
    if judge is None:
        raise EvaluationError("--unseen-words needs the action judge (CLANT-structured data with NICO's joints)")
    samples = task.samples(split)
    template = SIGNAL_PROMPTS["execute"]
    replace = task.cfg.data.replace_hyphens
    show = (lambda w: w.replace("-", " ")) if replace else (lambda w: w)

    def one(kind: str, canonical: str | None, word: str) -> dict | None:
        chosen = [i for i in indices if canonical is None
                  or (samples[i].colour if kind == "colour" else samples[i].verb) == canonical]
        if not chosen:
            return None

        def prompts(batch, _original):
            return [template.format(description=f"{show(s.verb)} {word}" if kind == "colour"
                                    else f"{word} {s.colour}") for s in batch]

        run = run_signal(model, task, "execute", split, chosen, batch_size, language=False, prompt_fn=prompts,
                         progress=progress, desc=f"unseen words/{split}")
        verdicts = judge_metrics(judge, run.predicted, [samples[i] for i in chosen])
        return {"kind": kind, "replaces": canonical, "word": word, "example": run.prompts[0], "n": len(chosen),
                "action_ok": verdicts["action_ok"], "successful": verdicts["successful"]}

    rows = []
    for kind, table in (("colour", vocabulary["colours"]), ("verb", vocabulary["verbs"])):
        for canonical, words in table.items():
            rows += [r for w in words if (r := one(kind, canonical, w)) is not None]
        control = vocabulary["control"][f"{kind}s"]
        rows += [r | {"control": True} for w in control if (r := one(kind, None, w)) is not None]

    def summary(kind: str, control: bool) -> dict | None:
        chosen = [r for r in rows if r["kind"] == kind and bool(r.get("control")) == control]
        if not chosen:
            return None
        return {"words": len(chosen), "action_ok": float(np.mean([r["action_ok"] for r in chosen])),
                "successful": float(np.mean([r["successful"] for r in chosen])),
                # words the model does not read: the commanded action right for under half
                "not_understood": [r["word"] for r in chosen if not control and r["action_ok"] < 0.5]}

    return {"words": rows, "summary": {f"{k}{' (control)' if c else ''}": summary(k, c)
                                       for k in ("colour", "verb") for c in (False, True) if summary(k, c)}}
