"""The unseen-words set: none of its words is a training word, and its scores are the judge's
verdicts on the trajectories for the reworded commands."""
from __future__ import annotations

import re

import numpy as np
import pytest

from crossllm import load_config
from crossllm.data import load_dataset, make_synthetic
from crossllm.evaluation import unseen_words as uw
from crossllm.evaluation.common import EvaluationError
from crossllm.evaluation.signals_eval import SignalRun, make_judge, reference_trajectories
from crossllm.training.train import build


def _training_words(dataset) -> set[str]:
    words = set()
    for s in dataset.split("train"):
        for d in s.descriptions:
            words |= set(re.split(r"[\s-]+", d.lower()))
    return words


def _vocabulary_words(vocab) -> set[str]:
    out = set()
    for table in (vocab["colours"], vocab["verbs"]):
        for phrases in table.values():
            for p in phrases:
                out |= set(p.lower().split())
    return out


@pytest.mark.parametrize("source", ["synthetic", "clant"])
def test_no_unseen_word_is_a_training_word(source, request):
    if source == "clant":
        dataset = load_dataset(str(request.getfixturevalue("clant_path")))
    else:
        dataset = make_synthetic()
    vocab = uw.load_vocabulary()
    content = {w for w in _vocabulary_words(vocab) if w not in {"to", "the", "you", "left", "right", "forward", "back",
                                                                 "away", "toward"}}
    assert not content & _training_words(dataset), content & _training_words(dataset)
    assert set(vocab["colours"]) == {s.colour for s in dataset.split("train")}
    assert set(vocab["verbs"]) == {s.verb for s in dataset.split("train")}


def test_scores_are_the_judges_verdicts(tiny_dir, monkeypatch):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    judge = make_judge(dataset)[0]
    refs = reference_trajectories(dataset)
    test = dataset.split("test")
    vocab = {"colours": {"red": ["crimson"]}, "verbs": {"push": ["nudge forward"]},
             "control": {"colours": ["florp"], "verbs": []}}

    def fake_run(right: bool):
        def run(model_, task_, signal, split, indices, batch_size, **kw):
            prompts = kw["prompt_fn"]([test[i] for i in indices], None)
            r = SignalRun(signal, split, list(indices), prompts=prompts)
            wrong = {"PUSH-L": "PULL-R"}
            r.predicted = [refs[test[i].action] if right else refs[wrong.get(test[i].action, "PUSH-L")]
                           for i in indices]
            return r
        return run

    idx = list(range(len(test)))
    monkeypatch.setattr(uw, "run_signal", fake_run(True))
    good = uw.evaluate_unseen_words(model, task, "test", idx, vocab, judge, 8, progress=False)
    monkeypatch.setattr(uw, "run_signal", fake_run(False))
    bad = uw.evaluate_unseen_words(model, task, "test", idx, vocab, judge, 8, progress=False)
    crimson = next(r for r in good["words"] if r["word"] == "crimson")
    assert crimson["n"] == sum(s.colour == "red" for s in test) and "crimson" in crimson["example"]
    assert all(r["action_ok"] == 1.0 and r["successful"] == 1.0 for r in good["words"])
    assert good["summary"]["colour"]["not_understood"] == []
    assert np.mean([r["action_ok"] for r in bad["words"]]) < 0.2
    assert bad["summary"]["verb"]["not_understood"] == ["nudge forward"]
    with pytest.raises(EvaluationError, match="needs the action judge"):
        uw.evaluate_unseen_words(model, task, "test", idx, vocab, None, 8, progress=False)


def test_a_bad_vocabulary_file_is_named(tmp_path):
    f = tmp_path / "v.yaml"
    f.write_text("colours: [red]\nverbs: {push: [nudge]}\n")
    with pytest.raises(EvaluationError, match="'colours' must map each canonical colour to a list of words"):
        uw.load_vocabulary(f)
    with pytest.raises(EvaluationError, match="does not exist"):
        uw.load_vocabulary(tmp_path / "none.yaml")
