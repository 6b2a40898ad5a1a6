"""Reading ~parameters into the core's config dataclasses (only main() functions call this)."""
from __future__ import annotations

from typing import TypeVar

import rospy

from ..config import from_dict

T = TypeVar("T")


def private_params() -> dict:
    """All of this node's private parameters as a plain dict."""
    name = rospy.get_name()
    params = rospy.get_param(name, {})
    return params if isinstance(params, dict) else {}


def section(params: dict, key: str, cls: type[T]) -> T:
    return from_dict(cls, params.get(key, {}) or {})
