"""Command following without a kinematic judge: which recorded motion is a trajectory nearest to?

For a data set of any shape (``crossllm/data/shaped.py``, your robot's recordings), each
action code's recorded joint trajectory is the reference; a generated trajectory is
classified as the action whose reference, held at its final pose to the same length, has the
smallest mean absolute joint difference. Command following then asks, per test scene, whether
"<verb> <colour>" gives the motion of the object of that colour: the sample's own object, and
the next object along (a command the scene was never recorded with).
"""
from __future__ import annotations

import numpy as np

from crossllm.data import POSITIONS


def nearest_action(trajectory: np.ndarray, references: dict[str, np.ndarray]) -> str:
    """The action code of ``references`` (code -> (T, J) degrees) nearest to ``trajectory``."""
    def gap(ref: np.ndarray) -> float:
        held = np.concatenate([ref, np.repeat(ref[-1:], max(0, len(trajectory) - len(ref)), 0)])[:len(trajectory)]
        return float(np.abs(held - trajectory).mean())

    return min(references, key=lambda code: gap(references[code]))


def same_verb_at(action: str, position: int) -> str:
    """The code of the same verb done to the object at ``position`` ("PUSH-L" -> "PUSH-M", "LIFT-0" -> "LIFT-2")."""
    parts = action.split("-")
    parts[1] = str(position) if parts[1].isdigit() else POSITIONS[position]
    return "-".join(parts)


def nearest_command_following(model, dataset, split: str = "test") -> dict[str, float]:
    """``{"n", "own", "other"}``: shares of ``split``'s samples whose executed trajectory is nearest
    to the commanded object's recorded motion, for the sample's own object and the next one."""
    references: dict[str, np.ndarray] = {}
    for s in dataset.split("train"):
        references.setdefault(s.action, s.joints)
    samples = dataset.split(split)
    own = other = 0
    for s in samples:
        k = s.position_index
        j = (k + 1) % len(s.arrangement)
        verb = s.verb.replace("-", " ")
        out = model.execute([f"{verb} {s.arrangement[k]}", f"{verb} {s.arrangement[j]}"],
                            [(s.joints[0], s.vision[0])] * 2)
        own += nearest_action(out[0], references) == s.action
        other += nearest_action(out[1], references) == same_verb_at(s.action, j)
    return {"n": len(samples), "own": own / len(samples), "other": other / len(samples)}
