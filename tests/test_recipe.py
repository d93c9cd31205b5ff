"""The recipe's building blocks: labelled-row logits, the null-action baseline, the query
norm, per-group learning rates, chat-templated translate prompts and the action probe."""
from __future__ import annotations

import pytest
import torch

from crossllm import load_config
from crossllm.errors import ConfigError
from crossllm.model.modeling import CrossModel
from crossllm.tasks.base import language_ce
from crossllm.evaluation.retention import _cache_file as REAL_CACHE_FILE
from crossllm.training.train import Trainer, param_groups


def _model(tiny_dir, family="llama", **cmt):
    return CrossModel.from_pretrained(str(tiny_dir(family)), cmt={"residual_init": "random", **cmt}).eval()


def _real_action(model, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    act = model.rest_action(batch)
    act.features[:, :, :30] = torch.rand(act.features[:, :, :30].shape, generator=g) * 2 - 1
    return act


@pytest.mark.parametrize("family", ["llama", "mistral", "qwen2", "gpt2", "gemma2", "gemma3_text", "t5", "bart"])
def test_labelled_logits_give_the_full_path_loss_and_gradients(tiny_dir, family, monkeypatch):
    """Decoder-only, the labelled path also runs the upper stack packed (no padding; every
    family's mask, sliding windows of 4 tokens included): the full path is the padded one."""
    m = _model(tiny_dir, family)
    # the third row's labels start 2 tokens after a long row: within a 4-token window of it,
    # were attention to cross sequences
    text = m.tokenize(["describe:", "execute: push the red cube now", "a"], ["push the red cube", "", "push red"])
    act = _real_action(m, 3)
    packed = []
    if not m.is_encoder_decoder:
        plain = type(m.adapter)._packed_upper
        monkeypatch.setattr(type(m.adapter), "_packed_upper", lambda self, *a: packed.append(1) or plain(self, *a))
    full, rows = m(text, act, logits=True), m(text, act, logits="labelled")
    assert len(packed) == (0 if m.is_encoder_decoder else 1)
    enc_dec = m.is_encoder_decoder
    labelled = text.labels if enc_dec else text.labels[:, 1:]  # decoder-only: position t predicts t+1
    assert rows.logits.shape[0] == int((labelled != -100).sum()) < full.logits.shape[0] * full.logits.shape[1]
    a = language_ce(full.logits, text.labels, enc_dec)
    b = language_ce(rows.logits, text.labels, enc_dec, rows.logit_labels)
    assert torch.allclose(a, b, atol=1e-6)
    params = [m.cmt.residual.weight, m.cmt.lang_in.weight, m.action_encoder.lstm.weight_ih_l0]
    for ga, gb in zip(torch.autograd.grad(a, params), torch.autograd.grad(b, params)):
        assert torch.allclose(ga, gb, atol=1e-6) and ga.abs().sum() > 0


@pytest.mark.parametrize("family", ["llama", "t5", "gemma3_text"])
def test_null_baseline_leaves_the_llm_unchanged_at_rest_and_reads_a_real_action(tiny_dir, family):
    m = _model(tiny_dir, family, null_baseline=True)  # random W: without the baseline it would act
    text = m.tokenize(["translate English to German: The house is small.", "push red"])
    low = m.lower(text.input_ids, text.attention_mask)
    assert torch.equal(m(text, m.rest_action(2), logits=False, joints=False).hidden, low)
    moved = m(text, _real_action(m, 2), logits=False, joints=False).hidden
    assert (moved - low).abs().max() > 1e-3
    plain = _model(tiny_dir, family)
    assert (plain(text, plain.rest_action(2), logits=False, joints=False).hidden - low).abs().max() > 1e-3


def test_null_baseline_memory_is_each_lengths_rest_input_encoded_on_its_own(tiny_dir):
    """The baseline rows ride in the batch's encoder call; they equal encoding them alone."""
    m = _model(tiny_dir, null_baseline=True)
    act = _real_action(m, 4)
    act.lengths = torch.tensor([5, 3, 5, 4])
    act.features[1, 3:] = act.features[3, 4:] = 0  # padding past each length, as batches have it
    mem = m.action_memory(act)
    alone = m.cmt.memory(m.action_encoder(act.features, act.lengths), act.mask)
    lengths = torch.tensor([5, 3, 5, 4])
    rest = m.rest_action(4, steps=act.features.shape[1], lengths=lengths)
    null = m.cmt.memory(m.action_encoder(rest.features, rest.lengths), rest.mask)
    for got, want in ((mem, alone), (mem.baseline, null)):
        assert torch.equal(got.mask, want.mask)
        for a, b in zip(got.keys + got.values, want.keys + want.values):
            # the same rows in a batch of another size go through other GEMM blockings: a few
            # fp32 ulps apart (1.2e-6 seen on one CPU), where one wrong length moved them by 2.3 (checked by hand)
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(mem.keys[0], mem.baseline.keys[0])


def test_query_norm_reads_the_next_blocks_input_norm_and_keeps_zero_init_equality(tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir("llama"))).eval()
    block = m.adapter.blocks[m.adapter.split]
    h = torch.randn(2, 3, m.adapter.hidden_size) * 50
    assert torch.equal(m.adapter.query_norm(h), block.input_layernorm(h))
    text = m.tokenize(["describe:"], ["push red"])
    ref = m.llm(input_ids=text.input_ids, attention_mask=text.attention_mask).logits
    assert torch.allclose(m(text, _real_action(m, 1)).logits, ref, atol=1e-5)
    # the query changes with the norm: a different CMT output for the same input
    off = CrossModel.from_pretrained(str(tiny_dir("llama")), cmt={"query_norm": False}).eval()
    low = m.lower(text.input_ids, text.attention_mask)
    mem, mem_off = m.action_memory(_real_action(m, 1)), off.action_memory(_real_action(off, 1))
    pos = m.positions(text.attention_mask)
    assert not torch.allclose(m.cmt(low, pos, mem)[1], off.cmt(low, pos, mem_off)[1])


def test_lr_scale_groups_parameters_by_longest_prefix_and_rejects_unknown_prefixes(tiny_dir):
    m = _model(tiny_dir)
    groups = param_groups(m, {"cmt": 0.5, "cmt.residual": 2.0, "action_encoder": 3.0})
    by_scale = {g["scale"]: {id(p) for p in g["params"]} for g in groups}
    assert id(m.cmt.residual.weight) in by_scale[2.0] and id(m.cmt.lang_in.weight) in by_scale[0.5]
    assert id(m.action_encoder.lstm.weight_ih_l0) in by_scale[3.0]
    assert id(m.action_decoder.out.weight) in by_scale[1.0]
    assert sum(len(g["params"]) for g in groups) == sum(1 for p in m.parameters() if p.requires_grad)
    with pytest.raises(ConfigError, match="no trainable parameter starts with"):
        param_groups(m, {"cmt.nothing": 2.0})


def test_trainer_applies_lr_scale_to_each_group(tiny_dir, tmp_path):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "train.max_steps=1",
                             "train.lr=1e-3", "train.lr_scale={action_encoder: 4.0}", "train.probe_size=0",
                             f"out={tmp_path}"])
    t = Trainer(cfg, progress=False)
    t.train_step()
    lrs = sorted(g["lr"] for g in t.optimizer.param_groups)
    assert lrs == pytest.approx([1e-3, 4e-3])


def test_chat_template_wraps_translate_prompts_of_decoder_only_models(tiny_dir):
    from crossllm.tasks.signals import translate_prompt

    m = CrossModel.from_pretrained(str(tiny_dir("llama")))
    m.tokenizer.chat_template = "{% for m in messages %}<|user|>{{ m['content'] }}{% endfor %}<|assistant|>"
    cfg = load_config(None, []).task
    assert translate_prompt(m, cfg, "Hi.") == "<|user|>Translate English to German: Hi.<|assistant|>"
    cfg.chat_template = False
    assert translate_prompt(m, cfg, "Hi.") == "Translate English to German: Hi.\nGerman:"
    t5 = CrossModel.from_pretrained(str(tiny_dir("t5")))
    assert translate_prompt(t5, load_config(None, []).task, "Hi.") == "translate English to German: Hi."


def test_action_probe_sees_a_collapsed_and_a_reading_model(tiny_dir, tmp_path):
    from crossllm.evaluation.diagnostics import ActionProbe

    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "train.max_steps=1",
                             "model.cmt.residual_init=random", f"out={tmp_path}"])
    t = Trainer(cfg, progress=False)
    probe = ActionProbe(t.task, size=8)
    reading = probe(t.model, ["describe", "translate"])
    assert reading["sensitivity"]["describe"]["max_logit_change"] > 0
    assert reading["residual_ratio"]["translate"] > 0
    with torch.no_grad():  # a CMT whose values ignore the action: the pathway has collapsed
        for layer in t.model.cmt.layers:
            layer.v.weight.zero_()
            layer.k.weight.zero_()
    collapsed = probe(t.model, ["describe"])
    assert collapsed["sensitivity"]["describe"] == {"changed_share": 0.0, "max_logit_change": 0.0}


def test_unsplit_outputs_are_cached_by_llm_prompts_and_budget(tiny_dir, tmp_path, monkeypatch):
    from crossllm.evaluation import retention

    monkeypatch.setattr(retention, "_cache_file", REAL_CACHE_FILE)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path))
    m = CrossModel.from_pretrained(str(tiny_dir("llama")))
    prompts = ["translate: the house", "push red"]
    first = retention.unsplit_reference(m, prompts, 5, 8, progress=False)
    assert first[0] == retention.generate_unsplit(m, prompts, 5)
    decoded = [t.strip() for t in m.tokenizer.batch_decode(first[1], skip_special_tokens=True)]
    assert decoded == first[0] and all(first[1])  # the token ids came with the texts
    files = list((tmp_path / "unsplit").glob("*.json"))
    assert len(files) == 1
    calls = []
    fake = (["x", "y"], [[1], [2]])
    monkeypatch.setattr(retention, "_generate_unsplit_batched", lambda *a, **k: calls.append(a) or fake)
    assert retention.unsplit_reference(m, prompts, 5, 8, progress=False) == first and not calls
    assert retention.generate_unsplit_batched(m, prompts, 5, 8, progress=False) == first[0] and not calls
    assert retention.generate_unsplit_batched(m, prompts, 6, 8, progress=False) == ["x", "y"]  # other budget
    files[0].write_text("not json")  # damaged: generated again, not trusted
    assert retention.generate_unsplit_batched(m, prompts, 5, 8, progress=False) == ["x", "y"]
