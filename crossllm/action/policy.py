"""A step-wise policy over ``CrossModel.execute``, in lerobot's convention.

A live robot or a simulator asks for one joint command per control step. ``ScenePolicy``
plans a whole chunk (the model's horizon) from the command and the current observation,
then hands it out one step at a time; after the chunk it holds the final pose. With
``replan_every=k`` it plans anew from the observation every k steps (closed loop, as ACT's
temporal re-querying; the model itself reads one frame, so re-planning is what lets it see
the scene change).

    policy = ScenePolicy(model, "push the red cube")
    policy.reset()
    while running:
        joints_deg = policy.select_action({"joints": joints_now, "vision": vision_now})
"""
from __future__ import annotations

from typing import Any

import numpy as np


class ScenePolicy:
    """``reset()``, then ``select_action(observation) -> (J,)`` joint command in degrees.

    ``observation``: what ``CrossModel.execute`` takes for one scene: ``(joints_deg, vision)``
    or a mapping with ``joints``/``vision`` (or ``observation.state``/``observation.environment_state``).
    ``replan_every``: None plans once per episode; k >= 1 plans again at every k-th step."""

    def __init__(self, model, command: str, replan_every: int | None = None):
        if replan_every is not None and (not isinstance(replan_every, int) or replan_every < 1):
            raise ValueError(f"replan_every must be None or an int >= 1, got {replan_every!r}")
        if not isinstance(command, str) or not command.strip():
            raise ValueError("command must be a non-empty string, e.g. 'push red'")
        self.model, self.command, self.replan_every = model, command, replan_every
        self.reset()

    def reset(self) -> None:
        """Forget the plan: the next ``select_action`` plans from its observation."""
        self.chunk: np.ndarray | None = None
        self.step = 0  # steps handed out since the chunk was planned
        self.plans = 0

    def plan(self, observation: Any) -> np.ndarray:
        """The (horizon, J) trajectory from this observation (its first row: the observed joints)."""
        self.chunk = self.model.execute([self.command], [observation])[0]
        self.step, self.plans = 0, self.plans + 1
        return self.chunk

    def select_action(self, observation: Any) -> np.ndarray:
        """The next joint command (degrees): step t of the plan is its row t + 1."""
        if self.chunk is None or (self.replan_every is not None and self.step >= self.replan_every):
            self.plan(observation)
        row = min(self.step + 1, len(self.chunk) - 1)  # after the chunk: its final pose, held
        self.step += 1
        return self.chunk[row].copy()
