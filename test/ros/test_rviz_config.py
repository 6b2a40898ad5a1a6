"""rviz/view_planning.rviz against the live simulated graph (sim.launch on a private master, plus
demo_node's RViz topics published here).

Two checks: every display's topic is published in that graph with the type its display class
reads (catches renamed topics and wrong types, which RViz only shows in its own panel), and
RViz itself loads the config under Xvfb for a few seconds without an ERROR line or a crash
(catches unknown display classes and broken YAML). The second is skipped when rviz or
xvfb-run is not installed (make setup installs both).
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from harvest_view_planning import PACKAGE_ROOT

CONFIG = PACKAGE_ROOT / "rviz" / "view_planning.rviz"
RVIZ_SECONDS = 15
#: Topic keys of each display class and the message type it subscribes with.
TOPIC_KEYS = {
    "rviz/Image": {"Image Topic": "sensor_msgs/Image"},
    "rviz/Marker": {"Marker Topic": "visualization_msgs/Marker"},
    "rviz/DepthCloud": {"Depth Map Topic": "sensor_msgs/Image", "Color Image Topic": "sensor_msgs/Image"},
    "rviz/PointCloud2": {"Topic": "sensor_msgs/PointCloud2"},
}
#: RViz lines that are harmless here (DESIGN.md: "no such package media_export").
HARMLESS = ("media_export", "librospack]: error while executing command")


def _displays(config: dict) -> list[dict]:
    return config["Visualization Manager"]["Displays"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """sim.launch on a private master, with a DemoNode's topics advertised; yields the master URI
    and {topic: type} of what is published."""
    port = _free_port()
    uri = f"http://127.0.0.1:{port}"
    work = tmp_path_factory.mktemp("rviz")
    log = open(work / "roslaunch.log", "w")
    env = {**os.environ, "ROS_MASTER_URI": uri, "OMP_NUM_THREADS": "1"}
    launch = subprocess.Popen(["roslaunch", "-p", str(port), "harvest_view_planning", "sim.launch", "width:=320",
                               "height:=240"], env=env, stdout=log, stderr=subprocess.STDOUT)
    helper = subprocess.Popen(["python", "-c", _PUBLISH_DEMO_TOPICS, str(work / "demo")], env=env, stdout=log,
                              stderr=subprocess.STDOUT)
    try:
        import rosgraph
        master = rosgraph.Master("/test_rviz_config", master_uri=uri)
        deadline = time.monotonic() + 90
        types = {}
        while time.monotonic() < deadline:
            try:
                pubs = {t for t, _ in master.getSystemState()[0]}
                types = {t: ty for t, ty in master.getTopicTypes() if t in pubs}
            except OSError:
                pass
            if {"/camera/color/image_raw", "/demo/status"} <= set(types):
                break
            time.sleep(0.5)
        yield uri, types
    finally:
        for p in (helper, launch):
            p.send_signal(signal.SIGINT)
        for p in (helper, launch):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


# A real DemoNode, built as demo_node's main() builds it but never run: what it advertises (its
# RViz topics and their types) is what the graph has during a demo.
_PUBLISH_DEMO_TOPICS = """
import sys
import rospy, tf2_ros
from harvest_view_planning.experiments.demo import DemoSpec
from harvest_view_planning.ros.demo_node import DemoNode, DemoNodeConfig
rospy.init_node("demo_node")
node = DemoNode(DemoNodeConfig(out_dir=sys.argv[1]), DemoSpec(), 72, tf2_ros.Buffer())
rospy.spin()
"""


def topic_problems(config_path: Path, published: dict) -> list[str]:
    """Each display topic that the graph does not publish with the type its display reads."""
    config = yaml.safe_load(config_path.read_text())
    problems = []
    for d in _displays(config):
        if not d.get("Enabled", True):
            continue
        cls = d["Class"]
        for key, want in TOPIC_KEYS.get(cls, {}).items():
            topic = d.get(key)
            if not topic:
                continue
            have = published.get(topic)
            if have is None:
                problems.append(f"{d['Name']} ({cls}): {topic} is not published")
            elif have != want:
                problems.append(f"{d['Name']} ({cls}): {topic} is {have}, the display reads {want}")
        if cls == "rviz/RobotModel" and d.get("Robot Description") != "robot_description":
            problems.append(f"{d['Name']}: Robot Description is {d.get('Robot Description')!r}, sim.launch sets "
                            "robot_description")
    fixed = config["Visualization Manager"]["Global Options"]["Fixed Frame"]
    if fixed not in ("base_link", "world"):
        problems.append(f"fixed frame {fixed!r} is not in the tf tree's root part (world, base_link)")
    return problems


def test_config_has_the_displays_a_user_expects():
    classes = [d["Class"] for d in _displays(yaml.safe_load(CONFIG.read_text()))]
    for cls in ("rviz/RobotModel", "rviz/Image", "rviz/DepthCloud", "rviz/Marker"):
        assert cls in classes


def test_every_display_topic_is_published_with_its_type(graph):
    _, published = graph
    assert "/camera/color/image_raw" in published, f"the sim graph did not come up: {published}"
    assert topic_problems(CONFIG, published) == []


def test_a_broken_copy_is_caught(graph, tmp_path):
    _, published = graph
    broken = tmp_path / "broken.rviz"
    broken.write_text(CONFIG.read_text().replace("Marker Topic: /sim/target_marker",
                                                 "Marker Topic: /camera/color/image_raw")
                      .replace("Image Topic: /camera/color/image_raw", "Image Topic: /camera/rgb/image_raw"))
    problems = topic_problems(broken, published)
    assert any("is sensor_msgs/Image, the display reads visualization_msgs/Marker" in p for p in problems), problems
    assert any("/camera/rgb/image_raw is not published" in p for p in problems), problems


def run_rviz(config: Path, uri: str, seconds: float) -> tuple[str, list[str]]:
    """RViz under Xvfb for ``seconds``, then SIGINT; returns its output and the problems seen."""
    script = (f'rviz -d "{config}" & pid=$!; sleep {seconds}; '
              'if kill -0 $pid 2>/dev/null; then kill -INT $pid; wait $pid; echo "RVIZ_EXIT $?"; '
              'else wait $pid; echo "RVIZ_DIED_EARLY $?"; fi')
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1400x900x24", "bash", "-c", script],
                          env={**os.environ, "ROS_MASTER_URI": uri}, capture_output=True, text=True,
                          timeout=seconds + 60)
    out = proc.stdout + proc.stderr
    problems = [line for line in out.splitlines()
                if ("[ERROR]" in line or "[FATAL]" in line or "RVIZ_DIED_EARLY" in line or "Segmentation" in line)
                and not any(h in line for h in HARMLESS)]
    if "RVIZ_EXIT" not in out and "RVIZ_DIED_EARLY" not in out:
        problems.append(f"rviz did not report its exit (xvfb-run exit code {proc.returncode})")
    return out, problems


@pytest.mark.skipif(shutil.which("rviz") is None or shutil.which("xvfb-run") is None,
                    reason="rviz or xvfb-run is not installed (make setup installs the rviz and xvfb packages)")
def test_rviz_loads_the_config_without_errors(graph):
    uri, _ = graph
    out, problems = run_rviz(CONFIG, uri, RVIZ_SECONDS)
    assert problems == [], out[-4000:]
