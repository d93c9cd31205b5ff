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


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


def test_training_paraphrases_share_no_word_with_what_evaluation_holds_out():
    import yaml

    from crossllm.evaluation.robustness import ALTERNATIVE_PHRASES
    from crossllm.tasks.phrasing import read_paraphrases
    unseen = yaml.safe_load((REPO / "crossllm" / "evaluation" / "unseen_words.yaml").read_text())
    held_out = _words(yaml.safe_dump(unseen)) | {w for p in ALTERNATIVE_PHRASES.values() for w in _words(p)}
    held_out |= {w for p in list(DEFAULT_PATTERNS) + load_patterns(REPO / "configs" / "patterns" / "extra.txt")
                 for w in _words(p)}
    clant = {"push", "pull", "slide", "to", "left", "right", "move", "up", "down", "sideways", "colour", "verb", "alt"}
    paraphrases = read_paraphrases()
    assert set(paraphrases) == {"push", "pull", "slide-to-left", "slide-to-right"}
    used = {w for phrases in paraphrases.values() for p in phrases for w in _words(p)}
    assert not used & (held_out - clant), sorted(used & (held_out - clant))


def test_training_paraphrases_the_verb_of_execute_only(tiny_dir):
    from crossllm.tasks.phrasing import read_paraphrases
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "task.paraphrase_share=1.0"])
    dataset, _, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    idx = list(range(16))
    lexicon = read_paraphrases()
    train = task.batch("execute", "train", idx, torch.Generator().manual_seed(0))
    for prompt, sample in zip(train.prompts, [dataset.split("train")[i] for i in idx]):
        command = prompt.split("execute: ", 1)[1] if "execute: " in prompt else prompt
        verb, _, colour = command.rpartition(" ")
        assert verb in lexicon[sample.verb] and colour in {task.description(sample, None, v).rpartition(" ")[2]
                                                            for v in range(len(sample.descriptions))}, prompt
    tidx = list(range(len(dataset.split("test"))))
    assert task.batch("execute", "test", tidx, None).prompts == task.batch("execute", "test", tidx, None, variant=0).prompts
    describe = task.batch("describe", "train", idx, torch.Generator().manual_seed(0))
    assert not any(p for p in describe.targets if p.rpartition(" ")[0] in lexicon["push"] + lexicon["pull"])


def test_bad_paraphrase_files_are_named(tmp_path):
    from crossllm.tasks.phrasing import read_paraphrases
    bad = tmp_path / "p.yaml"
    bad.write_text("push: [thrust]\n")
    with pytest.raises(ValueError, match="p.yaml must hold 'verbs:'"):
        read_paraphrases(bad)
    with pytest.raises(ConfigError, match="task.paraphrases: no YAML file"):
        load_config(None, ["task.paraphrases=/nope.yaml"])
    with pytest.raises(ConfigError, match=r"task.paraphrase_share must be in \[0, 1\]"):
        load_config(None, ["task.paraphrase_share=-1"])
