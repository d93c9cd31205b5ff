"""Rephrased commands: patterns such as ``"Kindly {verb} {colour}"`` filled with a command's
words. Evaluation tests execute with rephrased commands (``crossllm/evaluation/robustness.py``);
training can rephrase a share of its execute prompts with patterns of its own
(``task.phrasing_share``), so the command's words are not always the prompt's last ones."""
from __future__ import annotations

import string
from pathlib import Path

BUILTIN = Path(__file__).with_name("phrasings.txt")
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
