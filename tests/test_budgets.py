"""A budget per row (crossllm/adapters/budgets.py): each row gets exactly what decoding it with
that budget alone gives, on every generation path, and the greedy loop stops paying for a row
once it has spent its budget."""
from __future__ import annotations

import pytest
import torch

from crossllm import CrossModel
from crossllm.adapters.budgets import cut_to_budgets, row_budgets
from crossllm.adapters.greedy import greedy_generate
from crossllm.evaluation.retention import unsplit_reference
from crossllm.methods.early_fusion.model import EarlyFusionModel

from test_drafted import MIXED, _rows
from test_greedy import DECODER_ONLY, _stopping_token

BUDGETS = [3, 12, 1, 7, 12, 5, 9, 2]  # one per MIXED prompt


def _per_budget(generate, budgets: list[int]) -> list[list[int]]:
    """Row r of ``generate(b)`` (one int budget for the whole batch) for b = its budget:
    the reference that knows nothing of per-row budgets."""
    runs = {b: generate(b) for b in set(budgets)}
    return [runs[b][r] for r, b in enumerate(budgets)]


def _tokens(ids: torch.Tensor, pad: int, eos: int) -> list[list[int]]:
    """Each row's new tokens up to and including its EOS, padding after it dropped."""
    return [_rows(row[None], eos)[0] if eos in row.tolist() else [t for t in row.tolist() if t != pad]
            for row in ids]


@pytest.mark.parametrize("family", DECODER_ONLY)
def test_greedy_loop_stops_each_row_at_its_own_budget(family, tiny_dir):
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    tb = m.tokenize(MIXED, left_pad=True)
    eos = _stopping_token(m, tb, max(BUDGETS))
    pad = m.tokenizer.pad_token_id
    args = (m.llm, tb.input_ids, tb.attention_mask, m.adapter.positions(tb.attention_mask))
    want = _per_budget(lambda b: _tokens(greedy_generate(*args, b, pad, [eos]), pad, eos), BUDGETS)
    assert any(len(w) == b and eos not in w for w, b in zip(want, BUDGETS)), want  # some rows end by budget
    assert any(w and w[-1] == eos for w in want), want  # and some by EOS
    right = _rows(greedy_generate(*args, max(BUDGETS), pad, [eos]), eos)  # drafts past some rows' budgets
    for slots in (None, 3):
        for drafts in (None, right):
            rows_per_pass: list[int] = []
            got = greedy_generate(*args, BUDGETS, pad, [eos], lambda rows, pos: rows_per_pass.append(len(rows)),
                                  slots, drafts=drafts)
            assert _tokens(got, pad, eos) == want, (family, slots, drafts is not None)
            assert got.shape[1] == max(len(w) for w in want)
    # the work: without slots or drafts, a row leaves the batch at its budget
    steps: list[int] = []
    greedy_generate(*args, BUDGETS, pad, [eos], lambda rows, pos: steps.append(len(rows)))
    full: list[int] = []
    greedy_generate(*args, max(BUDGETS), pad, [eos], lambda rows, pos: full.append(len(rows)))
    assert sum(steps) < sum(full), (steps, full)


@pytest.mark.parametrize("family", ["t5", "bart", "gpt2", "llama"])
def test_generate_text_per_row_budgets_equal_one_budget_per_call(family, tiny_dir):
    """The split model (a different action per row): greedy with slots (decoder-only), HF's
    loop (encoder-decoder), chunks of ``batch_size``, and beams with one budget for all."""
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        m.cmt.residual.weight.copy_(torch.randn(m.cmt.residual.weight.shape, generator=g) * 0.5)
    action = m.rest_action(len(MIXED))
    action.features.add_(torch.randn(action.features.shape, generator=g))
    kw = {"min_new_tokens": 1} if m.is_encoder_decoder else {}  # never an empty text by an immediate EOS
    for batch_size in (None, 3):
        want = _per_budget(lambda b: m.generate_text(MIXED, action, max_new_tokens=b, batch_size=batch_size, **kw),
                           BUDGETS)
        got = m.generate_text(MIXED, action, max_new_tokens=BUDGETS, batch_size=batch_size, **kw)
        assert got == want, (family, batch_size)
    assert m.generate_text(MIXED, action, max_new_tokens=[4] * len(MIXED), num_beams=2) == \
        m.generate_text(MIXED, action, max_new_tokens=4, num_beams=2)
    with pytest.raises(ValueError, match="3 token budgets for 8 prompts"):
        m.generate_text(MIXED, action, max_new_tokens=[4, 5, 6])


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_early_fusion_and_the_unsplit_reference_take_per_row_budgets(family, tiny_dir):
    ef = EarlyFusionModel.from_pretrained(str(tiny_dir(family)), split=2).eval()
    want = _per_budget(lambda b: ef.generate_text(MIXED, max_new_tokens=b), BUDGETS)
    assert ef.generate_text(MIXED, max_new_tokens=BUDGETS) == want
    m = CrossModel.from_pretrained(str(tiny_dir(family))).eval()
    texts, ids = unsplit_reference(m, MIXED, BUDGETS, batch_size=3, progress=False)
    assert texts == _per_budget(lambda b: unsplit_reference(m, MIXED, b, batch_size=3, progress=False)[0], BUDGETS)
    if not m.is_encoder_decoder:  # the drafts: each row's ids, at most its budget
        assert all(len(row) <= b for row, b in zip(ids, BUDGETS)) and any(len(row) == b for row, b in zip(ids, BUDGETS))


def test_budget_helpers():
    assert row_budgets(5, 3) == [5, 5, 5] and row_budgets(torch.tensor(2), 2) == [2, 2]
    assert row_budgets((1, 2), 2) == [1, 2]
    with pytest.raises(ValueError, match="1 token budgets for 2 prompts"):
        row_budgets([4], 2)
    ids = torch.tensor([[0, 5, 6, 7], [0, 8, 9, 1]])
    assert torch.equal(cut_to_budgets(ids, 9, pad_token_id=0), ids)  # one budget: HF's own cut
    assert cut_to_budgets(ids, [1, 2], pad_token_id=0, offset=1).tolist() == [[0, 5, 0], [0, 8, 9]]
