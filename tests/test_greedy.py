"""crossllm's greedy loop (rows leave the batch once they end) equals HF's generate."""
from __future__ import annotations

import warnings

import pytest
import torch

from crossllm import CrossModel
from crossllm.adapters.greedy import greedy_generate, plain_greedy

DECODER_ONLY = ("gpt2", "llama", "mistral", "qwen2", "gemma2", "gemma3_text")
PROMPTS = ["describe: push red", "translate English to German: the robot pushes the cube now",
           "execute: slide the blue cube to the left", "repeat language: pull"]


def _stopping_token(m: CrossModel, tb, steps: int) -> int:
    """A token that ends some rows early and others late: the one row 0 says at step 2
    (random tiny models rarely say their EOS, and then every row would run to the limit)."""
    ids = m.llm.generate(input_ids=tb.input_ids, attention_mask=tb.attention_mask, do_sample=False,
                         max_new_tokens=steps, pad_token_id=m.tokenizer.pad_token_id,
                         eos_token_id=len(m.tokenizer) + 7)[:, tb.input_ids.shape[1]:]
    return int(ids[0, 2])


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_greedy_loop_equals_hf_generate_and_drops_finished_rows(family, tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    tb = m.tokenize(PROMPTS, left_pad=True)
    eos = _stopping_token(m, tb, 12)
    kw = dict(max_new_tokens=12, pad_token_id=m.tokenizer.pad_token_id, eos_token_id=eos)
    assert plain_greedy(m.llm, kw)
    with torch.no_grad():
        want = m.llm.generate(input_ids=tb.input_ids, attention_mask=tb.attention_mask, do_sample=False,
                              **kw)[:, tb.input_ids.shape[1]:]
    sizes: list[int] = []
    with warnings.catch_warnings(record=True) as caught:  # pyproject ignores FutureWarning: look here
        warnings.simplefilter("always")
        got = greedy_generate(m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask),
                              12, kw["pad_token_id"], [eos], lambda rows, pos: sizes.append(len(rows)))
    assert not [w for w in caught if "deprecated" in str(w.message)], [str(w.message) for w in caught]
    assert torch.equal(got, want), (family, got, want)
    ended = (want == eos).any(1)
    assert ended[0] and not ended.all(), want  # the test means something: rows end at different steps
    assert sizes[0] == len(PROMPTS) and sizes[-1] < len(PROMPTS)  # the batch shrank
    assert sizes == sorted(sizes, reverse=True)


@pytest.mark.parametrize("family,null_baseline", [("gpt2", False), ("llama", True), ("gemma3_text", False)])
def test_cmt_generation_follows_the_shrinking_batch(family, null_baseline, tiny_dir):
    """A trained-like CMT (each row its own action) gives the same text through crossllm's
    loop as through HF's, where the batch never shrinks (any extra argument goes to HF)."""
    m = CrossModel.from_pretrained(str(tiny_dir(family)), cmt={"null_baseline": null_baseline}).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape, generator=g) * 0.5)
    action = m.rest_action(len(PROMPTS))
    action.features.add_(torch.randn(action.features.shape, generator=g))  # a different action per row
    tb = m.tokenize(PROMPTS, left_pad=True)
    eos = _stopping_token(m, tb, 10)
    ours = m.generate_text(PROMPTS, action, max_new_tokens=10, eos_token_id=eos)
    hf = m.generate_text(PROMPTS, action, max_new_tokens=10, eos_token_id=eos, use_cache=True)
    assert ours == hf
    assert len(set(ours)) > 1, ours
    rest = m.generate_text(PROMPTS, max_new_tokens=10, eos_token_id=eos)
    assert rest != ours  # the action does reach the LLM


def test_logits_processors_in_the_generation_config_go_to_hf(tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir("llama")))
    kw = dict(max_new_tokens=4, pad_token_id=0)
    assert plain_greedy(m.llm, kw)
    assert not plain_greedy(m.llm, {**kw, "num_beams": 2})
    assert not plain_greedy(m.llm, {**kw, "min_new_tokens": 2})
    m.llm.generation_config.repetition_penalty = 1.3
    assert not plain_greedy(m.llm, kw)


def test_preallocated_cache_layer_equals_hf_dynamic_layer_when_it_grows_and_drops_rows():
    """The buffer hands out exactly the keys/values HF's concatenating layer would, also past
    its capacity (it grows) and after rows leave the batch."""
    from transformers import LlamaConfig
    from transformers.cache_utils import DynamicLayer

    from crossllm.adapters.greedy import preallocated_cache

    cfg = LlamaConfig(num_hidden_layers=2, hidden_size=16, num_attention_heads=2, intermediate_size=32,
                      vocab_size=50)
    cache = preallocated_cache(cfg, capacity=3)
    assert [type(layer).__name__ for layer in cache.layers] == ["_PreallocatedLayer"] * 2
    layer, plain = cache.layers[0], DynamicLayer()
    g, batch = torch.Generator().manual_seed(0), 4
    for step, n in enumerate([2, 1, 1, 3]):  # 2 + 1 fit, then the buffer must grow twice
        k, v = torch.randn(batch, 2, n, 8, generator=g), torch.randn(batch, 2, n, 8, generator=g)
        got, want = layer.update(k, v), plain.update(k, v)
        assert all(torch.equal(a, b) for a, b in zip(got, want)), step
        assert layer.get_seq_length() == plain.get_seq_length()
        if step == 1:
            rows = torch.tensor([0, 2, 3])
            layer.batch_select_indices(rows)
            plain.batch_select_indices(rows)
            batch = len(rows)
    assert layer.capacity >= 7 and layer.get_seq_length() == 7
    assert torch.equal(layer.keys, plain.keys) and torch.equal(layer.values, plain.values)


@pytest.mark.parametrize("family", ["llama", "gemma3_text"])
def test_the_unsplit_reference_is_hf_generate_of_the_frozen_llm(family, tiny_dir):
    """Retention's reference goes through crossllm's loop: it must equal HF's ``generate`` of
    the bare LLM, with the CMT bypassed even where it would change the text."""
    from crossllm.evaluation.retention import generate_unsplit

    m = CrossModel.from_pretrained(str(tiny_dir(family)), cmt={"null_baseline": False}).eval()
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape,
                                                generator=torch.Generator().manual_seed(0)) * 0.5)
    tb = m.tokenize(PROMPTS, left_pad=True)
    m.llm.generation_config.eos_token_id = _stopping_token(m, tb, 10)  # rows end at different steps
    with torch.no_grad():
        ids = m.llm.generate(input_ids=tb.input_ids, attention_mask=tb.attention_mask, do_sample=False,
                             max_new_tokens=10, pad_token_id=m.tokenizer.pad_token_id)[:, tb.input_ids.shape[1]:]
    want = [s.strip() for s in m.tokenizer.batch_decode(ids, skip_special_tokens=True)]
    assert len({len(r) for r in want}) > 1, want
    assert generate_unsplit(m, PROMPTS, 10) == want
    assert m.generate_text(PROMPTS, max_new_tokens=10) != want  # the CMT would have changed it


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_slots_refill_freed_rows_and_give_every_row_its_own_output(family, tiny_dir):
    """Continuous batching: with fewer slots than prompts, a row that ends hands its slot
    (and its rows of the KV cache) to the next prompt, and each prompt still gets exactly
    the tokens it gets in one full batch, sliding-window families included (HF's own sliding
    layers in the full batch, full buffers and the window mask with slots)."""
    from crossllm.adapters.greedy import preallocated_cache, refillable

    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    prompts = [PROMPTS[i % 4] + " now" * (i // 4) for i in (1, 2, 0, 5, 3, 6, 4, 7)]  # mixed lengths
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 12)
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask), 12,
            m.tokenizer.pad_token_id, [eos])
    want = greedy_generate(*args)
    passes: list[list[int]] = []
    ended: list[int] = []
    got = greedy_generate(*args, on_rows=lambda rows, pos: passes.append(rows.tolist()), slots=3,
                          on_finish=ended.append)
    assert torch.equal(got, want), (family, got, want)
    assert (want == eos).any(1).sum() >= 2, want  # rows end early, so slots do free up
    assert max(len(p) for p in passes) <= 3 and sum(ended) == len(prompts)
    assert refillable(preallocated_cache(m.llm.config, 1, sliding_in_full=True))  # sliding windows too
    mixed = [p for p in passes if len(set(p)) > 1 and max(p) - min(p) >= 3]
    assert mixed, passes  # a pass held a late prompt beside an early one: a slot was refilled


def test_slot_refill_moves_the_cache_both_ways_and_keeps_every_output(tiny_dir, monkeypatch):
    """Unsorted prompts: a long prompt arrives when the cache is shorter than it (room is made
    in front), and leading padding no live row reads is dropped (here after 2 positions)."""
    import crossllm.adapters.greedy as greedy

    moves: list[int] = []
    layer_class = greedy._preallocated_layer_class()[1]
    shift = layer_class.shift
    monkeypatch.setattr(layer_class, "shift", lambda self, k: (moves.append(k), shift(self, k))[1])
    monkeypatch.setattr(greedy, "TRIM_AT", 2)
    m = CrossModel.from_pretrained(str(tiny_dir("llama"))).eval()
    prompts = ["pull", "push red", "the robot pushes the cube now " * 3, "describe", "slide the blue cube " * 4,
               "go", "repeat language: pull", "left"]
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 16)
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask), 16,
            m.tokenizer.pad_token_id, [eos])
    want = greedy_generate(*args)
    got = greedy_generate(*args, slots=2)
    assert torch.equal(got, want), (got, want)
    assert any(k < 0 for k in moves) and any(k > 0 for k in moves), moves


@pytest.mark.parametrize("family", ["llama", "gemma3_text"])
def test_cmt_generation_with_slots_keeps_each_rows_action(family, tiny_dir):
    """A refilled slot takes its new prompt's action memory: with 2 slots over 8 prompts (each
    its own action) every text equals that of one full batch, and the chunks' texts differ."""
    m = CrossModel.from_pretrained(str(tiny_dir(family)), cmt={"null_baseline": True}).eval()
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape, generator=g) * 0.5)
    prompts = [PROMPTS[i % 4] + " now" * (i // 4) for i in range(8)]
    action = m.rest_action(len(prompts))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 10)
    done: list[int] = []
    full = m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos)
    slotted = m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos, batch_size=2,
                              on_finish=done.append)
    assert slotted == full and sum(done) == len(prompts)
    assert len(set(full)) > 2, full
    swapped = m.generate_text(prompts, action.take([1, 0, 3, 2, 5, 4, 7, 6]), max_new_tokens=10,
                              eos_token_id=eos, batch_size=2)
    assert swapped != full  # the action still reaches each row


def test_slots_on_a_cache_that_cannot_take_new_rows_run_in_groups(tiny_dir, monkeypatch):
    """A cache layer kind greedy.py cannot refill (say, linear attention): the prompts run in
    consecutive groups of ``slots``, each row still with its own full-batch tokens."""
    import crossllm.adapters.greedy as greedy

    m = CrossModel.from_pretrained(str(tiny_dir("llama"))).eval()
    prompts = [PROMPTS[i % 4] + " now" * (i // 4) for i in range(7)]
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 12)
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask), 12,
            m.tokenizer.pad_token_id, [eos])
    want = greedy_generate(*args)
    monkeypatch.setattr(greedy, "refillable", lambda cache: False)
    passes: list[list[int]] = []
    got = greedy_generate(*args, on_rows=lambda rows, pos: passes.append(rows.tolist()), slots=3)
    assert torch.equal(got, want), (got, want)
    assert all(max(p) // 3 == min(p) // 3 for p in passes) and {max(p) // 3 for p in passes} == {0, 1, 2}, passes


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_a_prefix_every_prompt_shares_is_run_once_with_the_same_outputs(family, tiny_dir, monkeypatch):
    """A chat template's system message starts every prompt: with slots, the plain LLM runs it
    once and each prefill starts from its keys/values (rows of every padding, a long prompt
    arriving late, leading padding trimmed), and every row gets the tokens of one full batch."""
    import crossllm.adapters.greedy as greedy

    monkeypatch.setattr(greedy, "TRIM_AT", 2)
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    system = "system: you are a helpful robot. user: "
    tails = ["pull", "push red now", "the robot pushes the cube " * 3, "go", "slide the blue cube " * 2,
             "describe", "repeat language: pull", "left"]
    tb = m.tokenize([system + t for t in tails], left_pad=True)
    eos = _stopping_token(m, tb, 12)
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask), 12,
            m.tokenizer.pad_token_id, [eos])
    want = greedy_generate(*args)  # one full batch: no queue, so no sharing (HF's own layers)
    seen: list[int] = []
    forward = m.llm.forward
    monkeypatch.setattr(m.llm, "forward", lambda *a, **k: (seen.append(k["input_ids"].numel()), forward(*a, **k))[1])
    got = greedy_generate(*args, slots=3)
    shared = sum(seen)
    assert torch.equal(got, want), (family, got, want)
    prefix = len(m.tokenizer(system, add_special_tokens=False)["input_ids"])
    assert prefix >= greedy.SHARED_PREFIX_MIN
    seen.clear()
    monkeypatch.setattr(greedy, "SHARED_PREFIX_MIN", 10 ** 6)
    assert torch.equal(greedy_generate(*args, slots=3), want)
    assert sum(seen) - shared >= (len(tails) - 1) * (prefix - 2), (sum(seen), shared, prefix)  # run once, not 8 times


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_a_prefill_from_the_shared_prefix_gives_the_logits_of_the_whole_prompt(family, tiny_dir):
    """The keys/values a prefill starts from sit where the whole prompt's would, in rows with
    and without padding: the next-token logits equal those of running every token."""
    import crossllm.adapters.greedy as greedy

    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    prompts = ["system: you are a helpful robot. user: " + t for t in ("go", "push the red cube now", "pull it")]
    tb = m.tokenize(prompts, left_pad=True)
    pos = m.adapter.positions(tb.attention_mask)
    dec = greedy._SlotDecoder(m.llm, tb.input_ids, tb.attention_mask, pos, [4] * 3, m.tokenizer.pad_token_id,
                              [0], None, None)
    dec.share_prefix()
    assert dec.prefix is not None
    width = tb.input_ids.shape[1]
    cache = greedy.preallocated_cache(m.llm.config, width, sliding_in_full=True)
    done = dec.start_from_prefix(cache, tb.attention_mask)
    assert greedy.SHARED_PREFIX_MIN <= done < int(tb.attention_mask.sum(1).min())
    with torch.no_grad():
        got = m.llm(input_ids=tb.input_ids[:, done:], attention_mask=tb.attention_mask, position_ids=pos[:, done:],
                    cache=cache, use_cache=True).logits
        want = m.llm(input_ids=tb.input_ids, attention_mask=tb.attention_mask, position_ids=pos).logits[:, done:]
    real = tb.attention_mask[:, done:].bool()
    torch.testing.assert_close(got[real], want[real], atol=1e-5, rtol=1e-4)
