"""teleop: the keyboard control panel for human demonstrations (like teleop_twist_keyboard).

Each key goes through the core :class:`~harvest_view_planning.planners.teleop.Teleop` (key map in its
docstring). A move or stop is published as a ViewAction on ``view_planner/action`` (stamped
now, in ``frame_id``, ``duration_s`` long, source "teleop"); ik_node turns it into arm motion.
Enter calls ``<recorder_ns>/stop`` and Backspace/z ``<recorder_ns>/discard`` (std_srvs/Trigger)
when the recorder answers within ``service_timeout_s``; otherwise a warning and the teleop goes
on. After each key a status line with ``sim/target_visibility`` (visible_fraction, ideal_view)
goes to stderr. Ctrl-C (``'\\x03'`` in the raw terminal) or the end of the key source quits.

The key source is anything yielding one-character keys (None = no key this tick): an iterable,
or a callable returning the next key; :class:`TerminalKeys` reads the terminal, so tests drive
:class:`TeleopNode` with a list instead.
"""
from __future__ import annotations

import os
import select
import sys
import termios
import tty
from dataclasses import dataclass, fields
from typing import Callable, Iterable, Iterator, TextIO, Union

import rospy
from std_srvs.srv import Trigger

from harvest_view_planning.msg import TargetVisibility, ViewAction

from ..world.config import fields_of, from_dict
from ..errors import ConfigError, HvpError
from ..arm.robot import CAMERA_FRAME
from ..planners.teleop import QUIT_KEY, Teleop, TeleopConfig, TeleopEvent, help_text
from . import conversions as conv
from .params import private_params

KeySource = Union[Callable[[], Union[str, None]], Iterable[Union[str, None]]]


@dataclass
class TeleopNodeConfig:
    frame_id: str = CAMERA_FRAME  # ViewAction.header.frame_id
    source: str = "teleop"  # ViewAction.source
    recorder_ns: str = "recorder"  # Trigger services <recorder_ns>/stop and <recorder_ns>/discard
    service_timeout_s: float = 0.5  # wait this long for a recorder service, then warn and go on
    status_line: bool = True  # print the visibility status line after each key

    def __post_init__(self):
        if not isinstance(self.frame_id, str):
            raise ConfigError(f"frame_id must be a string, got {self.frame_id!r}")
        if not isinstance(self.source, str) or not self.source:
            raise ConfigError(f"source must be a non-empty string, got {self.source!r}")
        if not isinstance(self.recorder_ns, str):
            raise ConfigError(f"recorder_ns must be a string, got {self.recorder_ns!r}")
        if not (isinstance(self.service_timeout_s, (int, float)) and self.service_timeout_s > 0):
            raise ConfigError(f"service_timeout_s must be > 0, got {self.service_timeout_s!r}")

    def service(self, name: str) -> str:
        ns = self.recorder_ns.rstrip("/")
        return f"{ns}/{name}" if ns else name


def configs_from_params(params: dict) -> tuple[TeleopNodeConfig, TeleopConfig]:
    """Split the node's flat ~parameters into the node's and the core's config, refusing unknown keys."""
    core_names = {f.name for f in fields(TeleopConfig)}
    node_names = {f.name for f in fields(TeleopNodeConfig)}
    unknown = sorted(set(params) - core_names - node_names)
    if unknown:
        raise ConfigError(f"unknown teleop parameter(s): {', '.join(unknown)}; known: "
                          f"{', '.join(sorted(core_names | node_names))}")
    node = from_dict(TeleopNodeConfig, fields_of(TeleopNodeConfig, params))
    core = from_dict(TeleopConfig, fields_of(TeleopConfig, params))
    return node, core


class TerminalKeys:
    """Single key presses from a terminal: raw mode, polled with ``select`` every ``timeout_s``.

    Use as a context manager (the terminal settings are restored on exit, whatever happens);
    calling it returns one key, or None when none came within the timeout. Escape sequences
    (arrow keys, F-keys) come back whole, as one unknown key.
    """

    def __init__(self, stream: TextIO | None = None, timeout_s: float = 0.1):
        self.stream = stream if stream is not None else sys.stdin
        self.timeout_s = timeout_s
        self._fd: int | None = None
        self._saved = None

    def __enter__(self) -> "TerminalKeys":
        try:
            fd = self.stream.fileno()
        except (AttributeError, ValueError, OSError):
            fd = -1
        if fd < 0 or not os.isatty(fd):
            raise HvpError("teleop needs an interactive terminal on stdin (run it with `rosrun harvest_view_planning "
                           "teleop` or roslaunch ... output=\"screen\" from a terminal, not in the background)")
        self._fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setraw(fd, termios.TCSANOW)
        # Raw input, but keep output processing so that '\n' in log lines still returns the carriage.
        attrs = termios.tcgetattr(fd)
        attrs[1] |= termios.OPOST | termios.ONLCR
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        return self

    def __exit__(self, *exc) -> None:
        self.restore()

    def restore(self) -> None:
        if self._fd is not None and self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        self._fd = self._saved = None

    def _ready(self, timeout: float) -> bool:
        return bool(select.select([self._fd], [], [], timeout)[0])

    def __call__(self) -> str | None:
        if self._fd is None:
            raise HvpError("TerminalKeys must be entered (with TerminalKeys() as keys: ...) before reading")
        if not self._ready(self.timeout_s):
            return None
        data = os.read(self._fd, 1)
        if not data:  # EOF
            return QUIT_KEY
        if data == b"\x1b":  # an escape sequence (arrow keys: ESC [ A): take it whole
            data += self._more(1)
            if data in (b"\x1b[", b"\x1bO"):
                while True:
                    byte = self._more(1)
                    data += byte
                    if not byte or data.startswith(b"\x1bO") or 0x40 <= byte[0] <= 0x7E:
                        break
        elif data[0] >= 0xC0:  # the lead byte of a multi-byte UTF-8 character
            data += self._more(1 if data[0] < 0xE0 else 2 if data[0] < 0xF0 else 3)
        return data.decode("utf-8", errors="replace")

    def _more(self, n: int) -> bytes:
        """Up to n bytes that are already waiting (the rest of one key), without blocking."""
        data = b""
        while len(data) < n and self._ready(0.0):
            byte = os.read(self._fd, 1)
            if not byte:
                break
            data += byte
        return data


def _iterate(source: KeySource) -> Iterator[str | None]:
    if callable(source):
        while True:
            yield source()
    else:
        yield from source


class TeleopNode:
    def __init__(self, config: TeleopNodeConfig, teleop: Teleop, key_source: KeySource, out: TextIO | None = None):
        self.config = config
        self.teleop = teleop
        self.key_source = key_source
        self.out = out if out is not None else sys.stderr
        self.visibility: TargetVisibility | None = None
        self.sent = 0  # ViewActions published
        self.pub = rospy.Publisher("view_planner/action", ViewAction, queue_size=10)
        self.sub_vis = rospy.Subscriber("sim/target_visibility", TargetVisibility, self._on_visibility, queue_size=1)

    def _on_visibility(self, msg: TargetVisibility) -> None:
        self.visibility = msg

    def action_msg(self, event: TeleopEvent) -> ViewAction:
        msg = ViewAction()
        msg.header = conv.header(rospy.Time.now(), self.config.frame_id)
        t = msg.twist
        (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) = (float(v) for v in event.twist)
        msg.duration = float(self.teleop.config.duration_s)
        msg.step = int(event.step)
        msg.source = self.config.source
        return msg

    def call_recorder(self, name: str) -> bool:
        """Call the recorder's Trigger service ``name``; False (and a warning) when it is not there or fails."""
        service = self.config.service(name)
        try:
            rospy.wait_for_service(service, timeout=self.config.service_timeout_s)
            res = rospy.ServiceProxy(service, Trigger)()
        except rospy.ROSException as err:  # includes ServiceException and the wait's timeout
            rospy.logwarn("teleop: recorder service %s not available (%s); going on", rospy.resolve_name(service), err)
            return False
        if not res.success:
            rospy.logwarn("teleop: %s refused: %s", rospy.resolve_name(service), res.message)
            return False
        rospy.loginfo("teleop: %s: %s", rospy.resolve_name(service), res.message or "ok")
        return True

    def status_text(self, event: TeleopEvent) -> str:
        v = self.visibility
        vis = ("visibility: no sim/target_visibility yet" if v is None else
               f"visible {v.visible_fraction:.2f}  ideal_view {'YES' if v.ideal_view else 'no'}  "
               f"in_frame {'yes' if v.in_frame else 'no'}  {v.distance_m:.2f} m")
        return f"[{event.message}] {vis}  | x{self.teleop.speed_scale:.2f}"

    def handle(self, key: str) -> TeleopEvent:
        """One key press: publish, call the recorder, print the status line."""
        event = self.teleop.press(key)
        if event.sends:
            self.pub.publish(self.action_msg(event))
            self.sent += 1
        elif event.kind == "done":
            self.call_recorder("stop")
        elif event.kind == "discard":
            self.call_recorder("discard")
        if self.config.status_line:
            print(self.status_text(event), file=self.out, flush=True)
        return event

    def spin(self) -> str:
        """Handle keys until quit, the end of the key source, or ROS shutdown; returns which."""
        for key in _iterate(self.key_source):
            if rospy.is_shutdown():
                return "shutdown"
            if key is None:
                continue
            if key == QUIT_KEY:
                return "quit"
            self.handle(key)
        return "shutdown" if rospy.is_shutdown() else "end of keys"


def main() -> None:
    rospy.init_node("teleop")
    try:
        config, teleop_config = configs_from_params(private_params())
        teleop = Teleop(teleop_config)
    except HvpError as err:
        rospy.logfatal("teleop: cannot start: %s", err)
        raise SystemExit(1)
    print(help_text(teleop_config), file=sys.stderr, flush=True)
    node = None
    try:
        with TerminalKeys() as keys:
            node = TeleopNode(config, teleop, keys)
            rospy.loginfo("teleop: publishing on %s (%s); recorder services %s, %s",
                          rospy.resolve_name("view_planner/action"), teleop.speed_text(),
                          rospy.resolve_name(config.service("stop")), rospy.resolve_name(config.service("discard")))
            how = node.spin()
    except HvpError as err:
        rospy.logfatal("teleop: %s", err)
        raise SystemExit(1)
    except KeyboardInterrupt:
        how = "interrupted"
    rospy.loginfo("teleop: %s after %d action(s)", how, node.sent if node is not None else 0)
    if not rospy.is_shutdown():
        rospy.signal_shutdown(how)
