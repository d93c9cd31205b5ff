"""Training phrasings for execute: none is an evaluation pattern, they carry the command's
words, evaluation never sees them, and a bad file is named."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from crossllm import load_config
from crossllm.data import make_synthetic
from crossllm.errors import ConfigError
from crossllm.evaluation.robustness import DEFAULT_PATTERNS, load_patterns
from crossllm.tasks.phrasing import read_phrasings, rephrase
from crossllm.training.train import build

REPO = Path(__file__).resolve().parents[1]


def _norm(pattern: str) -> str:
    return re.sub(r"[^a-z{} ]", "", pattern.lower()).strip()


def test_no_training_phrasing_is_an_evaluation_pattern_or_names_a_cube():
    train = read_phrasings()
    evaluation = list(DEFAULT_PATTERNS) + load_patterns(REPO / "configs" / "patterns" / "extra.txt")
    assert len(train) >= 10
    assert not {_norm(p) for p in train} & {_norm(p) for p in evaluation}
    assert not [p for p in train if re.search(r"\b(cube|block)s?\b", p, re.I)]


def test_rephrase_fills_the_description_words():
    assert rephrase("Kindly {verb} {colour}", "slide to left red") == "Kindly slide to left red"
    assert rephrase("{Colour} object, {verb}", "move up scarlet") == "Scarlet object, move up"


def test_training_rephrases_execute_prompts_and_evaluation_never(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic",
                             "task.phrasing_share=1.0"])
    dataset, _, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    idx = list(range(16))
    train = task.batch("execute", "train", idx, torch.Generator().manual_seed(0))
    canonical = task.batch("execute", "train", idx, None, variant=0)
    patterns = read_phrasings()
    for prompt, sample in zip(train.prompts, [dataset.split("train")[i] for i in idx]):
        command = prompt.split("execute: ", 1)[1] if "execute: " in prompt else prompt
        assert any(command == rephrase(p, task.description(sample, None, v))
                   for p in patterns for v in range(len(sample.descriptions))), prompt
    assert len(set(train.prompts) - set(canonical.prompts)) == len(idx)
    assert canonical.prompts == task.batch("execute", "train", idx, None, variant=0).prompts
    assert all(p.endswith(task.description(s, None, 0)) for p, s in
               zip(canonical.prompts, [dataset.split("train")[i] for i in idx]))


def test_bad_phrasing_files_are_named(tmp_path):
    bad = tmp_path / "p.txt"
    bad.write_text("Move the {thing}\n")
    with pytest.raises(ValueError, match=r"p.txt:1: phrasing 'Move the \{thing\}' must use \{verb\}"):
        read_phrasings(bad)
    with pytest.raises(ConfigError, match="task.phrasings: no pattern file"):
        load_config(None, ["task.phrasings=/nope.txt"])
    with pytest.raises(ConfigError, match=r"task.phrasing_share must be in \[0, 1\]"):
        load_config(None, ["task.phrasing_share=2"])
