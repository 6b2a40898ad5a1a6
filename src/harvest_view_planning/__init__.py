"""harvest_view_planning: viewpoint planning for robotic harvesting under occlusion.

The core package never imports rospy or generated messages; ROS adapters live in
``harvest_view_planning.ros``.
"""
from pathlib import Path

__version__ = "0.1.0"



def _package_root() -> Path:
    # Under a catkin devel space this file is exec'd from a generated shim elsewhere, so
    # __file__ is not to be trusted; the package's __path__ holds the real source folder.
    for entry in list(globals().get("__path__", [])) + [str(Path(__file__).parent)]:
        root = Path(entry).resolve().parents[1]
        if (root / "package.xml").is_file():
            return root
    raise ImportError("harvest_view_planning: cannot find the package root (package.xml) from " + __file__)


#: Root of the catkin package (the repository): urdf/, config/, launch/ live here.
PACKAGE_ROOT = _package_root()
URDF_PATH = PACKAGE_ROOT / "urdf" / "ur5e_camera.urdf"
CONFIG_DIR = PACKAGE_ROOT / "config"
