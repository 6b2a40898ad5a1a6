"""The robot model: a small URDF parser (kdl_parser_py is not in Debian), forward kinematics in
numpy for any link, and the serial chain between two links.

Inverse kinematics lives in :mod:`harvest_view_planning.arm.kinematics`, built on this chain.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import URDF_PATH
from ..errors import KinematicsError, UrdfError
from ..common.geometry import axis_angle_to_matrix, invert_transform, make_transform, rpy_to_matrix

#: The six actuated joints of the UR5e, in controller order.
ARM_JOINTS = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
    "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)
BASE_FRAME = "base_link"
TOOL_FRAME = "tool0"
CAMERA_FRAME = "camera_color_optical_frame"

#: Published UR5e DH parameters (standard convention), base -> tool0.
UR5E_DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
UR5E_DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
UR5E_DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # revolute, continuous, prismatic, fixed
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) parent -> joint frame at zero position
    axis: np.ndarray  # (3,) in the joint frame
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf

    @property
    def actuated(self) -> bool:
        return self.type != "fixed"

    def transform(self, q: float) -> np.ndarray:
        """parent -> child at joint position ``q`` (rad or m)."""
        if self.type in ("revolute", "continuous"):
            return self.origin @ make_transform(axis_angle_to_matrix(self.axis, q))
        if self.type == "prismatic":
            return self.origin @ make_transform(translation=self.axis * q)
        return self.origin


@dataclass
class RobotModel:
    """A kinematic tree parsed from URDF."""

    name: str
    joints: dict[str, Joint]
    links: list[str]
    root: str
    _parent_joint: dict[str, Joint] = field(default_factory=dict, repr=False)

    @classmethod
    def from_urdf_string(cls, xml: str) -> "RobotModel":
        try:
            root_el = ET.fromstring(xml)
        except ET.ParseError as err:
            raise UrdfError(f"URDF is not valid XML: {err}") from err
        if root_el.tag != "robot":
            raise UrdfError(f"URDF root element is <{root_el.tag}>, expected <robot>")
        links = [el.get("name") for el in root_el.findall("link")]
        joints: dict[str, Joint] = {}
        for el in root_el.findall("joint"):
            joints[el.get("name")] = _parse_joint(el)
        children = {j.child for j in joints.values()}
        roots = [name for name in links if name not in children]
        if len(roots) != 1:
            raise UrdfError(f"URDF must have exactly one root link, found {roots}")
        model = cls(name=root_el.get("name", ""), joints=joints, links=links, root=roots[0])
        model._parent_joint = {j.child: j for j in joints.values()}
        for j in joints.values():
            if j.parent not in links or j.child not in links:
                raise UrdfError(f"joint {j.name!r} names a link that does not exist: {j.parent!r} -> {j.child!r}")
        return model

    @classmethod
    def from_urdf_file(cls, path: str | Path = URDF_PATH) -> "RobotModel":
        path = Path(path)
        if not path.is_file():
            raise UrdfError(f"URDF file not found: {path}")
        return cls.from_urdf_string(path.read_text())

    def chain(self, base: str, tip: str) -> list[Joint]:
        """Joints from ``base`` down to ``tip`` (tip must be a descendant of base)."""
        for frame in (base, tip):
            if frame not in self.links:
                raise UrdfError(f"the robot description {self.name!r} has no link {frame!r} "
                                f"(wanted the chain {base!r} -> {tip!r}; its links: {', '.join(self.links)})")
        out: list[Joint] = []
        link = tip
        while link != base:
            joint = self._parent_joint.get(link)
            if joint is None:
                raise UrdfError(f"link {tip!r} is not below {base!r}")
            out.append(joint)
            link = joint.parent
        return out[::-1]

    def actuated_joints(self, base: str, tip: str) -> list[Joint]:
        return [j for j in self.chain(base, tip) if j.actuated]

    def fk(self, joint_positions: dict[str, float] | np.ndarray, tip: str, base: str = BASE_FRAME) -> np.ndarray:
        """Pose of ``tip`` in ``base`` (4x4). ``joint_positions`` maps names to values, or is an
        array in ARM_JOINTS order."""
        if not isinstance(joint_positions, dict):
            joint_positions = dict(zip(ARM_JOINTS, np.asarray(joint_positions, dtype=float)))
        try:
            return self._chain_transform(self.chain(base, tip), joint_positions)
        except UrdfError:
            # Not a descendant: go through the root (e.g. base_link -> base, a sibling frame).
            t_base = self._chain_transform(self.chain(self.root, base), joint_positions)
            t_tip = self._chain_transform(self.chain(self.root, tip), joint_positions)
            return invert_transform(t_base) @ t_tip

    def base_from_world(self, world: str = "world") -> np.ndarray:
        """world -> base_link (4x4): the arm's mount, the same for every joint position (no actuated
        joint lies between the two frames). ``base_from_world() @ p`` puts a world point in base_link."""
        up, down = self.chain(self.root, world), self.chain(self.root, BASE_FRAME)
        shared = 0
        while shared < min(len(up), len(down)) and up[shared] is down[shared]:
            shared += 1
        moving = [j.name for j in up[shared:] + down[shared:] if j.actuated]
        if moving:
            raise UrdfError(f"{', '.join(moving)} lie between {world!r} and {BASE_FRAME!r}: the arm's mount is not fixed")
        return invert_transform(self.fk(np.zeros(len(ARM_JOINTS)), BASE_FRAME, base=world))

    @staticmethod
    def _chain_transform(chain: list[Joint], joint_positions: dict[str, float]) -> np.ndarray:
        t = np.eye(4)
        for joint in chain:
            t = t @ joint.transform(joint_positions.get(joint.name, 0.0) if joint.actuated else 0.0)
        return t

    def limits(self, names=ARM_JOINTS) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([self.joints[n].lower for n in names]), np.array([self.joints[n].upper for n in names]))

    def check_within_limits(self, q: np.ndarray, names=ARM_JOINTS) -> None:
        """Raise KinematicsError naming the first joint of ``q`` (rad, in ``names`` order) outside
        its limits; the limits themselves are allowed."""
        lower, upper = self.limits(names)
        for i, (v, lo, hi) in enumerate(zip(q, lower, upper)):
            if not lo <= v <= hi:
                raise KinematicsError(f"joint {i + 1} = {v} rad is outside its limits [{lo:.4f}, {hi:.4f}]")

    def velocity_limits(self, names=ARM_JOINTS) -> np.ndarray:
        return np.array([self.joints[n].velocity for n in names])


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    vals = [float(v) for v in text.split()]
    if len(vals) != n:
        raise UrdfError(f"expected {n} numbers, got {text!r}")
    return np.array(vals)


def _parse_joint(el: ET.Element) -> Joint:
    name = el.get("name")
    jtype = el.get("type")
    if jtype not in ("revolute", "continuous", "prismatic", "fixed"):
        raise UrdfError(f"joint {name!r} has unsupported type {jtype!r}")
    parent = el.find("parent")
    child = el.find("child")
    if parent is None or child is None:
        raise UrdfError(f"joint {name!r} lacks <parent> or <child>")
    origin_el = el.find("origin")
    xyz = _floats(origin_el.get("xyz") if origin_el is not None else None, 3)
    rpy = _floats(origin_el.get("rpy") if origin_el is not None else None, 3)
    axis_el = el.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3) if axis_el is not None else np.array([1.0, 0, 0])
    norm = np.linalg.norm(axis)
    if jtype != "fixed" and norm < 1e-9:
        raise UrdfError(f"joint {name!r} has a zero axis")
    axis = axis / norm if norm > 0 else axis
    lower, upper, velocity = -np.inf, np.inf, np.inf
    limit_el = el.find("limit")
    if limit_el is not None:
        velocity = float(limit_el.get("velocity", np.inf))
        if jtype != "continuous":
            lower = float(limit_el.get("lower", 0.0))
            upper = float(limit_el.get("upper", 0.0))
    elif jtype in ("revolute", "prismatic"):
        raise UrdfError(f"joint {name!r} of type {jtype} needs a <limit>")
    return Joint(name=name, type=jtype, parent=parent.get("link"), child=child.get("link"),
                 origin=make_transform(rpy_to_matrix(*rpy), xyz), axis=axis,
                 lower=lower, upper=upper, velocity=velocity)


def dh_fk(q: np.ndarray, a=UR5E_DH_A, d=UR5E_DH_D, alpha=UR5E_DH_ALPHA) -> np.ndarray:
    """Standard DH product T = prod Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i): DH base -> tool0."""
    t = np.eye(4)
    for qi, ai, di, al in zip(q, a, d, alpha):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(al), np.sin(al)
        t = t @ np.array([
            [ct, -st * ca, st * sa, ai * ct],
            [st, ct * ca, -ct * sa, ai * st],
            [0.0, sa, ca, di],
            [0.0, 0.0, 0.0, 1.0],
        ])
    return t


_DEFAULT_MODEL: RobotModel | None = None


def robot_from_description(urdf_xml: str | None) -> RobotModel:
    """The robot a ``robot_description`` describes (URDF text), or the packaged UR5e + camera
    model when there is none (``None`` or blank): what the nodes build their kinematics from, so
    a lab's calibrated camera mount is the one IK uses. Raises UrdfError naming what is wrong."""
    if urdf_xml is None or not urdf_xml.strip():
        return default_robot()
    return RobotModel.from_urdf_string(urdf_xml)


def default_robot() -> RobotModel:
    """The project's UR5e + camera model, parsed once."""
    global _DEFAULT_MODEL
    if _DEFAULT_MODEL is None:
        _DEFAULT_MODEL = RobotModel.from_urdf_file(URDF_PATH)
    return _DEFAULT_MODEL
