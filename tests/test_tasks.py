"""Every PTAE signal's inputs and targets follow paper section 3.3, on real CLANT samples."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crossllm.action.io import Normalizers
from crossllm.configuration.config import load_config
from crossllm.errors import ConfigError
from crossllm.data import fit_normalizers, load_clant, make_synthetic
from crossllm.model.modeling import CrossModel
from crossllm.tasks import TASKS


@pytest.fixture(scope="module")
def setup(clant_path, tiny_dir):
    ds = load_clant(clant_path)
    norms = Normalizers.from_fitted(fit_normalizers(ds, "train"), "train")
    model = CrossModel.from_pretrained(str(tiny_dir("t5")), normalizers=norms)
    cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", "task.protocol=recorded"])  # PTAE's inputs
    return ds, model, TASKS.get("nico")(cfg, ds, model), norms


IDX = [0, 1, 5]  # three training samples with different lengths


def _norm(norms, s):
    return norms.joints.transform(s.joints), norms.vision.transform(s.vision)


def _check_rows(batch, expected, norms, samples):
    """expected(j, v) -> (encoder joints, encoder vision, decoder vision, first joints, target)."""
    for row, s in enumerate(samples):
        j, v = _norm(norms, s)
        T = len(j)
        assert int(batch.action.lengths[row]) == T
        enc_j, enc_v, dec_v, first, target = expected(j, v)
        feats = batch.action.features[row, :T].numpy()
        np.testing.assert_allclose(feats[:, 30:], enc_j, atol=1e-6)
        np.testing.assert_allclose(feats[:, :30], enc_v, atol=1e-6)
        np.testing.assert_allclose(batch.action.decoder_vision[row, :T].numpy(), dec_v, atol=1e-6)
        np.testing.assert_allclose(batch.action.first_joints[row].numpy(), first, atol=1e-6)
        np.testing.assert_allclose(batch.action_target[row, : T - 1].numpy(), target[1:], atol=1e-6)
        assert batch.action_mask[row].sum() == T - 1
        assert not batch.action.features[row, T:].any()  # padding is zero


def test_translate(setup):
    ds, model, task, norms = setup
    samples = [ds.train[i] for i in IDX]
    b = task.batch("translate", "train", IDX, torch.Generator().manual_seed(0))
    assert b.prompts == [f"translate English to German: {s.sentence}" for s in samples]
    assert b.targets is None and b.language_loss == "mse"  # mixed loss: h-vector for translate
    assert b.references == [s.translation for s in samples]
    rest = lambda j, v: (np.repeat(j[:1], len(j), 0), np.zeros_like(v), np.zeros_like(v), j[0],  # noqa: E731
                         np.repeat(j[:1], len(j), 0))
    _check_rows(b, rest, norms, samples)
    np.testing.assert_allclose(ds.train[0].joints[0], [0, -20, 0, -100, 0, 0, 20, 0, 100, 0])


def test_describe(setup):
    ds, model, task, norms = setup
    samples = [ds.train[i] for i in IDX]
    b = task.batch("describe", "train", IDX, torch.Generator().manual_seed(0))
    assert b.prompts == ["describe:"] * 3 and b.language_loss == "ce"
    for t, s in zip(b.targets, samples):
        assert t in [d.replace("-", " ") for d in s.descriptions]
    full = lambda j, v: (j, v, np.repeat(v[-1:], len(v), 0), j[-1], np.repeat(j[-1:], len(j), 0))  # noqa: E731
    _check_rows(b, full, norms, samples)


def test_describe_can_target_the_whole_trajectory(setup, tiny_dir):
    """task.describe_action=trajectory: the same language, the decoder as in repeat action."""
    ds, model, _, norms = setup
    cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", "task.describe_action=trajectory", "task.protocol=recorded"])
    b = TASKS.get("nico")(cfg, ds, model).batch("describe", "train", IDX, torch.Generator().manual_seed(0))
    assert b.prompts == ["describe:"] * 3 and b.language_loss == "ce"
    _check_rows(b, lambda j, v: (j, v, v, j[0], j), norms, [ds.train[i] for i in IDX])
    with pytest.raises(ConfigError, match="task.describe_action must be one of hold, trajectory"):
        load_config(None, [f"model.llm={tiny_dir('t5')}", "task.describe_action=repeat"])


def test_execute(setup):
    ds, model, task, norms = setup
    samples = [ds.train[i] for i in IDX]
    b = task.batch("execute", "train", IDX, None, variant=0)
    assert b.prompts == [f"execute: {s.descriptions[0].replace('-', ' ')}" for s in samples]
    assert b.targets == ["", "", ""]
    first = lambda j, v: (np.repeat(j[:1], len(j), 0), np.repeat(v[:1], len(v), 0), v, j[0], j)  # noqa: E731
    _check_rows(b, first, norms, samples)


def test_repeat_action_and_repeat_language(setup):
    ds, model, task, norms = setup
    samples = [ds.train[i] for i in IDX]
    b = task.batch("repeat_action", "train", IDX, None)
    assert b.prompts == ["repeat action:"] * 3 and b.targets == ["", "", ""]
    _check_rows(b, lambda j, v: (j, v, v, j[0], j), norms, samples)
    b = task.batch("repeat_language", "train", IDX, None, variant=2)
    descr = [s.descriptions[2].replace("-", " ") for s in samples]
    assert b.prompts == [f"repeat language: {d}" for d in descr] and b.targets == descr
    held = lambda j, v: (np.repeat(j[:1], len(j), 0), np.repeat(v[:1], len(v), 0), np.repeat(v[:1], len(v), 0),  # noqa: E731
                         j[0], np.repeat(j[:1], len(j), 0))
    _check_rows(b, held, norms, samples)


def test_descriptions_drawn_from_all_four_variants(setup):
    ds, model, task, norms = setup
    g = torch.Generator().manual_seed(0)
    seen = {task.batch("describe", "train", [0], g).targets[0] for _ in range(60)}
    assert seen == {d.replace("-", " ") for d in ds.train[0].descriptions}


def test_hyphens_kept_when_asked(tiny_dir):
    ds = make_synthetic(n_arrangements=4)
    model = CrossModel.from_pretrained(str(tiny_dir("t5")))
    cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", "data.replace_hyphens=false"])
    task = TASKS.get("nico")(cfg, ds, model)
    slide = next(i for i, s in enumerate(ds.train) if "-" in s.descriptions[0])
    assert task.batch("describe", "train", [slide], None, variant=0).targets == [ds.train[slide].descriptions[0]]


def test_decoder_only_labels_cover_only_the_target(tiny_dir):
    model = CrossModel.from_pretrained(str(tiny_dir("llama")))
    t = model.tokenize(["describe:", "repeat language: push red"], ["push red", "push red"])
    for row in range(2):
        n = int(t.attention_mask[row].sum())
        labelled = (t.labels[row] != -100).nonzero().flatten()
        prompt_len = int(t.prompt_mask[row].sum())
        assert labelled.min() == prompt_len and labelled.max() == n - 1  # target + EOS, nothing else
        assert t.input_ids[row, n - 1] == model.tokenizer.eos_token_id
    # the target continues the prompt's text with a space (" push red"), as the LLM would write it
    assert model.tokenizer.decode(t.input_ids[0][t.labels[0] != -100], skip_special_tokens=True) == " push red"
    spaced = model.tokenize(["describe: "], ["push red"])  # a prompt ending in a space gets none added
    assert model.tokenizer.decode(spaced.input_ids[0][spaced.labels[0] != -100],
                                  skip_special_tokens=True) == "push red"


def test_unknown_signal_and_task_are_clear_errors(setup):
    ds, model, task, norms = setup
    with pytest.raises(ValueError, match="unknown signal 'dance'.*describe"):
        task.batch("dance", "train", [0], None)
    with pytest.raises(KeyError, match="unknown task 'nope'; known: nico, translation"):
        TASKS.get("nope")
