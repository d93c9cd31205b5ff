"""NICO's two arms, a table and three cubes as a MuJoCo model, built from NICO's URDF.

Frames and units follow ``crossllm/evaluation/kinematics.py``: the world frame is the URDF's
torso frame (x forward, y to the robot's left, z up, metres); CLANT's 10 columns are
``r_shoulder_z, r_shoulder_y, r_arm_x, r_elbow_y, r_wrist_z`` then the same ``l_*`` joints, in
degrees, and URDF angle = ``deg2rad(CLANT)``.

What comes from the URDF (``kinematics.urdf``, the file kinematics.py reads): every joint's
origin (xyz, rpy), axis and limits, every link's mass, centre of mass and inertia. Only the
two arm subtrees (``r_shoulder_z`` / ``l_shoulder_z`` and everything below, hands included)
are built; the torso is fixed to the world, legs and head are left out (they never reach the
table). The 10 recorded joints are hinges driven by position actuators; every other joint of
the subtree (``*_wrist_x`` and the fingers, not recorded by CLANT) is rigid at 0 rad, as in
kinematics.py.

Geometry: the URDF's meshes are not available, so every link is a primitive sized from the
URDF itself: a capsule from the link's origin to each child joint's origin (the link's length;
a leaf link - a fingertip - reaches to twice its centre of mass), with a radius per link kind
(``LINK_RADII``, NICO's arm and finger thicknesses); the palm is the box spanning its origin
and its finger bases, padded by ``PALM_PAD``. Robot geoms collide with the cubes only (not with
each other, the torso or the table), so a generated trajectory that dips into the table is not
stopped there; cubes collide with the table, each other and the robot.

Everything scene-specific (cube edge, table height, cube centres) comes from
``calibration.json``, written by ``benchmarks/sim_calibrate.py`` (see there for how each
number was chosen).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from crossllm.data.types import POSITIONS
from crossllm.evaluation.kinematics import ARM_JOINT_NAMES, default_urdf_path

try:  # the physics judge is optional: everything else in crossllm works without MuJoCo
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised only without mujoco
    raise ImportError("crossllm.sim needs MuJoCo: pip install mujoco") from exc

# The 10 actuated joints in CLANT column order (right arm, then left arm), wrist_x excluded.
ACTUATED_JOINTS: tuple[str, ...] = ARM_JOINT_NAMES["right"][:5] + ARM_JOINT_NAMES["left"][:5]
ARM_ROOT_JOINTS = ("r_shoulder_z", "l_shoulder_z")
TORSO_LINK = "torso:11"
CALIBRATION_FILE = Path(__file__).with_name("calibration.json")

# Capsule radii (m) per link kind, matched on the URDF link name. NICO is a ~1 m child-sized
# robot: its arm shells are 4-5 cm thick, its fingers ~1.4 cm.
LINK_RADII: dict[str, float] = {
    "shoulder": 0.02, "collarbone": 0.02, "upper_arm": 0.025, "lower_arm": 0.022,
    "wrist": 0.018, "finger_segment": 0.007, "fingertip": 0.007,
}
PALM_PAD = 0.01  # palm box = bounding box of its origin and finger bases, plus 1 cm each side

# Physics step 2 ms (implicitfast integrator). The replay (crossllm/sim/judge.py) plays one
# CLANT frame every STEP_S = 0.1 s, setpoints linearly interpolated between frames and sent to
# the servos every physics step.
TIMESTEP = 0.002
# Position servo per joint: kp (N m / rad), critically damped, torque limited to the URDF
# effort (30); joint armature (reflected rotor inertia of NICO's geared servos) keeps the tiny
# link inertias stable at this gain. Gravity is compensated (gravcomp) as a servo's integral term
# does, so the arm follows its setpoints within a fraction of a degree.
KP = 60.0
ARMATURE = 0.01
CUBE_MASS = 0.05           # kg: a 5 cm wooden cube
CUBE_FRICTION = 0.6        # sliding friction of cube-table and cube-hand contacts
SOLREF = "0.005 1"         # stiffer contacts than MuJoCo's default (0.02): little penetration


@dataclass(frozen=True)
class SceneConstants:
    """The calibrated scene: cube edge, table-top height and the three cube centres (x, y)."""

    cube_size: float
    table_height: float
    cube_xy: dict[str, tuple[float, float]]

    @classmethod
    def load(cls, path: str | Path | None = None) -> SceneConstants:
        data = json.loads(Path(path or CALIBRATION_FILE).read_text())
        return cls(float(data["cube_size"]), float(data["table_height"]),
                   {p: (float(v[0]), float(v[1])) for p, v in data["cube_xy"].items()})

    def cube_centre(self, position: str) -> np.ndarray:
        x, y = self.cube_xy[position]
        return np.array([x, y, self.table_height + self.cube_size / 2])


def _floats(text: str | None, default: str = "0 0 0") -> list[float]:
    return [float(v) for v in (text or default).split()]


def rpy_to_quat(rpy: list[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw -> MuJoCo quaternion (w, x, y, z): R = Rz Ry Rx."""
    r, p, y = (v / 2 for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _radius(link: str) -> float:
    for kind in sorted(LINK_RADII, key=len, reverse=True):  # "finger_segment" before "wrist"...
        if kind in link:
            return LINK_RADII[kind]
    return 0.02


def _link_geoms(body: ET.Element, link: ET.Element, child_origins: list[np.ndarray],
                com: np.ndarray) -> None:
    name = link.get("name")
    common = {"contype": "4", "conaffinity": "2", "friction": f"{CUBE_FRICTION} 0.005 0.0001",
              "solref": SOLREF, "rgba": "0.75 0.75 0.75 1", "group": "1"}
    if "palm" in name:
        pts = np.stack([np.zeros(3), *child_origins])
        lo, hi = pts.min(0) - PALM_PAD, pts.max(0) + PALM_PAD
        ET.SubElement(body, "geom", name=f"{name}_box", type="box", pos=_fmt((lo + hi) / 2),
                      size=_fmt((hi - lo) / 2), mass="0", **common)
        return
    ends = child_origins or [2 * com]
    for k, end in enumerate(ends):
        if np.linalg.norm(end) < 1e-4:
            continue
        ET.SubElement(body, "geom", name=f"{name}_cap{k}", type="capsule",
                      fromto=_fmt([0, 0, 0, *end]), size=_fmt([_radius(name)]), mass="0", **common)


def _arm_body(parent: ET.Element, joint: ET.Element, by_parent: dict[str, list[ET.Element]],
              links: dict[str, ET.Element]) -> None:
    child = joint.find("child").get("link")
    origin = joint.find("origin")
    body = ET.SubElement(parent, "body", name=child,
                         pos=_fmt(_floats(origin.get("xyz") if origin is not None else None)),
                         quat=_fmt(rpy_to_quat(_floats(origin.get("rpy")
                                                       if origin is not None else None))),
                         gravcomp="1")
    link = links[child]
    inertial = link.find("inertial")
    com = np.zeros(3)
    if inertial is not None:
        com = np.array(_floats(inertial.find("origin").get("xyz")))
        i = inertial.find("inertia").attrib
        ET.SubElement(body, "inertial", pos=_fmt(com), mass=inertial.find("mass").get("value"),
                      fullinertia=_fmt([i[k] for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]))
    name = joint.get("name")
    if name in ACTUATED_JOINTS:
        limit = joint.find("limit")
        ET.SubElement(body, "joint", name=name, type="hinge",
                      axis=_fmt(_floats(joint.find("axis").get("xyz"), "1 0 0")),
                      range=f"{limit.get('lower')} {limit.get('upper')}",  # verbatim
                      armature=str(ARMATURE), limited="true")
    children = by_parent.get(child, [])
    origins = [np.array(_floats(j.find("origin").get("xyz"))) for j in children]
    _link_geoms(body, link, origins, com)
    for j in children:
        _arm_body(body, j, by_parent, links)


def build_mjcf(constants: SceneConstants, urdf: str | Path | None = None) -> str:
    """The scene as an MJCF string."""
    path = Path(urdf) if urdf is not None else default_urdf_path()
    if not path.is_file():
        raise ValueError(f"NICO URDF not found: {path}")
    root = ET.parse(path).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    joints = {j.get("name"): j for j in root.iter("joint")}
    by_parent: dict[str, list[ET.Element]] = {}
    for j in joints.values():
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
    missing = [n for n in ACTUATED_JOINTS if n not in joints]
    if missing:
        raise ValueError(f"{path} lacks joints {missing}")

    mj = ET.Element("mujoco", model="nico_table_cubes")
    ET.SubElement(mj, "compiler", angle="radian", balanceinertia="true", boundmass="1e-5",
                  boundinertia="1e-10")
    ET.SubElement(mj, "option", timestep=str(TIMESTEP), integrator="implicitfast",
                  cone="elliptic", impratio="10")
    world = ET.SubElement(mj, "worldbody")
    ET.SubElement(world, "light", pos="0.3 0 2", dir="0 0 -1")
    s, h = constants.cube_size, constants.table_height
    # Table: a 0.6 x 0.9 m top slab from x = 0.1 m (it starts under the resting hands).
    ET.SubElement(world, "geom", name="table", type="box", pos=_fmt([0.4, 0, h - 0.01]),
                  size="0.3 0.45 0.01", contype="1", conaffinity="2", rgba="0.55 0.4 0.25 1",
                  friction=f"{CUBE_FRICTION} 0.005 0.0001", solref=SOLREF)
    torso = ET.SubElement(world, "body", name=TORSO_LINK)
    for root_joint in ARM_ROOT_JOINTS:
        _arm_body(torso, joints[root_joint], by_parent, links)
    colours = {"L": "0.9 0.1 0.1 1", "M": "0.1 0.8 0.1 1", "R": "0.1 0.2 0.9 1"}
    for p in POSITIONS:
        cube = ET.SubElement(world, "body", name=f"cube_{p}", pos=_fmt(constants.cube_centre(p)))
        ET.SubElement(cube, "freejoint", name=f"cube_{p}")
        ET.SubElement(cube, "geom", name=f"cube_{p}", type="box", size=_fmt([s / 2] * 3),
                      mass=str(CUBE_MASS), contype="2", conaffinity="7", rgba=colours[p],
                      friction=f"{CUBE_FRICTION} 0.005 0.0001", solref=SOLREF)
    act = ET.SubElement(mj, "actuator")
    for name in ACTUATED_JOINTS:
        j = joints[name].find("limit")
        ET.SubElement(act, "position", name=name, joint=name, kp=str(KP), dampratio="1",
                      forcerange=f"-{j.get('effort', '30')} {j.get('effort', '30')}",
                      ctrlrange=f"{j.get('lower')} {j.get('upper')}")
    sensors = ET.SubElement(mj, "sensor")
    for p in POSITIONS:
        # Any contact of the robot (the torso's subtree) with this cube, this step.
        ET.SubElement(sensors, "contact", name=f"touch_{p}", body1=f"cube_{p}",
                      subtree2=TORSO_LINK, num="1", data="found", reduce="mindist")
    return ET.tostring(mj, encoding="unicode")


@lru_cache(maxsize=4)
def _model_cached(constants_key: tuple, urdf: str | None) -> mujoco.MjModel:
    size, height, xy = constants_key
    constants = SceneConstants(size, height, dict(xy))
    return mujoco.MjModel.from_xml_string(build_mjcf(constants, urdf))


def build_model(constants: SceneConstants | None = None,
                urdf: str | Path | None = None) -> mujoco.MjModel:
    """The compiled scene (cached per constants and URDF path)."""
    c = constants or SceneConstants.load()
    key = (c.cube_size, c.table_height, tuple(sorted(c.cube_xy.items())))
    return _model_cached(key, None if urdf is None else str(urdf))


@dataclass(frozen=True)
class SceneIndex:
    """Addresses into a compiled scene: actuated qpos slots, cube qpos slots, sensor slots."""

    arm_qpos: np.ndarray      # (10,) qpos index per CLANT column
    cube_qpos: np.ndarray     # (3,) first qpos index (x) of each cube's free joint
    touch_sensor: np.ndarray  # (3,) sensordata index of each cube's contact sensor

    @classmethod
    def of(cls, model: mujoco.MjModel) -> SceneIndex:
        arm = [model.jnt_qposadr[model.joint(n).id] for n in ACTUATED_JOINTS]
        cubes = [model.jnt_qposadr[model.joint(f"cube_{p}").id] for p in POSITIONS]
        touch = [model.sensor_adr[model.sensor(f"touch_{p}").id] for p in POSITIONS]
        return cls(np.array(arm), np.array(cubes), np.array(touch))
