"""Forward kinematics of NICO's two arms: recorded joint angles -> palm positions.

The chain numbers come from NICO's URDF (``kinematics.urdf`` of the NICO software repository,
Knowledge Technology group, University of Hamburg, CC BY-SA 4.0). They are parsed from the file
when it is available and are also embedded below, so FK works without the file; a test checks
that both agree.

Conventions (checked against the CLANT data and the URDF):

* URDF base frame = the torso link: x forward, y to the robot's left, z up, metres.
* CLANT columns 0-4 are ``r_shoulder_z, r_shoulder_y, r_arm_x, r_elbow_y, r_wrist_z`` and
  columns 5-9 the same ``l_*`` joints. ``l_wrist_x``/``r_wrist_x`` are not recorded and held at 0.
* URDF angle = ``deg2rad(CLANT degrees)``, same sign for every joint. Evidence: every CLANT value
  lies inside ``kinematics.urdf``'s (tightened, mirrored) limits, e.g. ``r_elbow_y`` in
  [-100, 0] deg and ``l_elbow_y`` in [0, 100] deg while the rest pose holds them at -100/+100;
  flipping signs would leave the limits. With this convention the rest pose
  ``0 -20 0 -100 0 | 0 20 0 100 0`` tilts the upper arms slightly back and points the forearms
  forward: palms at x = 0.18 m (in front of the torso), z = 0.59 m (0.2 m below the shoulders),
  y = -0.154 / +0.154 m (mirrored within 1 mm). Negated angles would put the palms behind the
  back (x = -0.07 m). Pushes end further forward, pulls come back, and the palm of PUSH-L /
  PUSH-M / PUSH-R ends at y = +0.20 / +0.02 / -0.17 m: "L" is the robot's own left (+y).
* The "palm position" is the origin of the palm link (``right_palm:11`` / ``left_palm:11``),
  i.e. the point on the unrecorded wrist_x axis. Any point further into the hand would depend
  on wrist_x, which CLANT does not record.
* ``complete.urdf`` gives ``l_wrist_z`` the axis (0 0 -1), ``kinematics.urdf`` (0 0 1). Wrist_z
  only swings the palm origin on its 2.4 cm lever, and judge and reference share one model, so
  we follow ``kinematics.urdf`` (whose tighter limits match CLANT) and note the difference.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

ARMS: tuple[str, str] = ("right", "left")

# URDF joint names per arm, in CLANT column order; the 6th (wrist_x) is not recorded and is
# only needed for its origin, which carries the palm link.
ARM_JOINT_NAMES: dict[str, tuple[str, ...]] = {
    "right": ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z", "r_wrist_x"),
    "left": ("l_shoulder_z", "l_shoulder_y", "l_arm_x", "l_elbow_y", "l_wrist_z", "l_wrist_x"),
}
PALM_LINKS: dict[str, str] = {"right": "right_palm:11", "left": "left_palm:11"}
BASE_LINK = "torso:11"
RECORDED_PER_ARM = 5
REST_POSE_DEG: tuple[float, ...] = (0, -20, 0, -100, 0, 0, 20, 0, 100, 0)


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: origin (parent -> joint frame), axis in the joint frame, limits (rad)."""

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float


Chains = dict[str, tuple[JointSpec, ...]]

# Source: kinematics.urdf from the NICO software repository, Knowledge Technology group,
# University of Hamburg, CC BY-SA 4.0. Chain torso:11 -> {right,left}_palm:11.
EMBEDDED_CHAINS: Chains = {
    "right": (
        JointSpec("r_shoulder_z", (0.026783, -0.049912, 0.748809), (0, 0, -0.20444), (0, 0, 1),
                  -1.308996939, 0.959931088597),
        JointSpec("r_shoulder_y", (0.026211, -0.018056, 0.037), (0, 0, 0.20444), (0, -1, 0),
                  -0.523598775598, 1.7453292519943295),
        JointSpec("r_arm_x", (0.0245, -0.073664, -0.022853), (0, 0, 0), (1, 0, 0),
                  -2.05948851735, 1.51843644924),
        JointSpec("r_elbow_y", (-0.023001, -0.024001, -0.1732), (0, 0, 0), (0, 1, 0),
                  -1.745, 0.0),
        JointSpec("r_wrist_z", (0, 0.0102, -0.12605), (0, 0, 0.028946), (0, 0, 1),
                  -1.396, 1.396),
        JointSpec("r_wrist_x", (0.023416, 0.006052, -0.070337), (-0.433097, 0, 0), (1, 0, 0),
                  0.0, 0.872665),
    ),
    "left": (
        JointSpec("l_shoulder_z", (0.026783, 0.049488, 0.748809), (0, 0, 0.019617), (0, 0, 1),
                  -1.308996939, 0.959931088597),
        JointSpec("l_shoulder_y", (0.022445, 0.022567, 0.037), (0, -0.00445, -0.019538), (0, 1, 0),
                  -1.7453292519943295, 0.523598775598),
        JointSpec("l_arm_x", (0.0245, 0.073663, -0.022853), (0.000683, -0.051282, -0.000035),
                  (1, 0, 0), -1.51843644924, 2.05948851735),
        JointSpec("l_elbow_y", (-0.034583, 0.023066, -0.169859), (0, 0.055976, 0), (0, -1, 0),
                  0.0, 1.745),
        JointSpec("l_wrist_z", (0, -0.010201, -0.12555), (3.141593, 0, 0.028703), (0, 0, 1),
                  -1.396, 1.396),
        JointSpec("l_wrist_x", (0.023416, 0.006052, 0.070837), (0.460941, 0, 0), (1, 0, 0),
                  -0.872665, 0.0),
    ),
}


def default_urdf_path() -> Path:
    """``<repo>/../shared/NICO/kinematics.urdf`` (may not exist; callers check)."""
    return Path(__file__).resolve().parents[2].parent / "shared" / "NICO" / "kinematics.urdf"


def _floats(text: str | None, default: str) -> tuple[float, float, float]:
    values = tuple(float(v) for v in (text or default).split())
    if len(values) != 3:
        raise ValueError(f"expected 3 numbers, got {text!r}")
    return values  # type: ignore[return-value]


def parse_urdf_chains(path: str | Path) -> Chains:
    """Read both arm chains from a NICO URDF and check they really end at the palm links."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"URDF file not found: {path}")
    joints = {j.get("name"): j for j in ET.parse(path).getroot().iter("joint")}
    chains: Chains = {}
    for arm in ARMS:
        specs = []
        parent = BASE_LINK
        for name in ARM_JOINT_NAMES[arm]:
            node = joints.get(name)
            if node is None:
                raise ValueError(f"joint {name!r} missing from {path}")
            # The chain must be contiguous, otherwise the FK below would silently skip links.
            if node.find("parent").get("link") != parent:  # type: ignore[union-attr]
                raise ValueError(f"joint {name!r} in {path} does not follow link {parent!r}")
            parent = node.find("child").get("link")  # type: ignore[union-attr]
            origin, axis, limit = node.find("origin"), node.find("axis"), node.find("limit")
            specs.append(JointSpec(
                name=name,
                xyz=_floats(origin.get("xyz") if origin is not None else None, "0 0 0"),
                rpy=_floats(origin.get("rpy") if origin is not None else None, "0 0 0"),
                axis=_floats(axis.get("xyz") if axis is not None else None, "1 0 0"),
                lower=float(limit.get("lower", "nan")) if limit is not None else float("nan"),
                upper=float(limit.get("upper", "nan")) if limit is not None else float("nan"),
            ))
        if parent != PALM_LINKS[arm]:
            raise ValueError(f"{arm} chain in {path} ends at {parent!r}, not {PALM_LINKS[arm]!r}")
        chains[arm] = tuple(specs)
    return chains


@lru_cache(maxsize=1)
def default_chains() -> Chains:
    """Chains from the shared URDF when present, else the embedded copy of the same numbers."""
    path = default_urdf_path()
    return parse_urdf_chains(path) if path.is_file() else EMBEDDED_CHAINS


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    # URDF convention: fixed-axis roll (x), pitch (y), yaw (z) => R = Rz @ Ry @ Rx.
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _axis_angle(axis: tuple[float, float, float], angles: np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices (T, 3, 3) for one unit axis and T angles."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def arm_palm_positions(angles_rad: np.ndarray, chain: tuple[JointSpec, ...]) -> np.ndarray:
    """Palm-link origin (T, 3) in the torso frame for one arm's recorded angles (T, 5) in rad."""
    steps = angles_rad.shape[0]
    rot = np.broadcast_to(np.eye(3), (steps, 3, 3))
    pos = np.zeros((steps, 3))
    for i, joint in enumerate(chain):
        # Joint frame = parent frame moved by the fixed origin, then rotated about the axis.
        pos = pos + rot @ np.asarray(joint.xyz, dtype=float)
        rot = rot @ _rpy_matrix(joint.rpy)
        if i < angles_rad.shape[1]:
            rot = rot @ _axis_angle(joint.axis, angles_rad[:, i])
    return pos


def palm_positions(joints_deg: np.ndarray, chains: Chains | None = None) -> np.ndarray:
    """Right and left palm positions (T, 2, 3) in metres for CLANT joint angles (T, 10) in deg."""
    joints = np.asarray(joints_deg, dtype=float)
    if joints.ndim != 2 or joints.shape[1] != 2 * RECORDED_PER_ARM:
        raise ValueError(f"joints_deg must have shape (T, 10), got {joints.shape}")
    chains = default_chains() if chains is None else chains
    rad = np.deg2rad(joints)
    right = arm_palm_positions(rad[:, :RECORDED_PER_ARM], chains["right"])
    left = arm_palm_positions(rad[:, RECORDED_PER_ARM:], chains["left"])
    return np.stack([right, left], axis=1)
