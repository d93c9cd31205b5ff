"""A CLANT-shaped synthetic data set, for tests and for running without the real data.

Structure copied from CLANT (checked against the published files): 6 colours
and 4 verbs with one synonym each, 120 arrangements (every ordered choice of
3 of the 6 colours) x 12 actions = 1440 samples, a 3:1 train/test split,
episode lengths per action as in CLANT and one fixed joint trajectory per
action. Vision is a fixed random linear map of the scene and the arm state,
so a model can only describe a sample correctly by reading both.
"""

from __future__ import annotations

import itertools

import numpy as np

from .types import POSITIONS, ActionDataset, ActionSample

# Canonical colour -> synonym, in CLANT's arrangement order (red+green+blue first).
COLOUR_SYNONYMS: dict[str, str] = {
    "red": "scarlet",
    "green": "harlequin",
    "blue": "azure",
    "yellow": "blonde",
    "cyan": "greenish-blue",
    "violet": "purple",
}
COLOURS: tuple[str, ...] = tuple(COLOUR_SYNONYMS)
VERB_SYNONYMS: dict[str, str] = {
    "push": "move-up",
    "pull": "move-down",
    "slide-to-left": "move-sideways-to-left",
    "slide-to-right": "move-sideways-to-right",
}
# The 12 actions in CLANT's order within one arrangement, with CLANT's episode
# length (time steps) for each; the lengths are the same for every sample.
ACTION_LENGTHS: dict[str, int] = {
    "PUSH-L": 60, "PULL-L": 60, "SLIDE-L-L": 85, "SLIDE-L-R": 40,
    "PUSH-M": 60, "PULL-M": 40, "SLIDE-M-L": 40, "SLIDE-M-R": 40,
    "PUSH-R": 60, "PULL-R": 50, "SLIDE-R-L": 40, "SLIDE-R-R": 85,
}
ACTIONS: tuple[str, ...] = tuple(ACTION_LENGTHS)
# NICO's rest pose: right arm (shoulder_z, shoulder_y, arm_x, elbow_y, wrist_z), then left arm.
REST_POSE = np.array([0, -20, 0, -100, 0, 0, 20, 0, 100, 0], dtype=np.float64)
# Per-feature spread of CLANT's vision features: its channel groups 0-9 and
# 20-29 vary about twice as much as 10-19.
_VISION_SCALE = np.repeat([11.0, 5.0, 11.0], 10)
_VISION_NOISE = 0.03  # in units of _VISION_SCALE; frame-to-frame jitter of the real features

# Simple English/German pairs for the translation task, cycled over samples.
SENTENCE_PAIRS: tuple[tuple[str, str], ...] = (
    ("The house is small.", "Das Haus ist klein."),
    ("The cat sleeps on the sofa.", "Die Katze schlaeft auf dem Sofa."),
    ("I drink a cup of tea.", "Ich trinke eine Tasse Tee."),
    ("The weather is nice today.", "Das Wetter ist heute schoen."),
    ("We are going to the station.", "Wir gehen zum Bahnhof."),
    ("My brother reads a book.", "Mein Bruder liest ein Buch."),
    ("The children play in the garden.", "Die Kinder spielen im Garten."),
    ("Where is the library?", "Wo ist die Bibliothek?"),
    ("The train arrives at eight.", "Der Zug kommt um acht an."),
    ("She works in a hospital.", "Sie arbeitet in einem Krankenhaus."),
    ("The door is open.", "Die Tuer ist offen."),
    ("I like apples and bread.", "Ich mag Aepfel und Brot."),
    ("The water is cold.", "Das Wasser ist kalt."),
    ("He writes a letter to his mother.", "Er schreibt einen Brief an seine Mutter."),
    ("The shop closes at six.", "Das Geschaeft schliesst um sechs."),
    ("We have a new car.", "Wir haben ein neues Auto."),
    ("The dog runs in the park.", "Der Hund laeuft im Park."),
    ("Thank you for your help.", "Danke fuer Ihre Hilfe."),
    ("The meeting starts tomorrow.", "Die Sitzung beginnt morgen."),
    ("The city has many bridges.", "Die Stadt hat viele Bruecken."),
    ("I am learning German.", "Ich lerne Deutsch."),
    ("The window is closed.", "Das Fenster ist geschlossen."),
    ("My father cooks dinner.", "Mein Vater kocht das Abendessen."),
    ("The sun is shining.", "Die Sonne scheint."),
    ("The book is on the table.", "Das Buch liegt auf dem Tisch."),
    ("She buys fresh fruit.", "Sie kauft frisches Obst."),
    ("The road is long.", "Die Strasse ist lang."),
    ("We eat lunch at noon.", "Wir essen zu Mittag um zwoelf."),
    ("The teacher explains the lesson.", "Der Lehrer erklaert die Lektion."),
    ("It is raining in the mountains.", "Es regnet in den Bergen."),
    ("The river flows to the sea.", "Der Fluss fliesst ins Meer."),
    ("I need a new phone.", "Ich brauche ein neues Telefon."),
    ("The museum is very old.", "Das Museum ist sehr alt."),
    ("Our friends visit us on Sunday.", "Unsere Freunde besuchen uns am Sonntag."),
    ("The milk is in the fridge.", "Die Milch ist im Kuehlschrank."),
    ("He plays the piano well.", "Er spielt gut Klavier."),
    ("The flowers are red.", "Die Blumen sind rot."),
    ("The bus is late again.", "Der Bus ist wieder spaet."),
    ("I open the box.", "Ich oeffne die Kiste."),
    ("The robot moves the cube.", "Der Roboter bewegt den Wuerfel."),
)


def make_synthetic(
    seed: int = 0,
    n_arrangements: int = 120,
    vision_noise: float = _VISION_NOISE,
) -> ActionDataset:
    """Generate a CLANT-like data set (deterministic for a given seed).

    n_arrangements=120 uses every arrangement, in CLANT's order; fewer picks a
    seeded subset (n_arrangements=4 gives 48 samples for unit tests). Within
    each group of 4 consecutive arrangements every action is test exactly once,
    as in CLANT, so multiples of 4 give an exact 3:1 split.
    """
    all_arrangements = list(itertools.permutations(COLOURS, len(POSITIONS)))
    if not 1 <= n_arrangements <= len(all_arrangements):
        raise ValueError(f"n_arrangements must be in 1..{len(all_arrangements)}, got {n_arrangements}")
    # Independent streams so e.g. the vision map does not change with n_arrangements.
    map_rng, pick_rng, split_rng, noise_rng = (np.random.default_rng([seed, k]) for k in range(4))
    picked = sorted(pick_rng.choice(len(all_arrangements), n_arrangements, replace=False))
    arrangements = [all_arrangements[i] for i in picked]
    vision_map = _VisionMap(map_rng)
    trajectories = {a: action_trajectory(a) for a in ACTIONS}

    train: list[ActionSample] = []
    test: list[ActionSample] = []
    for block in range(0, n_arrangements, 4):
        test_slot = split_rng.integers(0, 4, size=len(ACTIONS))  # which arrangement of the block
        for offset, arrangement in enumerate(arrangements[block : block + 4]):
            for k, action in enumerate(ACTIONS):
                index = len(ACTIONS) * (block + offset) + k
                split = "test" if test_slot[k] == offset else "train"
                joints = trajectories[action]
                sentence, translation = SENTENCE_PAIRS[index % len(SENTENCE_PAIRS)]
                sample = ActionSample(
                    index=index,
                    split=split,
                    joints=joints.copy(),
                    vision=vision_map(arrangement, joints, noise_rng, vision_noise),
                    descriptions=describe(action, arrangement),
                    sentence=sentence,
                    translation=translation,
                    action=action,
                    arrangement=arrangement,
                )
                (test if split == "test" else train).append(sample)
    return ActionDataset(
        train=train, test=test, name="synthetic", root=None,
        meta={"split_scheme": "published", "seed": seed, "n_arrangements": n_arrangements},
    )


def action_verb(action: str) -> str:
    """CLANT's verb for an action code: PUSH-x push, PULL-x pull, SLIDE-x-L slide-to-left."""
    parts = action.split("-")
    if parts[0] == "SLIDE":
        return "slide-to-left" if parts[2] == "L" else "slide-to-right"
    return parts[0].lower()


def describe(action: str, arrangement: tuple[str, ...]) -> list[str]:
    """The 4 CLANT variants: (verb, verb synonym) x (colour, colour synonym), verb varying fastest."""
    verb = action_verb(action)
    colour = arrangement[POSITIONS.index(action.split("-")[1])]
    return [
        f"{v} {c}"
        for c in (colour, COLOUR_SYNONYMS[colour])
        for v in (verb, VERB_SYNONYMS[verb])
    ]


def action_trajectory(action: str) -> np.ndarray:
    """(T, 10) float32 joint angles: rest, reach the cube, act, hold.

    One arm acts, like in CLANT: the robot's left arm for the left cube, the
    right arm for the others; slides push from the far side, so a slide to
    the left uses the right arm and a slide to the right the left arm. Offsets
    are in the right arm's frame; the left arm's joints mirror (negate) them.
    """
    parts = action.split("-")
    kind, position = parts[0], parts[1]
    if kind == "SLIDE":
        arm = "right" if parts[2] == "L" else "left"
    else:
        arm = "left" if position == "L" else "right"
    # Yaw towards the cube: larger for cubes further from the acting arm.
    near_to_far = ("R", "M", "L") if arm == "right" else ("L", "M", "R")
    yaw = 5.0 + 20.0 * near_to_far.index(position)
    #                      shoulder_z  shoulder_y  arm_x  elbow_y  wrist_z
    reach = np.array([yaw, 35.0, 5.0, 40.0, 0.0])
    if kind == "PUSH":  # reach, then extend forward through the cube
        final = reach + [0.0, 25.0, 0.0, 30.0, 0.0]
        keys = [reach, final]
    elif kind == "PULL":  # reach beyond the cube with the wrist turned, then draw back
        far = reach + [0.0, 25.0, 0.0, 30.0, 50.0]
        keys = [far, far - [0.0, 35.0, 0.0, 40.0, 0.0]]
    else:  # sweep the shoulder sideways, away from the acting arm
        keys = [reach, reach + [20.0, 0.0, 0.0, 0.0, 0.0]]
    sign, cols = (1.0, slice(0, 5)) if arm == "right" else (-1.0, slice(5, 10))
    poses = [REST_POSE.copy()]
    for offset in keys:
        pose = REST_POSE.copy()
        pose[cols] += sign * offset
        poses.append(pose)
    # Keyframe times: rest held briefly, reach, act, then the final pose held.
    times = np.array([0.0, 0.1, 0.55, 0.9, 1.0])
    poses = [poses[0], poses[0], *poses[1:], poses[-1]]
    t = np.linspace(0.0, 1.0, ACTION_LENGTHS[action])
    out = np.empty((len(t), len(REST_POSE)))
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = (t - times[seg]) / (times[seg + 1] - times[seg])
    smooth = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # minimum-jerk profile
    for i, (s, w) in enumerate(zip(seg, smooth)):
        out[i] = poses[s] + w * (poses[s + 1] - poses[s])
    return np.clip(out, -100.0, 100.0).astype(np.float32)


class _VisionMap:
    """Fixed random linear map: (scene one-hot, arm state) -> 30 features.

    Scene = one-hot colour per cube position (3 x 6); arm state = joint
    offsets from rest in units of 60 degrees. Each feature gets unit variance
    from each term, then CLANT's per-feature scale and an offset.
    """

    def __init__(self, rng: np.random.Generator, n_features: int = 30):
        n_scene = len(POSITIONS) * len(COLOURS)
        self.scene = rng.normal(0.0, 1.0 / np.sqrt(len(POSITIONS)), (n_scene, n_features))
        self.arm = rng.normal(0.0, 1.0 / np.sqrt(len(REST_POSE)), (len(REST_POSE), n_features))
        self.offset = rng.normal(0.0, 0.4, n_features)

    def __call__(
        self, arrangement: tuple[str, ...], joints: np.ndarray, rng: np.random.Generator, noise: float
    ) -> np.ndarray:
        scene = np.zeros(len(POSITIONS) * len(COLOURS))
        for p, colour in enumerate(arrangement):
            scene[p * len(COLOURS) + COLOURS.index(colour)] = 1.0
        arm = (joints.astype(np.float64) - REST_POSE) / 60.0
        unit = scene @ self.scene + arm @ self.arm + self.offset
        unit = unit + rng.normal(0.0, noise, unit.shape)
        return (unit * _VISION_SCALE).astype(np.float32)
