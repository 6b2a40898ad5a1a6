"""harvest_view_planning: viewpoint planning for robotic harvesting under occlusion.

The core package never imports rospy or generated messages; ROS adapters live in
``harvest_view_planning.ros``.
"""
from pathlib import Path

__version__ = "0.1.0"

#: Root of the catkin package (the repository): urdf/, config/, launch/ live here.
PACKAGE_ROOT = Path(__file__).resolve().parents[2]
URDF_PATH = PACKAGE_ROOT / "urdf" / "ur5e_camera.urdf"
CONFIG_DIR = PACKAGE_ROOT / "config"
