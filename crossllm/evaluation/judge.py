"""Did a generated NICO trajectory do what the command asked?  An action-success judge.

``KinematicJudge`` answers two questions about a (T, 10) joint trajectory in degrees:

(a) *Which action is it?*  The nearest of CLANT's 12 reference trajectories (one per action
    code) in joint space. Distance: RMS joint difference over ``max(len_pred, len_ref)`` steps,
    each trajectory extended by holding its last frame. We chose this over DTW because CLANT's
    trajectories are time-locked (the model is trained to reproduce their timing, every one
    starts at the rest pose), holding the final pose is what the robot physically does after a
    trajectory ends, and DTW would hide gross timing errors. It must equal the commanded action.
(b) *Where does the hand go?*  Forward kinematics of the active arm's palm (the arm whose palm
    moves most in the reference). The prediction is compared over the reference's length (a
    shorter one is padded with its last frame, a longer one cut) - this window is "the stroke".
    ``max_dev_m`` = the largest distance of a predicted palm point from the reference palm
    path (a polyline, so timing does not count); ``reach`` = the share of the reference path
    (by arc length) that the predicted path passes within ``SUCCESS_TOL_M`` of. Deviation alone
    cannot catch a hand that stops short (rest is on every path); reach does.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossllm.evaluation.kinematics import ARMS, palm_positions

# Half the edge of CLANT's 5 cm cubes: a palm further off the reference path than that may
# touch the cube off-centre or miss it. Neighbouring cube positions are ~19 cm apart.
SUCCESS_TOL_M = 0.025
# "Perfect": within 1 cm everywhere, i.e. indistinguishable from the demonstration in practice.
PERFECT_TOL_M = 0.01
# The stroke must cover at least 80 % of the reference palm path, so a hand that stops short
# before moving the cube fails even though it never leaves the path.
REACH_MIN = 0.8
# Reference paths are resampled at this many equally spaced arc-length points for ``reach``.
_REACH_SAMPLES = 256

POSITIONS = ("L", "M", "R")  # index in the arrangement (robot's left to right) = cube position
ACTION_CODES: tuple[str, ...] = tuple(
    [f"{verb}-{p}" for p in POSITIONS for verb in ("PUSH", "PULL")]
    + [f"SLIDE-{p}-{d}" for p in POSITIONS for d in ("L", "R")]
)
# Verb -> action stem, both CLANT spellings (descriptions and their synonym variants); checked
# against descriptionstcnoexc.txt and every language_{train,test} file.
VERB_TO_STEM: dict[str, str] = {
    "push": "PUSH", "move-up": "PUSH",
    "pull": "PULL", "move-down": "PULL",
    "slide-to-left": "SLIDE-L", "move-sideways-to-left": "SLIDE-L",
    "slide-to-right": "SLIDE-R", "move-sideways-to-right": "SLIDE-R",
}
# Colour synonyms used in CLANT's variant descriptions -> the arrangement file's colour names.
COLOUR_SYNONYMS: dict[str, str] = {
    "scarlet": "red", "harlequin": "green", "azure": "blue",
    "blonde": "yellow", "greenish-blue": "cyan", "purple": "violet",
}


def _check_code(code: str) -> str:
    if code not in ACTION_CODES:
        raise ValueError(f"unknown action code {code!r}; known: {', '.join(ACTION_CODES)}")
    return code


def expected_action(verb: str, colour: str, arrangement: Sequence[str] | str) -> str:
    """Action code commanded by ``verb colour`` in a scene, e.g. ("push", "red",
    ("blue", "red", "green")) -> "PUSH-M". ``arrangement`` lists colours from the robot's left
    to right (a tuple or CLANT's "blue+red+green"); slides are ``SLIDE-<cube>-<direction>``."""
    stem = VERB_TO_STEM.get(verb.strip().lower())
    if stem is None:
        raise ValueError(f"unknown verb {verb!r}; known: {', '.join(VERB_TO_STEM)}")
    scene = arrangement.split("+") if isinstance(arrangement, str) else list(arrangement)
    if len(scene) != len(POSITIONS):
        raise ValueError(f"arrangement must name 3 colours, got {arrangement!r}")
    name = colour.strip().lower()
    name = COLOUR_SYNONYMS.get(name, name)
    if scene.count(name) != 1:
        raise ValueError(f"colour {colour!r} must appear exactly once in {arrangement!r}")
    position = POSITIONS[scene.index(name)]
    if stem.startswith("SLIDE"):
        return f"SLIDE-{position}-{stem[-1]}"
    return f"{stem}-{position}"


@dataclass(frozen=True)
class SampleContext:
    """What the robot was told to do, reduced to CLANT's action code."""

    commanded_action: str

    def __post_init__(self) -> None:
        _check_code(self.commanded_action)

    @classmethod
    def from_description(cls, description: str, arrangement: Sequence[str] | str
                         ) -> SampleContext:
        """From a two-word CLANT description ("push red") and the scene's arrangement."""
        words = description.split()
        if len(words) != 2:
            raise ValueError(f"description must be '<verb> <colour>', got {description!r}")
        return cls(expected_action(words[0], words[1], arrangement))


@dataclass(frozen=True)
class Verdict:
    action_ok: bool          # nearest reference == commanded action
    successful: bool         # action_ok, max_dev_m < SUCCESS_TOL_M and reach >= REACH_MIN
    perfect: bool            # successful and within PERFECT_TOL_M (deviation and reach)
    predicted_action: str    # nearest reference's action code
    max_dev_m: float         # largest palm distance from the commanded reference path (m)
    reach: float             # share of the reference palm path covered within SUCCESS_TOL_M


class ActionJudge(ABC):
    """Contract: judge one generated trajectory (T, 10) in degrees against its command."""

    @abstractmethod
    def judge(self, trajectory: np.ndarray, context: SampleContext) -> Verdict:
        ...


def _check_trajectory(trajectory: np.ndarray, what: str) -> np.ndarray:
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 2 or traj.shape[1] != 10 or traj.shape[0] == 0:
        raise ValueError(f"{what} must have shape (T>0, 10) in degrees, got {traj.shape}")
    if not np.isfinite(traj).all():
        raise ValueError(f"{what} contains NaN or infinite joint values")
    return traj


def hold_last(traj: np.ndarray, length: int) -> np.ndarray:
    """Cut to ``length`` steps or extend by repeating the last frame (the robot holds still)."""
    if len(traj) >= length:
        return traj[:length]
    return np.concatenate([traj, np.repeat(traj[-1:], length - len(traj), axis=0)])


def point_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance (N,) of each point (N, 3) to the polyline through ``path`` (M, 3)."""
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=-1)
    a, b = path[:-1], path[1:]
    d = b - a
    dd = np.einsum("sk,sk->s", d, d)
    rel = points[:, None, :] - a[None]
    # Zero-length segments (the arm standing still) degrade to their start point.
    t = np.where(dd > 0, np.einsum("nsk,sk->ns", rel, d) / np.where(dd > 0, dd, 1.0), 0.0)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * d[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1)


def _resample_by_arc_length(path: np.ndarray, samples: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] <= 0:
        return path[:1]
    s = np.linspace(0.0, arc[-1], samples)
    return np.stack([np.interp(s, arc, path[:, k]) for k in range(3)], axis=-1)


@dataclass(frozen=True)
class PathComparison:
    """Palm-path comparison of one trajectory against one reference's active arm."""

    max_dev_m: float
    reach: float          # coverage within SUCCESS_TOL_M
    reach_perfect: float  # coverage within PERFECT_TOL_M


class KinematicJudge(ActionJudge):
    """Joint-space nearest reference for *which* action, palm FK for *where* the hand went."""

    def __init__(self, references: Mapping[str, np.ndarray]):
        if not references:
            raise ValueError("references is empty; need one trajectory per action code")
        self.references = {_check_code(c): _check_trajectory(t, f"reference {c!r}")
                           for c, t in references.items()}
        self._palms: dict[str, np.ndarray] = {}
        self.active_arm: dict[str, int] = {}
        self._dense: dict[str, np.ndarray] = {}
        for code, traj in self.references.items():
            palms = palm_positions(traj)  # (T, 2, 3)
            moved = np.linalg.norm(np.diff(palms, axis=0), axis=-1).sum(axis=0)
            arm = int(np.argmax(moved))
            self.active_arm[code] = arm
            self._palms[code] = palms[:, arm]
            self._dense[code] = _resample_by_arc_length(palms[:, arm], _REACH_SAMPLES)

    def palm_path(self, code: str) -> np.ndarray:
        """(T, 3) the reference's active palm, metres (x forward, y to the robot's left, z up)."""
        return self._palms[_check_code(code)]

    def active_arm_name(self, code: str) -> str:
        return ARMS[self.active_arm[_check_code(code)]]

    def classify(self, trajectory: np.ndarray) -> tuple[str, dict[str, float]]:
        """Nearest reference code and the RMS joint distance (deg) to every reference."""
        traj = _check_trajectory(trajectory, "trajectory")
        dists = {}
        for code, ref in self.references.items():
            n = max(len(traj), len(ref))
            diff = hold_last(traj, n) - hold_last(ref, n)
            dists[code] = float(np.sqrt(np.mean(np.square(diff))))
        return min(dists, key=dists.__getitem__), dists

    def compare_path(self, trajectory: np.ndarray, code: str) -> PathComparison:
        """Palm deviation and reach of ``trajectory`` against reference ``code``'s stroke."""
        traj = _check_trajectory(trajectory, "trajectory")
        ref_path = self._palms[_check_code(code)]
        stroke = hold_last(traj, len(ref_path))
        pred_path = palm_positions(stroke)[:, self.active_arm[code]]
        max_dev = float(point_to_polyline(pred_path, ref_path).max())
        covered = point_to_polyline(self._dense[code], pred_path)
        return PathComparison(max_dev, float(np.mean(covered <= SUCCESS_TOL_M)),
                              float(np.mean(covered <= PERFECT_TOL_M)))

    def judge(self, trajectory: np.ndarray, context: SampleContext) -> Verdict:
        code = context.commanded_action
        if code not in self.references:
            raise ValueError(f"no reference for commanded action {code!r}; "
                             f"known: {', '.join(self.references)}")
        predicted, _ = self.classify(trajectory)
        path = self.compare_path(trajectory, code)
        action_ok = predicted == code
        successful = action_ok and path.max_dev_m < SUCCESS_TOL_M and path.reach >= REACH_MIN
        perfect = (successful and path.max_dev_m < PERFECT_TOL_M
                   and path.reach_perfect >= REACH_MIN)
        return Verdict(action_ok, successful, perfect, predicted, path.max_dev_m, path.reach)


_ACTION_LINE = re.compile(r"^(\S+)\s+(train|test)\s*$")


def references_from_clant(root: str | Path, verify: bool = False) -> dict[str, np.ndarray]:
    """One reference trajectory (T, 10) per action code, from CLANT's behaviour files.

    Takes the first sample of each action in ``actionstcnoexc.txt``. CLANT repeats one identical
    trajectory per action; ``verify=True`` reads every sample (slower) and raises if not.
    """
    root = Path(root)
    listing = root / "actionstcnoexc.txt"
    if not listing.is_file():
        raise ValueError(f"not a CLANT directory (no actionstcnoexc.txt): {root}")
    refs: dict[str, np.ndarray] = {}
    for index, line in enumerate(listing.read_text().splitlines()):
        match = _ACTION_LINE.match(line)
        if match is None:
            raise ValueError(f"{listing}:{index + 1}: expected '<ACTION> <train|test>', "
                             f"got {line!r}")
        code, split = _check_code(match.group(1)), match.group(2)
        if code in refs and not verify:
            continue
        traj = np.loadtxt(root / f"behavior_{split}" / f"target{index:04d}.txt", ndmin=2)
        if code not in refs:
            refs[code] = _check_trajectory(traj, f"sample {index} ({code})")
        elif traj.shape != refs[code].shape or not np.array_equal(traj, refs[code]):
            raise ValueError(f"sample {index} ({code}) differs from that action's first sample")
    missing = set(ACTION_CODES) - set(refs)
    if missing:
        raise ValueError(f"{listing} lacks action codes: {', '.join(sorted(missing))}")
    return refs
