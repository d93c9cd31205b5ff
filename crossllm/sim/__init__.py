"""Physics judge: NICO's arms, a table and three cubes in MuJoCo (optional dependency ``mujoco``).

``judge_physics(trajectories, samples)`` replays generated joint trajectories and applies the
CrossT5 paper's definitions (successful / perfect, from what the cubes did); ``scene`` builds
the model from NICO's URDF; ``calibration.json`` holds the constants that
``benchmarks/sim_calibrate.py`` derives from CLANT's recorded trajectories.
"""

from crossllm.sim.judge import (JudgeConstants, PhysicsReport, PhysicsSim, PhysicsVerdict,
                                Replay, action_direction, action_position, judge_physics,
                                setpoints, verdict_of)
from crossllm.sim.scene import SceneConstants, build_mjcf, build_model

__all__ = [
    "JudgeConstants", "PhysicsReport", "PhysicsSim", "PhysicsVerdict", "Replay",
    "SceneConstants", "action_direction", "action_position", "build_mjcf", "build_model",
    "judge_physics", "setpoints", "verdict_of",
]
