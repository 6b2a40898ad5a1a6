"""Shared fixtures. Tests are split in tiers: unit/ (plain pytest, no ROS master), ros/ (a
sourced workspace, no master), rostest/ (launch files with their own master, via rostest)."""
from __future__ import annotations

import pytest

from harvest_view_planning.config import SceneConfig


@pytest.fixture(scope="session")
def sim():
    """One simulator for the session (building a PyBullet world costs ~50 ms, scenes ~1 s)."""
    from harvest_view_planning.sim import Simulator
    s = Simulator()
    yield s
    s.close()


@pytest.fixture(scope="session")
def pepper_scene(sim):
    """Scene 3 (train split), pepper, medium occlusion, at occluded viewpoint 0."""
    return sim.reset(3, SceneConfig(crop="pepper", occlusion="medium"), 0)
