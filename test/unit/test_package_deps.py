"""package.xml is complete: every module the package imports (src/, scripts/, test/) maps to a
dependency it declares (or, for the PyPI pins, to requirements.txt), and every ROS tool the README
tells a user to run is installed by make setup."""
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OWN = {"harvest_view_planning", "mutations", "recorder_killed_test", "test_act", "waiting"}  # the package; test helpers beside the tests

# module -> (rosdep key in package.xml, or "pip:NAME" for requirements.txt)
KEYS = {
    "rospy": "rospy", "rosbag": "rosbag", "rostest": "rostest", "rosgraph": "rosgraph", "roslaunch": "roslaunch",
    "tf2_ros": "tf2_ros", "tf2_msgs": "tf2_msgs", "rosgraph_msgs": "rosgraph_msgs", "cv_bridge": "cv_bridge",
    "message_filters": "message_filters", "std_msgs": "std_msgs", "std_srvs": "std_srvs",
    "geometry_msgs": "geometry_msgs", "sensor_msgs": "sensor_msgs", "trajectory_msgs": "trajectory_msgs",
    "visualization_msgs": "visualization_msgs", "PyKDL": "python3-pykdl", "numpy": "python3-numpy",
    "yaml": "python3-yaml", "h5py": "python3-h5py", "cv2": "python3-opencv", "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib", "pytest": "python3-pytest",
    "torch": "pip:torch", "torchvision": "pip:torchvision", "pybullet": "pip:pybullet", "ray": "pip:ray",
    "PIL": "pip:pillow",
    # the optional extra (make yolo), pinned in requirements-yolo.txt, never a default dependency
    "ultralytics": "extra:ultralytics-opencv-headless",
}


def imported_modules(paths) -> dict:
    found = {}
    for path in paths:
        try:
            tree = ast.parse(path.read_text(), str(path))
        except (SyntaxError, UnicodeDecodeError):
            continue
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                found.setdefault(name.split(".")[0], set()).add(str(path.relative_to(ROOT)))
    return found


def python_files():
    files = list((ROOT / "src").rglob("*.py")) + list((ROOT / "test").rglob("*.py"))
    files += [p for p in (ROOT / "scripts").iterdir() if p.is_file() and p.read_text(errors="ignore").startswith("#!/usr/bin/env python")]
    return files


def declared() -> set:
    xml = (ROOT / "package.xml").read_text()
    return set(re.findall(r"<(?:depend|exec_depend|test_depend|build_depend)(?: [^>]*)?>([^<]+)</", xml))


def test_every_imported_module_is_a_declared_dependency():
    deps = declared()
    def pinned(name):
        return {line.split("==")[0].strip().lower() for line in (ROOT / name).read_text().splitlines()
                if line.strip() and not line.startswith("#")}
    pins, extra = pinned("requirements.txt"), pinned("requirements-yolo.txt")
    problems = []
    for module, where in sorted(imported_modules(python_files()).items()):
        if module in sys.stdlib_module_names or module in OWN or module == "__future__":
            continue
        key = KEYS.get(module)
        if key is None:
            problems.append(f"{module} (imported by {sorted(where)[0]}): unknown; map it to a package.xml key here")
        elif key.startswith("pip:"):
            if key[4:].lower() not in pins:
                problems.append(f"{module}: not pinned in requirements.txt")
        elif key.startswith("extra:"):
            if key[6:].lower() not in extra:
                problems.append(f"{module}: not pinned in requirements-yolo.txt")
        elif key not in deps:
            problems.append(f"{module} (imported by {sorted(where)[0]}): package.xml lacks <exec_depend>{key}</exec_depend>")
    assert not problems, "\n".join(problems)


def test_the_checker_sees_a_missing_dependency(tmp_path):
    """The scan itself: a module imported inside a function is found."""
    src = tmp_path / "m.py"
    src.write_text("def f():\n    import tf2_msgs.msg\n    from rosgraph_msgs.msg import Clock\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        assert set(imported_modules([src])) == {"tf2_msgs", "rosgraph_msgs"}
    finally:
        ROOT = saved


def test_the_tools_the_readme_names_are_installed_by_setup():
    make = (ROOT / "Makefile").read_text()
    readme = (ROOT / "README.md").read_text()
    for tool, package in (("rosrun", "rosbash"), ("tf2_tools", "tf2-tools"), ("image_view", "ros-image-view")):
        if tool in readme:
            assert re.search(rf"\b{re.escape(package)}\b", make), f"the README runs {tool}; make setup must install {package}"
    for path in re.findall(r"\./env\.sh (/usr/\S+)", readme):  # tools run by their path exist once set up
        assert Path(path).is_file(), f"the README runs {path}, which make setup did not install"
    for text in [readme] + [p.read_text() for p in (ROOT / "launch").glob("*.launch")]:
        assert not re.search(r"rqt_image_view\s+/", text), "Debian ships no rqt_image_view: run image_view"
