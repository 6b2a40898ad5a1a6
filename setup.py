# Installed by catkin_python_setup(); not meant to be run by hand.
from setuptools import setup
from catkin_pkg.python_setup import generate_distutils_setup

setup(**generate_distutils_setup(
    packages=["harvest_view_planning"] + [f"harvest_view_planning.{p}" for p in (
        "common", "arm", "world", "episodes", "planners", "act", "detector", "experiments", "ros")],
    package_dir={"": "src"},
))
