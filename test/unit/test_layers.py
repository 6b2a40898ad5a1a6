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


# The layers, lowest first (docs/ARCHITECTURE.md draws them), one folder each (act/ and detector/
# sit beside planners/ as their own packages). A module may import its own layer and those below
# it, never one above: the arm knows nothing of planners, planners nothing of experiments, and only
# the edge (the command line, the ROS nodes) sees everything.
LAYERS = [
    ("base", {"__init__", "errors", "common"}),
    ("arm", {"arm"}),
    ("world", {"world"}),
    ("data and the episode runner", {"episodes"}),
    ("planners and perception", {"planners", "act", "detector"}),
    ("experiments", {"experiments", "detector.confidence", "detector.commands"}),
    ("edge", {"cli", "ros", "msg", "srv"}),  # msg, srv: the messages catkin generates
]


def test_the_package_root_shows_the_layers():
    """`ls src/harvest_view_planning` is the architecture: the layer folders, and at the root only
    the package's paths (__init__), its errors and the command line. A new module goes into the
    folder of its layer."""
    root = {p.name for p in PKG.iterdir() if p.name != "__pycache__" and not p.name.startswith(".")}
    folders = {n for _, names in LAYERS for n in names if "." not in n} - {"__init__", "errors", "cli"}
    assert root - {"msg", "srv"} == {"__init__.py", "errors.py", "cli.py"} | (folders - {"msg", "srv"})


def module_name(rel: Path) -> str:
    parts = list(rel.with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" and len(parts) > 1 else parts)


def layer_of(module: str) -> int:
    """The most specific entry wins: detector.confidence before detector."""
    best = None
    for i, (_, names) in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and (best is None or len(name) > len(best[1])):
                best = (i, name)
    assert best is not None, f"{module} is in no layer: add it to LAYERS (and docs/ARCHITECTURE.md)"
    return best[0]


def package_imports(rel: Path, text: str) -> set[str]:
    """Modules of this package that the module at ``rel`` imports (lazily or not)."""
    out = set()
    depth = len(rel.parts) - 1
    for node in ast.walk(ast.parse(text, str(rel))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(rel.parts[:-1])[:max(depth - (node.level - 1), 0)]
            if node.module:
                out.add(".".join([*base, *node.module.split(".")]))
            else:  # from . import x: x is a module or a name of the package's __init__
                out.update(".".join([*base, a.name]) if (PKG.joinpath(*base, a.name + ".py").is_file()
                           or PKG.joinpath(*base, a.name).is_dir()) else ".".join(base) or "__init__" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("harvest_view_planning"):
            out.add(node.module[len("harvest_view_planning."):] or "__init__")
    return {m or "__init__" for m in out}


def test_imports_go_down_the_layers_only():
    problems = []
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG)
        mod = module_name(rel)
        for imported in package_imports(rel, p.read_text()):
            if layer_of(imported) > layer_of(mod):
                problems.append(f"{mod} ({LAYERS[layer_of(mod)][0]}) imports {imported} ({LAYERS[layer_of(imported)][0]})")
    assert not problems, "\n".join(sorted(problems))


def test_there_is_no_import_circle():
    graph = {}
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG)
        graph[module_name(rel)] = {m for m in package_imports(rel, p.read_text()) if m != module_name(rel)}
    graph = {k: {m for m in v if m in graph} for k, v in graph.items()}
    done, stack, circles = set(), [], []

    def visit(node):
        if node in stack:
            circles.append(" -> ".join(stack[stack.index(node):] + [node]))
            return
        if node in done:
            return
        stack.append(node)
        for nxt in sorted(graph[node]):
            visit(nxt)
        stack.pop()
        done.add(node)
    for node in sorted(graph):
        visit(node)
    assert not circles, "\n".join(circles)


def test_the_layer_check_sees_an_upward_import():
    """An arm module importing a planner is caught (the check is not vacuous)."""
    assert (layer_of("arm.motion") < layer_of("planners.expert") < layer_of("experiments.evaluate")
            < layer_of("ros.planner_node"))
    assert "planners.expert" in package_imports(Path("arm/motion.py"),
                                                "def f():\n    from ..planners.expert import ScriptedExpert\n")
    assert "act.policy" in package_imports(Path("detector/model.py"), "from ..act.policy import x\n")
