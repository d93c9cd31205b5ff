"""Per-feature min/max scaling to [-1, 1] for joints and vision.

Decoders predict with tanh, so targets must live in [-1, 1]; scaling each
feature by its own range keeps small joints (wrist) as visible to the loss as
large ones (elbow). Parameters serialise to plain JSON lists (never pickle).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from .types import ActionDataset

NORMALIZER_SOURCES: tuple[str, ...] = ("train", "train+test")


class MinMaxNormalizer:
    """x -> 2 (x - min) / (max - min) - 1 per feature (last axis).

    A constant feature (max == min) has no range to scale; it maps to 0 and
    `inverse` maps 0 back to the constant.
    """

    def __init__(self, minimum: Sequence[float] | None = None, maximum: Sequence[float] | None = None):
        self.min: np.ndarray | None = None
        self.max: np.ndarray | None = None
        if minimum is not None or maximum is not None:
            if minimum is None or maximum is None:
                raise ValueError("give both minimum and maximum, or neither")
            self._set(np.asarray(minimum, dtype=np.float64), np.asarray(maximum, dtype=np.float64))

    def _set(self, minimum: np.ndarray, maximum: np.ndarray) -> None:
        if minimum.shape != maximum.shape or minimum.ndim != 1:
            raise ValueError(f"minimum and maximum must be 1-D of equal length, got {minimum.shape} and {maximum.shape}")
        if np.any(maximum < minimum):
            raise ValueError("maximum must be >= minimum for every feature")
        self.min, self.max = minimum, maximum

    @property
    def fitted(self) -> bool:
        return self.min is not None

    @property
    def n_features(self) -> int:
        return len(self._require()[0])

    def fit(self, arrays: Iterable[np.ndarray]) -> MinMaxNormalizer:
        """Fit on one (..., F) array or an iterable of them (e.g. variable-length episodes)."""
        if isinstance(arrays, np.ndarray):
            arrays = [arrays]
        flat = [np.asarray(a, dtype=np.float64).reshape(-1, np.shape(a)[-1]) for a in arrays]
        if not flat:
            raise ValueError("fit needs at least one array")
        if len({f.shape[1] for f in flat}) != 1:
            raise ValueError(f"arrays have different feature counts: {sorted({f.shape[1] for f in flat})}")
        data = np.concatenate(flat)
        if data.size == 0:
            raise ValueError("fit needs at least one row")
        self._set(data.min(axis=0), data.max(axis=0))
        return self

    def _require(self) -> tuple[np.ndarray, np.ndarray]:
        if self.min is None or self.max is None:
            raise RuntimeError("MinMaxNormalizer is not fitted; call fit() or from_dict() first")
        return self.min, self.max

    def _range(self) -> tuple[np.ndarray, np.ndarray]:
        """Minimum and range, the range set to 1 where constant (no division by zero)."""
        lo, hi = self._require()
        span = hi - lo
        return lo, np.where(span > 0, span, 1.0)

    def _check(self, x: np.ndarray) -> None:
        if x.shape[-1] != self.n_features:
            raise ValueError(f"expected {self.n_features} features in the last axis, got shape {x.shape}")

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Scale to [-1, 1] (on fitted data); keeps the input dtype for float arrays."""
        x = np.asarray(x)
        self._check(x)
        lo, span = self._range()
        # This form hits -1 and 1 exactly at the fitted extremes (a centre /
        # half-range form can be off by an ulp). Constant features would give
        # -1; they map to 0 instead.
        constant = self._require()[1] == lo
        out = np.where(constant, 0.0, 2.0 * (x - lo) / span - 1.0)
        return out.astype(x.dtype if np.issubdtype(x.dtype, np.floating) else np.float32)

    def inverse(self, y: np.ndarray) -> np.ndarray:
        """Map scaled values back to raw units."""
        y = np.asarray(y)
        self._check(y)
        lo, span = self._range()
        hi = self._require()[1]
        out = np.where(hi > lo, (y + 1.0) / 2.0 * span + lo, lo)
        return out.astype(y.dtype if np.issubdtype(y.dtype, np.floating) else np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        lo, hi = self._require()
        return {"min": lo.tolist(), "max": hi.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> MinMaxNormalizer:
        try:
            return cls(data["min"], data["max"])
        except KeyError as exc:
            raise ValueError(f"normalizer dict needs keys 'min' and 'max', missing {exc}") from None

    def __repr__(self) -> str:
        return f"MinMaxNormalizer(n_features={self.n_features if self.fitted else None})"


def standard_scaler(arrays: Iterable[np.ndarray]) -> MinMaxNormalizer:
    """z-scores as a MinMaxNormalizer on (mean - std, mean + std): the same class and JSON, for
    inputs that are never a tanh target (vision). CLANT's per-sample scene differences, which
    carry the cube colours, span ~0.2 of the min/max range but ~0.5 standard deviations."""
    data = np.concatenate([np.asarray(a, dtype=np.float64).reshape(-1, np.shape(a)[-1]) for a in arrays])
    mean, std = data.mean(axis=0), data.std(axis=0)
    return MinMaxNormalizer(mean - std, mean + std)


def with_gain(norm: MinMaxNormalizer, gain: float) -> MinMaxNormalizer:
    """The same centre, outputs ``gain`` times larger (the range shrunk by ``gain``).

    For inputs only (vision), never for tanh targets. Why it matters: the action encoder's
    LSTM starts with input weights of about 1/sqrt(hidden), so unit-scale vision moves its
    gates by ~0.2; the colour of the manipulated cube, a product of vision and arm position,
    is then found late. Measured with the encoder alone (benchmarks/vision_gain.py): test
    colour accuracy at 200 steps 56 % with gain 1, 92 % with gain 6."""
    if gain <= 0:
        raise ValueError(f"vision gain must be > 0, got {gain}")
    lo, hi = norm._require()
    centre, half = (lo + hi) / 2, (hi - lo) / 2 / gain
    return MinMaxNormalizer(centre - half, centre + half)


def fit_normalizers(dataset: ActionDataset, source: str = "train",
                    vision_scaling: str = "minmax", vision_gain: float = 1.0) -> dict[str, MinMaxNormalizer]:
    """Fit {"joints": ..., "vision": ...} normalizers on `dataset`.

    source="train" uses the training split only (the sound choice).
    source="train+test" reproduces the original CrossT5/PTAE code, which took
    min/max over both splits; that leaks test data into the scaling, so use it
    only to replicate published numbers. ``vision_gain`` multiplies the scaled vision
    (see `with_gain`); the fitted range carries it, so checkpoints need nothing else.
    """
    if source not in NORMALIZER_SOURCES:
        raise ValueError(f"unknown normalizer source {source!r}; valid: {', '.join(NORMALIZER_SOURCES)}")
    samples = dataset.train + (dataset.test if source == "train+test" else [])
    if not samples:
        raise ValueError(f"{dataset.name} has no samples in {source!r} to fit normalizers on")
    return {
        "joints": MinMaxNormalizer().fit(s.joints for s in samples),
        "vision": with_gain(standard_scaler(s.vision for s in samples) if vision_scaling == "standard"
                            else MinMaxNormalizer().fit(s.vision for s in samples), vision_gain),
    }
