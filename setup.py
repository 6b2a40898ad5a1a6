# Installed by catkin_python_setup(); not meant to be run by hand.
from setuptools import setup
from catkin_pkg.python_setup import generate_distutils_setup

setup(**generate_distutils_setup(
    packages=["harvest_view_planning", "harvest_view_planning.ros", "harvest_view_planning.act",
              "harvest_view_planning.detector"],
    package_dir={"": "src"},
))
