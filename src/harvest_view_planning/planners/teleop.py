"""Keyboard teleoperation of the camera for human demonstrations (no ROS here).

One key press is one ViewAction: a constant camera twist in the optical frame
(``camera_color_optical_frame``: z forward, x right, y down) held for ``duration_s``, in the
manner of teleop_twist_keyboard. :class:`Teleop` turns keys into :class:`TeleopEvent` s; the
ROS node (``ros/teleop_node.py``) publishes them and talks to the episode recorder.

Key map (case-sensitive; the twist order is vx vy vz wx wy wz):

=========  =====================  ==========================================
key        twist component        meaning
=========  =====================  ==========================================
``w``      +vz                    forward (along the optical axis)
``s``      -vz                    back
``d``      +vx                    right
``a``      -vx                    left
``f``      +vy                    down
``r``      -vy                    up
``l``      +wy                    yaw right (about optical y: forward turns to +x)
``j``      -wy                    yaw left
``k``      +wx                    pitch up (about optical x: forward tilts to -y)
``i``      -wx                    pitch down
``o``      +wz                    roll clockwise seen from behind the camera (optical z)
``u``      -wz                    roll counter-clockwise
space/x    zero twist             stop: the camera holds still
``e``      speed scale * factor   faster (up to ``max_speed_scale`` and the MotionLimits)
``q``      speed scale / factor   slower (down to ``min_speed_scale``)
Enter      --                     episode done (``'\\r'`` or ``'\\n'``)
Bksp/z     --                     discard the episode (``'\\x7f'``, ``'\\b'`` or ``z``)
=========  =====================  ==========================================

A move sends one component at ``linear_step_mps`` (or ``angular_step_rad_s``) times the
current speed scale; the other five are zero. Speeds never exceed the MotionLimits defaults
(0.10 m/s, 0.5 rad/s), whatever the scale. Each move or stop is one step (0 = the first of an
episode); "done" and "discard" end the episode and the next command is step 0 again. Any other
key is "unknown" and sends nothing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..arm.motion import MotionLimits

_LIMITS = MotionLimits()

#: key -> (twist index, sign, label). Indices: 0..2 linear x y z, 3..5 angular x y z.
MOVE_KEYS: dict[str, tuple[int, float, str]] = {
    "w": (2, +1.0, "forward (+z)"),
    "s": (2, -1.0, "back (-z)"),
    "d": (0, +1.0, "right (+x)"),
    "a": (0, -1.0, "left (-x)"),
    "f": (1, +1.0, "down (+y)"),
    "r": (1, -1.0, "up (-y)"),
    "l": (4, +1.0, "yaw right (+wy)"),
    "j": (4, -1.0, "yaw left (-wy)"),
    "k": (3, +1.0, "pitch up (+wx)"),
    "i": (3, -1.0, "pitch down (-wx)"),
    "o": (5, +1.0, "roll cw (+wz)"),
    "u": (5, -1.0, "roll ccw (-wz)"),
}
STOP_KEYS = (" ", "x")
SPEED_UP_KEYS = ("e",)
SPEED_DOWN_KEYS = ("q",)
DONE_KEYS = ("\r", "\n")
DISCARD_KEYS = ("\x7f", "\b", "z")
#: Read by the node, not by :class:`Teleop`: Ctrl-C in a raw-mode terminal.
QUIT_KEY = "\x03"

EVENT_KINDS = ("move", "stop", "speed", "done", "discard", "unknown")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


@dataclass
class TeleopConfig:
    """Step sizes and the speed scale of the keyboard teleop (config/teleop.yaml)."""

    linear_step_mps: float = 0.05  # a translation key, at speed scale 1
    angular_step_rad_s: float = 0.25  # a rotation key, at speed scale 1
    speed_factor: float = 1.25  # e multiplies the scale by this, q divides it
    min_speed_scale: float = 0.2
    max_speed_scale: float = 2.0
    initial_speed_scale: float = 1.0
    duration_s: float = 0.1  # ViewAction.duration
    max_linear_speed_mps: float = _LIMITS.max_linear_speed_mps  # never sent faster (MotionLimits)
    max_angular_speed_rad_s: float = _LIMITS.max_angular_speed_rad_s

    def __post_init__(self):
        for name in ("linear_step_mps", "angular_step_rad_s", "speed_factor", "min_speed_scale", "max_speed_scale",
                     "initial_speed_scale", "duration_s", "max_linear_speed_mps", "max_angular_speed_rad_s"):
            v = getattr(self, name)
            if not (_number(v) and v > 0):
                raise ConfigError(f"teleop.{name} must be a number > 0, got {v!r}")
        if self.max_linear_speed_mps > _LIMITS.max_linear_speed_mps:
            raise ConfigError(f"teleop.max_linear_speed_mps must be <= {_LIMITS.max_linear_speed_mps} (MotionLimits), "
                              f"got {self.max_linear_speed_mps!r}")
        if self.max_angular_speed_rad_s > _LIMITS.max_angular_speed_rad_s:
            raise ConfigError(f"teleop.max_angular_speed_rad_s must be <= {_LIMITS.max_angular_speed_rad_s} "
                              f"(MotionLimits), got {self.max_angular_speed_rad_s!r}")
        if self.linear_step_mps > self.max_linear_speed_mps:
            raise ConfigError(f"teleop.linear_step_mps must be <= max_linear_speed_mps ({self.max_linear_speed_mps}), "
                              f"got {self.linear_step_mps!r}")
        if self.angular_step_rad_s > self.max_angular_speed_rad_s:
            raise ConfigError(f"teleop.angular_step_rad_s must be <= max_angular_speed_rad_s "
                              f"({self.max_angular_speed_rad_s}), got {self.angular_step_rad_s!r}")
        if self.speed_factor <= 1.0:
            raise ConfigError(f"teleop.speed_factor must be > 1, got {self.speed_factor!r}")
        if not self.min_speed_scale <= self.max_speed_scale:
            raise ConfigError(f"teleop.min_speed_scale must be <= max_speed_scale, got {self.min_speed_scale!r} "
                              f"and {self.max_speed_scale!r}")
        if not self.min_speed_scale <= self.initial_speed_scale <= self.max_speed_scale:
            raise ConfigError(f"teleop.initial_speed_scale must be in [{self.min_speed_scale}, {self.max_speed_scale}], "
                              f"got {self.initial_speed_scale!r}")
        if self.duration_s > _LIMITS.max_duration_s:
            raise ConfigError(f"teleop.duration_s must be <= {_LIMITS.max_duration_s} (MotionLimits), "
                              f"got {self.duration_s!r}")

    @property
    def top_speed_scale(self) -> float:
        """The largest usable scale: max_speed_scale, capped so that neither speed passes its limit."""
        return min(self.max_speed_scale, self.max_linear_speed_mps / self.linear_step_mps,
                   self.max_angular_speed_rad_s / self.angular_step_rad_s)


@dataclass
class TeleopEvent:
    kind: str  # one of EVENT_KINDS
    key: str
    message: str
    twist: np.ndarray | None = None  # (6,) vx vy vz wx wy wz, for move and stop
    step: int | None = None  # step of the command sent, for move and stop

    @property
    def sends(self) -> bool:
        """Whether this event is a ViewAction to publish."""
        return self.kind in ("move", "stop")


@dataclass
class Teleop:
    """Key presses -> teleop events. Counts the commands sent within the current episode."""

    config: TeleopConfig = field(default_factory=TeleopConfig)

    def __post_init__(self):
        self.speed_scale = min(self.config.initial_speed_scale, self.config.top_speed_scale)
        self.step = 0  # step of the next command
        self.episodes = 0  # episodes ended with done or discard

    @property
    def linear_speed_mps(self) -> float:
        return min(self.config.linear_step_mps * self.speed_scale, self.config.max_linear_speed_mps)

    @property
    def angular_speed_rad_s(self) -> float:
        return min(self.config.angular_step_rad_s * self.speed_scale, self.config.max_angular_speed_rad_s)

    def speed_text(self) -> str:
        return f"speed x{self.speed_scale:.2f}: {self.linear_speed_mps:.3f} m/s, {self.angular_speed_rad_s:.3f} rad/s"

    def _command(self, kind: str, key: str, twist: np.ndarray, what: str) -> TeleopEvent:
        step = self.step
        self.step += 1
        return TeleopEvent(kind, key, f"step {step}: {what}", twist, step)

    def _end_episode(self, kind: str, key: str, what: str) -> TeleopEvent:
        steps = self.step
        self.step = 0
        self.episodes += 1
        return TeleopEvent(kind, key, f"{what} after {steps} step(s)")

    def press(self, key: str) -> TeleopEvent:
        """Handle one key press (a one-character string)."""
        if key in MOVE_KEYS:
            index, sign, label = MOVE_KEYS[key]
            twist = np.zeros(6)
            twist[index] = sign * (self.linear_speed_mps if index < 3 else self.angular_speed_rad_s)
            unit = "m/s" if index < 3 else "rad/s"
            return self._command("move", key, twist, f"{label} {abs(twist[index]):.3f} {unit}")
        if key in STOP_KEYS:
            return self._command("stop", key, np.zeros(6), "stop")
        if key in SPEED_UP_KEYS or key in SPEED_DOWN_KEYS:
            cfg = self.config
            top = cfg.top_speed_scale
            scale = self.speed_scale * cfg.speed_factor if key in SPEED_UP_KEYS else self.speed_scale / cfg.speed_factor
            scale = min(max(scale, cfg.min_speed_scale), top)
            note = " (at maximum)" if scale >= top else " (at minimum)" if scale <= cfg.min_speed_scale else ""
            self.speed_scale = scale
            return TeleopEvent("speed", key, self.speed_text() + note)
        if key in DONE_KEYS:
            return self._end_episode("done", key, "episode done")
        if key in DISCARD_KEYS:
            return self._end_episode("discard", key, "episode discarded")
        hint = " (caps lock?)" if len(key) == 1 and key.isupper() and key.lower() in MOVE_KEYS else ""
        return TeleopEvent("unknown", key, f"unknown key {key!r}{hint}; nothing sent")


def help_text(config: TeleopConfig | None = None) -> str:
    """The key banner printed when the teleop starts."""
    cfg = config or TeleopConfig()
    return f"""\
Camera teleop: one key = one ViewAction in the camera optical frame (z forward, x right, y down),
each held for {cfg.duration_s:g} s. Watch the camera: rqt_image_view /camera/color/image_raw (or RViz).

  translate            rotate
     w  forward          k  pitch up      i  pitch down   (wx)
  a  s  d                j  yaw left      l  yaw right    (wy)
  left back right        u  roll ccw      o  roll cw      (wz)
  r  up    f  down

  space or x : stop (zero twist)
  e / q      : speed up / down (x{cfg.speed_factor:g}; scale {cfg.min_speed_scale:g}..{cfg.top_speed_scale:g},
               at most {cfg.max_linear_speed_mps:g} m/s and {cfg.max_angular_speed_rad_s:g} rad/s)
  Enter      : episode done (stops the recorder)
  Backspace/z: discard the episode
  Ctrl-C     : quit
"""
