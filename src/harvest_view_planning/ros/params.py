"""Reading ~parameters into the core's config dataclasses, and robot_description into its
kinematics (only main() functions call this)."""
from __future__ import annotations

from typing import TypeVar

import rospy

from .. import URDF_PATH
from ..world.config import from_dict
from ..errors import HvpError, UrdfError

T = TypeVar("T")


def private_params() -> dict:
    """All of this node's private parameters as a plain dict."""
    name = rospy.get_name()
    params = rospy.get_param(name, {})
    return params if isinstance(params, dict) else {}


def section(params: dict, key: str, cls: type[T]) -> T:
    return from_dict(cls, params.get(key, {}) or {})


def robot_description() -> tuple[str | None, str]:
    """The URDF text of the ``robot_description`` nearest this node's namespace (``ns/robot_description``,
    then upwards to ``/robot_description``, as rospy.search_param looks) and its resolved name;
    ``(None, "")`` when there is none."""
    name = rospy.search_param("robot_description")
    if not name or not rospy.has_param(name):
        return None, ""
    xml = rospy.get_param(name)
    if not isinstance(xml, str):
        raise UrdfError(f"{name} is a {type(xml).__name__}, not URDF text")
    return xml, name


def kinematics_from_param(base_frame: str, tip_frame: str, config=None):
    """``(robot, kinematics, source)`` of the chain ``base_frame -> tip_frame`` in this graph's
    ``robot_description`` (a lab's calibrated camera mount), or in the packaged URDF when the
    parameter does not exist (``config``: an IkConfig for the solver); ``source`` says which, for the start-up log. Raises UrdfError
    naming the parameter and the missing frame."""
    from ..arm.kinematics import kinematics_from_description  # PyKDL: only the nodes that solve IK load it
    xml, name = robot_description()
    source = name or f"the packaged urdf/{URDF_PATH.name} (no robot_description parameter)"
    try:
        robot, kin = kinematics_from_description(xml, base_frame, tip_frame, config)
    except HvpError as err:
        raise UrdfError(f"cannot build the kinematics {base_frame} -> {tip_frame} from {source}: {err}") from err
    return robot, kin, source
