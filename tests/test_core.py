"""Core contract: a fresh CrossModel is the unsplit LLM, for every family and split."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crossllm import ADAPTERS, ConfigError, CrossModel, ModelLoadError
from crossllm.testing import TINY_FAMILIES

PROMPTS = ["describe: push red", "translate English to German: the robot pushes the cube now"]


def _splits(family: str) -> list[int]:
    # tiny models have 4 blocks: enc-dec 1..4 (4 = boundary), decoder-only 1..3; Gemma 6 blocks
    # (sliding and full attention on both sides of splits 2..4; the prompts are longer than the window)
    if family in ("gemma2", "gemma3_text"):
        return [1, 2, 3, 4, 5]
    return [1, 2, 4] if family in ("t5", "mt5", "bart", "mbart") else [1, 2, 3]


def test_every_registered_model_type_has_a_tiny_model():
    assert set(ADAPTERS.names()) == set(TINY_FAMILIES)


@pytest.mark.parametrize("family", TINY_FAMILIES)
def test_fresh_model_reproduces_unsplit_logits_and_generation(family, tiny_dir):
    for split in _splits(family):
        m = CrossModel.from_pretrained(str(tiny_dir(family)), split=split).eval()
        assert m.adapter.split == split
        targets = ["push red", "der Roboter"]
        text = m.tokenize(PROMPTS, targets)
        out = m(text, m.rest_action(2))
        with torch.no_grad():
            if m.is_encoder_decoder:
                ref = m.llm(input_ids=text.input_ids, attention_mask=text.attention_mask, labels=text.labels).logits
                valid = text.labels != -100
            else:
                ref = m.llm(input_ids=text.input_ids, attention_mask=text.attention_mask).logits
                valid = text.attention_mask.bool()
        torch.testing.assert_close(out.logits[valid], ref[valid], atol=1e-5, rtol=0)

        for kw in GENERATION:  # greedy and beam search, each non-empty (else equality says little)
            kw = {**kw, "suppress_tokens": _silent_tokens(m)}
            want = _unsplit_generate(m, PROMPTS, **kw)
            assert all(want), (family, split, kw, want)
            assert m.generate_text(PROMPTS, **kw) == want, (family, split, kw)


# min_new_tokens: random tiny models like to emit EOS at once, and two empty outputs are equal
GENERATION = [dict(max_new_tokens=6, min_new_tokens=3), dict(max_new_tokens=6, min_new_tokens=3, num_beams=3)]


def _silent_tokens(m: CrossModel) -> list[int]:
    """Special tokens other than EOS (pad, unk, bos): they decode to nothing, and random tiny
    T5s like to generate pad, so that min_new_tokens alone still gives empty strings."""
    return sorted(set(m.tokenizer.all_special_ids) - {m.tokenizer.eos_token_id})


def _unsplit_generate(m: CrossModel, prompts: list[str], **kw) -> list[str]:
    """The frozen LLM's own ``generate`` on the tokens ``generate_text`` feeds it."""
    tb = m.tokenize(prompts, left_pad=not m.is_encoder_decoder)
    with torch.no_grad():
        ids = m.llm.generate(input_ids=tb.input_ids, attention_mask=tb.attention_mask, do_sample=False,
                             pad_token_id=m.tokenizer.pad_token_id, **kw)
    if not m.is_encoder_decoder:
        ids = ids[:, tb.input_ids.shape[1]:]
    return [s.strip() for s in m.tokenizer.batch_decode(ids, skip_special_tokens=True)]


def _trained_like(m: CrossModel, seed: int = 0) -> CrossModel:
    """Give the zero-initialised residual random weights, so the CMT actually changes the LLM."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape, generator=g) * 0.5)
    return m.eval()


@pytest.mark.parametrize("family", ["t5", "bart", "gpt2", "llama"])
def test_cached_equals_uncached_and_batched_equals_single(family, tiny_dir):
    m = _trained_like(CrossModel.from_pretrained(str(tiny_dir(family))))
    assert (m.cmt.residual.weight != 0).any()
    fresh = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    kw = dict(max_new_tokens=8, min_new_tokens=4, suppress_tokens=_silent_tokens(m))  # see GENERATION
    batched = m.generate_text(PROMPTS, **kw)
    assert all(batched), batched
    text = m.tokenize(PROMPTS, ["push red", "der Roboter"])  # the CMT does change the LLM
    assert not torch.allclose(m(text, m.rest_action(2)).logits, fresh(text, fresh.rest_action(2)).logits)
    assert m.generate_text(PROMPTS, use_cache=False, **kw) == batched
    assert [m.generate_text([p], **kw)[0] for p in PROMPTS] == batched
    beams = m.generate_text(PROMPTS, num_beams=3, **kw)
    assert [m.generate_text([p], num_beams=3, **kw)[0] for p in PROMPTS] == beams


@pytest.mark.parametrize("family", ["gpt2", "llama", "qwen2"])
def test_decoder_only_cmt_keeps_causality(family, tiny_dir):
    m = _trained_like(CrossModel.from_pretrained(str(tiny_dir(family))))
    a = m.tokenize(["describe: push the red cube"])
    b_ids = a.input_ids.clone()
    b_ids[0, -1] = (b_ids[0, -1] + 7) % len(m.tokenizer)
    b = type(a)(b_ids, a.attention_mask, a.prompt_mask)
    act = m.rest_action(1)
    la, lb = m(a, act).logits, m(b, act).logits
    torch.testing.assert_close(la[:, :-1], lb[:, :-1], atol=0, rtol=0)
    assert not torch.equal(la[:, -1], lb[:, -1])


def test_save_load_round_trip_is_bit_exact(tiny_dir, tmp_path):
    m = _trained_like(CrossModel.from_pretrained(str(tiny_dir("t5")), split=2, cmt={"width": 64}))
    with torch.no_grad():
        for p in m.action_decoder.parameters():
            p.add_(0.01)
    out = m.save_pretrained(tmp_path / "ckpt")
    files = sorted(p.name for p in out.iterdir())
    assert files == ["README.md", "crossllm_config.json", "manifest.json", "model.safetensors"]
    # only the trainable weights: far smaller than the LLM
    assert (out / "model.safetensors").stat().st_size < 4 * sum(p.numel() for p in m.parameters() if p.requires_grad) + 64_000
    r = CrossModel.from_pretrained(str(out))
    assert r.config.split == 2 and r.cmt.width == 64
    sa, sb = m.trainable_state_dict(), r.trainable_state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    assert r.generate_text(PROMPTS, max_new_tokens=6) == m.generate_text(PROMPTS, max_new_tokens=6)
    act = [(np.tile(np.asarray(m.config.action.rest_pose), (5, 1)), np.zeros((5, 30)))]
    np.testing.assert_array_equal(r.act(["execute: push red"], act)[0], m.act(["execute: push red"], act)[0])


def test_only_inserted_parts_train(tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir("llama")))
    assert not any(p.requires_grad for p in m.llm.parameters())
    rep = m.parameter_report()
    assert rep["llm"]["trainable"] == 0 and rep["llm"]["frozen"] > 0
    assert rep["total"]["trainable"] == sum(rep[k]["trainable"] for k in ("cmt", "action_encoder", "action_decoder"))
    assert m.cmt.width == m.adapter.hidden_size == 32


def test_parameter_counts_at_paper_settings():
    """t5-small width 512: the paper reports 2,629,120 CMT and 3,021,322 action parameters.

    Ours: the CMT has one more LayerNorm (each modality its own: +1,024) and the action
    decoder's initial-state projection (+525,312) is counted with the action model; the
    residual W (262,656) is counted with the CMT. See docs/architecture.md."""
    from crossllm.action.lstm import ActionDecoder, ActionEncoder
    from crossllm.model.cmt import CrossmodalTransformer

    cmt = CrossmodalTransformer(512, 512, 512, layers=1, heads=4, ff=1024)
    n = lambda mod: sum(p.numel() for p in mod.parameters())  # noqa: E731
    assert n(cmt) - n(cmt.residual) - n(cmt.action_norm) == 2_629_120
    enc, dec = ActionEncoder(40, 256, 2), ActionDecoder(512, 30, 10, 256, 2)
    assert n(enc) + n(dec) - n(dec.init_state) == 3_021_322


def test_bad_split_and_unknown_family_errors(tiny_dir, tmp_path):
    with pytest.raises(ConfigError, match=r"valid: 1\.\.3"):
        CrossModel.from_pretrained(str(tiny_dir("llama")), split=4)
    with pytest.raises(ConfigError, match=r"valid: 1\.\.4 \(default 4\)"):
        CrossModel.from_pretrained(str(tiny_dir("t5")), split=5)
    with pytest.raises(ConfigError, match=r"split must be >= 1"):
        CrossModel.from_pretrained(str(tiny_dir("t5")), split=0)
    import transformers as tf

    cfg = tf.BertConfig(vocab_size=64, hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                        intermediate_size=16, is_decoder=True)
    tf.BertLMHeadModel(cfg).save_pretrained(tmp_path / "bert")
    from crossllm.testing import build_tokenizer

    build_tokenizer(False).save_pretrained(tmp_path / "bert")
    with pytest.raises(ConfigError, match=r"unsupported architecture 'bert'.*llama.*register_adapter"):
        CrossModel.from_pretrained(str(tmp_path / "bert"))


def test_missing_model_fails_fast_and_clearly(tmp_path, monkeypatch):
    """An uncached hub id fails at once: offline, without touching the network; otherwise
    after one short probe of the hub (transformers alone would retry for ~45 s)."""
    with pytest.raises(ModelLoadError, match="does not exist"):
        CrossModel.from_pretrained(str(tmp_path / "nope"))
    probes = []

    def unreachable(address, timeout=None, *args, **kwargs):
        probes.append((address, timeout))
        raise OSError("network is unreachable")

    monkeypatch.setattr("crossllm.model.loading.socket.create_connection", unreachable)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(ModelLoadError, match="local model directory"):
        CrossModel.from_pretrained("some-org/not-a-cached-model")
    assert probes == []
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    with pytest.raises(ModelLoadError, match="local model directory"):
        CrossModel.from_pretrained("some-org/not-a-cached-model")
    assert len(probes) == 1 and 0 < probes[0][1] <= 3.0, probes
