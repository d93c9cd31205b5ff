"""Read and write the CLANT data set in its original directory layout.

Layout (NNNN = sample index, 0000.. over both splits; S = train | test)::

    actionstcnoexc.txt          line i: "ACTION   S" of sample i (e.g. "PUSH-L   train")
    arrangementstcnoexc.txt     line i: cube colours left to right, "red+green+blue"
    descriptionstcnoexc.txt     4 blocks of N lines: variant k of sample i is line k*N + i
    vocabularytc.txt            PTAE's vocabulary (not needed for loading)
    behavior_S/targetNNNN.txt   T x 10 joint angles in degrees
    vision_S/targetNNNN.txt     T x 30 visual features
    language_S/targetNNNN.txt   4 lines: canonical description + 3 synonym variants
    language_oh_S/targetNNNN.txt  one-hot tokens of the 4 descriptions (ignored on load)
    translate_S/targetNNNN.txt  one English sentence
    translate_target_S/targetNNNN.txt  its German reference

Every check fails with a `DataError` naming the file (and line) so a broken
copy can be repaired without reading this code.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .errors import DataError
from .splits import apply_split_scheme
from .types import POSITIONS, SPLITS, ActionDataset, ActionSample

ACTIONS_FILE = "actionstcnoexc.txt"
ARRANGEMENTS_FILE = "arrangementstcnoexc.txt"
DESCRIPTIONS_FILE = "descriptionstcnoexc.txt"
VOCABULARY_FILE = "vocabularytc.txt"
N_JOINTS = 10
N_VISION = 30
N_DESCRIPTIONS = 4
# Folder prefix of each per-sample file kind; the folder is f"{prefix}_{split}".
FOLDERS = {
    "joints": "behavior",
    "vision": "vision",
    "language": "language",
    "language_oh": "language_oh",
    "sentence": "translate",
    "translation": "translate_target",
}
# PUSH-L .. PULL-R, and SLIDE-<position>-<direction>.
_ACTION_RE = re.compile(r"^(?:(?:PUSH|PULL)-[LMR]|SLIDE-[LMR]-[LR])$")
# PTAE's task prefixes, kept in vocabularytc.txt after the words.
_TASK_TOKENS = ("describe:", "execute:", "repeat action:", "repeat both:", "repeat language:")


def sample_file(root: Path, kind: str, split: str, index: int) -> Path:
    """Path of one per-sample file, e.g. behavior_train/target0000.txt."""
    return root / f"{FOLDERS[kind]}_{split}" / f"target{index:04d}.txt"


# ---------------------------------------------------------------- reading


def load_clant(
    root: str | os.PathLike,
    split_scheme: str = "published",
    holdout: Iterable | None = None,
) -> ActionDataset:
    """Load and validate a CLANT directory.

    split_scheme: "published" keeps the original 1080/360 split;
    "compositional" re-splits both halves by (colour, cube position), see
    `crossllm.data.splits.compositional_split` (`holdout` is passed on).
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"CLANT directory not found: {root}")
    actions = _read_actions(root / ACTIONS_FILE)
    arrangements = _read_arrangements(root / ARRANGEMENTS_FILE)
    if len(arrangements) != len(actions):
        raise DataError(
            f"{root / ARRANGEMENTS_FILE} has {len(arrangements)} lines but "
            f"{root / ACTIONS_FILE} has {len(actions)}; expected one line per sample in both"
        )
    _check_folders(root, actions)
    splits: dict[str, list[ActionSample]] = {s: [] for s in SPLITS}
    for index, ((action, split), arrangement) in enumerate(zip(actions, arrangements)):
        splits[split].append(_read_sample(root, index, split, action, arrangement))
    _check_descriptions_file(root / DESCRIPTIONS_FILE, splits)
    dataset = ActionDataset(
        train=splits["train"], test=splits["test"], name="clant", root=str(root),
        meta={"split_scheme": "published"},
    )
    return apply_split_scheme(dataset, split_scheme, holdout)


def _read_lines(path: Path) -> list[str]:
    """Lines of a UTF-8 text file, trailing blank lines dropped (CLANT files may lack a final newline)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"missing file: {path}") from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text ({exc})") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def _read_actions(path: Path) -> list[tuple[str, str]]:
    out = []
    for lineno, line in enumerate(_read_lines(path), 1):
        parts = line.split()
        if len(parts) != 2 or not _ACTION_RE.match(parts[0]) or parts[1] not in SPLITS:
            raise DataError(
                f"{path}, line {lineno}: expected 'ACTION SPLIT' with ACTION like PUSH-L, "
                f"PULL-M or SLIDE-R-L and SPLIT in {SPLITS}, got {line!r}"
            )
        out.append((parts[0], parts[1]))
    if not out:
        raise DataError(f"{path} is empty")
    return out


def _read_arrangements(path: Path) -> list[tuple[str, ...]]:
    out = []
    for lineno, line in enumerate(_read_lines(path), 1):
        colours = tuple(line.strip().split("+"))
        if len(colours) != len(POSITIONS) or not all(colours):
            raise DataError(
                f"{path}, line {lineno}: expected {len(POSITIONS)} colours joined by '+' "
                f"(e.g. red+green+blue), got {line!r}"
            )
        out.append(colours)
    return out


def _check_folders(root: Path, actions: list[tuple[str, str]]) -> None:
    """Every folder exists and holds exactly the samples the actions file assigns to it."""
    expected = {s: {f"target{i:04d}.txt" for i, (_, sp) in enumerate(actions) if sp == s} for s in SPLITS}
    for kind in ("joints", "vision", "language", "sentence", "translation"):
        for split in SPLITS:
            folder = root / f"{FOLDERS[kind]}_{split}"
            if not folder.is_dir():
                raise DataError(f"missing folder: {folder}")
            present = {n for n in os.listdir(folder) if n.startswith("target") and n.endswith(".txt")}
            if missing := sorted(expected[split] - present):
                raise DataError(
                    f"missing file: {folder / missing[0]} ({len(missing)} of {len(expected[split])} "
                    f"{split} samples listed in {ACTIONS_FILE} are absent from {folder})"
                )
            if extra := sorted(present - expected[split]):
                raise DataError(
                    f"{folder / extra[0]} is not a {split} sample according to "
                    f"{root / ACTIONS_FILE} ({len(extra)} such files in {folder})"
                )


def _read_sample(
    root: Path, index: int, split: str, action: str, arrangement: tuple[str, ...]
) -> ActionSample:
    joints_path = sample_file(root, "joints", split, index)
    vision_path = sample_file(root, "vision", split, index)
    joints = read_matrix(joints_path, N_JOINTS)
    vision = read_matrix(vision_path, N_VISION)
    if len(joints) != len(vision):
        raise DataError(
            f"length mismatch: {joints_path} has {len(joints)} time steps, "
            f"{vision_path} has {len(vision)}; they must be equal"
        )
    return ActionSample(
        index=index,
        split=split,
        joints=joints,
        vision=vision,
        descriptions=_read_descriptions(sample_file(root, "language", split, index)),
        sentence=_read_sentence(sample_file(root, "sentence", split, index)),
        translation=_read_sentence(sample_file(root, "translation", split, index)),
        action=action,
        arrangement=arrangement,
    )


def read_matrix(path: Path, n_cols: int) -> np.ndarray:
    """A whitespace-separated float matrix with exactly `n_cols` columns, as float32."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            # loadtxt's C parser reads all 2880 CLANT matrices in ~0.5 s.
            arr = np.loadtxt(path, dtype=np.float32, ndmin=2)
    except FileNotFoundError:
        raise DataError(f"missing file: {path}") from None
    except ValueError as exc:
        _raise_bad_line(path, n_cols, exc)
    if arr.size == 0:
        raise DataError(f"{path} is empty; expected T lines of {n_cols} numbers")
    if arr.shape[1] != n_cols:
        raise DataError(f"{path}, line 1: expected {n_cols} columns, got {arr.shape[1]}")
    if not np.isfinite(arr).all():
        row, col = np.argwhere(~np.isfinite(arr))[0]
        raise DataError(
            f"{path}, line {_line_of_row(path, int(row))}: non-finite value "
            f"{arr[row, col]} in column {col + 1} (NaN/inf, or beyond float32 range)"
        )
    return arr


def _raise_bad_line(path: Path, n_cols: int, exc: Exception) -> None:
    """Slow path after loadtxt failed: find and name the first bad line."""
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != n_cols:
            raise DataError(f"{path}, line {lineno}: expected {n_cols} columns, got {len(tokens)}")
        for tok in tokens:
            try:
                float(tok)
            except ValueError:
                raise DataError(f"{path}, line {lineno}: not a number: {tok!r}") from None
    raise DataError(f"{path}: cannot parse as a {n_cols}-column matrix ({exc})")


def _line_of_row(path: Path, row: int) -> int:
    """1-based line number of matrix row `row` (loadtxt skips blank lines)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    non_blank = [i for i, line in enumerate(lines, 1) if line.strip()]
    return non_blank[row]


def _read_descriptions(path: Path) -> list[str]:
    lines = [line.strip() for line in _read_lines(path)]
    if len(lines) != N_DESCRIPTIONS:
        raise DataError(
            f"{path}: expected {N_DESCRIPTIONS} description lines "
            f"(canonical + 3 synonym variants), got {len(lines)}"
        )
    for lineno, line in enumerate(lines, 1):
        if not line:
            raise DataError(f"{path}, line {lineno}: empty description")
    return lines


def _read_sentence(path: Path) -> str:
    text = " ".join(line.strip() for line in _read_lines(path)).strip()
    if not text:
        raise DataError(f"{path} is empty; expected one sentence")
    return text


def _check_descriptions_file(path: Path, splits: dict[str, list[ActionSample]]) -> None:
    """The global descriptions file, when present, must agree with language_*/ files.

    It is stored variant-major: lines 0..N-1 are the canonical descriptions of
    samples 0..N-1, lines N..2N-1 their first synonym variant, and so on.
    """
    if not path.exists():
        return
    lines = [line.strip() for line in _read_lines(path)]
    samples = sorted(splits["train"] + splits["test"], key=lambda s: s.index)
    n = len(samples)
    if len(lines) != N_DESCRIPTIONS * n:
        raise DataError(f"{path}: expected {N_DESCRIPTIONS} x {n} = {N_DESCRIPTIONS * n} lines, got {len(lines)}")
    for k in range(N_DESCRIPTIONS):
        for s in samples:
            if lines[k * n + s.index] != s.descriptions[k]:
                raise DataError(
                    f"{path}, line {k * n + s.index + 1}: {lines[k * n + s.index]!r} disagrees with "
                    f"line {k + 1} of {sample_file(Path(path).parent, 'language', s.split, s.index)} "
                    f"({s.descriptions[k]!r})"
                )


# ---------------------------------------------------------------- writing


def write_clant_layout(dataset: ActionDataset, root: str | os.PathLike) -> Path:
    """Write `dataset` in the CLANT layout under `root`; returns `root`.

    Samples go to the folders of the list that holds them (dataset.train ->
    *_train). Indices must be exactly 0..N-1, because line i of the index
    files describes sample i. Floats are written with 9 significant digits,
    which reproduces every float32 exactly, so reading back is lossless.
    """
    root = Path(root)
    samples = [(s, "train") for s in dataset.train] + [(s, "test") for s in dataset.test]
    samples.sort(key=lambda item: item[0].index)
    if [s.index for s, _ in samples] != list(range(len(samples))):
        raise ValueError("write_clant_layout needs sample indices 0..N-1 without gaps or duplicates")
    for prefix in FOLDERS.values():
        for split in SPLITS:
            (root / f"{prefix}_{split}").mkdir(parents=True, exist_ok=True)
    vocabulary = _vocabulary(s for s, _ in samples)
    for s, split in samples:
        np.savetxt(sample_file(root, "joints", split, s.index), s.joints, fmt="%.9g")
        np.savetxt(sample_file(root, "vision", split, s.index), s.vision, fmt="%.9g")
        _write_text(sample_file(root, "language", split, s.index), s.descriptions)
        np.savetxt(sample_file(root, "language_oh", split, s.index), _one_hot(s.descriptions, vocabulary), fmt="%.6f")
        _write_text(sample_file(root, "sentence", split, s.index), [s.sentence])
        _write_text(sample_file(root, "translation", split, s.index), [s.translation])
    # Column widths as in the original file ("PUSH-L            train").
    _write_text(root / ACTIONS_FILE, [f"{s.action:<18}{split}" for s, split in samples])
    _write_text(root / ARRANGEMENTS_FILE, ["+".join(s.arrangement) for s, _ in samples])
    _write_text(
        root / DESCRIPTIONS_FILE,
        [s.descriptions[k] for k in range(N_DESCRIPTIONS) for s, _ in samples],
    )
    _write_text(root / VOCABULARY_FILE, vocabulary + list(_TASK_TOKENS))
    return root


def _write_text(path: Path, lines: list[str]) -> None:
    # Like CLANT: no trailing newline.
    path.write_text("\n".join(lines), encoding="utf-8")


def _vocabulary(samples: Iterable[ActionSample]) -> list[str]:
    """<BOS>, <EOS>, then all description words sorted (PTAE's order)."""
    words = {w for s in samples for d in s.descriptions for w in d.split()}
    return ["<BOS>", "<EOS>"] + sorted(words)


def _one_hot(descriptions: list[str], vocabulary: list[str]) -> np.ndarray:
    """One row per token of "<BOS> verb colour <EOS>" for each description."""
    tokens = [t for d in descriptions for t in ["<BOS>", *d.split(), "<EOS>"]]
    out = np.zeros((len(tokens), len(vocabulary)), dtype=np.float32)
    out[np.arange(len(tokens)), [vocabulary.index(t) for t in tokens]] = 1.0
    return out
