"""Doing less work changes no result: the lower-stack cache, duplicate and padding skipping
in the action encoder and the CMT, the written-out decoder cell, a bf16 frozen LLM."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from crossllm import CrossModel
from crossllm.action.lstm import ActionDecoder, ActionEncoder, _length_groups
from crossllm.training.cache import LowerCache
from crossllm.model.cmt import CrossmodalTransformer
from crossllm.configuration.config import load_config
from crossllm.testing import build_tiny_llm
from crossllm.training.train import Trainer, train

PROMPTS = ["describe:", "translate English to German: the robot pushes the cube", "execute: push red"]


def _cfg(model_dir, out, *extra):
    return load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", "train.max_steps=6",
                              "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                              "model.action.hidden=32", "model.cmt.ff=64", "model.cmt.residual_init=random",
                              *extra])


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_training_with_and_without_cache_is_identical(family, tiny_dir, tmp_path):
    runs = {}
    for cached in (True, False):
        cfg = _cfg(tiny_dir(family), tmp_path / str(cached), f"train.cache_lower={str(cached).lower()}")
        runs[cached] = train(cfg, progress=False)
    on, off = runs[True], runs[False]
    assert [r["signal"] for r in on.history] == [r["signal"] for r in off.history]
    assert {r["signal"] for r in on.history} >= {"translate"}  # the h-vector path is exercised
    for a, b in zip(on.history, off.history):
        for k in ("loss", "language", "action"):
            assert a[k] == pytest.approx(b[k], abs=1e-6, rel=0), (a["step"], k)
    ma, mb = CrossModel.from_pretrained(str(on.final_checkpoint)), CrossModel.from_pretrained(str(off.final_checkpoint))
    kw = dict(max_new_tokens=6, min_new_tokens=3)
    assert ma.generate_text(PROMPTS, **kw) == mb.generate_text(PROMPTS, **kw)


def test_cached_states_equal_the_lower_stack_and_need_right_padding(tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir("t5"))).eval()
    cache = LowerCache(m)
    text = m.tokenize(PROMPTS)
    got = cache(text)
    want = m.lower(text.input_ids, text.attention_mask)
    valid = text.attention_mask.bool()
    torch.testing.assert_close(got[valid], want[valid], atol=1e-6, rtol=0)
    assert not got[~valid].any()  # padding is zeros
    assert (cache.misses, cache.hits) == (3, 0)
    again = cache(m.tokenize(PROMPTS[::-1]))  # other order, other padding width: all hits
    assert (cache.misses, cache.hits) == (3, 3) and torch.equal(again[0, : got.shape[1]][valid[2]], got[2][valid[2]])
    llama = CrossModel.from_pretrained(str(tiny_dir("llama")))
    with pytest.raises(ValueError, match="right-padded"):
        LowerCache(llama)(llama.tokenize(PROMPTS, left_pad=True))


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_lower_in_length_chunks_equals_the_padded_batch(family, tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    text = m.tokenize(PROMPTS + ["describe: push the red cube to the left, slowly", "repeat action:"])
    want = m.lower(text.input_ids, text.attention_mask)
    valid = text.attention_mask.bool()
    for budget in (1, 8, 10_000):  # one row per chunk, a few rows, the whole batch
        got = m.lower_by_length(text.input_ids, text.attention_mask, max_tokens=budget)
        torch.testing.assert_close(got[valid], want[valid], atol=1e-5, rtol=1e-5)
        assert not got[~valid].any()


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_lower_of_distinct_rows_runs_each_prompt_once(family, tiny_dir, monkeypatch):
    """act()'s lower stack: repeated prompts (describe's is every sample's) run once, and
    every row still gets its own states."""
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    prompts = ["describe:", PROMPTS[1], "describe:", PROMPTS[1], "repeat action:", "describe:"]
    text = m.tokenize(prompts)
    want = m.lower(text.input_ids, text.attention_mask)
    rows = []
    real = m.lower
    monkeypatch.setattr(m, "lower", lambda ids, mask: rows.append(len(ids)) or real(ids, mask))
    got = m.lower_of_distinct(text.input_ids, text.attention_mask)
    valid = text.attention_mask.bool()
    torch.testing.assert_close(got[valid], want[valid], atol=1e-5, rtol=1e-5)
    assert sum(rows) == 3, rows
    with torch.no_grad():  # a new policy head holds the first pose whatever it reads
        m.action_decoder.out.weight.normal_(0.0, 0.05)
    traj = m.act(prompts)
    assert all(np.allclose(traj[0], traj[i]) for i in (2, 5)) and not np.allclose(traj[0], traj[1])


def test_a_warm_cache_never_runs_the_frozen_stack(tiny_dir, tmp_path, monkeypatch):
    trainer = Trainer(_cfg(tiny_dir("t5"), tmp_path, "task.signals={translate: 1.0}"), progress=False)
    calls = []
    real = trainer.model.adapter.lower
    monkeypatch.setattr(trainer.model.adapter, "lower", lambda *a: calls.append(1) or real(*a))
    batch = trainer.task.batch("translate", "train", list(range(8)), None)
    trainer.task.loss(batch, trainer.cache)  # cold: the batch's sentences run once, together
    assert len(calls) == 1
    trainer.task.loss(batch, trainer.cache)[0].backward()  # warm: the h-vector target is the cached state
    assert len(calls) == 1


def test_disk_cache_is_reused_and_invalidated(tmp_path):
    model_dir = build_tiny_llm("t5", tmp_path / "m")
    m = CrossModel.from_pretrained(str(model_dir))
    first = LowerCache(m, tmp_path / "c")
    first(m.tokenize(PROMPTS))
    first.save()
    again = LowerCache(m, tmp_path / "c")
    assert again.path == first.path and len(again.entries) == 3
    again(m.tokenize(PROMPTS))
    assert again.misses == 0
    others = [CrossModel.from_pretrained(str(model_dir), split=2),
              CrossModel.from_pretrained(str(model_dir), dtype="bfloat16"),
              CrossModel.from_pretrained(str(build_tiny_llm("t5", tmp_path / "m", seed=1)))]  # same path
    for other in others:
        c = LowerCache(other, tmp_path / "c")
        assert c.path != first.path and not c.entries


def _packed_reference(enc: ActionEncoder, x, lengths):
    out, _ = enc.lstm(pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False))
    return pad_packed_sequence(out, batch_first=True, total_length=x.shape[1])[0]


def test_action_encoder_equals_packed_lstm_with_duplicates_and_mixed_lengths():
    torch.manual_seed(0)
    enc = ActionEncoder(6, 8, 2)
    lengths = torch.tensor([3, 17, 40, 17, 2, 40, 25] * 6)
    x = torch.randn(42, 40, 6) * (torch.arange(40)[None, :, None] < lengths[:, None, None])
    x[3], x[5] = x[1], x[2]  # duplicate rows are encoded once
    assert len(_length_groups(lengths.tolist())) >= 2  # several length groups are exercised
    grads = []
    for f in (lambda: _packed_reference(enc, x, lengths), lambda: enc(x, lengths)):
        enc.zero_grad()
        y = f()
        (y * torch.linspace(-1, 1, y.numel()).view_as(y)).sum().backward()
        grads.append((y.detach(), [p.grad.clone() for p in enc.parameters()]))
    torch.testing.assert_close(grads[1][0], grads[0][0], atol=1e-6, rtol=0)
    for a, b in zip(grads[0][1], grads[1][1]):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-5)
    xg = x.clone().requires_grad_(True)  # inputs that want gradients get their own
    enc(xg, lengths).sum().backward()
    ref = x.clone().requires_grad_(True)
    _packed_reference(enc, ref, lengths).sum().backward()
    torch.testing.assert_close(xg.grad, ref.grad, atol=1e-6, rtol=0)


def test_action_decoder_equals_one_step_lstm_calls():
    torch.manual_seed(0)
    dec = ActionDecoder(12, 5, 3, 8, 2)
    ctx, first, vision = torch.randn(4, 12, requires_grad=True), torch.randn(4, 3).tanh(), torch.randn(4, 9, 5)

    def reference():
        state = dec.init_state(ctx).view(4, 2, 2, 8).permute(2, 1, 0, 3)
        h, c, joints, out = state[0].contiguous(), state[1].contiguous(), first, []
        for t in range(8):
            y, (h, c) = dec.lstm(torch.cat([vision[:, t], joints], -1).unsqueeze(1), (h, c))
            joints = torch.tanh(dec.out(y[:, 0]))
            out.append(joints)
        return torch.stack(out, 1)

    results = []
    for f in (reference, lambda: dec(ctx, first, vision, 8)):
        dec.zero_grad()
        ctx.grad = None
        y = f()
        y.square().sum().backward()
        results.append((y.detach(), ctx.grad.clone(), [p.grad.clone() for p in dec.parameters()]))
    torch.testing.assert_close(results[1][0], results[0][0], atol=1e-6, rtol=0)
    torch.testing.assert_close(results[1][1], results[0][1], atol=1e-6, rtol=0)
    for a, b in zip(results[0][2], results[1][2]):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-5)


def test_cmt_skips_padding_without_changing_valid_positions():
    torch.manual_seed(0)
    cmt = CrossmodalTransformer(16, 12, 16, layers=2, heads=4, ff=32, dropout=0.0, residual_init="random").eval()
    hidden, positions = torch.randn(3, 5, 16), torch.arange(5).expand(3, 5)
    lang = torch.arange(5)[None] < torch.tensor([5, 2, 4])[:, None]
    act = torch.arange(7)[None] < torch.tensor([7, 3, 5])[:, None]
    memory = cmt.memory(torch.randn(3, 7, 12), act)
    full, h_full = cmt(hidden, positions, memory)
    out, h = cmt(hidden, positions, memory, lang)
    torch.testing.assert_close(out[lang], full[lang], atol=1e-6, rtol=0)
    torch.testing.assert_close(h[lang], h_full[lang], atol=1e-6, rtol=0)
    assert torch.equal(out[~lang], hidden[~lang]) and not h[~lang].any()
    assert not torch.allclose(out[lang], hidden[lang])  # the CMT does change the valid positions


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_bf16_llm_trains_with_an_fp32_cmt(family, tiny_dir, tmp_path):
    cfg = _cfg(tiny_dir(family), tmp_path, "model.dtype=bfloat16", "train.max_steps=3")
    trainer = Trainer(cfg, progress=False)
    m = trainer.model
    assert next(m.llm.parameters()).dtype == torch.bfloat16
    assert all(p.dtype == torch.float32 for p in m.cmt.parameters())
    for signal in ("translate", "describe"):
        batch = trainer.task.batch(signal, "train", list(range(8)), None)
        loss, parts = trainer.task.loss(batch, trainer.cache)
        m.zero_grad()
        loss.backward()
        assert torch.isfinite(loss) and m.cmt.lang_in.weight.grad.abs().sum() > 0, signal
    assert len(m.generate_text(PROMPTS, max_new_tokens=4)) == 3


def test_generation_stops_when_every_sequence_has_ended(tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir("t5"))).eval()
    steps = []
    handle = m.llm.decoder.register_forward_hook(lambda *a: steps.append(1))
    try:
        m.generate_text(PROMPTS, max_new_tokens=12, min_new_tokens=12)
        assert len(steps) == 12
        steps.clear()
        # every token ends a sequence: all have ended after the first step, and the loop stops
        m.generate_text(PROMPTS, max_new_tokens=12, eos_token_id=list(range(m.llm.config.vocab_size)))
        assert len(steps) == 1
    finally:
        handle.remove()


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_bf16_autocast_trains_every_signal_like_fp32(family, tiny_dir, tmp_path):
    """train.mixed_precision=bf16 (accelerate's autocast): every signal's step runs, the trained
    weights and their gradients stay fp32, and the loss is the fp32 loss to bf16 precision."""
    losses = {}
    for mp in ("no", "bf16"):
        torch.manual_seed(0)
        trainer = Trainer(_cfg(tiny_dir(family), tmp_path / mp, f"train.mixed_precision={mp}",
                               "model.cmt.dropout=0.0"), progress=False)
        m = trainer.model
        for signal in trainer.signals:
            batch = trainer.task.batch(signal, "train", list(range(8)), None)
            loss, _ = trainer.task.loss(batch, trainer.cache, trainer.forward)
            losses[mp, signal] = loss.item()
            m.zero_grad()
            trainer.accelerator.backward(loss)
            grads = [p.grad for p in m.parameters() if p.requires_grad and p.grad is not None]
            assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads), signal
        trainer.train_step()
        assert all(p.dtype == torch.float32 for p in m.parameters() if p.requires_grad)
    for signal in trainer.signals:
        assert losses["bf16", signal] == pytest.approx(losses["no", signal], rel=0.05), signal


def test_encoder_lstm_under_cpu_autocast_without_avx512_runs_fp32(monkeypatch):
    """Where oneDNN has no bf16 LSTM kernel (no AVX-512), CPU autocast runs the encoder's
    fused LSTM in fp32: the encoding is the fp32 one, and gradients reach the weights."""
    import crossllm.action.lstm as action

    monkeypatch.setattr(action, "_CPU_LOW_PRECISION_LSTM", False)
    torch.manual_seed(0)
    enc = ActionEncoder(6, 8, 2)
    x, lengths = torch.randn(3, 5, 6), torch.tensor([5, 3, 4])
    ref = enc(x, lengths)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = enc(x, lengths)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=0)
    out.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in enc.parameters())
