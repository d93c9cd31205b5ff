"""Rephrased commands: patterns such as ``"Kindly {verb} {colour}"`` filled with a command's
words. Evaluation tests execute with rephrased commands (``crossllm/evaluation/robustness.py``);
training can rephrase a share of its execute prompts with patterns of its own
(``task.phrasing_share``), so the command's words are not always the prompt's last ones."""
from __future__ import annotations

import string
from pathlib import Path

BUILTIN = Path(__file__).with_name("phrasings.txt")
BUILTIN_PARAPHRASES = Path(__file__).with_name("paraphrases.yaml")
FIELDS = ("verb", "Verb", "colour", "Colour")


def capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def fill(pattern: str, verb: str, colour: str, **more: str) -> str:
    """``pattern`` with ``{verb} {colour}``, their capitalised ``{Verb} {Colour}`` and ``more``."""
    return pattern.format(verb=verb, Verb=capital(verb), colour=colour, Colour=capital(colour), **more)


def read_phrasings(path: str | Path | None = None) -> list[str]:
    """The patterns of a file (one a line, ``#`` comments), using only ``{verb} {colour}``
    and their capitalised forms; None: the built-in training phrasings."""
    p = Path(path) if path is not None else BUILTIN
    patterns = []
    for number, line in enumerate(p.read_text().splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = {f for _, f, _, _ in string.Formatter().parse(text) if f is not None}
        if not fields or fields - set(FIELDS):
            raise ValueError(f"{p}:{number}: phrasing {text!r} must use {{verb}} and {{colour}} "
                             f"(or {{Verb}}, {{Colour}}) and nothing else")
        patterns.append(text)
    if not patterns:
        raise ValueError(f"{p} holds no phrasing (one a line, '#' starts a comment)")
    return patterns


def rephrase(pattern: str, description: str) -> str:
    """A "<verb> <colour>" description in ``pattern`` (the verb may be several words)."""
    verb, _, colour = description.rpartition(" ")
    return fill(pattern, verb or colour, colour if verb else "")


def read_paraphrases(path: str | Path | None = None) -> dict[str, list[str]]:
    """``{verb: [phrase, ...]}`` of a paraphrase file (YAML, a ``verbs:`` mapping from the data
    set's canonical verbs to phrases); None: the built-in CLANT paraphrases."""
    import yaml

    p = Path(path) if path is not None else BUILTIN_PARAPHRASES
    data = yaml.safe_load(p.read_text())
    verbs = data.get("verbs") if isinstance(data, dict) else None
    if not isinstance(verbs, dict) or not verbs or not all(
            isinstance(v, list) and v and all(isinstance(x, str) and x.strip() for x in v) for v in verbs.values()):
        raise ValueError(f"{p} must hold 'verbs:', a mapping from each verb to a list of phrases "
                         f"(e.g. 'verbs: {{push: [thrust, propel]}}')")
    return {str(k): [x.strip() for x in v] for k, v in verbs.items()}
