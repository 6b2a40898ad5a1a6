"""detector_node: the fruit detector on a camera's colour images.

Input: ``camera/color/image_raw`` (sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8; remap it for a
real RealSense). Outputs: ``camera/color/detections`` (harvest_view_planning/Detection2DArray,
the image's header copied, boxes in its pixels, best score first) and, while someone subscribes,
``camera/color/detections_image`` (rgb8, the image with the boxes and scores drawn, for RViz).

Parameters: ``~model`` (detector file; '' = the shipped models/detector.pt), ``~min_score``
(report detections at least this confident), ``~max_detections``, ``~max_rate_hz`` (detect on
at most this many images per second of ROS time, dropping the rest; 0 = every image);
``~yolo`` (true: ``~model`` is an Ultralytics YOLO weights file of your own; needs the optional
extra, ``make yolo``), ``~yolo_imgsz`` (its input size, 320) and ``~yolo_classes`` (a list of
the class names that are fruit; empty = every class).

Bad input never crashes the node: an image of another encoding, an empty or truncated image is
logged once with the reason and skipped; a model that is missing or not a detector stops
start-up with a message saying how to train one (``hvp detect train``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rospy
from sensor_msgs.msg import Image

from harvest_view_planning.msg import Detection2DArray

from ..errors import ConfigError
from . import conversions as conv

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")


@dataclass
class DetectorNodeConfig:
    model: str = ""  # '' = the shipped detector
    min_score: float = 0.25
    max_detections: int = 20
    max_rate_hz: float = 10.0  # 0 = detect on every image
    yolo: bool = False  # model is an Ultralytics YOLO weights file (the optional extra)
    yolo_imgsz: int = 320
    yolo_classes: tuple = ()  # class names that count as fruit; empty = all

    def __post_init__(self):
        if not 32 <= self.yolo_imgsz <= 4096:
            raise ConfigError(f"yolo_imgsz must be in 32..4096, got {self.yolo_imgsz}")
        if isinstance(self.yolo_classes, str):
            self.yolo_classes = tuple(c for c in self.yolo_classes.replace(",", " ").split() if c)
        self.yolo_classes = tuple(str(c) for c in self.yolo_classes)
        if not 0.0 <= self.min_score <= 1.0:
            raise ConfigError(f"min_score must be in [0, 1], got {self.min_score}")
        if not 1 <= self.max_detections <= 1000:
            raise ConfigError(f"max_detections must be in 1..1000, got {self.max_detections}")
        if self.max_rate_hz < 0:
            raise ConfigError(f"max_rate_hz must be >= 0 (0 = every image), got {self.max_rate_hz}")


def image_problem(msg: Image) -> str | None:
    """Why ``msg`` cannot be run through the detector, or None when it can."""
    if msg.encoding not in COLOUR_ENCODINGS:
        return f"encoding {msg.encoding!r} is not a colour image (expected one of {', '.join(COLOUR_ENCODINGS)})"
    if msg.width == 0 or msg.height == 0:
        return f"empty image ({msg.width}x{msg.height})"
    channels = 3 if msg.encoding in ("rgb8", "bgr8") else 4
    if msg.step < msg.width * channels or len(msg.data) < msg.step * msg.height:
        return (f"truncated image: {len(msg.data)} bytes for {msg.width}x{msg.height} {msg.encoding} "
                f"with step {msg.step}")
    return None


class DetectorNode:
    def __init__(self, config: DetectorNodeConfig, detector):
        self.config = config
        self.detector = detector
        self._last_warning = ""
        self._last_time: rospy.Time | None = None
        self.processed = 0
        self.pub = rospy.Publisher("camera/color/detections", Detection2DArray, queue_size=5)
        self.pub_image = rospy.Publisher("camera/color/detections_image", Image, queue_size=2)
        # queue_size=1 and a large buffer: a slow detector works on the newest image, not a backlog.
        self.sub = rospy.Subscriber("camera/color/image_raw", Image, self._on_image, queue_size=1, buff_size=2 ** 25)

    def _warn_once(self, msg: str) -> None:
        if msg != self._last_warning:
            rospy.logwarn("detector_node: %s", msg)
        self._last_warning = msg

    def _due(self) -> bool:
        if self.config.max_rate_hz <= 0:
            return True
        now = rospy.Time.now()
        if self._last_time is not None and now >= self._last_time and \
                (now - self._last_time).to_sec() < 1.0 / self.config.max_rate_hz:
            return False
        self._last_time = now  # (a clock that went backwards, as after a simulator reset, restarts the count)
        return True

    def _on_image(self, msg: Image) -> None:
        problem = image_problem(msg)
        if problem:
            self._warn_once(f"image skipped: {problem}")
            return
        if not self._due():
            return
        try:
            rgb = conv.msg_to_rgb(msg)
            dets = self.detector.detect(np.ascontiguousarray(rgb), self.config.min_score, self.config.max_detections)
        except Exception as err:  # cv_bridge raises its own error types, the detector DetectorError
            self._warn_once(f"image skipped: {type(err).__name__}: {err}")
            return
        self.pub.publish(conv.detections_to_msg(dets, msg.header, msg.width, msg.height))
        self.processed += 1
        if self._last_warning:
            rospy.loginfo("detector_node: images are fine again")
            self._last_warning = ""
        if self.pub_image.get_num_connections() > 0:
            from ..detector.draw import draw_detections
            self.pub_image.publish(conv.rgb_to_msg(draw_detections(rgb, dets), msg.header.stamp, msg.header.frame_id))


def build_detector(config: DetectorNodeConfig):
    """The detector named in the config; raises DetectorError (an HvpError) saying how to train one."""
    import torch

    from ..detector.model import open_detector
    torch.set_num_threads(1)
    return open_detector(config.model, config.yolo, config.yolo_imgsz, config.yolo_classes or None)


def main() -> None:
    from ..world.config import fields_of
    from ..errors import HvpError
    from .params import private_params
    rospy.init_node("detector_node")
    params = private_params()
    try:
        config = DetectorNodeConfig(**fields_of(DetectorNodeConfig, params))
        detector = build_detector(config)
    except HvpError as err:
        rospy.logfatal("detector_node: cannot start: %s", err)
        raise SystemExit(1)
    DetectorNode(config, detector)
    rospy.loginfo("detector_node: %s (%d parameters), min_score %.2f, %s", detector.path, detector.n_parameters,
                  config.min_score, f"at most {config.max_rate_hz:g} images/s" if config.max_rate_hz else "every image")
    rospy.spin()
