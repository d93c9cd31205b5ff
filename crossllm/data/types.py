"""Plain containers for action samples and data sets (no I/O here)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SPLITS: tuple[str, ...] = ("train", "test")
# Cube positions from the robot's own view. The index into `arrangement` equals
# the position's index here: CLANT names the colour at arrangement[0] for every
# "-L" action (verified on all 1440 samples, see tests/test_data.py).
POSITIONS: tuple[str, ...] = ("L", "M", "R")


@dataclass
class ActionSample:
    """One robot episode: what was said, seen and done.

    `split` is the split the sample belongs to in the data set that holds it
    (the published split, or the compositional one when re-split).
    """

    index: int  # NNNN of targetNNNN.txt
    split: str  # "train" | "test"
    joints: np.ndarray  # (T, 10) float32, raw degrees
    vision: np.ndarray  # (T, 30) float32, raw features
    descriptions: list[str]  # 4 variants; [0] is canonical ("push red")
    sentence: str  # English sentence (translation input)
    translation: str  # German reference
    action: str  # e.g. "PUSH-L", "SLIDE-M-R"
    arrangement: tuple[str, ...]  # cube colours, left to right

    @property
    def colour(self) -> str:
        """Colour named by the canonical description (its last word)."""
        return self.descriptions[0].split()[-1]

    @property
    def verb(self) -> str:
        """Verb of the canonical description ("push", "slide-to-left", ...)."""
        return self.descriptions[0].split()[0]

    @property
    def position(self) -> str:
        """Cube position the action manipulates: "L", "M" or "R" (a number in data sets of
        other shapes, ``crossllm/data/shaped.py``)."""
        return self.action.split("-")[1]

    @property
    def position_index(self) -> int:
        """Index of the manipulated cube in `arrangement`."""
        return int(self.position) if self.position.isdigit() else POSITIONS.index(self.position)


@dataclass
class ActionDataset:
    """Train and test samples of one data set."""

    train: list[ActionSample]
    test: list[ActionSample]
    name: str
    root: str | None = None  # directory it was read from; None if generated
    meta: dict = field(default_factory=dict)  # e.g. {"split_scheme": ..., "holdout": ...}

    def __len__(self) -> int:
        return len(self.train) + len(self.test)

    def split(self, name: str) -> list[ActionSample]:
        """Samples of split `name` ("train" or "test")."""
        if name not in SPLITS:
            raise ValueError(f"unknown split {name!r}; valid: {', '.join(SPLITS)}")
        return self.train if name == "train" else self.test

    @property
    def samples(self) -> list[ActionSample]:
        """All samples ordered by index."""
        return sorted(self.train + self.test, key=lambda s: s.index)
