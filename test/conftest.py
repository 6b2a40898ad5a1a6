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


class _Payload:
    """Unpickling this calls open(marker, "w"): a torch file that runs code when loaded."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def malicious_torch_file(tmp_path):
    """``make(path, **fields) -> marker``: writes a torch file holding ``fields`` and a payload
    that creates ``marker`` if the file is ever unpickled with code allowed."""
    def make(path, **fields):
        import torch
        marker = tmp_path / f"{path.stem}_payload_ran"
        torch.save({**fields, "payload": _Payload(marker)}, path)
        return marker
    return make
