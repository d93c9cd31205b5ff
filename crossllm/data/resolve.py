"""Turn a user's `--data` value into a data set.

Accepted specs: "synthetic" (generated, no files), a CLANT directory path, or
"clant" / None (look in the usual places, in this order):

1. the directory in $CROSSLLM_DATA,
2. the download cache: $CROSSLLM_CACHE/CLANT, else ~/.cache/crossllm/CLANT
   (filled by `crossllm data fetch`).

"auto" (the recipe's ``data.source``) is CLANT where those places hold it, else the
synthetic set (:func:`choose_data`; training, evaluation and `crossllm data info` all
resolve it there). A $CROSSLLM_DATA that is set but not a directory is an error for every
spec that looks CLANT up, "auto" included: a setting that points nowhere is a mistake to
fix, not a reason to train on other data.

The current working directory is deliberately not searched, so a run never
depends on where it was started from.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from .clant import load_clant
from .errors import DataError
from .fetch import CLANT_DIRNAME, ENV_DATA, default_cache_dir
from .splits import apply_split_scheme
from .synthetic import make_synthetic
from .types import ActionDataset

SYNTHETIC = "synthetic"
CLANT = "clant"
AUTO = "auto"
_HINT = (
    "run `crossllm data fetch` to download it, pass --data DIR (a CLANT folder), "
    f"set {ENV_DATA}=DIR, or use --data {SYNTHETIC}"
)
# how to get CLANT where "auto" found none (the synthetic set needs nothing)
GET_CLANT = f"run `crossllm data fetch` (downloads it into the cache), pass --data DIR (a CLANT folder) or set {ENV_DATA}=DIR"


@dataclass(frozen=True)
class DataChoice:
    """What a ``data.source`` resolves to: ``source`` is what :func:`load_dataset` takes (a
    CLANT directory, "clant", None or "synthetic"); for "auto", ``looked_in`` says where CLANT
    was looked for and ``fell_back`` whether none was there and the synthetic set was chosen."""

    source: str | os.PathLike | None
    looked_in: tuple[str, ...] = ()
    fell_back: bool = False

    @property
    def reason(self) -> str:
        """Why "auto" chose the synthetic set ("" where it did not)."""
        return f"CLANT not found (looked in {', '.join(self.looked_in)})" if self.fell_back else ""


def choose_data(spec: str | os.PathLike | None) -> DataChoice:
    """Resolve "auto": the CLANT directory found ($CROSSLLM_DATA, then the cache), else
    "synthetic". Any other spec is passed on as it is (its errors come from load_dataset)."""
    if spec is None or str(spec) != AUTO:
        return DataChoice(spec)
    found, looked_in = find_clant()
    if found is None:
        return DataChoice(SYNTHETIC, tuple(looked_in), fell_back=True)
    return DataChoice(str(found), tuple(looked_in))


def resolve_data_root(spec: str | os.PathLike | None) -> Path | None:
    """The CLANT directory `spec` refers to; None for "synthetic"."""
    if spec is not None and str(spec) == SYNTHETIC:
        return None
    if spec is None or str(spec).lower() == CLANT:
        return _find_clant()
    path = Path(spec).expanduser()
    if not path.is_dir():
        raise DataError(
            f"data directory not found: {path} (valid --data values: {SYNTHETIC!r}, "
            f"{CLANT!r}, or a CLANT directory)"
        )
    return path


def find_clant() -> tuple[Path | None, list[str]]:
    """The CLANT directory of $CROSSLLM_DATA, else of the cache, or None; and where it looked
    (each place with what it found there). A $CROSSLLM_DATA that is set but not a directory
    is a DataError."""
    tried = []
    env = os.environ.get(ENV_DATA)
    if env:
        path = Path(env).expanduser()
        if path.is_dir():
            return path, [f"${ENV_DATA}={env}"]
        # An explicit setting that points nowhere is an error, not a reason to fall back.
        raise DataError(f"{ENV_DATA}={env} is not a directory; {_HINT}")
    tried.append(f"${ENV_DATA} (not set)")
    cached = default_cache_dir() / CLANT_DIRNAME
    if cached.is_dir():
        return cached, [*tried, str(cached)]
    tried.append(f"{cached} (not found)")
    return None, tried


def _find_clant() -> Path:
    found, tried = find_clant()
    if found is None:
        raise DataError(f"CLANT data not found; tried {', '.join(tried)}. To fix: {_HINT}.")
    return found


def load_dataset(
    spec: str | os.PathLike | None,
    split_scheme: str = "published",
    holdout: Iterable | None = None,
    seed: int = 0,
) -> ActionDataset:
    """Load the data set named by `spec`; `seed` only affects "synthetic"."""
    root = resolve_data_root(spec)
    if root is None:
        return apply_split_scheme(make_synthetic(seed=seed), split_scheme, holdout)
    return load_clant(root, split_scheme=split_scheme, holdout=holdout)
