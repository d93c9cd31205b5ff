"""Robustness to rephrased commands (the CrossT5 paper's Table 3).

Each pattern rewrites the execute command of a sample ("push red") into another phrasing;
the robot's action input and target stay the same, so any drop in NRMSE or success is due to
the wording alone. Placeholders (``str.format`` fields):

  {verb} {colour}   the sample's canonical verb and colour ("push", "slide to left", "red")
  {Verb} {Colour}   the same, first letter upper-case ("Push", "Red")
  {alt} {Alt}       an alternative phrasing of verb + colour ("shove red", "move red to the left")

A pattern file has one pattern a line; blank lines and lines starting with ``#`` are skipped.
"""
from __future__ import annotations

import string
from pathlib import Path

from crossllm.evaluation.common import EvaluationError
from crossllm.evaluation.signals_eval import action_metrics, judge_metrics, run_signal
from crossllm.tasks.phrasing import capital, fill
from crossllm.tasks.signals import SIGNAL_PROMPTS

# The paper's nine patterns (Table 3), written for "push red".
DEFAULT_PATTERNS: tuple[str, ...] = (
    "Please {verb} {colour}",
    "Would you please {verb} {colour}",
    "{Verb} the {colour} cube",
    "{Verb} the {colour} cube now",
    "Please {verb} the {colour} cube",
    "Would you please {verb} the {colour} cube",
    "{Colour} {verb}",
    "The {colour} cube {verb}",
    "{Alt}",
)
# The training phrasing (description variant 0): the baseline every pattern is compared with.
BASELINE_PATTERN = "{verb} {colour}"
# An alternative verb per CLANT verb. "shove" and "drag" are not in CLANT's vocabulary; "move"
# is (as in the synonym "move-sideways-to-left"), but never in this word order.
ALTERNATIVE_PHRASES: dict[str, str] = {
    "push": "shove {colour}",
    "pull": "drag {colour}",
    "slide-to-left": "move {colour} to the left",
    "slide-to-right": "move {colour} to the right",
}
PLACEHOLDERS = ("verb", "Verb", "colour", "Colour", "alt", "Alt")


def _fields(pattern: str) -> list[str]:
    try:
        return [f for _, f, _, _ in string.Formatter().parse(pattern) if f is not None]
    except ValueError as e:
        raise EvaluationError(f"robustness pattern {pattern!r} is malformed: {e}") from None


def check_pattern(pattern: str, where: str = "pattern") -> str:
    fields = _fields(pattern)
    bad = sorted(set(fields) - set(PLACEHOLDERS))
    if bad:
        raise EvaluationError(f"{where} {pattern!r} uses unknown placeholder(s) {bad}; "
                              f"valid: {', '.join('{' + p + '}' for p in PLACEHOLDERS)}")
    if not fields:
        raise EvaluationError(f"{where} {pattern!r} has no placeholder; it must name the command, "
                              f"e.g. 'Please {{verb}} {{colour}}'")
    return pattern


def load_patterns(path: str | Path | None) -> list[str]:
    """The default nine patterns, or the ones in a pattern file (validated line by line)."""
    if path is None:
        return list(DEFAULT_PATTERNS)
    p = Path(path)
    if not p.is_file():
        raise EvaluationError(f"--patterns file {str(p)!r} does not exist")
    patterns = []
    for number, line in enumerate(p.read_text().splitlines(), 1):
        text = line.strip()
        if text and not text.startswith("#"):
            patterns.append(check_pattern(text, f"{p}:{number}: pattern"))
    if not patterns:
        raise EvaluationError(f"--patterns file {str(p)!r} holds no pattern (one a line, '#' starts a comment)")
    return patterns


def render(pattern: str, verb: str, colour: str, replace_hyphens: bool = True) -> str:
    """``pattern`` for one sample; ``verb`` is CLANT's canonical spelling ("slide-to-left")."""
    shown = verb.replace("-", " ") if replace_hyphens else verb
    more = {}
    if {"alt", "Alt"} & set(_fields(pattern)):
        if verb not in ALTERNATIVE_PHRASES:
            raise EvaluationError(f"no alternative phrasing for verb {verb!r}; known verbs: "
                                  f"{', '.join(ALTERNATIVE_PHRASES)}")
        alt = ALTERNATIVE_PHRASES[verb].format(colour=colour)
        more = {"alt": alt, "Alt": capital(alt)}
    return fill(pattern, shown, colour, **more)


def evaluate_robustness(model, task, split: str, indices: list[int], patterns: list[str],
                        value_range: tuple[float, float], judge, batch_size: int,
                        progress: bool = True, execute_run=None) -> dict:
    """``{"baseline": metrics, "patterns": {pattern: metrics}}`` for the execute signal.

    Only trajectories are computed (``model.act``): no text is generated, as none is scored.
    ``execute_run``: the execute signal's run on the same samples; where its prompts are the
    baseline pattern's, its trajectories are reused instead of computing them again."""
    if "execute" not in task.signals:
        raise EvaluationError(f"--robustness needs a task with the 'execute' signal; task {task.name!r} has "
                              f"{', '.join(task.signals)}")

    replace = task.cfg.data.replace_hyphens
    template = SIGNAL_PROMPTS["execute"]
    samples = task.samples(split)

    def one(pattern: str) -> dict:
        def prompts(batch_samples, _original):
            return [template.format(description=render(pattern, s.verb, s.colour, replace)) for s in batch_samples]

        run = execute_run
        if (run is None or pattern != BASELINE_PATTERN or list(run.indices) != list(indices)
                or run.prompts != prompts([samples[i] for i in indices], None)):
            run = run_signal(model, task, "execute", split, indices, batch_size, language=False,
                             prompt_fn=prompts, progress=progress, desc=f"robustness/{split}")
        first = samples[indices[0]]
        result = {"example": render(pattern, first.verb, first.colour, replace), "n": len(indices),
                  **action_metrics(run.predicted, run.target, value_range)}
        if judge is not None:
            verdicts = judge_metrics(judge, run.predicted, [samples[i] for i in indices])
            result.update({k: verdicts[k] for k in ("action_ok", "successful", "perfect")})
        return result

    return {"baseline": one(BASELINE_PATTERN), "patterns": {p: one(p) for p in patterns}}
