"""Physics judge: replay NICO joint trajectories in MuJoCo and read what the cubes did.

The paper's definitions (CrossT5), applied to the cube the command names:

* **successful**: the commanded cube moved in the commanded direction by at least
  ``min_move`` (and its displacement lies within ``MAX_ANGLE_DEG`` of that direction), and no
  other cube was touched (no robot contact during the replay, and moved less than
  ``OTHER_MOVE_EPS``, which also catches a cube knocked by the commanded one);
* **perfect**: successful, and the commanded cube moved at least as far along the commanded
  direction as the recorded trajectory of that action moves it in the same simulator
  (``reference_move[action]``, less ``PERFECT_TOL`` / ``PERFECT_REL_TOL`` of slack for
  the contact dynamics' sensitivity).

Directions (kinematics.py's frame: x forward, y to the robot's left): PUSH +x (away from the
robot), PULL -x, SLIDE-*-L +y, SLIDE-*-R -y.

Replay ("control rate"): CLANT frame k is the setpoint at t = k * STEP_S (10 Hz); between frames
the setpoint is linearly interpolated and sent to the joints' position servos every physics step
(TIMESTEP = 2 ms, i.e. 500 Hz); after the last frame the arm holds it for SETTLE_S so the cubes
come to rest before they are read. A trajectory of T frames therefore runs
(T - 1) * STEP_S + SETTLE_S simulated seconds. Joint setpoints are clipped to the URDF limits.

``min_move`` and ``reference_move`` come from calibration.json (benchmarks/sim_calibrate.py
derives them by replaying the 12 recorded trajectories here).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from crossllm.data.types import POSITIONS
from crossllm.sim.scene import (CALIBRATION_FILE, TIMESTEP, SceneConstants,
                                SceneIndex, build_model, mujoco)

STEP_S = 0.1          # seconds per CLANT frame (10 Hz)
SETTLE_S = 1.0        # hold the last frame this long before reading the cubes
MAX_ANGLE_DEG = 45.0  # the commanded cube's displacement must lie within this of the direction
OTHER_MOVE_EPS = 0.005  # m: another cube moved further than this counts as touched
# Slack on "at least as far as the recorded motion": contact outcomes are sensitive (a 1e-5 m
# change of the table height shifts a push's end by ~2 mm), so a generated trajectory equal to
# the recording up to rounding must not lose "perfect" to that noise: 2 mm or 5 % of the
# reference move, whichever is larger.
PERFECT_TOL = 0.002
PERFECT_REL_TOL = 0.05

DIRECTIONS: dict[str, tuple[float, float]] = {
    "PUSH": (1.0, 0.0), "PULL": (-1.0, 0.0), "L": (0.0, 1.0), "R": (0.0, -1.0)}


def action_direction(code: str) -> np.ndarray:
    """Unit xy direction the action moves its cube: PUSH-M -> (1, 0), SLIDE-L-R -> (0, -1)."""
    parts = code.split("-")
    key = parts[2] if parts[0] == "SLIDE" else parts[0]
    if key not in DIRECTIONS or parts[1] not in POSITIONS:
        raise ValueError(f"unknown action code {code!r}")
    return np.array(DIRECTIONS[key])


def action_position(code: str) -> int:
    """Index (0 = L, 1 = M, 2 = R) of the cube an action code manipulates."""
    return POSITIONS.index(code.split("-")[1])


@dataclass(frozen=True)
class Replay:
    """What one replay did to the three cubes (index 0/1/2 = positions L/M/R)."""

    displacement: np.ndarray  # (3, 3) final minus initial cube centre, metres
    touched: np.ndarray       # (3,) bool: the robot touched the cube at some physics step
    sim_seconds: float


@dataclass(frozen=True)
class PhysicsVerdict:
    action: str                 # the commanded action code
    successful: bool
    perfect: bool
    move: float                 # commanded cube's displacement along the commanded direction (m)
    reference_move: float       # the recorded trajectory's move for this action (m)
    moved: dict[str, tuple[float, float]]  # position -> (dx, dy) of every cube (m)
    touched: dict[str, bool]    # position -> robot contact
    colours: dict[str, str] = field(default_factory=dict)  # position -> colour, when known
    # The action's own recording moves its cube at least min_move here; where it does not
    # (PULL-L, PULL-R in the current scene), this action's verdicts say little.
    reference_ok: bool = True


@dataclass
class PhysicsReport:
    verdicts: list[PhysicsVerdict]
    seconds: float = 0.0

    @property
    def successful_rate(self) -> float:
        return float(np.mean([v.successful for v in self.verdicts])) if self.verdicts else 0.0

    @property
    def perfect_rate(self) -> float:
        return float(np.mean([v.perfect for v in self.verdicts])) if self.verdicts else 0.0

    def per_action(self) -> dict[str, dict[str, float]]:
        """action -> {n, successful, perfect, mean_move}."""
        table: dict[str, dict[str, float]] = {}
        for code in sorted({v.action for v in self.verdicts}):
            vs = [v for v in self.verdicts if v.action == code]
            table[code] = {"n": len(vs),
                           "successful": float(np.mean([v.successful for v in vs])),
                           "perfect": float(np.mean([v.perfect for v in vs])),
                           "mean_move": float(np.mean([v.move for v in vs])),
                           "reference_ok": all(v.reference_ok for v in vs)}
        return table

    def metrics(self) -> dict:
        return {"successful": self.successful_rate, "perfect": self.perfect_rate,
                "n": len(self.verdicts), "seconds": self.seconds,
                "per_action": self.per_action()}

    def format_table(self) -> str:
        lines = [f"{'action':<10} {'n':>4} {'success':>8} {'perfect':>8} {'move cm':>8}"]
        for code, row in self.per_action().items():
            flag = "" if row["reference_ok"] else "  (its recording fails here too)"
            lines.append(f"{code:<10} {row['n']:>4d} {row['successful']:>8.2f} "
                         f"{row['perfect']:>8.2f} {100 * row['mean_move']:>8.2f}{flag}")
        lines.append(f"{'all':<10} {len(self.verdicts):>4d} {self.successful_rate:>8.2f} "
                     f"{self.perfect_rate:>8.2f}")
        return "\n".join(lines)


def _check(traj: np.ndarray) -> np.ndarray:
    t = np.asarray(traj, dtype=float)
    if t.ndim != 2 or t.shape[1] != 10 or len(t) == 0 or not np.isfinite(t).all():
        raise ValueError(f"trajectory must be finite with shape (T>0, 10) in degrees, got {t.shape}")
    return t


def setpoints(traj_deg: np.ndarray, model: mujoco.MjModel) -> np.ndarray:
    """Per-physics-step joint setpoints (n, 10) in rad: frames at STEP_S, linear in between,
    held for SETTLE_S after the last frame, clipped to the actuators' (URDF) ranges."""
    traj = np.deg2rad(_check(traj_deg))
    duration = (len(traj) - 1) * STEP_S + SETTLE_S
    n = int(round(duration / TIMESTEP))
    frame = np.minimum(np.arange(1, n + 1) * TIMESTEP / STEP_S, len(traj) - 1)
    lo = np.floor(frame).astype(int)
    hi = np.minimum(lo + 1, len(traj) - 1)
    w = (frame - lo)[:, None]
    ctrl = (1 - w) * traj[lo] + w * traj[hi]
    rng = model.actuator_ctrlrange
    return np.clip(ctrl, rng[:, 0], rng[:, 1])


class PhysicsSim:
    """One compiled scene; ``replay`` runs a trajectory from the rest of the scene's cubes."""

    def __init__(self, constants: SceneConstants | None = None, urdf: str | Path | None = None):
        self.constants = constants or SceneConstants.load()
        self.model = build_model(self.constants, urdf)
        self.index = SceneIndex.of(self.model)
        self.data = mujoco.MjData(self.model)

    def replay(self, traj_deg: np.ndarray,
               cube_xy: dict[str, tuple[float, float]] | None = None) -> Replay:
        """Run one trajectory; ``cube_xy`` moves cubes away from their calibrated places."""
        m, d, ix = self.model, self.data, self.index
        ctrl = setpoints(traj_deg, m)
        mujoco.mj_resetData(m, d)
        d.qpos[ix.arm_qpos] = ctrl[0]
        d.ctrl[:] = ctrl[0]
        start = np.zeros((3, 3))
        for k, p in enumerate(POSITIONS):
            centre = self.constants.cube_centre(p)
            if cube_xy and p in cube_xy:
                centre[:2] = cube_xy[p]
            a = ix.cube_qpos[k]
            d.qpos[a:a + 3] = centre
            d.qpos[a + 3:a + 7] = (1, 0, 0, 0)
            start[k] = centre
        mujoco.mj_forward(m, d)
        touched = np.zeros(3, dtype=bool)
        sensor = ix.touch_sensor
        for k in range(len(ctrl)):
            d.ctrl[:] = ctrl[k]
            mujoco.mj_step(m, d)
            touched |= d.sensordata[sensor] > 0
        end = np.stack([d.qpos[a:a + 3] for a in ix.cube_qpos])
        return Replay(end - start, touched, len(ctrl) * TIMESTEP)


@dataclass(frozen=True)
class JudgeConstants:
    """Threshold and per-action reference moves (from calibration.json)."""

    min_move: float
    reference_move: dict[str, float]

    @classmethod
    def load(cls, path: str | Path | None = None) -> JudgeConstants:
        data = json.loads(Path(path or CALIBRATION_FILE).read_text())
        return cls(float(data["min_move"]), {k: float(v) for k, v in data["reference_move"].items()})


def verdict_of(replay: Replay, action: str, constants: JudgeConstants,
               colours: Sequence[str] | None = None) -> PhysicsVerdict:
    """Apply the paper's definitions to one replay of a trajectory commanded ``action``."""
    k = action_position(action)
    direction = action_direction(action)
    dxy = replay.displacement[:, :2]
    move = float(dxy[k] @ direction)
    norm = float(np.linalg.norm(dxy[k]))
    in_direction = move >= constants.min_move and move >= np.cos(np.radians(MAX_ANGLE_DEG)) * norm
    others = [j for j in range(3) if j != k]
    others_clean = all(not replay.touched[j] and np.linalg.norm(dxy[j]) < OTHER_MOVE_EPS
                       for j in others)
    successful = bool(in_direction and others_clean)
    reference = constants.reference_move.get(action, float("nan"))
    slack = max(PERFECT_TOL, PERFECT_REL_TOL * abs(reference))
    perfect = bool(successful and move >= reference - slack)
    return PhysicsVerdict(
        action=action, successful=successful, perfect=perfect, move=move,
        reference_move=reference,
        moved={p: (float(dxy[j, 0]), float(dxy[j, 1])) for j, p in enumerate(POSITIONS)},
        touched={p: bool(replay.touched[j]) for j, p in enumerate(POSITIONS)},
        colours=dict(zip(POSITIONS, colours)) if colours is not None else {},
        reference_ok=bool(reference >= constants.min_move))


def judge_physics(trajectories: Sequence[np.ndarray], samples: Sequence,
                  sim: PhysicsSim | None = None,
                  constants: JudgeConstants | None = None) -> PhysicsReport:
    """Judge generated trajectories (each (T, 10) degrees) against their samples' commands.

    ``samples``: CLANT ``ActionSample`` objects (their ``action`` is the commanded action code
    and ``arrangement`` names the cubes' colours) or plain action codes ("PUSH-L").
    """
    if len(trajectories) != len(samples):
        raise ValueError(f"{len(trajectories)} trajectories but {len(samples)} samples")
    sim = sim or PhysicsSim()
    constants = constants or JudgeConstants.load()
    start = time.perf_counter()
    verdicts = []
    for traj, sample in zip(trajectories, samples):
        action = sample if isinstance(sample, str) else sample.action
        colours = None if isinstance(sample, str) else getattr(sample, "arrangement", None)
        verdicts.append(verdict_of(sim.replay(traj), action, constants, colours))
    return PhysicsReport(verdicts, time.perf_counter() - start)


def verdicts_json(report: PhysicsReport) -> list[dict]:
    """The verdicts as plain dicts (for writing next to other evaluation outputs)."""
    return [asdict(v) for v in report.verdicts]
