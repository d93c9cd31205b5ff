"""Drafted greedy decoding (crossllm/adapters/drafted.py): whatever the guesses, every row gets
exactly its plain greedy tokens; right guesses replace the decoding steps by one pass."""
from __future__ import annotations

import pytest
import torch

from crossllm import CrossModel
from crossllm.adapters.drafted import clip
from crossllm.adapters.greedy import greedy_generate

from test_greedy import DECODER_ONLY, PROMPTS, _stopping_token

BUDGET = 12
MIXED = [PROMPTS[i % 4] + " now" * (i // 4) for i in (1, 2, 0, 5, 3, 6, 4, 7)]  # rows end by EOS and by budget


def _rows(ids: torch.Tensor, eos: int) -> list[list[int]]:
    """Each row's tokens up to its EOS (what a cached reference holds)."""
    return [clip(row.tolist(), ids.shape[1], {eos}) for row in ids]


def _setup(family, tiny_dir, prompts):
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, BUDGET)
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask), BUDGET,
            m.tokenizer.pad_token_id, [eos])
    return m, args, eos


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_right_drafts_give_the_greedy_tokens_without_decoding_steps(family, tiny_dir):
    m, args, eos = _setup(family, tiny_dir, MIXED)
    want = greedy_generate(*args)
    assert (want == eos).any(1).sum() >= 2 and not (want == eos).any(1).all(), want  # EOS and budget ends
    widths: list[int] = []
    got = greedy_generate(*args, on_rows=lambda rows, pos: widths.append(pos.shape[1]), drafts=_rows(want, eos))
    assert torch.equal(got, want), (family, got, want)
    assert widths and min(widths) > 1, widths  # verification passes only: no one-token decoding step


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_wrong_drafts_never_change_the_output(family, tiny_dir):
    """A draft wrong from its 4th token, one cut short, an empty one, one past the budget, one
    of another row, one all wrong: each row's tokens equal plain greedy decoding, with slots too."""
    m, args, eos = _setup(family, tiny_dir, MIXED)
    want = greedy_generate(*args)
    right = _rows(want, eos)
    vocab = m.llm.get_output_embeddings().weight.shape[0]
    other = lambda t: (t + 1) % vocab if (t + 1) % vocab != eos else (t + 2) % vocab  # noqa: E731
    drafts = [right[0][:3] + [other(right[0][3])] + right[0][4:] if len(right[0]) > 3 else [other(right[0][0])],
              right[1][:len(right[1]) // 2],
              [],
              right[3] + [5] * (2 * BUDGET),
              right[5],
              [other(t) for t in right[5]],
              right[6],
              right[7]]
    assert drafts[4] != right[4]
    for slots in (None, 3):
        decode_steps: list[int] = []
        got = greedy_generate(*args, drafts=drafts, slots=slots,
                              on_rows=lambda rows, pos: decode_steps.append(pos.shape[1] == 1))
        assert torch.equal(got, want), (family, slots, got, want)
        assert any(decode_steps)  # the wrong guesses did go on decoding


def test_drafts_must_match_the_prompts(tiny_dir):
    m, args, eos = _setup("llama", tiny_dir, PROMPTS)
    with pytest.raises(ValueError, match="3 drafts for 4 prompts"):
        greedy_generate(*args, drafts=[[1], [2], [3]])


def translate_case(family, tiny_dir, seed: int):
    """Evaluation's translate case on a tiny model: a null-baseline CMT with a random residual
    (at rest it is its frozen LLM, under an action it is not), 8 prompts, a stopping token that
    ends some rows early, and the frozen LLM's 10-token outputs. Returns the model, a generator
    for actions, the prompts, the token and the outputs."""
    m = CrossModel.from_pretrained(str(tiny_dir(family)), cmt={"null_baseline": True}).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape, generator=g) * 0.5)
    prompts = [PROMPTS[i % 4] + " now" * (i // 4) for i in range(8)]
    tb = m.tokenize(prompts, left_pad=True)
    eos = _stopping_token(m, tb, 10)
    unsplit = m.adapter.generate(tb.input_ids, tb.attention_mask, max_new_tokens=10,
                                 pad_token_id=m.tokenizer.pad_token_id, eos_token_id=eos)
    return m, g, prompts, eos, unsplit


@pytest.mark.parametrize("family", ["llama", "gemma3_text"])
def test_cmt_generation_with_the_frozen_llms_output_as_drafts(family, tiny_dir):
    """The evaluation's translate case: at rest a null-baseline CMT is its frozen LLM, so the
    unsplit output confirms every row in one pass; with a different action per row the same
    drafts are partly wrong, and the texts still equal plain decoding's, slots or not."""
    m, g, prompts, eos, unsplit = translate_case(family, tiny_dir, seed=1)
    drafts = _rows(unsplit, eos)
    steps, checks = [], []  # the LLM's decoding passes (tokens per row); the checks' passes
    forward, upper = m.llm.forward, m.adapter.upper_logits
    m.llm.forward = lambda *a, **k: (steps.append(k["input_ids"].shape[1]), forward(*a, **k))[1]
    m.adapter.upper_logits = lambda h, *a, **k: (checks.append(h.shape[1]), upper(h, *a, **k))[1]
    at_rest = m.generate_text(prompts, max_new_tokens=10, eos_token_id=eos, drafts=drafts, batch_size=3)
    assert checks and not steps, (checks, steps)  # confirmed in verification passes alone
    assert at_rest == [t.strip() for t in m.tokenizer.batch_decode(unsplit, skip_special_tokens=True)]
    action = m.rest_action(len(prompts))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    want = m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos)
    assert want != at_rest  # the drafts are wrong for some rows
    for slots in (None, 3):
        steps.clear(), checks.clear()
        assert m.generate_text(prompts, action, max_new_tokens=10, eos_token_id=eos, drafts=drafts,
                               batch_size=slots) == want
        assert checks and 1 in steps
