"""Split schemes: the published split, or a compositional (colour, position) one.

The published CLANT split puts every (colour, cube position) combination in
both train and test, so it cannot tell memorised bindings from generalisation.
The compositional scheme holds out whole combinations: a test sample names a
colour at a cube position that never occurred together in training.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

from .errors import DataError
from .types import POSITIONS, ActionDataset, ActionSample

SPLIT_SCHEMES: tuple[str, ...] = ("published", "compositional")

# One held-out position per colour, rotating L, M, R over CLANT's colours, so
# each colour still appears at two positions in training and each position
# with four colours. 6 of 18 combinations -> 1/3 of the samples are test.
DEFAULT_HOLDOUT: tuple[tuple[str, str], ...] = (
    ("red", "L"),
    ("green", "M"),
    ("blue", "R"),
    ("yellow", "L"),
    ("cyan", "M"),
    ("violet", "R"),
)

Combo = tuple[str, str]


def apply_split_scheme(
    dataset: ActionDataset, split_scheme: str, holdout: Iterable | None = None
) -> ActionDataset:
    """Return `dataset` re-split according to `split_scheme`."""
    if split_scheme == "published":
        if holdout is not None:
            raise ValueError("holdout is only used with split_scheme='compositional'")
        return dataset
    if split_scheme == "compositional":
        return compositional_split(dataset, holdout)
    raise ValueError(f"unknown split_scheme {split_scheme!r}; valid: {', '.join(SPLIT_SCHEMES)}")


def parse_holdout(holdout: Iterable | None) -> tuple[Combo, ...]:
    """Normalise holdout entries: ("red", "L") pairs or "red-L" / "red:L" strings."""
    if holdout is None:
        return DEFAULT_HOLDOUT
    if isinstance(holdout, str):  # a single "red-L,green-M" string from a CLI flag
        holdout = [h for h in holdout.split(",") if h.strip()]
    combos = []
    for item in holdout:
        if isinstance(item, str):
            sep = ":" if ":" in item else "-"
            colour, _, position = item.strip().rpartition(sep)
        else:
            colour, position = item
        if position not in POSITIONS or not colour:
            raise DataError(
                f"bad holdout entry {item!r}: expected (colour, position) with position in "
                f"{POSITIONS}, e.g. ('red', 'L') or 'red-L'"
            )
        combos.append((colour, position))
    return tuple(combos)


def compositional_split(dataset: ActionDataset, holdout: Iterable | None = None) -> ActionDataset:
    """Pool both splits; samples whose (colour, position) is in `holdout` become test.

    The colour is the canonical description's last word ("push red" -> red),
    the position the action's cube letter (PUSH-L -> L). `holdout=None` uses
    DEFAULT_HOLDOUT (its entries for colours the data set has). Raises
    DataError when a given holdout colour does not occur, nothing is held
    out, or some colour or position would vanish from training.
    """
    pool = dataset.samples
    colours = sorted({s.colour for s in pool})
    combos = set(parse_holdout(holdout))
    if holdout is None:  # small synthetic sets may lack some default colours
        combos = {(c, p) for c, p in combos if c in colours}
    if unknown := sorted({c for c, _ in combos} - set(colours)):
        raise DataError(f"holdout colours {unknown} do not occur in {dataset.name}; colours: {colours}")
    train: list[ActionSample] = []
    test: list[ActionSample] = []
    for s in pool:
        held = (s.colour, s.position) in combos
        (test if held else train).append(dataclasses.replace(s, split="test" if held else "train"))
    if not test:
        raise DataError(f"holdout {sorted(combos)} matches no sample of {dataset.name}")
    missing = sorted(set(colours) - {s.colour for s in train}) + sorted(
        set(POSITIONS) - {s.position for s in train}
    )
    if missing:
        raise DataError(
            f"holdout {sorted(combos)} leaves no training sample for {missing}; "
            "every colour and position must keep some training samples (a data set this small "
            "may need a smaller holdout)"
        )
    return dataclasses.replace(
        dataset,
        train=train,
        test=test,
        name=f"{dataset.name}-compositional",
        meta={**dataset.meta, "split_scheme": "compositional", "holdout": sorted(combos)},
    )
