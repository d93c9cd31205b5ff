"""Small pieces every evaluation module shares: the error type, sample selection, batching,
whole-file JSON writes."""
from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from crossllm.errors import CrossLLMError

SPLIT_CHOICES = ("test", "train", "both")


class EvaluationError(CrossLLMError, ValueError):
    """Bad evaluation input; the message names what is wrong and what is valid."""


def parse_split(split: str) -> list[str]:
    if split not in SPLIT_CHOICES:
        raise EvaluationError(f"--split {split!r} is not valid; valid: {', '.join(SPLIT_CHOICES)}")
    return ["train", "test"] if split == "both" else [split]


def select_indices(n: int, limit: int | None) -> list[int]:
    """All ``n`` sample indices, or ``limit`` of them evenly spaced over the split.

    Evenly spaced rather than the first ``limit``: CLANT (and the synthetic set) list samples
    arrangement by arrangement, so the first few would all show the same cubes.
    """
    if limit is not None and limit < 1:
        raise EvaluationError(f"--limit must be >= 1, got {limit}")
    if n == 0:
        return []
    if limit is None or limit >= n:
        return list(range(n))
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, limit)})


def chunks(items: Sequence, size: int) -> Iterator[list]:
    if size < 1:
        raise EvaluationError(f"--batch-size must be >= 1, got {size}")
    for start in range(0, len(items), size):
        yield list(items[start:start + size])


def joint_range(samples) -> tuple[float, float]:
    """(min, max) of every joint value (degrees) over ``samples``: the NRMSE denominator."""
    if not samples:
        raise EvaluationError("cannot compute a joint range over no samples")
    lo = min(float(np.min(s.joints)) for s in samples)
    hi = max(float(np.max(s.joints)) for s in samples)
    if not hi > lo:
        raise EvaluationError(f"the joint values span nothing ({lo}..{hi}); NRMSE needs a positive range")
    return lo, hi


def pad_trajectories(rows: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Zero-pad (T_i, J) arrays to (B, T_max, J) and return them with the (B, T_max) valid mask."""
    width = max(len(r) for r in rows)
    out = np.zeros((len(rows), width, rows[0].shape[-1]), dtype=np.float64)
    mask = np.zeros((len(rows), width), dtype=bool)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
        mask[i, :len(r)] = True
    return out, mask


def write_json(path: Path, data, indent: int | None = 2) -> None:
    """Written whole or not at all: a run cut off mid-write leaves the previous file (or none)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=indent), encoding="utf-8")
    tmp.replace(path)
