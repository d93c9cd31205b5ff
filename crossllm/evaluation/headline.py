"""The headline figures of one ``crossllm eval`` metrics.json: the rows that docs/results.md,
the README and ``benchmarks/seed_table.py`` show. One list, so a figure has one definition."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


def get(m: Any, *path: str, default=None):
    for p in path:
        if not isinstance(m, dict) or p not in m:
            return default
        m = m[p]
    return m


def _unseen(m: dict, kind: str, key: str) -> float:
    """The sample-weighted share over the unseen words of ``kind`` (the made-up controls left out)."""
    words = [w for w in get(m, "unseen_words", "test", "words") if w["kind"] == kind and not w.get("control")]
    return 100 * sum(w[key] * w["n"] for w in words) / sum(w["n"] for w in words)


def _control(m: dict, kind: str) -> float:
    words = [w for w in get(m, "unseen_words", "test", "words") if w["kind"] == kind and w.get("control")]
    return 100 * sum(w["action_ok"] * w["n"] for w in words) / sum(w["n"] for w in words)


def _patterns(m: dict) -> dict:
    return get(m, "robustness", "test", "patterns")


def _canonical_verb_patterns(m: dict) -> list[float]:
    return [100 * p["successful"] for k, p in _patterns(m).items() if "{Alt}" not in k]


def pct(signal: str, *path: str) -> Callable[[dict], float]:
    """A share in the test split's metrics of ``signal``, as a percentage."""
    return lambda m: 100 * get(m, signal, "test", *path)


def raw(signal: str, *path: str) -> Callable[[dict], float]:
    return lambda m: get(m, signal, "test", *path)


@dataclass(frozen=True)
class Row:
    key: str  # a short name that render blocks select rows by
    label: str
    value: Callable[[dict], float]
    digits: int = 1


ROWS = [
    Row("describe", "describe, any variant (%)",
        pct("describe", "language", "sentence_accuracy_any_variant")),
    Row("describe_canonical", "describe, the canonical sentence (%)",
        pct("describe", "language", "sentence_accuracy")),
    Row("describe_sensitivity", "describe action sensitivity (%)",
        pct("describe", "sensitivity", "action_sensitivity")),
    Row("translate_identical", "translate identical to the frozen LLM's own output (%)",
        pct("translate_retention", "crossmodel_vs_unsplit", "exact_match")),
    Row("execute_action", "execute: the commanded cube's action (%)", pct("execute", "judge", "action_ok")),
    Row("execute_successful", "execute successful (%)", pct("execute", "judge", "successful")),
    Row("execute_perfect", "execute perfect (%)", pct("execute", "judge", "perfect")),
    Row("command_following", "execute command following, another cube of the scene (%)",
        pct("execute", "sensitivity", "command_following")),
    Row("execute_nrmse", "execute NRMSE (%)", raw("execute", "action", "nrmse"), 2),
    Row("repeat_action", "repeat action successful (%)", pct("repeat_action", "judge", "successful")),
    Row("repeat_action_nrmse", "repeat action NRMSE (%)", raw("repeat_action", "action", "nrmse"), 2),
    Row("repeat_language", "repeat language, exact (%)",
        pct("repeat_language", "language", "sentence_accuracy")),
    Row("phrasings_mean", "the 9 phrasings: successful, mean (%)",
        lambda m: float(np.mean([100 * p["successful"] for p in _patterns(m).values()]))),
    Row("phrasings_loss", "the 9 phrasings: worst loss of success against the canonical command (points)",
        lambda m: max(100 * (get(m, "robustness", "test", "baseline", "successful") - p["successful"])
                      for p in _patterns(m).values())),
    Row("phrasings_canonical_worst", "the 8 phrasings of the canonical verbs: worst successful (%)",
        lambda m: min(_canonical_verb_patterns(m))),
    Row("alt_action", "the alternative verbs, `{Alt}`: action right (%)",
        lambda m: 100 * next(p["action_ok"] for k, p in _patterns(m).items() if "{Alt}" in k)),
    Row("alt_successful", "the alternative verbs, `{Alt}`: successful (%)",
        lambda m: 100 * next(p["successful"] for k, p in _patterns(m).items() if "{Alt}" in k)),
    Row("unseen_verbs", "unseen verbs: action right (%)", lambda m: _unseen(m, "verb", "action_ok")),
    Row("unseen_verbs_successful", "unseen verbs: successful (%)", lambda m: _unseen(m, "verb", "successful")),
    Row("unseen_colours", "unseen colours: action right (%)", lambda m: _unseen(m, "colour", "action_ok")),
    Row("unseen_colours_successful", "unseen colours: successful (%)",
        lambda m: _unseen(m, "colour", "successful")),
    Row("made_up_words", "made-up words (control): action right, verb / colour (%)",
        lambda m: f"{_control(m, 'verb'):.1f} / {_control(m, 'colour'):.1f}"),
]
ROW_KEYS = {r.key: r for r in ROWS}


def value(row: Row, metrics: dict) -> float | str | None:
    """The row's value for one metrics.json, None where that evaluation did not measure it."""
    try:
        return row.value(metrics)
    except (TypeError, KeyError, AttributeError, StopIteration, ValueError, ZeroDivisionError):
        return None


def cell(row: Row, v: float | str | None) -> str:
    if v is None:
        return "–"
    return v if isinstance(v, str) else f"{v:.{row.digits}f}"
