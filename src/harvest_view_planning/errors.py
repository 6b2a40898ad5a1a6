"""Typed errors of the core. Each carries the offending value in its message; nodes catch
them, log once and keep running."""


class HvpError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(HvpError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class SceneError(HvpError, ValueError):
    """A scene cannot be built from the given seed and parameters."""


class TrajectoryError(HvpError, ValueError):
    """A joint trajectory command is malformed or outside the robot's limits."""


class KinematicsError(HvpError):
    """Forward or inverse kinematics cannot be computed for the given input."""


class UrdfError(HvpError, ValueError):
    """The URDF cannot be parsed into the chain this package needs."""
