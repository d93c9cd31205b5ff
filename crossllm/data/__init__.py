"""Data layer: CLANT loading and validation, synthetic data, splits, scaling."""

from .clant import load_clant, write_clant_layout
from .errors import DataError
from .fetch import DEFAULT_URL, default_cache_dir, fetch_clant
from .normalize import MinMaxNormalizer, fit_normalizers
from .resolve import DataChoice, choose_data, find_clant, load_dataset, resolve_data_root
from .shaped import make_shaped_synthetic, shaped_action_overrides
from .splits import DEFAULT_HOLDOUT, SPLIT_SCHEMES, compositional_split
from .synthetic import ACTION_LENGTHS, ACTIONS, COLOURS, REST_POSE, make_synthetic
from .types import POSITIONS, ActionDataset, ActionSample

__all__ = [
    "ACTIONS",
    "ACTION_LENGTHS",
    "COLOURS",
    "DEFAULT_HOLDOUT",
    "DEFAULT_URL",
    "POSITIONS",
    "REST_POSE",
    "SPLIT_SCHEMES",
    "ActionDataset",
    "ActionSample",
    "DataChoice",
    "DataError",
    "MinMaxNormalizer",
    "choose_data",
    "compositional_split",
    "default_cache_dir",
    "fetch_clant",
    "find_clant",
    "fit_normalizers",
    "load_clant",
    "load_dataset",
    "make_shaped_synthetic",
    "make_synthetic",
    "resolve_data_root",
    "shaped_action_overrides",
    "write_clant_layout",
]
