"""Text metrics and NRMSE on hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crossllm.evaluation.metrics import (
    bleu2,
    empty_share,
    exact_match,
    normalize_text,
    nrmse,
    nrmse_padded_variant,
)


def test_normalize_text_collapses_whitespace() -> None:
    assert normalize_text("  push \t red\n") == "push red"
    assert normalize_text("   ") == ""
    with pytest.raises(ValueError, match="expected a string"):
        normalize_text(None)  # type: ignore[arg-type]


def test_exact_match_after_normalisation() -> None:
    assert exact_match(["push red", " pull  blue "], ["push red", "pull red"]) == 0.5
    assert exact_match(["pull  blue"], ["pull blue"]) == 1.0
    with pytest.raises(ValueError, match="differ in length"):
        exact_match(["a"], ["a", "b"])
    with pytest.raises(ValueError, match="empty"):
        exact_match([], [])


def test_empty_share() -> None:
    assert empty_share(["", " ", "push red", "pull red"]) == 0.5
    with pytest.raises(ValueError):
        empty_share([])


def test_bleu2_hand_computed_single_pair() -> None:
    # hyp "push the red cube" vs ref "push the blue cube":
    # unigram precision 3/4 (push, the, cube), bigram precision 1/3 ("push the"),
    # equal lengths -> BP = 1; BLEU-2 = sqrt(3/4 * 1/3) = sqrt(1/4) = 0.5 -> 50.0.
    scores = bleu2(["push the red cube"], ["push the blue cube"])
    assert scores["corpus"] == pytest.approx(50.0)
    assert scores["sentence_mean"] == pytest.approx(50.0)


def test_bleu2_exp_smoothing_and_brevity_penalty() -> None:
    # hyp "push red" vs ref "push the red cube": unigrams 2/2; bigram "push red" 0/1 matches,
    # 'exp' smoothing turns that precision into 1 / (2 * 1) = 1/2; BP = exp(1 - 4/2) = e^-1.
    # BLEU-2 = e^-1 * sqrt(1 * 1/2) = 0.26013 -> 26.013.
    expected = 100 * math.exp(-1) * math.sqrt(0.5)
    scores = bleu2(["push red"], ["push the red cube"])
    assert scores["sentence_mean"] == pytest.approx(expected, abs=1e-3)
    assert scores["corpus"] == pytest.approx(expected, abs=1e-3)


def test_bleu2_corpus_differs_from_sentence_mean() -> None:
    preds = ["push the red cube", "pull red"]
    refs = ["push the blue cube", "pull red"]
    # corpus: unigrams (3+2)/(4+2), bigrams (1+1)/(3+1), BP = 1 -> sqrt(5/6 * 1/2) = 0.6455.
    # sentence mean: (50 + 100) / 2 = 75.
    scores = bleu2(preds, refs)
    assert scores["corpus"] == pytest.approx(100 * math.sqrt(5 / 12), abs=1e-3)
    assert scores["sentence_mean"] == pytest.approx(75.0)


def test_bleu2_empty_strings() -> None:
    assert bleu2([""], ["push red"])["sentence_mean"] == 0.0
    assert bleu2([" "], [""])["sentence_mean"] == 100.0
    mixed = bleu2(["", "push red"], ["pull blue", "push red"])
    assert mixed["sentence_mean"] == pytest.approx(50.0)
    assert 0.0 <= mixed["corpus"] <= 100.0


def test_nrmse_constant_offset() -> None:
    target = np.linspace(-100, 100, 50)[:, None].repeat(3, axis=1)  # range 200 deg
    assert nrmse(target + 2.0, target) == pytest.approx(1.0)
    # value_range as a span or a (min, max) pair overrides the target's own range.
    assert nrmse(target + 2.0, target, value_range=100.0) == pytest.approx(2.0)
    assert nrmse(target + 2.0, target, value_range=(-50.0, 50.0)) == pytest.approx(2.0)


def _padded_batch() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two sequences (10 and 5 valid steps) zero-padded to 10, prediction off by 2 deg."""
    target = np.zeros((2, 10, 4))
    target[0] = np.linspace(-100, 100, 10)[:, None]
    target[1, :5] = np.linspace(-100, 100, 5)[:, None]
    mask = np.zeros((2, 10), dtype=bool)
    mask[0], mask[1, :5] = True, True
    pred = target + 2.0
    pred[1, 5:] = 55.0  # garbage after the end must not matter
    return pred, target, mask


def test_nrmse_ignores_padding() -> None:
    pred, target, mask = _padded_batch()
    assert nrmse(pred, target, mask) == pytest.approx(1.0)


def test_padded_variant_is_lower_with_padding() -> None:
    pred, target, mask = _padded_batch()
    # 15 of 20 steps are valid: padded RMSE = 2 * sqrt(15/20) -> 0.866 % of 200 deg.
    padded = nrmse_padded_variant(pred, target, mask)
    assert padded == pytest.approx(100 * 2 * math.sqrt(15 / 20) / 200)
    assert padded < nrmse(pred, target, mask)
    # Without padding both definitions agree.
    assert nrmse_padded_variant(pred[:1], target[:1]) == pytest.approx(nrmse(pred[:1], target[:1]))


def test_nrmse_rejects_bad_inputs() -> None:
    pred, target, mask = _padded_batch()
    with pytest.raises(ValueError, match="shapes differ"):
        nrmse(pred[:, :5], target)
    with pytest.raises(ValueError, match="mask must have shape"):
        nrmse(pred, target, mask[:, :5])
    with pytest.raises(ValueError, match="boolean"):
        nrmse(pred, target, mask.astype(int))
    with pytest.raises(ValueError, match="no valid step"):
        nrmse(pred, target, np.zeros_like(mask))
    with pytest.raises(ValueError, match="positive"):
        nrmse(np.ones((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError, match=r"\(T, J\) or \(B, T, J\)"):
        nrmse(np.ones(3), np.ones(3))


def _two_samples() -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Sample A: 5 steps, error 1 deg at steps 1..4; sample B: 2 steps, error 4 deg at step 1.
    Both are 50 deg off at step 0 (the given start frame, never predicted). 2 joints; the
    targets span only -10..10 deg, the data set -100..100."""
    rng = np.random.default_rng(0)
    target = [rng.uniform(-10, 10, (5, 2)), rng.uniform(-10, 10, (2, 2))]
    pred = [target[0] + 1.0, target[1] + 4.0]
    for p in pred:
        p[0] += 49.0  # 50 deg off at step 0
    return pred, target


def test_nrmse_pools_all_valid_values_of_the_split() -> None:
    """docs/evaluation.md: one RMSE over all valid values (steps 1..T-1 of every sample, all
    joints), not a mean of per-sample RMSEs; the range is the split's global one."""
    from crossllm.evaluation.common import pad_trajectories
    from crossllm.evaluation.signals_eval import action_metrics

    pred, target = _two_samples()
    # by hand: A has 4 steps x 2 joints of squared error 1, B 1 step x 2 joints of 16
    pooled = 100 * math.sqrt((8 * 1 + 2 * 16) / 10) / 200  # RMSE 2 deg of 200 -> 1.0 %
    per_sample = 100 * (1.0 + 4.0) / 2 / 200  # mean of the per-sample RMSEs: 1.25 %
    assert pooled == pytest.approx(1.0) and per_sample == pytest.approx(1.25)

    got = action_metrics(pred, target, value_range=(-100.0, 100.0))
    assert got["nrmse"] == pytest.approx(pooled)  # step 0 left out, pooled, global range
    p, mask = pad_trajectories([x[1:] for x in pred])
    t, _ = pad_trajectories([x[1:] for x in target])
    assert nrmse(p, t, mask, value_range=(-100.0, 100.0)) == pytest.approx(pooled)
    # what the other definitions would give, so the test can tell them apart
    assert nrmse(p, t, mask) > 5 * pooled  # the targets' own range (< 20 deg) instead of the split's
    full, full_mask = pad_trajectories(pred)
    gold, _ = pad_trajectories(target)
    assert nrmse(full, gold, full_mask, value_range=200.0) > 10 * pooled  # step 0 included
    # padded variant: 10 valid of 2 x 4 x 2 = 16 padded values count as zero error
    assert got["nrmse_padded"] == pytest.approx(100 * math.sqrt(40 / 16) / (t.max() - t.min()))
