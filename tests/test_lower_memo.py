"""The lower stack's states kept for reuse within an evaluation (crossllm/model/lower_memo.py,
``CrossModel.lower_states_reused``): a sequence met before is not run again, and what comes
back is what running it would give."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crossllm import CrossModel
from crossllm.evaluation.retention import _cache_file as REAL_CACHE_FILE  # before conftest's fixture replaces it
from crossllm.model.lower_memo import LowerMemo, read_states, write_states

from test_drafted import _rows, translate_case
from test_greedy import PROMPTS, _stopping_token


def test_memo_keeps_states_and_their_named_prefixes():
    memo = LowerMemo()
    states = torch.arange(12.0).reshape(4, 3)
    memo.put([5, 6, 7, 8], states, prefixes=[2, 4, 0, 9])  # only 0 < k < 4 names a prefix
    assert torch.equal(memo.get([5, 6, 7, 8]), states)
    assert torch.equal(memo.get((5, 6)), states[:2])
    assert memo.get([5, 6, 7]) is None and memo.get([5]) is None
    assert (memo.hits, memo.misses) == (2, 2) and len(memo) == 2
    with pytest.raises(ValueError, match="3 states for 2 tokens"):
        memo.put([1, 2], states[:3])


def test_memo_drops_the_least_recently_used_with_its_prefixes():
    one = torch.zeros(4, 8)  # 128 bytes
    memo = LowerMemo(max_bytes=3 * one.numel() * one.element_size())
    for first in range(3):
        memo.put([first, 1, 2, 3], one + first, prefixes=[2])
    memo.get([0, 1, 2, 3])  # now the most recently used
    memo.put([9, 1, 2, 3], one + 9, prefixes=[2])
    assert memo.get([1, 1, 2, 3]) is None and memo.get([1, 1]) is None  # gone, and its prefix with it
    assert float(memo.get([0, 1])[0, 0]) == 0.0 and float(memo.get([9, 1, 2, 3])[0, 0]) == 9.0
    memo.put([0, 1], one[:2] + 5)  # a prefix given its own states replaces the view
    assert float(memo.get([0, 1])[0, 0]) == 5.0 and float(memo.get([0, 1, 2, 3])[0, 0]) == 0.0


@pytest.mark.parametrize("family", ["llama", "t5"])
def test_lower_of_distinct_reuses_what_it_ran_and_gives_the_same_states(family, tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    calls: list[int] = []
    lower = m.lower
    m.lower = lambda ids, mask: (calls.append(ids.shape[0]), lower(ids, mask))[1]
    prompts = [PROMPTS[i % 3] + " now" * (i % 2) for i in range(6)]  # 6 rows, 3 prompts twice
    tb = m.tokenize(prompts)
    plain = m.lower_of_distinct(tb.input_ids, tb.attention_mask)
    assert sum(calls) == len(set(prompts))  # each distinct row once, even without the memo
    with m.lower_states_reused():
        calls.clear()
        first = m.lower_of_distinct(tb.input_ids, tb.attention_mask)
        assert sum(calls) == len(set(prompts))
        calls.clear()
        again = m.lower_of_distinct(tb.input_ids[:4], tb.attention_mask[:4])
        assert calls == [] and m._lower_memo.hits >= 3  # all met before
    assert torch.equal(first, plain)  # computed here: the very same states
    assert torch.equal(again, plain[:4, :again.shape[1]])
    assert m._lower_memo is None  # nothing kept outside
    if not m.is_encoder_decoder:  # left-padded rows (a drafted check) find the right-padded ones
        left = m.tokenize(prompts, left_pad=True)
        with m.lower_states_reused():
            m.lower_of_distinct(tb.input_ids, tb.attention_mask)
            calls.clear()
            got = m.lower_of_distinct(left.input_ids, left.attention_mask, left_pad=True)
        assert calls == []
        valid = left.attention_mask.bool()
        assert torch.equal(got[valid], plain[tb.attention_mask.bool()])
        assert not got[~valid].any()


@pytest.mark.parametrize("family", ["llama", "gemma3_text"])
def test_trajectories_after_a_drafted_check_reuse_its_prompts(family, tiny_dir):
    """Evaluation's translate signal: the drafted check runs each prompt with its draft, and
    the trajectory pass then finds the prompts' states; texts and trajectories are those of a
    model without the memo (the states come from a batch of another shape: equal to rounding)."""
    m, g, prompts, eos, unsplit = translate_case(family, tiny_dir, seed=3)
    action = m.rest_action(len(prompts))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    want_text = m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos)
    want_traj = m.act(prompts, action)
    calls: list[int] = []
    lower = m.lower
    m.lower = lambda ids, mask: (calls.append(ids.shape[0]), lower(ids, mask))[1]
    with m.lower_states_reused():
        got_text = m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos,
                                   drafts=_rows(unsplit, eos), batch_size=3)
        assert calls  # the check ran the prompts with their drafts
        calls.clear()
        got_traj = m.act(prompts, action)
        assert calls == []  # every prompt found
    assert got_text == want_text
    for got, want in zip(got_traj, want_traj):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


SYSTEM = "system: you are a helpful robot. user: "  # a shared prefix the greedy loop runs once
TAILS = ["pull", "push red now", "the robot pushes the cube " * 3, "go", "slide the blue cube " * 2,
         "describe", "repeat language: pull", "left"]


@pytest.mark.parametrize("family", ["llama", "gpt2", "gemma3_text"])
@pytest.mark.parametrize("slots", [3, None])
def test_the_frozen_references_decoding_hands_its_lower_states_to_the_drafted_check(family, slots, tiny_dir,
                                                                                     monkeypatch):
    """Evaluation's first translate pass: the frozen LLM's greedy decoding keeps each row's
    states below the split (with slots: from the shared prefix, refilled slots, trimmed
    cache), so the split model's check of that output and its trajectories run no lower stack.
    The kept states equal running the lower stack on each sequence to rounding, and the
    texts and trajectories equal those of a model without the memo."""
    import crossllm.adapters.greedy as greedy
    from crossllm.evaluation.retention import _unsplit_with_ids

    monkeypatch.setattr(greedy, "TRIM_AT", 2)
    m, g = translate_case(family, tiny_dir, seed=5)[:2]
    prompts = [SYSTEM + t for t in TAILS]
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 10)
    budgets = [10, 4, 10, 7, 10, 10, 2, 10]
    monkeypatch.setattr("crossllm.evaluation.retention.stop_kwargs", lambda model: {"eos_token_id": eos})
    action = m.rest_action(len(prompts))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    texts, drafts = _unsplit_with_ids(m, prompts, budgets, slots, None)
    want_text = m.generate_text(prompts, action, max_new_tokens=budgets, eos_token_id=eos)
    want_traj = m.act(prompts, action)
    calls: list[int] = []
    lower = m.lower
    m.lower = lambda ids, mask: (calls.append(ids.shape[0]), lower(ids, mask))[1]
    with m.lower_states_reused():
        assert (texts, drafts) == _unsplit_with_ids(m, prompts, budgets, slots, None)  # recording changes nothing
        memo = m._lower_memo
        # each prompt with its tokens but the last, and the prompt alone (one key if it has one token)
        assert len(memo) == sum(1 + (len(d) > 1) for d in drafts) > len(prompts)
        width = tb.input_ids.shape[1]
        for r, n in enumerate(tb.attention_mask.sum(1).tolist()):
            seq = tb.input_ids[r, width - n:].tolist() + drafts[r][:-1]
            ids = torch.tensor([seq])
            np.testing.assert_allclose(memo.get(seq), lower(ids, torch.ones_like(ids))[0], rtol=1e-4, atol=1e-5)
        got_text = m.generate_text(prompts, action, max_new_tokens=budgets, eos_token_id=eos, drafts=drafts,
                                   batch_size=3)
        got_traj = m.act(prompts, action)
        assert calls == []  # neither the check nor the trajectories ran the lower stack
    assert got_text == want_text
    for got, want in zip(got_traj, want_traj):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_states_written_to_disk_come_back_and_damaged_files_give_none(tmp_path):
    rows = [([5, 6, 7], 2, torch.randn(3, 4)), ([9], 1, torch.randn(1, 4))]
    path = tmp_path / "s.safetensors"
    write_states(path, rows)
    back = read_states(path)
    assert [(t, k) for t, k, _ in back] == [((5, 6, 7), 2), ((9,), 1)]
    assert all(torch.equal(s, want) for (_, _, s), (_, _, want) in zip(back, rows))
    assert read_states(tmp_path / "missing.safetensors") == []
    path.write_bytes(b"not safetensors")
    assert read_states(path) == []
    from safetensors.torch import save_file
    save_file({"tokens": torch.tensor([1, 2]), "lengths": torch.tensor([3]), "prefixes": torch.tensor([1]),
               "states": torch.zeros(2, 4)}, str(path))  # lengths that do not add up to the tokens
    assert read_states(path) == []


def test_a_cached_reference_brings_back_the_lower_states_of_its_decoding(tiny_dir, tmp_path, monkeypatch):
    """Evaluation's frozen translations read from the disk cache come with the states at the
    split that their decoding computed: the check and the trajectories then run no lower stack,
    and give what they gave after the decoding itself, bit for bit. A states file that is damaged,
    or of other sequences or another dtype, is not used: the states are computed afresh before
    the check and written over it, and the results stay the same."""
    import crossllm.evaluation.retention as retention

    monkeypatch.setattr(retention, "_cache_file", REAL_CACHE_FILE)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path))
    m, g = translate_case("llama", tiny_dir, seed=7)[:2]
    prompts = [SYSTEM + t for t in TAILS]
    eos = _stopping_token(m, m.tokenize(prompts, left_pad=True), 10)
    monkeypatch.setattr(retention, "stop_kwargs", lambda model: {"eos_token_id": eos})
    budgets = [10, 4, 10, 7, 10, 10, 2, 10]
    action = m.rest_action(len(prompts))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    calls: list[int] = []
    lower = m.lower
    m.lower = lambda ids, mask: (calls.append(ids.shape[0]), lower(ids, mask))[1]

    def translate():
        """Texts, the split model's texts, trajectories, the memo, and the lower-stack rows run
        by the reference and by the check + trajectories."""
        calls.clear()
        with m.lower_states_reused():
            texts, drafts = retention.unsplit_reference(m, prompts, budgets, 3, progress=False)
            reference = sum(calls)
            out = m.generate_text(prompts, action, max_new_tokens=budgets, eos_token_id=eos, drafts=drafts,
                                  batch_size=3)
            return texts, out, m.act(prompts, action), dict(m._lower_memo._states), reference, sum(calls) - reference

    first = translate()
    [states_file] = (tmp_path / "unsplit").glob("*.safetensors")
    saved = read_states(states_file)
    assert len(saved) == len(prompts) and all(torch.equal(first[3][t], s) for t, _, s in saved)
    monkeypatch.setattr(retention, "_generate_unsplit_batched", lambda *a, **k: pytest.fail("decoded again"))
    cached = translate()
    assert cached[4:] == (0, 0)  # neither the reference, nor the check, nor the trajectories ran the lower stack
    assert cached[:2] == first[:2]
    assert all(np.array_equal(a, b) for a, b in zip(cached[2], first[2]))
    assert cached[3].keys() == first[3].keys() and all(torch.equal(cached[3][k], v) for k, v in first[3].items())

    for damaged in ("other sequences", "other dtype", "not safetensors"):
        if damaged == "other sequences":  # the outputs' sequences with a token more
            write_states(states_file, [(t + (t[-1],), k, torch.cat([s, s[-1:]])) for t, k, s in saved])
        elif damaged == "other dtype":
            write_states(states_file, [(t, k, s.double()) for t, k, s in saved])
        else:
            states_file.write_bytes(b"damaged")
        again = translate()
        assert again[4] > 0 and again[5] == 0, damaged  # computed before the check, which then found them
        assert again[:2] == first[:2]
        for a, b in zip(again[2], first[2]):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
        rewritten = read_states(states_file)
        assert [(t, k) for t, k, _ in rewritten] == [(t, k) for t, k, _ in saved]
        for (_, _, a), (_, _, b) in zip(rewritten, saved):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
        assert translate()[4:] == (0, 0)  # the next evaluation finds them
