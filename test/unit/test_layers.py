"""The core never imports rospy or the ROS edge (src/harvest_view_planning/ros/): nodes are thin
wrappers around it, and only the command line (cli.py) hands ROS parts (a bag writer, the
launch drivers) to the core."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "src" / "harvest_view_planning"
EDGE = {"cli.py"}  # the command line: parses, dispatches, may start the ROS paths


def ros_imports(rel: Path, text: str) -> list[str]:
    """Imports of ROS in the source ``text`` of the module at ``rel`` (relative to the package)."""
    found = []
    depth = len(rel.parts) - 1  # package levels below harvest_view_planning
    for node in ast.walk(ast.parse(text, str(rel))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                base = list(rel.parts[:-1])[:max(depth - (node.level - 1), 0)]
                names = [".".join(["harvest_view_planning", *base, *(node.module or "").split(".")]).strip(".")]
            else:
                names = [node.module or ""]
        else:
            continue
        for name in names:
            top = name.split(".")
            if top[0] in ("rospy", "rosbag", "tf2_ros", "roslaunch") or top[:2] == ["harvest_view_planning", "ros"]:
                found.append(f"{rel}:{node.lineno} imports {name}")
    return found


def core_modules():
    return [p for p in PKG.rglob("*.py") if p.relative_to(PKG).parts[0] != "ros" and p.name not in EDGE]


def test_the_core_never_imports_rospy_or_the_ros_edge():
    assert len(core_modules()) > 20
    problems = [line for p in core_modules() for line in ros_imports(p.relative_to(PKG), p.read_text())]
    assert not problems, "\n".join(problems)


def test_the_scan_resolves_relative_imports():
    """A lazy `from .ros.bags import ...` inside a function is found (collect.py had one), and
    `from ..ros import x` from a subpackage too; `from .rosette` is not ROS."""
    src = "def f():\n    from .ros.bags import write_episode_bag\n    import rospy\n    from .rosette import y\n"
    found = [line.split(" imports ")[1] for line in ros_imports(Path("collect.py"), src)]
    assert found == ["harvest_view_planning.ros.bags", "rospy"]
    found = [line.split(" imports ")[1] for line in ros_imports(Path("act/train.py"), "from ..ros import bags\n")]
    assert found == ["harvest_view_planning.ros"]
