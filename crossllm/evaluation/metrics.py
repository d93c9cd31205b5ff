"""Text metrics (exact match, BLEU-2) and joint-trajectory error (NRMSE) for CLANT evaluation."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sacrebleu.metrics import BLEU

# sacrebleu's own default smoothing ('exp', Chen & Cherry 2014 method 3 / NIST mteval): an
# n-gram order without matches gets precision 1 / (2^k * total) instead of 0, so short
# two-word descriptions with one wrong word still get partial credit instead of 0.
BLEU_SMOOTH_METHOD = "exp"
BLEU_MAX_ORDER = 2


def normalize_text(s: str) -> str:
    """Strip and collapse every whitespace run to one space (case and punctuation kept)."""
    if not isinstance(s, str):
        raise ValueError(f"expected a string, got {type(s).__name__}: {s!r}")
    return " ".join(s.split())


def _check_pairs(preds: Sequence[str], refs: Sequence[str]) -> None:
    if len(preds) != len(refs):
        raise ValueError(f"preds and refs differ in length: {len(preds)} vs {len(refs)}")
    if len(preds) == 0:
        raise ValueError("preds and refs are empty; a metric over no pairs is undefined")


def exact_match(preds: Sequence[str], refs: Sequence[str]) -> float:
    """Share in [0, 1] of predictions equal to their reference after ``normalize_text``."""
    _check_pairs(preds, refs)
    hits = sum(normalize_text(p) == normalize_text(r) for p, r in zip(preds, refs))
    return hits / len(preds)


def empty_share(preds: Sequence[str]) -> float:
    """Share in [0, 1] of predictions that are empty after ``normalize_text``."""
    if len(preds) == 0:
        raise ValueError("preds is empty; the empty share of no predictions is undefined")
    return sum(normalize_text(p) == "" for p in preds) / len(preds)


def bleu2(preds: Sequence[str], refs: Sequence[str]) -> dict[str, float]:
    """BLEU with uni- and bigrams (equal weights 1/2 each), one reference per prediction.

    Returns ``{"corpus": ..., "sentence_mean": ...}``, both on a 0-100 scale.

    * Tokenisation: sacrebleu's default ``'13a'`` (mteval-v13a: splits punctuation off words),
      case-sensitive; inputs are whitespace-normalised first.
    * Smoothing: ``'exp'`` (sacrebleu's default, NIST/Chen & Cherry method 3) for both scores;
      sentence scores also use ``effective_order=True`` (sacrebleu's sentence-level default),
      so a one-token hypothesis is scored on unigrams only instead of getting 0.
    * ``corpus``: n-gram counts and lengths are summed over all pairs first, then one BLEU is
      computed (sacrebleu ``corpus_score``) - the standard MT number.
    * ``sentence_mean``: the mean of per-pair sentence BLEU-2 - what the CrossT5 paper averaged.
      On short descriptions it differs from ``corpus`` because brevity penalty and smoothing act
      per sentence.
    * Empty strings: an empty prediction against a non-empty reference scores 0; an empty
      prediction against an empty reference counts as a perfect 100 (sacrebleu itself would
      give 0 there). ``corpus`` simply includes them in the sums.
    """
    _check_pairs(preds, refs)
    hyps = [normalize_text(p) for p in preds]
    golds = [normalize_text(r) for r in refs]
    corpus_metric = BLEU(max_ngram_order=BLEU_MAX_ORDER, smooth_method=BLEU_SMOOTH_METHOD)
    sentence_metric = BLEU(max_ngram_order=BLEU_MAX_ORDER, smooth_method=BLEU_SMOOTH_METHOD,
                           effective_order=True)
    corpus = corpus_metric.corpus_score(hyps, [golds]).score
    scores = []
    for hyp, gold in zip(hyps, golds):
        if hyp == "" or gold == "":
            scores.append(100.0 if hyp == gold else 0.0)
        else:
            scores.append(sentence_metric.sentence_score(hyp, [gold]).score)
    return {"corpus": float(corpus), "sentence_mean": float(np.mean(scores))}


def _prepare(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (pred, target, mask) as (B, T, J) float arrays and a (B, T) bool mask."""
    pred = np.asarray(pred, dtype=float)
    target = np.asarray(target, dtype=float)
    if pred.shape != target.shape:
        raise ValueError(f"pred and target shapes differ: {pred.shape} vs {target.shape}")
    if pred.ndim not in (2, 3):
        raise ValueError(f"pred must be (T, J) or (B, T, J), got shape {pred.shape}")
    if pred.ndim == 2:
        pred, target = pred[None], target[None]
        mask = None if mask is None else np.asarray(mask)[None]
    if mask is None:
        mask = np.ones(pred.shape[:2], dtype=bool)
    mask = np.asarray(mask)
    if mask.shape != pred.shape[:2]:
        raise ValueError(f"mask must have shape {pred.shape[:2]} (B, T), got {mask.shape}")
    if mask.dtype != bool:
        raise ValueError(f"mask must be boolean (True = valid step), got dtype {mask.dtype}")
    if not mask.any():
        raise ValueError("mask marks no valid step; NRMSE over nothing is undefined")
    return pred, target, mask


def _range(values: np.ndarray, value_range: float | tuple[float, float] | None) -> float:
    if value_range is None:
        span = float(values.max() - values.min())
    elif isinstance(value_range, tuple):
        if len(value_range) != 2:
            raise ValueError(f"value_range must be a span or a (min, max) pair, got {value_range}")
        span = float(value_range[1] - value_range[0])
    else:
        span = float(value_range)
    if not span > 0:
        raise ValueError(f"value range must be positive, got {span} (from {value_range!r})")
    return span


def nrmse(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None,
          value_range: float | tuple[float, float] | None = None) -> float:
    """Normalised RMSE in percent over the valid (unpadded) steps only.

    ``100 * sqrt(mean over valid steps and all joints of (pred - target)^2) / range``, where
    ``range`` = max - min of the target's valid joint values (degrees), unless ``value_range``
    gives it (a span, or a ``(min, max)`` pair such as the dataset's global ``(-100, 100)``).
    Arrays are (B, T, J) with mask (B, T), or (T, J) with mask (T,); True marks a valid step.
    Padding never enters the mean, so a sequence's error does not depend on how long the
    longest sequence in its batch is.
    """
    pred, target, mask = _prepare(pred, target, mask)
    sq = np.square(pred - target)[mask]
    return 100.0 * float(np.sqrt(sq.mean())) / _range(target[mask], value_range)


def nrmse_padded_variant(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None,
                         value_range: float | tuple[float, float] | None = None) -> float:
    """NRMSE in percent as the released CrossT5 evaluation script computes it.

    That script zero-pads every sequence to the longest length, multiplies the prediction by the
    padding mask, and takes ``np.mean`` over the whole padded array; range = max - min of the
    (padded) data. Padded steps therefore count as zero error and dilute the mean, so this
    value is lower than ``nrmse`` whenever there is padding: by ``sqrt(valid share)`` for the
    same errors. (The script also drops step 0, its teacher-forcing start; pass arrays already
    sliced if you need that.) Reported only to compare with the paper's numbers.
    """
    pred, target, mask = _prepare(pred, target, mask)
    keep = mask[..., None]
    pred, target = pred * keep, target * keep
    return 100.0 * float(np.sqrt(np.mean(np.square(pred - target)))) / _range(target, value_range)
