"""Turn a user's `--data` value into a data set.

Accepted specs: "synthetic" (generated, no files), a CLANT directory path, or
"clant" / None (look in the usual places, in this order):

1. the directory in $CROSSLLM_DATA,
2. the download cache: $CROSSLLM_CACHE/CLANT, else ~/.cache/crossllm/CLANT
   (filled by `crossllm data fetch`).

The current working directory is deliberately not searched, so a run never
depends on where it was started from.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from .clant import load_clant
from .errors import DataError
from .fetch import CLANT_DIRNAME, ENV_DATA, default_cache_dir
from .splits import apply_split_scheme
from .synthetic import make_synthetic
from .types import ActionDataset

SYNTHETIC = "synthetic"
CLANT = "clant"
_HINT = (
    "run `crossllm data fetch` to download it, pass --data DIR (a CLANT folder), "
    f"set {ENV_DATA}=DIR, or use --data {SYNTHETIC}"
)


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


def _find_clant() -> Path:
    tried = []
    env = os.environ.get(ENV_DATA)
    if env:
        path = Path(env).expanduser()
        if path.is_dir():
            return path
        # An explicit setting that points nowhere is an error, not a reason to fall back.
        raise DataError(f"{ENV_DATA}={env} is not a directory; {_HINT}")
    tried.append(f"${ENV_DATA} (not set)")
    cached = default_cache_dir() / CLANT_DIRNAME
    if cached.is_dir():
        return cached
    tried.append(f"{cached} (not found)")
    raise DataError(f"CLANT data not found; tried {', '.join(tried)}. To fix: {_HINT}.")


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
